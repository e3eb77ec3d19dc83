//! 10,000 malformed or wrong-encoding messages on every key a service listens to: each service
//! still answers, its status counts them, and a following evaluation is unaffected.

use std::time::Duration;

use openvln_e2e::*;
use openvln_schemas::{ServiceStatus, WeightsAnnouncement, WireEncoding, codec, keys};

const FLOOD: usize = 10_000;

/// Bad payload number `i`: garbage, truncated, a valid message in the wrong encoding, or none.
fn bad(i: usize, valid_json: &[u8], valid_cbor: &[u8]) -> (Vec<u8>, &'static str) {
    match i % 5 {
        0 => (vec![0xff; i % 97], "application/cbor"),
        1 => (b"{\"not\": \"it\"".to_vec(), "application/json"),
        2 => (valid_json.to_vec(), "text/plain"),
        3 => (valid_cbor.to_vec(), "application/json"),
        _ => (
            valid_cbor[..valid_cbor.len() / 2].to_vec(),
            "application/cbor",
        ),
    }
}

fn status(bus: &openvln_bus::Bus, service: &str, id: &str) -> ServiceStatus {
    let replies = bus
        .query_all(&keys::status(service, id), Some(Duration::from_secs(5)))
        .unwrap();
    let payload = replies
        .into_iter()
        .find_map(|r| r.payload.ok())
        .unwrap_or_else(|| panic!("{service} {id} does not answer"));
    serde_json::from_slice(&payload).unwrap()
}

#[test]
fn floods_of_bad_messages_change_nothing() {
    let d = scratch("flood");
    let data = small_dataset(&d, 6);
    let data = data.to_str().unwrap().to_string();
    let local = d.join("local");
    run_ok(&[
        "eval",
        "--policy",
        "random",
        "--data",
        &data,
        "--out",
        local.to_str().unwrap(),
        "--name",
        "m",
    ]);
    let expected = results_by_id(&local.join("m_test_seen_l1.jsonl"));

    let logs = d.join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    let stack = Stack::start(&logs, 1, &["--policy", "random"]);
    let bus = client(&stack.endpoint);
    wait_for("the services", Duration::from_secs(30), || {
        bus.alive("openvln/alive/**", Duration::from_secs(1))
            .map(|a| a.len() >= 3)
            .unwrap_or(false)
    });
    let weights = WeightsAnnouncement {
        version: 1,
        checkpoint: "/nowhere".into(),
    };
    let (wj, wc) = (
        codec::encode(&weights, WireEncoding::Json),
        codec::encode(&weights, WireEncoding::Cbor),
    );
    for i in 0..FLOOD {
        let (p, mime) = bad(i, &wj, &wc);
        bus.put_bytes(keys::POLICY_WEIGHTS, p.clone(), mime)
            .unwrap();
        bus.put_bytes(&keys::result("flood", "w"), p, mime).unwrap();
    }
    // Queries: the policy's act key (it takes CBOR), with a bad payload or none.
    for i in 0..FLOOD {
        let (p, mime) = bad(i, &wj, &wc);
        let replies = bus
            .query_bytes(keys::POLICY_ACT, p, mime, Duration::from_secs(5))
            .unwrap();
        assert!(
            replies.iter().all(|r| r.payload.is_err()),
            "a bad request got an answer: {replies:?}"
        );
    }
    wait_for(
        "every refusal to be counted",
        Duration::from_secs(60),
        || {
            let p = status(&bus, "policy", "policy-0");
            let m = status(&bus, "metrics", "metrics-0");
            p.rejects.get(keys::POLICY_ACT) == Some(&(FLOOD as u64))
                && p.rejects.get(keys::POLICY_WEIGHTS) == Some(&(FLOOD as u64))
                && m.rejects.get(keys::RESULTS_ALL) == Some(&(FLOOD as u64))
        },
    );
    assert_eq!(
        status(&bus, "policy", "policy-0")
            .counters
            .get("reloads")
            .copied()
            .unwrap_or(0),
        0,
        "no bad message reached the policy"
    );
    assert_eq!(status(&bus, "simulator", "sim-0").service, "simulator");

    // A good evaluation, with the coordinator's own keys flooded while it runs.
    let flooding = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let flooder = {
        let (bus, flooding) = (bus.clone(), flooding.clone());
        std::thread::spawn(move || {
            let mut n = 0usize;
            while flooding.load(std::sync::atomic::Ordering::SeqCst) {
                let (p, mime) = bad(n, b"{}", &[0xa0]);
                for key in ["openvln/eval/*/lease", "openvln/eval/*/submit"] {
                    let _ = bus.query_bytes(key, p.clone(), mime, Duration::from_secs(2));
                }
                n += 1;
            }
            n
        })
    };
    let dist = d.join("dist");
    stack.eval(&[
        "eval",
        "--policy",
        "random",
        "--data",
        &data,
        "--out",
        dist.to_str().unwrap(),
        "--name",
        "m",
        "--run",
        "flood",
    ]);
    flooding.store(false, std::sync::atomic::Ordering::SeqCst);
    let sent = flooder.join().unwrap();
    assert!(sent > 0);
    assert_eq!(results_by_id(&dist.join("m_test_seen_l1.jsonl")), expected);

    // SIGTERM: each service withdraws its liveliness token and exits 0.
    let mut stack = stack;
    for name in ["sim-0", "policy", "metrics"] {
        let child = stack
            .procs
            .0
            .iter_mut()
            .find(|(n, _)| n == name)
            .map(|(_, c)| c)
            .unwrap();
        let pid = child.id().to_string();
        assert!(
            std::process::Command::new("kill")
                .args(["-TERM", &pid])
                .status()
                .unwrap()
                .success()
        );
        let mut status = None;
        wait_for(
            &format!("{name} to stop on SIGTERM"),
            Duration::from_secs(30),
            || {
                status = child.try_wait().unwrap();
                status.is_some()
            },
        );
        assert!(status.unwrap().success(), "{name} exited with {status:?}");
    }
    wait_for("the tokens to go", Duration::from_secs(10), || {
        bus.alive("openvln/alive/**", Duration::from_secs(1))
            .map(|a| a.is_empty())
            .unwrap_or(false)
    });
    bus.close();
    let _ = std::fs::remove_dir_all(&d);
}

