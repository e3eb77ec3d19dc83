//! A policy in another language: the example Python policy service (eclipse-zenoh + cbor2)
//! answers `openvln/policy/act` for an evaluation through the router, and the results are the
//! in-process `fixed` baseline's, line for line. The zenoh command line client reads the metrics.

use std::process::Command;
use std::time::Duration;

use openvln_e2e::*;

#[test]
fn an_evaluation_against_the_python_policy_matches_the_rust_one() {
    let venv = venv();
    let d = scratch("python");
    let data = small_dataset(&d, 6);
    let data = data.to_str().unwrap().to_string();
    let local = d.join("local");
    run_ok(&[
        "eval",
        "--policy",
        "fixed",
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
    let mut stack = Stack::start_with(&logs, 2, None);
    let mut py = Command::new(venv.join("bin/python"));
    py.arg(repo().join("examples/python_policy/policy.py"))
        .args(["--connect", &stack.endpoint, "--id", "py1"]);
    stack.procs.spawn_cmd("python-policy", &logs, &mut py);
    let dist = d.join("dist");
    stack.eval(&[
        "eval",
        "--policy",
        "fixed",
        "--data",
        &data,
        "--out",
        dist.to_str().unwrap(),
        "--name",
        "m",
        "--run",
        "py",
    ]);
    assert_eq!(
        results_by_id(&dist.join("m_test_seen_l1.jsonl")),
        expected,
        "python policy vs in-process fixed"
    );

    // The zenoh CLI (zenoh-cli from PyPI, pinned) gets the metrics JSON through the router.
    let mut line = String::new();
    wait_for(
        "the zenoh CLI to read the counters",
        Duration::from_secs(30),
        || {
            let out = Command::new(venv.join("bin/zenoh"))
                .args([
                    "--connect",
                    &stack.endpoint,
                    "--cfg",
                    "scouting/multicast/enabled:false",
                    "get",
                    "-s",
                    "openvln/metrics/py/counters",
                    "--decoder",
                    "json",
                    "--line",
                    "{key} -> {value}",
                ])
                .output()
                .unwrap();
            line = String::from_utf8_lossy(&out.stdout).into_owned();
            line.contains("openvln/metrics/py/counters -> ")
                && line.contains("\"episodes_done\": 6")
        },
    );
    let _ = std::fs::remove_dir_all(&d);
}
