//! The short version of `scripts/endurance` (issue 14): RL training through the services with
//! seeded chaos (a simulator worker SIGKILLed and restarted, the policy service and the router
//! restarted) every few seconds, memory sampled, then a flood of junk during an evaluation of the
//! final checkpoint. The script's own checks must pass: every iteration's rollouts counted once,
//! every chaos event recovered from, nothing died unkilled, the evaluation under the flood as
//! in-process, and the final weights bit for bit those of an in-process run.

use openvln_e2e::*;

#[test]
fn training_survives_seeded_chaos_and_a_flood_with_the_in_process_weights() {
    let dir = scratch("endurance");
    let data = training_dataset(&dir, 16);
    let (config, sft, value) = sft_and_value(&dir, &data);
    let out = dir.join("out");
    let run = std::process::Command::new(repo().join("scripts/endurance"))
        .arg("--binary")
        .arg(openvln_bin())
        .args(["--data", &s(&data), "--config", &s(&config)])
        .args(["--sft", &s(&sft), "--value", &s(&value), "--out", &s(&out)])
        .args(["--iterations", "16", "--chaos-min", "1", "--chaos-max", "3"])
        .args(["--cut-min", "10", "--cut-max", "12"])
        .args([
            "--sample-every",
            "1",
            "--flood",
            "10000",
            "--max-minutes",
            "10",
        ])
        .arg("--reference")
        .output()
        .unwrap();
    let report = std::fs::read_to_string(out.join("report.md")).unwrap_or_default();
    assert!(
        run.status.success(),
        "scripts/endurance failed:\n{}\n{report}\n--- trainer ---\n{}",
        String::from_utf8_lossy(&run.stderr),
        std::fs::read_to_string(out.join("logs/trainer.log")).unwrap_or_default()
    );
    eprintln!("{report}");
    // The run was disturbed: at least one chaos event, each recovered from.
    let events = std::fs::read_to_string(out.join("events.tsv")).unwrap();
    assert!(events.lines().count() >= 2, "no chaos event:\n{events}");
    assert!(!events.contains("\tnone"), "{events}");
    assert!(
        report.contains("the same final weights as an in-process run: yes"),
        "{report}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
