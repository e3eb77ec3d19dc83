//! The same evaluation in-process, through `openvln up`, and through a router with two simulator
//! processes, a policy and a metrics service gives the same per-episode result lines; killing a
//! worker mid-run loses and doubles nothing; the metrics come back over REST; one worker flying
//! three episodes at once (`worker.episodes_at_once`) gives the same results, each lane its UAV.

use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use openvln_e2e::*;

const EPISODES: usize = 16;

fn eval_args<'a>(policy: &'a str, data: &'a str, out: &'a str) -> Vec<&'a str> {
    vec![
        "eval", "--policy", policy, "--data", data, "--out", out, "--name", "m", "--seed", "7",
    ]
}

#[test]
fn in_process_embedded_and_distributed_runs_agree() {
    let d = scratch("equivalence");
    let data = small_dataset(&d, EPISODES);
    let ckpt = checkpoint(&d);
    let (data, ckpt_policy) = (
        data.to_str().unwrap().to_string(),
        format!("checkpoint:{}", ckpt.display()),
    );
    let file = "m_test_seen_l1.jsonl";
    for (policy, window) in [("random", "0"), (ckpt_policy.as_str(), "5")] {
        let tag = if policy == "random" { "random" } else { "ckpt" };
        let out = |what: &str| {
            d.join(format!("{tag}-{what}"))
                .to_str()
                .unwrap()
                .to_string()
        };
        let local = out("local");
        run_ok(&eval_args(policy, &data, &local));
        let expected = results_by_id(&d.join(&local).join(file));
        assert_eq!(expected.len(), EPISODES);

        let up = out("up");
        let mut args = vec!["up"];
        args.extend(eval_args(policy, &data, &up));
        args.extend([
            "--workers",
            "2",
            "--batch-window-ms",
            window,
            "--no-dashboard",
        ]);
        run_ok(&args);
        assert_eq!(
            results_by_id(&d.join(&up).join(file)),
            expected,
            "{policy}: openvln up differs from in-process"
        );

        let logs = d.join(format!("{tag}-logs"));
        std::fs::create_dir_all(&logs).unwrap();
        let stack = Stack::start(
            &logs,
            2,
            &[
                "--policy",
                policy,
                "--data",
                &data,
                "--batch-window-ms",
                window,
            ],
        );
        stack.wait_for_simulators(2);
        let dist = out("dist");
        let mut args = eval_args(policy, &data, &dist);
        args.extend(["--run", tag]);
        stack.eval(&args);
        assert_eq!(
            results_by_id(&d.join(&dist).join(file)),
            expected,
            "{policy}: distributed differs from in-process"
        );

        // The metrics service's table is the in-process one, and its counters add up.
        let summary: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(d.join(&local).join("summary.json")).unwrap(),
        )
        .unwrap();
        let url = format!(
            "http://127.0.0.1:{}/openvln/metrics/{tag}/**",
            stack.rest_port
        );
        let mut replies = serde_json::Value::Null;
        wait_for("the metrics over REST", Duration::from_secs(20), || {
            let out = Command::new("curl")
                .args(["-sf", &url])
                .output()
                .expect("curl (installed by scripts/test)");
            replies = serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
            replies.as_array().is_some_and(|a| {
                a.iter().any(|r| {
                    r["key"] == format!("openvln/metrics/{tag}/counters")
                        && r["value"]["episodes_done"] == EPISODES
                })
            })
        });
        let table = replies
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["key"] == format!("openvln/metrics/{tag}/table"))
            .expect("a table reply");
        assert_eq!(
            table["value"], summary,
            "metrics service table vs in-process summary.json"
        );
        let counters = replies
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["key"] == format!("openvln/metrics/{tag}/counters"))
            .unwrap();
        let workers = counters["value"]["workers"].as_object().unwrap();
        let flown: u64 = workers
            .values()
            .map(|w| w["episodes"].as_u64().unwrap())
            .sum();
        assert_eq!(flown, EPISODES as u64, "{counters}");
        // Both workers took part in the random run. The checkpoint's episodes end after one
        // step, so the first worker to find the coordinator (workers poll every 200 ms) can fly
        // all 16 before the other asks: CI saw exactly that.
        if tag == "random" {
            assert_eq!(workers.len(), 2, "{counters}");
        }
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn killing_a_worker_mid_run_loses_and_doubles_nothing() {
    let d = scratch("kill");
    let data = small_dataset(&d, EPISODES);
    let data = data.to_str().unwrap().to_string();
    let local = d.join("local");
    run_ok(&eval_args("random", &data, local.to_str().unwrap()));
    let expected = results_by_id(&local.join("m_test_seen_l1.jsonl"));

    let logs = d.join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    let mut stack = Stack::start(&logs, 2, &["--policy", "random"]);
    let dist = d.join("dist");
    let file = dist.join("m_test_seen_l1.jsonl");
    let mut args = eval_args("random", &data, dist.to_str().unwrap());
    args.extend([
        "--connect",
        &stack.endpoint,
        "--lease-ms",
        "2000",
        "--run",
        "kill",
    ]);
    stack.procs.spawn("eval", &logs, &args);
    // Kill sim-0 once the run is under way (some results written, most not).
    wait_for("the first results", Duration::from_secs(120), || {
        std::fs::read_to_string(&file)
            .map(|t| t.lines().count() >= 2)
            .unwrap_or(false)
    });
    stack.procs.kill("sim-0");
    let eval = stack
        .procs
        .0
        .iter_mut()
        .find(|(n, _)| n == "eval")
        .map(|(_, c)| c)
        .unwrap();
    let mut status = None;
    wait_for(
        "the evaluation to finish on the other worker",
        Duration::from_secs(300),
        || {
            status = eval.try_wait().unwrap();
            status.is_some()
        },
    );
    assert!(
        status.unwrap().success(),
        "{}",
        std::fs::read_to_string(logs.join("eval.log")).unwrap_or_default()
    );
    let got = results_by_id(&file);
    let ids: Vec<&str> = got.iter().map(|(id, _)| id.as_str()).collect();
    let mut unique = ids.clone();
    unique.dedup();
    assert_eq!(ids.len(), unique.len(), "an episode counted twice");
    assert_eq!(
        got, expected,
        "every episode exactly once, with the in-process result"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn one_worker_flies_episodes_at_once_with_the_in_process_results() {
    let d = scratch("at-once");
    let data = small_dataset(&d, 6);
    let data = s(&data);
    let local = d.join("local");
    run_ok(&eval_args("random", &data, &s(&local)));
    let expected = results_by_id(&local.join("m_test_seen_l1.jsonl"));

    let logs = d.join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    let mut stack = Stack::start(&logs, 0, &["--policy", "random"]);
    let bus = client(&stack.endpoint);
    // (UAV, episode, started) in the order announced.
    let announced = Arc::new(Mutex::new(Vec::<(String, String, bool)>::new()));
    let _episodes = {
        let announced = announced.clone();
        bus.subscribe(
            "openvln/episodes/*",
            openvln_schemas::WireEncoding::Json,
            move |_, e: serde_json::Value| {
                announced.lock().unwrap().push((
                    e["worker"].as_str().unwrap_or_default().into(),
                    e["episode_id"].as_str().unwrap_or_default().into(),
                    e["end"].is_null(),
                ))
            },
        )
        .unwrap()
    };
    // At a watchable pace each episode lasts long enough for the three lanes to overlap.
    stack.procs.spawn_cmd(
        "sim-0",
        &logs,
        openvln()
            .args(["serve", "simulator", "--connect", &stack.endpoint])
            .args(["--id", "sim-0"])
            .env("OPENVLN_WORKER__EPISODES_AT_ONCE", "3")
            .env("OPENVLN_WORKER__PACE_HZ", "20"),
    );
    wait_for("the worker", Duration::from_secs(30), || {
        status_of(&bus, "simulator", "sim-0").is_some()
    });
    let dist = d.join("dist");
    let dist_arg = s(&dist);
    let mut args = eval_args("random", &data, &dist_arg);
    args.extend(["--run", "at-once"]);
    stack.eval(&args);
    assert_eq!(
        results_by_id(&dist.join("m_test_seen_l1.jsonl")),
        expected,
        "three lanes of one worker give the in-process results"
    );
    // The last end announcements may still be on their way.
    wait_for("every announcement", Duration::from_secs(10), || {
        announced.lock().unwrap().len() >= 2 * expected.len()
    });
    let announced = announced.lock().unwrap().clone();
    let uavs: std::collections::BTreeSet<&str> =
        announced.iter().map(|(u, _, _)| u.as_str()).collect();
    assert_eq!(
        uavs.into_iter().collect::<Vec<_>>(),
        ["sim-0", "sim-0-1", "sim-0-2"],
        "{announced:?}"
    );
    // Some moment had two or more episodes in flight.
    let mut flying = 0i32;
    let most = announced
        .iter()
        .map(|(_, _, started)| {
            flying += if *started { 1 } else { -1 };
            flying
        })
        .max();
    assert!(most >= Some(2), "{announced:?}");
    assert_eq!(announced.len(), 2 * expected.len(), "{announced:?}");
    stack.procs.terminate("sim-0");
    let _ = std::fs::remove_dir_all(&d);
}
