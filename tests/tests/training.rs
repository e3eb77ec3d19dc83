//! RL fine-tuning in-process, through `openvln up train rl`, and through a router with separate
//! simulator, policy, value, verifier and metrics processes gives the same checkpoint and curves,
//! bit for bit; so does a distributed run that loses a simulator worker mid-iteration, gains one
//! mid-run and whose trainer is SIGKILLed between two checkpoints and started again; and
//! `openvln train all --connect`, whose policy and value services start before their models
//! exist, gives what `openvln train all` gives in one process.

use std::path::{Path, PathBuf};
use std::time::Duration;

use openvln_e2e::*;

/// What must be the same bits in two runs.
const SAME: [&str; 4] = [
    "curves.csv",
    "model.safetensors",
    "optimizer.safetensors",
    "model.json",
];

fn assert_same(expected: &Path, got: &Path, what: &str) {
    for f in SAME {
        let (a, b) = (
            std::fs::read(expected.join(f)).unwrap(),
            std::fs::read(got.join(f))
                .unwrap_or_else(|e| panic!("{what}: {}: {e}", got.join(f).display())),
        );
        assert!(a == b, "{what}: {f} differs from the in-process run's");
    }
}

struct Setup {
    dir: PathBuf,
    data: PathBuf,
    config: PathBuf,
    sft: PathBuf,
    value: PathBuf,
    local: PathBuf,
}

fn setup(name: &str) -> Setup {
    let dir = scratch(name);
    let data = training_dataset(&dir, 16);
    let (config, sft, value) = sft_and_value(&dir, &data);
    let local = dir.join("local");
    run_ok(&[
        "train",
        "rl",
        "--data",
        &s(&data),
        "--config",
        &s(&config),
        "--policy",
        &s(&sft),
        "--value",
        &s(&value),
        "--out",
        &s(&local),
    ]);
    // The comparisons below are not vacuous: RL flew rollouts and moved the weights.
    let curves = std::fs::read_to_string(local.join("curves.csv")).unwrap();
    assert_eq!(curves.lines().count(), 1 + 1 + 4, "{curves}");
    assert!(
        std::fs::read(local.join("model.safetensors")).unwrap()
            != std::fs::read(sft.join("model.safetensors")).unwrap(),
        "RL left the SFT weights as they were"
    );
    Setup {
        dir,
        data,
        config,
        sft,
        value,
        local,
    }
}

impl Setup {
    fn rl_args(&self, out: &Path) -> Vec<String> {
        self.rl_args_with(&self.config, out)
    }

    fn rl_args_with(&self, config: &Path, out: &Path) -> Vec<String> {
        [
            "--data",
            &s(&self.data),
            "--config",
            &s(config),
            "--policy",
            &s(&self.sft),
            "--value",
            &s(&self.value),
            "--out",
            &s(out),
        ]
        .iter()
        .map(|a| a.to_string())
        .collect()
    }

    fn stack(&self, logs: &str, workers: usize) -> Stack {
        let logs = self.dir.join(logs);
        std::fs::create_dir_all(&logs).unwrap();
        let policy = format!("checkpoint:{}", s(&self.sft));
        let mut stack = Stack::start(
            &logs,
            workers,
            &["--policy", &policy, "--data", &s(&self.data)],
        );
        stack.start_training(&["--value", &s(&self.value)], &self.data, &self.config);
        stack
    }
}

