//! The `openvln` command under bad input (issue 8): each case runs the real binary and checks that
//! it either gives a clear error (exit 1, the message once, no backtrace, no colour codes) or a
//! correct result, and that an evaluation keeps, resumes and refuses data as documented.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use openvln_benchmark::dataset::{DatasetConfig, DatasetSummary, generate_plans};
use openvln_benchmark::splits::SplitPlan;
use openvln_benchmark::store::write_dataset;
use openvln_schemas::{EndReason, EpisodeResult, EpisodeSpec, Split, jsonl};
use openvln_world::config::SimConfig;

fn openvln(args: &[impl AsRef<OsStr>], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_openvln"));
    c.args(args)
        .env("RUST_BACKTRACE", "1")
        .env_remove("RUST_LOG");
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("runs openvln")
}

/// `eval --policy oracle --data DATA` followed by `extra`.
fn oracle_eval(data: &Path, extra: &[&str]) -> Vec<String> {
    let mut args = owned(&["eval", "--policy", "oracle", "--data", s(data)]);
    args.extend(owned(extra));
    args
}

fn owned(args: &[&str]) -> Vec<String> {
    args.iter().map(|a| a.to_string()).collect()
}

/// The error text of a failed run, checked for the general rules.
fn error_of(out: &Output) -> String {
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    // clap's own argument errors exit 2, every other error 1.
    assert!(
        matches!(out.status.code(), Some(1 | 2)),
        "{:?} {stderr}",
        out.status
    );
    assert!(
        !stderr.contains("stack backtrace") && !stderr.contains("Stack backtrace"),
        "{stderr}"
    );
    assert!(
        !stderr.contains('\u{1b}'),
        "no colour codes when stderr is not a terminal: {stderr:?}"
    );
    assert_eq!(
        stderr.matches("error: ").count(),
        1,
        "printed once: {stderr}"
    );
    stderr
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("openvln-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Three real Test-Seen episodes (scene 2), generated once.
fn episodes() -> &'static [EpisodeSpec] {
    static E: OnceLock<Vec<EpisodeSpec>> = OnceLock::new();
    E.get_or_init(|| {
        let plans = [SplitPlan {
            split: Split::TestSeen,
            episodes: 3,
            scenes: vec![2],
            held_out_targets: false,
        }];
        generate_plans(
            &DatasetConfig::default(),
            &SimConfig::default(),
            &plans,
            &|| (),
        )
        .unwrap()
        .splits
        .remove(0)
        .1
    })
}

fn dataset(dir: &Path, test_seen: Vec<EpisodeSpec>) -> PathBuf {
    let data = dir.join("data");
    write_dataset(
        &data,
        &[("test_seen".into(), test_seen)],
        DatasetSummary::default(),
    )
    .unwrap();
    data
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn evaluation_keeps_resumes_and_refuses() {
    let d = scratch("resume");
    let data = dataset(&d, episodes().to_vec());
    let out = d.join("eval");
    let eval = |extra: &[&str]| {
        let mut a = oracle_eval(&data, &["--out", s(&out)]);
        if !extra.contains(&"--episodes") {
            a.extend(owned(&["--episodes", "2"]));
        }
        a.extend(owned(extra));
        openvln(&a, &[])
    };
    ok(&eval(&[]));
    let file = out.join("oracle_test_seen_l1.jsonl");
    let first: Vec<EpisodeResult> = jsonl::read(&file, "r").unwrap();
    let first_bytes = std::fs::read(&file).unwrap();
    assert_eq!(first.len(), 2);
    // Results are never silently replaced.
    let e = error_of(&eval(&[]));
    assert!(
        e.contains("already holds 2 results") && e.contains("--resume"),
        "{e}"
    );
    // Interrupted after one episode (a cut line left behind): resume flies only what is missing.
    let text = std::fs::read_to_string(&file).unwrap();
    let one = text.lines().next().unwrap().to_string();
    std::fs::write(&file, format!("{one}\n{{\"episode_id\": \"cut")).unwrap();
    ok(&eval(&["--resume"]));
    let resumed: Vec<EpisodeResult> = jsonl::read(&file, "r").unwrap();
    assert_eq!(
        resumed, first,
        "resume gives the same results, in episode order"
    );
    assert!(
        std::fs::read(&file).unwrap() == first_bytes,
        "byte for byte, floats included"
    );
    ok(&eval(&["--resume", "--episodes", "3"]));
    assert_eq!(jsonl::read::<EpisodeResult>(&file, "r").unwrap().len(), 3);
    ok(&eval(&["--overwrite", "--episodes", "1"]));
    assert_eq!(jsonl::read::<EpisodeResult>(&file, "r").unwrap().len(), 1);
    // What eval writes, metrics reads; the same file twice is refused.
    let table = ok(&openvln(&["metrics", "--episodes", s(&file)], &[]));
    assert!(table.contains("| oracle | L1 | 1 | 0 |"), "{table}");
    let e = error_of(&openvln(
        &["metrics", "--episodes", s(&file), s(&file)],
        &[],
    ));
    assert!(e.contains("given twice"), "{e}");
    let e = error_of(&openvln(
        &["metrics", "--episodes", s(&file), "--json", s(&file)],
        &[],
    ));
    assert!(e.contains("same path"), "{e}");
}

#[test]
fn the_travel_uav_protocol_is_recorded_and_not_mixed_with_ours() {
    let d = scratch("protocol");
    let data = dataset(&d, episodes().to_vec());
    let eval = |out: &Path, extra: &[&str]| {
        let mut a = oracle_eval(&data, &["--out", s(out), "--episodes", "2"]);
        a.extend(owned(extra));
        openvln(&a, &[])
    };
    let (ours, theirs) = (d.join("ours"), d.join("theirs"));
    ok(&eval(&ours, &[]));
    ok(&eval(&theirs, &["--protocol", "traveluav"]));
    let read = |dir: &Path| -> Vec<EpisodeResult> {
        jsonl::read(&dir.join("oracle_test_seen_l1.jsonl"), "r").unwrap()
    };
    let (a, b) = (read(&ours), read(&theirs));
    assert!(a.iter().all(|r| r.traveluav.is_none()));
    // The oracle stops only within reach; SPL takes the dense flight log under TravelUAV's rules
    // (`metrics` below checks it against the decision-step positions).
    assert_eq!(a.len(), b.len());
    for y in &b {
        let t = y.traveluav.expect("a TravelUAV record");
        assert_eq!(t.early_stop_step, None);
        assert_eq!(y.metrics.path_length_m, t.dense_path_length_m);
    }
    assert!(b.iter().any(|y| y.metrics.success), "{b:?}");
    ok(&openvln(
        &[
            "metrics",
            "--episodes",
            s(&theirs.join("oracle_test_seen_l1.jsonl")),
        ],
        &[],
    ));
    let e = error_of(&eval(&theirs, &["--resume"]));
    assert!(
        e.contains("traveluav protocol") && e.contains("--protocol"),
        "{e}"
    );
    let e = error_of(&eval(&ours, &["--protocol", "airsim"]));
    assert!(e.contains("\"airsim\" is not a protocol"), "{e}");
}

#[test]
fn bad_inputs_are_refused_before_anything_flies() {
    let d = scratch("refuse");
    let mut bad = episodes().to_vec();
    bad[1].reference_path[1] = [1e300, 0.0, 10.0];
    let data = dataset(&d, bad);
    let out = d.join("eval");
    let e = error_of(&openvln(&oracle_eval(&data, &["--out", s(&out)]), &[]));
    assert!(
        e.contains("test_seen.jsonl:2") && e.contains("flight volume"),
        "{e}"
    );
    assert!(!out.exists(), "nothing written before the input is valid");

    let good = dataset(&scratch("refuse-good"), episodes().to_vec());
    let episodes_file = good.join("test_seen.jsonl");
    let (new, v, sft) = (d.join("new"), d.join("v"), d.join("sft"));
    for (args, want) in [
        (
            oracle_eval(&good, &["--out", s(&good)]),
            "same path as --data",
        ),
        (
            oracle_eval(&good, &["--out", s(good.parent().unwrap())]),
            "contains --data",
        ),
        (
            oracle_eval(&good, &["--name", "../../escaped"]),
            "contains '/'",
        ),
        (oracle_eval(&good, &["--name", ""]), "is empty"),
        (
            oracle_eval(&good, &["--episodes", "0"]),
            "--episodes <EPISODES>': must be at least 1",
        ),
        (oracle_eval(&good, &["--seed", "-1"]), "invalid value '-1'"),
        (
            owned(&["dataset", "generate", "--out", s(&new), "--fraction", "1.5"]),
            "--fraction",
        ),
        (
            owned(&["dataset", "generate", "--out", s(&new), "--seed", "-1"]),
            "invalid value '-1'",
        ),
        (
            owned(&[
                "dataset",
                "partition",
                "--episodes",
                s(&episodes_file),
                "--fraction",
                "0.5",
                "--out",
                s(&episodes_file),
            ]),
            "same path",
        ),
        (
            oracle_eval(&d.join("missing"), &[]),
            "summary.json is missing",
        ),
        (
            owned(&[
                "train",
                "rl",
                "--data",
                s(&good),
                "--policy",
                s(&d),
                "--value",
                s(&v),
                "--out",
                s(&v),
            ]),
            "same path as --value",
        ),
        (
            owned(&["train", "sft", "--data", s(&good), "--out", s(&sft)]),
            "lists no train.jsonl",
        ),
    ] {
        let e = error_of(&openvln(&args, &[]));
        assert!(e.contains(want), "{args:?}: want {want:?}, got {e}");
    }
    assert!(
        !new.exists(),
        "a bad --fraction is refused before generation"
    );
    // A cause that the message already states is not repeated.
    let e = error_of(&openvln(
        &["sim", "scenes", "--config", s(&d.join("missing.toml"))],
        &[],
    ));
    assert_eq!(e.matches("No such file").count(), 1, "{e}");
    for (var, value, want) in [
        ("OPENVLN_TRAIN__SFT__ADAM__LR", "inf", "sft.adam.lr = inf"),
        ("OPENVLN_TRAIN__SFT__ADAM__LR", "-1", "(0, 1]"),
        ("OPENVLN_TRAIN__SFT__BATCH_SIZE", "0", "sft.batch_size = 0"),
    ] {
        let e = error_of(&openvln(
            &["train", "sft", "--data", s(&good), "--out", s(&sft)],
            &[(var, value)],
        ));
        assert!(e.contains(want) && e.contains(var), "{var}={value}: {e}");
        assert!(!sft.exists(), "nothing trained or saved");
    }
    // A file of the dataset changed after generation.
    let mut other = episodes().to_vec();
    other.truncate(2);
    jsonl::write(&good.join("test_seen.jsonl"), &other).unwrap();
    let e = error_of(&openvln(
        &oracle_eval(&good, &["--out", s(&d.join("o"))]),
        &[],
    ));
    assert!(e.contains("does not match summary.json"), "{e}");
}

#[test]
fn a_failing_policy_is_a_policy_error_not_a_stop() {
    let d = scratch("policy");
    let data = dataset(&d, episodes()[..1].to_vec());
    let ckpt = d.join("ckpt");
    let model =
        openvln_nn::policy::PolicyModel::new(Default::default(), 0, &openvln_nn::default_device())
            .unwrap();
    let scale = openvln_learning::samples::action_scale(&SimConfig::default().episode);
    model
        .save(&ckpt, 0, serde_json::json!({ "action_scale": scale }), None)
        .unwrap();
    let out = d.join("eval");
    let policy = format!("checkpoint:{}", s(&ckpt));
    let r = openvln(
        &[
            "eval",
            "--policy",
            &policy,
            "--data",
            s(&data),
            "--out",
            s(&out),
            "--name",
            "broken",
        ],
        &[
            ("OPENVLN_SIM__CAMERA__WIDTH", "7"),
            ("OPENVLN_SIM__CAMERA__HEIGHT", "7"),
        ],
    );
    let e = error_of(&r);
    assert!(e.contains("policy failed in 1 episode"), "{e}");
    let results: Vec<EpisodeResult> =
        jsonl::read(&out.join("broken_test_seen_l1.jsonl"), "r").unwrap();
    assert_eq!(results[0].end_reason, EndReason::PolicyError);
    assert!(!results[0].metrics.success && results[0].error.is_some());
    let table = String::from_utf8_lossy(&r.stdout);
    assert!(table.contains("| broken | L1 | 1 | 1 |"), "{table}");
}

#[test]
fn compare_pairs_two_methods_and_names_a_bad_file() {
    let d = scratch("compare");
    let data = dataset(&d, episodes().to_vec());
    let out = d.join("eval");
    for policy in ["oracle", "random"] {
        let args = owned(&[
            "eval",
            "--policy",
            policy,
            "--data",
            s(&data),
            "--out",
            s(&out),
        ]);
        ok(&openvln(&args, &[]));
    }
    let (a, b) = (
        out.join("oracle_test_seen_l1.jsonl"),
        out.join("random_test_seen_l1.jsonl"),
    );
    let json = d.join("rows.json");
    let table = ok(&openvln(
        &["compare", s(&a), s(&b), "--json", s(&json)],
        &[],
    ));
    assert!(
        table.contains("A = oracle_test_seen_l1, B = random_test_seen_l1"),
        "{table}"
    );
    assert!(
        table.contains("### Test-Seen") && table.contains("| L1 | Full | 3 |"),
        "{table}"
    );
    // The rows agree with the files' own successes.
    let wins = |f: &Path| {
        jsonl::read::<EpisodeResult>(f, "r")
            .unwrap()
            .iter()
            .filter(|r| r.metrics.success)
            .count() as f64
    };
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let full = &rows[0];
    assert_eq!(full["subset"], "Full");
    let diff = full["sr"]["diff"].as_f64().unwrap();
    assert!(
        (diff - 100.0 * (wins(&a) - wins(&b)) / 3.0).abs() < 1e-9,
        "{full}"
    );
    // A method against itself: no difference, nothing discordant.
    let same = ok(&openvln(&["compare", s(&a), s(&a)], &[]));
    assert!(same.contains("| 1.000 (0 : 0) |"), "{same}");
    // A missing file and a bootstrap too small to read a 95% interval from are refused.
    let e = error_of(&openvln(&["compare", s(&a), "no/such.jsonl"], &[]));
    assert!(e.contains("no/such.jsonl"), "{e}");
    let e = error_of(&openvln(
        &["compare", s(&a), s(&b), "--resamples", "5"],
        &[],
    ));
    assert!(e.contains("--resamples"), "{e}");
    // Matched seeds want a partner for each of A's files.
    let two = format!("{},{}", s(&a), s(&a));
    let e = error_of(&openvln(&["compare", &two, s(&b), "--matched-seeds"], &[]));
    assert!(e.contains("as many runs in A as in B, not 2 and 1"), "{e}");
    ok(&openvln(&["compare", &two, &two, "--matched-seeds"], &[]));
}
