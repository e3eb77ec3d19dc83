//! Who may say what (issue 14): a router with the access control of `deploy/acl.toml` and a
//! password per identity (`scripts/make-credentials`). A session without credentials, or with a
//! wrong password, cannot connect; a client logged in as the dashboard cannot publish weights or
//! a result, answer for the policy or hand in work (nothing reaches the services, the router logs
//! each refusal); an authorised simulator that hands in forged or replayed results is refused by
//! the coordinator and counted; and the evaluation through the secured stack gives the in-process
//! results.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use openvln_e2e::*;
use openvln_schemas::{
    EpisodeResult, LeaseReply, LeaseRequest, Submission, SubmitReply, WireEncoding, keys,
};

#[test]
fn the_router_refuses_what_an_identity_may_not_say() {
    let d = scratch("acl");
    let (data, local) = random_reference(&d, 4);
    let expected = results_by_id(&local.join("m_test_seen_l1.jsonl"));
    let in_process: Vec<EpisodeResult> =
        openvln_schemas::jsonl::read(&local.join("m_test_seen_l1.jsonl"), "results").unwrap();

    let secrets = Secrets::make(&d.join("secrets"));
    let logs = d.join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    let mut procs = Procs::default();
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut router = vec!["router", "--listen", &endpoint, "--rest-port", "0"];
    let router_args = secrets.router_args();
    router.extend(router_args.iter().map(String::as_str));
    procs.spawn("router", &logs, &router);
    wait_for("the router", Duration::from_secs(30), || {
        std::net::TcpStream::connect(("127.0.0.1", port)).is_ok()
    });
    let log = |n: &str| std::fs::read_to_string(logs.join(format!("{n}.log"))).unwrap_or_default();

    // Logged in, a session is connected; without credentials or with a wrong password it is not.
    let dashboard = secrets.client(&endpoint, "dashboard");
    wait_for("the dashboard to connect", Duration::from_secs(10), || {
        !dashboard.routers().is_empty()
    });
    let refused = |config: openvln_bus::BusConfig| match openvln_bus::Bus::open(&config) {
        Ok(bus) => bus.routers().is_empty(),
        Err(e) => e
            .to_string()
            .contains("refuses a session without the right user"),
    };
    let anonymous = openvln_bus::BusConfig::default().client_of(&endpoint);
    assert!(refused(anonymous.clone()), "no credentials, connected");
    assert!(
        refused(anonymous.with_login("dashboard", "not-the-password")),
        "a wrong password, connected"
    );

    // Witnesses: what a policy service and the metrics service would receive.
    let weights_seen = Arc::new(AtomicU64::new(0));
    let policy_eye = secrets.client(&endpoint, "policy");
    let _weights = policy_eye
        .subscribe_raw(keys::POLICY_WEIGHTS_UPDATE, {
            let n = weights_seen.clone();
            move |_, _, _| {
                n.fetch_add(1, Ordering::SeqCst);
            }
        })
        .unwrap();
    let results_seen = Arc::new(Mutex::new(Vec::<String>::new()));
    let metrics_eye = secrets.client(&endpoint, "metrics");
    let _results = metrics_eye
        .subscribe_raw(keys::RESULTS_ALL, {
            let seen = results_seen.clone();
            move |key, _, _| seen.lock().unwrap().push(key.to_string())
        })
        .unwrap();
    let trainer = secrets.client(&endpoint, "trainer");

    // The dashboard tries to publish weights and a result, and to answer for the policy.
    let junk = b"\xa1junk".to_vec();
    dashboard
        .put_bytes(
            keys::POLICY_WEIGHTS_UPDATE,
            junk.clone(),
            "application/cbor",
        )
        .unwrap();
    dashboard
        .put_bytes(
            &keys::result("sec", "dashboard"),
            br#"{"forged":true}"#.to_vec(),
            "application/json",
        )
        .unwrap();
    let acted = Arc::new(AtomicU64::new(0));
    let _fake_policy = dashboard
        .serve_json(keys::POLICY_ACT, {
            let n = acted.clone();
            move |_| {
                n.fetch_add(1, Ordering::SeqCst);
                vec![]
            }
        })
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    // The trainer may: its put arrives, and the dashboard's, sent before it, never did.
    trainer
        .put_bytes(keys::POLICY_WEIGHTS_UPDATE, junk, "application/cbor")
        .unwrap();
    wait_for("the trainer's weights", Duration::from_secs(10), || {
        weights_seen.load(Ordering::SeqCst) >= 1
    });

    // An evaluation through the secured stack: a policy service and the coordinator, each
    // logged in as itself; the simulator comes after the forger below.
    let with = |identity: &str, args: &[&str]| {
        let mut c = openvln();
        c.args(args).envs(secrets.env(identity));
        c
    };
    procs.spawn_cmd(
        "policy",
        &logs,
        &mut with(
            "policy",
            &[
                "serve",
                "policy",
                "--policy",
                "random",
                "--connect",
                &endpoint,
                "--id",
                "policy-0",
            ],
        ),
    );
    let dist = d.join("dist");
    procs.spawn_cmd(
        "eval",
        &logs,
        &mut with(
            "coordinator",
            &[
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
                "sec",
                "--connect",
                &endpoint,
            ],
        ),
    );

    // An authorised simulator that forges: it takes a lease, then hands in another episode's
    // result, a result under a lease never granted, one under its lease in another worker's
    // name, the true result (accepted) and that again (a replay).
    let forger = secrets.client(&endpoint, "simulator");
    let mut assignment = None;
    wait_for("a lease for the forger", Duration::from_secs(60), || {
        let asked: Result<LeaseReply, _> = forger.query(
            keys::LEASE_ANY,
            &LeaseRequest {
                worker: "forger".into(),
                renew: None,
            },
            WireEncoding::Json,
            WireEncoding::Json,
        );
        if let Ok(LeaseReply::Granted(a)) = asked {
            assignment = Some(*a);
        }
        assignment.is_some()
    });
    let a = assignment.unwrap();
    let mine = in_process
        .iter()
        .find(|r| r.episode_id == a.episode.id)
        .unwrap()
        .clone();
    let other = in_process
        .iter()
        .find(|r| r.episode_id != a.episode.id)
        .unwrap()
        .clone();
    let hand_in = |worker: &str, lease: u64, result: &EpisodeResult| -> SubmitReply {
        forger
            .query(
                &a.submit_key(),
                &Submission {
                    worker: worker.into(),
                    lease,
                    result: result.clone(),
                },
                WireEncoding::Json,
                WireEncoding::Json,
            )
            .unwrap()
    };
    assert_eq!(hand_in("forger", a.lease, &other), SubmitReply::Unknown);
    assert_eq!(
        hand_in("forger", a.lease ^ 0x5a5a, &mine),
        SubmitReply::Unknown
    );
    assert_eq!(hand_in("sim-0", a.lease, &mine), SubmitReply::Unknown);
    assert_eq!(hand_in("forger", a.lease, &mine), SubmitReply::Accepted);
    assert_eq!(hand_in("forger", a.lease, &mine), SubmitReply::Duplicate);
    // The dashboard hands in too: the router drops its query, the coordinator never sees it.
    let _ = dashboard.query_bytes(
        &a.submit_key(),
        serde_json::to_vec(&Submission {
            worker: "forger".into(),
            lease: a.lease,
            result: other.clone(),
        })
        .unwrap(),
        "application/json",
        Duration::from_secs(1),
    );
    // The coordinator counted each refusal by kind (read by the dashboard, which may ask).
    let counters = {
        let mut counters = Default::default();
        wait_for("the coordinator's status", Duration::from_secs(10), || {
            let replies = dashboard
                .query_all("openvln/coordinator/*/status", Some(Duration::from_secs(2)))
                .unwrap_or_default();
            let status = replies
                .into_iter()
                .filter_map(|r| r.payload.ok())
                .find_map(|p| serde_json::from_slice::<openvln_schemas::ServiceStatus>(&p).ok());
            if let Some(s) = status {
                counters = s.counters;
                return true;
            }
            false
        });
        counters
    };
    let count = |k: &str| counters.get(k).copied().unwrap_or(0);
    assert_eq!(
        (
            count("refused"),
            count("refused_wrong_item"),
            count("refused_unknown_lease"),
            count("refused_forged"),
            count("duplicates"),
        ),
        (3, 1, 1, 1, 1),
        "{counters:?}"
    );

    // An honest simulator flies the rest; the run ends with the in-process results.
    procs.spawn_cmd(
        "sim-0",
        &logs,
        &mut with(
            "simulator",
            &[
                "serve",
                "simulator",
                "--connect",
                &endpoint,
                "--id",
                "sim-0",
            ],
        ),
    );
    let mut status = None;
    wait_for("the evaluation", Duration::from_secs(180), || {
        status = procs
            .0
            .iter_mut()
            .find(|(n, _)| n == "eval")
            .unwrap()
            .1
            .try_wait()
            .unwrap();
        status.is_some()
    });
    assert!(
        status.unwrap().success(),
        "eval: {}\nsim: {}\nrouter: {}",
        log("eval"),
        log("sim-0"),
        log("router")
    );
    assert_eq!(
        results_by_id(&dist.join("m_test_seen_l1.jsonl")),
        expected,
        "secured stack vs in-process"
    );

    // Nothing the dashboard said arrived: one weights update (the trainer's), only the
    // coordinator's results, and no request was ever sent to its fake policy.
    assert_eq!(weights_seen.load(Ordering::SeqCst), 1);
    wait_for(
        "every result at the metrics witness",
        Duration::from_secs(10),
        || results_seen.lock().unwrap().len() >= expected.len(),
    );
    let results = results_seen.lock().unwrap().clone();
    assert_eq!(results.len(), expected.len(), "{results:?}");
    assert!(
        results.iter().all(|k| !k.ends_with("/dashboard")),
        "{results:?}"
    );
    assert_eq!(
        acted.load(Ordering::SeqCst),
        0,
        "the dashboard answered for the policy"
    );
    // Each refusal is in the router's log.
    let router_log = log("router");
    for key in [
        keys::POLICY_WEIGHTS_UPDATE,
        "openvln/results/sec/dashboard",
        keys::POLICY_ACT,
        "submit",
    ] {
        assert!(
            router_log
                .lines()
                .any(|l| l.contains("ACL refused") && l.contains(key)),
            "no refusal of {key} in the router's log:\n{router_log}"
        );
    }
    // And nothing else: the table refused none of what the honest services said (a decision
    // from zenoh's cache names the session by its id only).
    let dashboard_zid = dashboard.zid();
    let others: Vec<&str> = router_log
        .lines()
        .filter(|l| l.contains("ACL refused"))
        .filter(|l| !l.contains("Username(dashboard)") && !l.contains(&dashboard_zid))
        .collect();
    assert!(
        others.is_empty(),
        "refusals of honest services: {others:#?}"
    );
    let refusals: Vec<&str> = router_log
        .lines()
        .filter(|l| l.contains("ACL refused"))
        .collect();
    eprintln!(
        "{} refusals in the router's log, e.g.:\n{}",
        refusals.len(),
        refusals[0]
    );
    drop(procs);
    let _ = std::fs::remove_dir_all(&d);
}