#[test]
fn in_process_embedded_and_distributed_training_agree() {
    let t = setup("train-equivalence");
    let up_args = |out: &Path| {
        let mut args = vec!["up".to_string(), "train".into(), "rl".into()];
        args.extend(t.rl_args(out));
        args.extend(["--workers".into(), "2".into(), "--no-dashboard".into()]);
        args
    };
    let up = t.dir.join("up");
    succeeded(openvln().args(up_args(&up)), "openvln up train rl");
    assert_same(&t.local, &up, "openvln up train rl");

    // The workers sample from the policy service at every step instead of from the job's weights
    // fetched once (`worker.rollout_policy`): the same bytes.
    let up_service = t.dir.join("up-service");
    succeeded(
        openvln()
            .args(up_args(&up_service))
            .env("OPENVLN_WORKER__ROLLOUT_POLICY", "service"),
        "openvln up train rl, rollout_policy = service",
    );
    assert_same(
        &t.local,
        &up_service,
        "openvln up train rl (policy service)",
    );

    let stack = t.stack("logs", 2);
    let dist = t.dir.join("dist");
    let mut args = vec!["train".to_string(), "rl".into()];
    args.extend(t.rl_args(&dist));
    args.extend([
        "--connect".into(),
        stack.endpoint.clone(),
        "--run".into(),
        "dist".into(),
    ]);
    let out = openvln().args(&args).output().expect("runs openvln");
    assert!(
        out.status.success(),
        "train rl --connect failed: {}{}",
        String::from_utf8_lossy(&out.stderr),
        stack.logs()
    );
    assert_same(&t.local, &dist, "train rl --connect");

    // The curves are on the metrics service, one point per row of curves.csv.
    let url = format!(
        "http://127.0.0.1:{}/openvln/metrics/curves/dist",
        stack.rest_port
    );
    let rows = std::fs::read_to_string(t.local.join("curves.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    let mut points = serde_json::Value::Null;
    wait_for("the curves over REST", Duration::from_secs(20), || {
        let out = std::process::Command::new("curl")
            .args(["-sf", &url])
            .output()
            .expect("curl (installed by scripts/test)");
        points = serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
        points[0]["value"]
            .as_array()
            .is_some_and(|p| p.len() == rows)
    });
    let last = &points[0]["value"][rows - 1];
    assert_eq!(last["iteration"], 4, "{last}");
    for k in [
        "reward",
        "kl",
        "clip_fraction",
        "entropy",
        "value_loss",
        "val_sr",
        "steps_per_second",
        "train_osr",
        "successes_per_1k_steps",
        "ends_stop",
        "advantage_std",
    ] {
        assert!(last["values"][k].is_number(), "{k} missing from {last}");
    }
    let _ = std::fs::remove_dir_all(&t.dir);
}

/// The columns of `curves.csv` and its rows of iterations 1.., as maps.
fn curve_rows(dir: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let text = std::fs::read_to_string(dir.join("curves.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    lines
        .map(|l| {
            header
                .iter()
                .zip(l.split(','))
                .map(|(h, v)| (h.to_string(), v.to_string()))
                .collect()
        })
        .filter(|row: &std::collections::HashMap<String, String>| row["step"] != "0")
        .collect()
}

#[test]
fn asynchronous_collection_agrees_at_depth_one_and_keeps_its_staleness_bound() {
    let t = setup("train-async");
    let config = |name: &str, extra: &str| {
        let p = t.dir.join(name);
        std::fs::write(&p, format!("{TRAIN_CONFIG}asynchronous = true\n{extra}")).unwrap();
        p
    };
    // Depth 1: each batch flies with the policy the update in progress started from, so the
    // run is the same bits in-process and through `up`.
    let depth1 = config("async1.toml", "");
    let local = t.dir.join("async-local");
    let mut args = vec!["train".to_string(), "rl".into()];
    args.extend(t.rl_args_with(&depth1, &local));
    run_ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let up = t.dir.join("async-up");
    let mut args = vec!["up".to_string(), "train".into(), "rl".into()];
    args.extend(t.rl_args_with(&depth1, &up));
    args.extend(["--workers".into(), "2".into(), "--no-dashboard".into()]);
    run_ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_same(&local, &up, "asynchronous openvln up train rl");
    let rows = curve_rows(&local);
    let staleness: Vec<&str> = rows.iter().map(|r| r["staleness"].as_str()).collect();
    assert_eq!(staleness, ["0", "1", "1", "1"], "{rows:?}");
    assert!(
        std::fs::read(local.join("model.safetensors")).unwrap()
            != std::fs::read(t.local.join("model.safetensors")).unwrap(),
        "asynchronous learning from one-version-old batches gave the synchronous weights"
    );

    // Deeper: how old a batch is depends on timing, but never more than the bound; what was
    // dropped is counted the same in the curves and the summary.
    let deep = config("async3.toml", "async_depth = 3\nmax_staleness = 1\n");
    let out = t.dir.join("async-deep");
    let mut args = vec!["up".to_string(), "train".into(), "rl".into()];
    args.extend(t.rl_args_with(&deep, &out));
    args.extend(["--workers".into(), "2".into(), "--no-dashboard".into()]);
    run_ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let rows = curve_rows(&out);
    assert_eq!(rows.len(), 4, "{rows:?}");
    let mut dropped = 0;
    for r in &rows {
        let s: u64 = r["staleness"].parse().unwrap();
        assert!(s <= 1, "a batch {s} versions old was learned from: {r:?}");
        dropped += r["dropped_rollouts"].parse::<usize>().unwrap();
    }
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["dropped_rollouts"], dropped, "{summary}");
    eprintln!(
        "depth 3, max_staleness 1: {dropped} rollouts ({} steps) dropped, {} steps learned from",
        summary["dropped_steps"], summary["env_steps"]
    );
    // A depth without asynchronous collection would do nothing: refused, naming the setting.
    let bad = t.dir.join("bad.toml");
    std::fs::write(&bad, format!("{TRAIN_CONFIG}async_depth = 2\n")).unwrap();
    let mut args = vec!["train".to_string(), "rl".into()];
    args.extend(t.rl_args_with(&bad, &t.dir.join("bad")));
    let o = openvln().args(&args).output().expect("runs openvln");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("rl.async_depth"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&t.dir);
}

#[test]
fn training_survives_a_lost_worker_a_new_worker_and_a_killed_trainer() {
    let t = setup("train-faults");
    let mut stack = t.stack("logs", 2);
    let bus = client(&stack.endpoint);
    let out = t.dir.join("dist");
    let trainer_args = |resume: bool| {
        let mut a = vec!["train".to_string(), "rl".into()];
        a.extend(t.rl_args(&out));
        a.extend([
            "--connect".into(),
            stack.endpoint.clone(),
            "--run".into(),
            "faults".into(),
            "--lease-ms".into(),
            "3000".into(),
        ]);
        if resume {
            a.push("--resume".into());
        }
        a
    };
    let logs = t.dir.join("logs");
    stack.procs.spawn(
        "trainer",
        &logs,
        &trainer_args(false)
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );

    // Mid-iteration 1 (a rollout is in and others are flying), sim-0 dies.
    let accepted = |bus: &openvln_bus::Bus| {
        status_of(bus, "trainer", "faults")
            .and_then(|s| s.counters.get("episodes").copied())
            .unwrap_or(0)
    };
    wait_for("the first rollout", Duration::from_secs(300), || {
        accepted(&bus) >= 1
    });
    // Killed while it flies: a worker that just handed in its last lease leaves nothing to reclaim.
    let holds_a_lease = |bus: &openvln_bus::Bus| {
        status_of(bus, "simulator", "sim-0")
            .and_then(|s| s.detail.get("leases_held")?.parse::<u64>().ok())
            .is_some_and(|n| n >= 1)
    };
    wait_for("sim-0 to hold a lease", Duration::from_secs(300), || {
        holds_a_lease(&bus)
    });
    stack.procs.kill("sim-0");
    // A worker that joins is given work within a lease period.
    let e = stack.endpoint.clone();
    stack.procs.spawn(
        "sim-2",
        &logs,
        &["serve", "simulator", "--connect", &e, "--id", "sim-2"],
    );
    let joined = std::time::Instant::now();
    wait_for("sim-2's first rollout", Duration::from_secs(300), || {
        status_of(&bus, "simulator", "sim-2")
            .is_some_and(|s| s.counters.get("episodes").copied().unwrap_or(0) >= 1)
    });
    eprintln!(
        "sim-2 handed in its first rollout {:.1} s after it started",
        joined.elapsed().as_secs_f64()
    );

    // Between the checkpoints of iterations 2 and 4, the trainer dies.
    let latest = out.join("checkpoints/LATEST");
    wait_for(
        "the checkpoint of iteration 2",
        Duration::from_secs(300),
        || std::fs::read_to_string(&latest).is_ok_and(|l| l.trim() == "it-000002"),
    );
    let reclaimed = status_of(&bus, "trainer", "faults")
        .and_then(|s| s.counters.get("reclaimed").copied())
        .unwrap_or(0);
    stack.procs.kill("trainer");
    assert!(
        !out.join("model.safetensors").exists(),
        "the run was not finished"
    );
    let mut resumed = openvln();
    resumed.args(trainer_args(true));
    let done = resumed.output().expect("runs openvln");
    assert!(
        done.status.success(),
        "the resumed trainer failed: {}{}",
        String::from_utf8_lossy(&done.stderr),
        stack.logs()
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["resumed_from"], 2, "{summary}");
    assert_same(
        &t.local,
        &out,
        "a run with a lost worker and a restarted trainer",
    );
    let local: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(t.local.join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(
        summary["env_steps"], local["env_steps"],
        "the run's step count"
    );
    eprintln!("leases reclaimed from the killed worker: {reclaimed}");
    if std::env::var_os("OPENVLN_KEEP").is_some() {
        eprintln!("{}", stack.logs());
    }
    assert!(
        reclaimed >= 1,
        "sim-0 died holding no lease?{}",
        stack.logs()
    );
    bus.close();
    let _ = std::fs::remove_dir_all(&t.dir);
}

#[test]
fn train_all_through_services_that_start_empty_agrees_with_in_process() {
    let dir = scratch("train-all");
    let data = training_dataset(&dir, 16);
    let config = dir.join("train.toml");
    std::fs::write(&config, TRAIN_CONFIG).unwrap();
    // The same command line in two directories: sidecars name their inputs by relative path.
    let train_all = |cwd: &Path, more: &[&str]| {
        std::fs::create_dir_all(cwd).unwrap();
        let mut cmd = openvln();
        cmd.current_dir(cwd).args([
            "train",
            "all",
            "--data",
            &s(&data),
            "--config",
            &s(&config),
            "--out",
            "all",
        ]);
        cmd.args(more);
        cmd.output().expect("runs openvln")
    };
    let local = dir.join("local");
    let out = train_all(&local, &[]);
    assert!(
        out.status.success(),
        "train all: {}",
        String::from_utf8_lossy(&out.stderr)
    );

    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    let fetched = s(&dir.join("fetched"));
    let from_run = ["--from-run", "all", "--fetch-dir", &fetched];
    let data_arg = s(&data);
    let mut policy = from_run.to_vec();
    policy.extend(["--data", &data_arg]);
    let mut stack = Stack::start(&logs, 2, &policy);
    stack.start_training(&from_run, &data, &config);
    // With nothing to load yet, the policy and value services wait (and do not give up).
    std::thread::sleep(Duration::from_secs(2));
    for name in ["policy", "value"] {
        let child = &mut stack.procs.0.iter_mut().find(|(n, _)| n == name).unwrap().1;
        assert!(
            child.try_wait().unwrap().is_none(),
            "{name} exited while waiting for its checkpoint{}",
            stack.logs()
        );
    }
    let dist = dir.join("dist");
    let out = train_all(&dist, &["--connect", &stack.endpoint]);
    assert!(
        out.status.success(),
        "train all --connect failed: {}{}",
        String::from_utf8_lossy(&out.stderr),
        stack.logs()
    );
    // The value sidecar names its encoder by absolute path, its own run's sft/; all else is equal.
    let sidecar = |dir: &Path| {
        let mut v: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join("model.json")).unwrap()).unwrap();
        if let Some(e) = v["info"].as_object_mut().and_then(|i| i.remove("encoder")) {
            let sft = dir.parent().unwrap().join("sft");
            assert_eq!(Path::new(e.as_str().unwrap()), sft.canonicalize().unwrap());
        }
        v
    };
    for stage in ["sft", "value"] {
        let (a, b) = (local.join("all").join(stage), dist.join("all").join(stage));
        assert!(
            std::fs::read(a.join("model.safetensors")).unwrap()
                == std::fs::read(b.join("model.safetensors")).unwrap(),
            "train all --connect: {stage}/model.safetensors differs"
        );
        assert_eq!(
            sidecar(&a),
            sidecar(&b),
            "train all --connect: {stage}/model.json"
        );
    }
    assert_same(
        &local.join("all/rl"),
        &dist.join("all/rl"),
        "train all --connect",
    );
    // The services served what the trainer handed out.
    for (id, stage) in [
        ("policy-0", "sft"),
        ("value-0", "sft"),
        ("value-0", "value"),
    ] {
        let got = dir.join("fetched").join(id).join("all").join(stage);
        assert!(
            std::fs::read(got.join("model.safetensors")).unwrap()
                == std::fs::read(local.join("all").join(stage).join("model.safetensors")).unwrap(),
            "{id} fetched another {stage} checkpoint"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
