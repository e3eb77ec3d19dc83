//! The Python tooling against the real thing: `scripts/install-python` builds the venv (or finds
//! it built), then
//! - `examples/python_policy/test_policy.py` runs with the venv's python;
//! - an `ActRequest` encoded by the Rust wire contract goes through our router to
//!   `examples/python_policy/policy.py`, and its `ActReply` decodes to the Fixed baseline's action;
//! - zenoh-cli (`zenoh get`, installed in the venv) reads a JSON queryable through our router.
//!
//! The venv is `$OPENVLN_VENV`, else `~/.cache/openvln/venv`; installing it needs PyPI once.
//! Every child process has a deadline and is killed on every path.

mod common;

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use common::*;
use openvln_schemas::codec::{decode, encode};
use openvln_schemas::{
    ActReply, ActRequest, Action, AssistanceLevel, CameraFrame, CameraView, EpisodeStart, Hint,
    Observation, Pose, UavState, WireEncoding,
};
use zenoh::Wait;
use zenoh::bytes::Encoding;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

/// The venv's directory, from `scripts/install-python` (run once per test binary).
fn venv() -> &'static Path {
    static VENV: OnceLock<PathBuf> = OnceLock::new();
    VENV.get_or_init(|| {
        let out = run_bounded(
            Command::new(repo().join("scripts/install-python")),
            Duration::from_secs(600),
        );
        assert!(
            out.status.success(),
            "scripts/install-python failed:\n{}",
            out.stderr
        );
        let dir = PathBuf::from(out.stdout.trim());
        assert!(dir.join("bin/python").exists(), "no bin/python in {dir:?}");
        dir
    })
}

struct Output {
    status: ExitStatus,
    stdout: String,
    stderr: String,
}

/// Kills the child on every path (a failed assertion included).
struct Child(std::process::Child);