/// `openvln flood` (junk queries at the policy's act and sample keys and the metrics table, junk
/// weights and results puts) while an evaluation runs: the evaluation's results and the metrics
/// service's table are the in-process ones, and the services count what they refused.
#[test]
fn a_flood_at_the_policy_and_metrics_during_an_evaluation_changes_nothing() {
    let d = scratch("flood-during");
    let (data, local) = random_reference(&d, 6);
    let expected = results_by_id(&local.join("m_test_seen_l1.jsonl"));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(local.join("summary.json")).unwrap())
            .unwrap();

    let logs = d.join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    let mut stack = Stack::start(&logs, 2, &["--policy", "random"]);
    stack.wait_for_simulators(2);
    let flood_out = d.join("flood.out");
    let flood = openvln()
        .args(["flood", "--connect", &stack.endpoint, "--count", "30000"])
        .args(["--seconds", "60", "--run", "during"])
        .stdout(std::fs::File::create(&flood_out).unwrap())
        .stderr(std::fs::File::create(logs.join("flood.log")).unwrap())
        .spawn()
        .unwrap();
    stack.procs.0.push(("flood".into(), flood));
    let dist = d.join("dist");
    stack.eval(&[
        "eval",
        "--policy",
        "random",
        "--data",
        &data,
        "--out",
        &s(&dist),
        "--name",
        "m",
        "--run",
        "during",
    ]);
    assert_eq!(
        results_by_id(&dist.join("m_test_seen_l1.jsonl")),
        expected,
        "the evaluation under the flood"
    );
    let mut done = None;
    wait_for("the flood to end", Duration::from_secs(90), || {
        done = stack
            .procs
            .0
            .iter_mut()
            .find(|(n, _)| n == "flood")
            .unwrap()
            .1
            .try_wait()
            .unwrap();
        done.is_some()
    });
    let report = std::fs::read_to_string(&flood_out).unwrap();
    assert!(
        done.unwrap().success(),
        "flood: {}\n{report}",
        std::fs::read_to_string(logs.join("flood.log")).unwrap_or_default()
    );
    eprintln!("{report}");
    assert!(report.contains("sent 30000 junk messages"), "{report}");

    // The metrics service's table is the in-process summary, junk results notwithstanding.
    let bus = client(&stack.endpoint);
    let mut table = serde_json::Value::Null;
    wait_for("the metrics table", Duration::from_secs(20), || {
        table = bus
            .query_all(
                &keys::metrics("during", "table"),
                Some(Duration::from_secs(2)),
            )
            .ok()
            .and_then(|r| r.into_iter().find_map(|r| r.payload.ok()))
            .and_then(|p| serde_json::from_slice(&p).ok())
            .unwrap_or_default();
        table == summary
    });
    // Each service says what it refused.
    let (p, m) = (
        status(&bus, "policy", "policy-0"),
        status(&bus, "metrics", "metrics-0"),
    );
    for key in [
        keys::POLICY_ACT,
        keys::POLICY_SAMPLE,
        keys::POLICY_WEIGHTS_UPDATE,
    ] {
        assert!(
            p.rejects.get(key).is_some_and(|&n| n > 0),
            "{key}: {:?}",
            p.rejects
        );
    }
    assert!(
        m.rejects.get(keys::RESULTS_ALL).is_some_and(|&n| n > 0),
        "{:?}",
        m.rejects
    );
    bus.close();
    drop(stack);
    let _ = std::fs::remove_dir_all(&d);
}