/// A mutual-TLS link carries queries and samples both ways at once and does not drop: every query
/// is answered. zenoh-link-tls 1.10.2 let a link's reader and writer into one rustls connection at
/// once, and under such traffic the link dropped ("TX task failed: handshake not complete") with
/// its queries in flight (vendor/zenoh-link-tls/PATCH.md).
#[test]
fn a_tls_link_carries_traffic_both_ways_at_once() {
    let d = scratch("tls-link");
    let secrets = Secrets::make(&d.join("secrets")).with_certs("IP:127.0.0.1");
    let certs = secrets.certs.clone().unwrap();
    let logs = d.join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    let mut procs = Procs::default();
    let port = free_port();
    let endpoint = format!("tls/127.0.0.1:{port}");
    let mut router = vec!["router", "--listen", &endpoint, "--rest-port", "0"];
    let tls = secrets.tls_router_args();
    router.extend(tls.iter().map(String::as_str));
    procs.spawn("router", &logs, &router);
    wait_for("the router", Duration::from_secs(30), || {
        std::net::TcpStream::connect(("127.0.0.1", port)).is_ok()
    });
    let open = || {
        let mut config = openvln_bus::BusConfig::default().client_of(&endpoint);
        config.tls = openvln_bus::TlsFiles {
            root_ca: Some(certs.join("ca.pem")),
            certificate: Some(certs.join("host.pem")),
            private_key: Some(certs.join("host.key")),
            mutual: true,
        };
        // A query lost with a dropped link fails in 5 s rather than 10.
        config.query_timeout_ms = 5_000;
        openvln_bus::Bus::open(&config).unwrap()
    };
    let (a, b) = (open(), open());
    let echo = "openvln/test/echo";
    let _served = a
        .serve(echo, WireEncoding::Json, WireEncoding::Json, |n: u64| {
            Ok::<u64, String>(n)
        })
        .unwrap();
    let received = Arc::new(AtomicU64::new(0));
    let subscribed = |bus: &openvln_bus::Bus, key: &str| {
        let received = received.clone();
        bus.subscribe_raw(key, move |_, _, _| {
            received.fetch_add(1, Ordering::Relaxed);
        })
        .unwrap()
    };
    let _to_b = subscribed(&b, "openvln/test/to-b");
    let _to_a = subscribed(&a, "openvln/test/to-a");
    wait_for("the echo queryable", Duration::from_secs(30), || {
        b.query::<u64, u64>(echo, &0, WireEncoding::Json, WireEncoding::Json)
            .is_ok()
    });

    // Each end writes a stream of 8 KiB samples while it reads the other's, and B's four
    // threads query A through it all.
    let stop = std::sync::atomic::AtomicBool::new(false);
    let (threads, per_thread) = (4u64, 250u64);
    let answered: u64 = std::thread::scope(|scope| {
        for (bus, key) in [(&a, "openvln/test/to-b"), (&b, "openvln/test/to-a")] {
            let stop = &stop;
            scope.spawn(move || {
                let payload = vec![7u8; 8 * 1024];
                while !stop.load(Ordering::Relaxed) {
                    bus.put_bytes(key, payload.clone(), "application/octet-stream")
                        .unwrap();
                    // Paced, so that the queries do not queue behind a saturated link.
                    std::thread::sleep(Duration::from_micros(200));
                }
            });
        }
        let queries: Vec<_> = (0..threads)
            .map(|t| {
                let b = &b;
                scope.spawn(move || {
                    (0..per_thread)
                        .filter(|i| {
                            let n = t * per_thread + i;
                            b.query::<u64, u64>(echo, &n, WireEncoding::Json, WireEncoding::Json)
                                .is_ok_and(|r| r == n)
                        })
                        .count() as u64
                })
            })
            .collect();
        let answered = queries.into_iter().map(|q| q.join().unwrap()).sum();
        stop.store(true, Ordering::Relaxed);
        answered
    });
    let log = std::fs::read_to_string(logs.join("router.log")).unwrap_or_default();
    assert_eq!(
        answered,
        threads * per_thread,
        "queries unanswered over TLS ({} samples got through)\nrouter log:\n{log}",
        received.load(Ordering::Relaxed)
    );
    assert!(
        received.load(Ordering::Relaxed) > 0,
        "no sample got through"
    );
    drop(procs);
    let _ = std::fs::remove_dir_all(&d);
}