impl Drop for Child {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Runs `cmd` to its end, killing it after `timeout` (then panics with what it printed).
fn run_bounded(mut cmd: Command, timeout: Duration) -> Output {
    let desc = format!("{cmd:?}");
    let mut child = Child(
        cmd.stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot run {desc}: {e}")),
    );
    let reader = |mut pipe: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut s = String::new();
            let _ = pipe.read_to_string(&mut s);
            s
        })
    };
    let out = reader(Box::new(child.0.stdout.take().unwrap()));
    let err = reader(Box::new(child.0.stderr.take().unwrap()));
    let deadline = Instant::now() + timeout;
    let status = loop {
        if let Some(status) = child.0.try_wait().unwrap() {
            break Some(status);
        }
        if Instant::now() >= deadline {
            let _ = child.0.kill();
            break None;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let (stdout, stderr) = (out.join().unwrap(), err.join().unwrap());
    let Some(status) = status else {
        panic!("{desc} ran over {timeout:?}; stdout:\n{stdout}\nstderr:\n{stderr}");
    };
    Output {
        status,
        stdout,
        stderr,
    }
}

#[test]
fn python_policy_self_test_passes() {
    let mut cmd = Command::new(venv().join("bin/python"));
    cmd.arg(repo().join("examples/python_policy/test_policy.py"));
    let out = run_bounded(cmd, Duration::from_secs(120));
    assert!(
        out.status.success(),
        "test_policy.py failed ({}); stdout:\n{}\nstderr:\n{}",
        out.status,
        out.stdout,
        out.stderr
    );
    assert!(out.stdout.contains("1 passed, 0 failed"), "{}", out.stdout);
}

/// An observation as the simulator sends one: five 4x3 cameras.
fn observation() -> Observation {
    let (w, h) = (4u32, 3u32);
    let n = (w * h) as usize;
    Observation {
        step: 0,
        state: UavState {
            pose: Pose::level([1.0, 2.0, 0.5], 0.3),
            ..UavState::default()
        },
        frames: CameraView::ALL
            .iter()
            .map(|&view| CameraFrame {
                view,
                width: w,
                height: h,
                rgb: (0..n * 3).map(|i| i as u8).collect(),
                depth: (0..n).map(|i| 1.0 + i as f32 * 0.5).collect(),
            })
            .collect(),
        instruction: "fly over the bridge".into(),
        hint: Some(Hint::TakeOff),
    }
}

#[test]
fn a_rust_act_request_through_the_router_gets_the_fixed_action_from_python() {
    let (router, zenoh_port, _rest) = start_router();
    let mut cmd = Command::new(venv().join("bin/python"));
    cmd.arg(repo().join("examples/python_policy/policy.py"))
        .args([
            "--connect",
            &format!("tcp/127.0.0.1:{zenoh_port}"),
            "--id",
            "rusttest",
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit());
    let _policy = Child(cmd.spawn().expect("policy.py runs"));
    let session = client_session(zenoh_port);

    let status = until(Duration::from_secs(30), || {
        let replies = session
            .get("openvln/policy/rusttest/status")
            .timeout(Duration::from_secs(2))
            .wait()
            .ok()?;
        let sample = replies.recv().ok()?.into_result().ok()?;
        Some(String::from_utf8(sample.payload().to_bytes().to_vec()).unwrap())
    })
    .expect("policy.py's status answered within 30 s");
    let status: openvln_schemas::ServiceStatus = serde_json::from_str(&status).unwrap();
    assert_eq!(
        (status.service.as_str(), status.id.as_str()),
        ("policy", "rusttest")
    );

    let ask = |request: &ActRequest| -> ActReply {
        let replies = session
            .get(openvln_schemas::keys::POLICY_ACT)
            .payload(encode(request, WireEncoding::Cbor))
            .encoding(Encoding::APPLICATION_CBOR)
            .timeout(Duration::from_secs(10))
            .wait()
            .unwrap();
        let sample = replies
            .recv()
            .expect("a reply")
            .into_result()
            .expect("an OK reply");
        decode(
            &sample.payload().to_bytes(),
            &sample.encoding().to_string(),
            WireEncoding::Cbor,
        )
        .expect("an ActReply")
    };
    let start = EpisodeStart {
        episode_id: "ep-7".into(),
        scene: 2,
        instruction: "fly over the bridge".into(),
        start: Pose::level([1.0, 2.0, 0.5], 0.3),
        level: AssistanceLevel::L2,
        seed: 99,
    };
    let mut request = ActRequest {
        worker: "w1".into(),
        episode_id: "ep-7".into(),
        start: Some(start),
        observation: observation(),
    };
    let fixed = ActReply {
        action: Some(Action::fly(5.0, 0.0, 1.0, 0.0)),
        log_prob: None,
        version: 0,
        error: None,
        candidates: Vec::new(),
    };
    assert_eq!(ask(&request), fixed);
    request.start = None;
    request.observation.step = 1;
    request.observation.hint = None;
    assert_eq!(ask(&request), fixed);
    drop(session);
    router.close().unwrap();
}

/// The command the README shows, against our router: a JSON queryable on `openvln/metrics/test`
/// read back by zenoh-cli.
#[test]
fn zenoh_cli_gets_json_metrics_through_the_router() {
    let (router, zenoh_port, _rest) = start_router();
    let session = client_session(zenoh_port);
    let value = r#"{"service":"test","cpu":0.5}"#;
    let _queryable = serve_json(&session, "openvln/metrics/test", value.to_string());

    let connect = format!("tcp/127.0.0.1:{zenoh_port}");
    let mut last = None;
    // zenoh-cli's session may be up before the queryable has reached the router: retry a bit.
    let found = until(Duration::from_secs(60), || {
        let mut cmd = Command::new(venv().join("bin/zenoh"));
        cmd.args([
            "--connect",
            &connect,
            "--cfg",
            "scouting/multicast/enabled:false",
        ])
        .args(["get", "-s", "openvln/metrics/**", "--decoder", "json"])
        .args(["--line", "{key} -> {value}"]);
        let out = run_bounded(cmd, Duration::from_secs(60));
        let ok = out.status.success() && out.stdout.contains("openvln/metrics/test -> ");
        let stdout = out.stdout.clone();
        last = Some(out);
        ok.then_some(stdout)
    });
    let last = last.unwrap();
    let stdout = found.unwrap_or_else(|| {
        panic!(
            "zenoh get never printed the key ({}):\n{}\n{}",
            last.status, last.stdout, last.stderr
        )
    });
    eprintln!("zenoh-cli printed:\n{stdout}");
    let line = stdout
        .lines()
        .find(|l| l.starts_with("openvln/metrics/test -> "))
        .unwrap();
    let printed: serde_json::Value =
        serde_json::from_str(line.trim_start_matches("openvln/metrics/test -> ")).unwrap();
    assert_eq!(
        printed,
        serde_json::from_str::<serde_json::Value>(value).unwrap(),
        "{line}"
    );
    drop(session);
    router.close().unwrap();
}
