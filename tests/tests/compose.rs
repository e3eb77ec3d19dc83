//! The docker compose stack (deploy/) on the machine's real Docker engine: images built by
//! deploy/build-images (a debootstrap base, nothing pulled), `up` with two simulators and the
//! reverse proxy (`--profile proxy`), a short `train all` through the containers, the metrics
//! through the proxy (TLS, basic authentication; REST itself on the router's loopback), one
//! simulator container killed while training goes on, and `down` leaving nothing behind.
//! Skipped, saying so, where no Docker engine runs.

use std::path::PathBuf;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use openvln_e2e::*;

fn docker_runs() -> bool {
    Command::new("docker")
        .args(["info", "--format", "{{.ServerVersion}}"])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// One compose project; `down -v` on every path out of the test.
struct Project {
    name: String,
    env: Vec<(String, String)>,
    file: PathBuf,
}

impl Project {
    fn compose(&self, args: &[&str]) -> Output {
        let mut c = Command::new("docker-compose");
        c.args(["-p", &self.name, "-f"])
            .arg(&self.file)
            .args(["--profile", "proxy"])
            .args(args);
        for (k, v) in &self.env {
            c.env(k, v);
        }
        c.output().expect("docker-compose runs")
    }

    fn compose_ok(&self, args: &[&str]) -> String {
        let out = self.compose(args);
        assert!(
            out.status.success(),
            "docker-compose {args:?}: {}{}",
            String::from_utf8_lossy(&out.stderr),
            self.logs()
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    fn logs(&self) -> String {
        let out = self.compose(&["logs", "--no-color", "--tail", "40"]);
        format!("\n--- logs ---\n{}", String::from_utf8_lossy(&out.stdout))
    }

    fn containers(&self, service: &str) -> Vec<String> {
        self.compose_ok(&["ps", "-q", service])
            .lines()
            .map(str::to_string)
            .collect()
    }

    /// Containers of this project that exited with a failure (a service that gave up).
    fn failed(&self) -> Vec<String> {
        let label = format!("label=com.docker.compose.project={}", self.name);
        let o = Command::new("docker")
            .args(["ps", "-a", "--filter", &label, "--filter", "status=exited"])
            .args(["--format", "{{.Names}} {{.Status}}"])
            .output()
            .unwrap();
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .filter(|l| !l.contains("Exited (0)"))
            .map(str::to_string)
            .collect()
    }

    /// Everything docker still holds of this project.
    fn leftovers(&self) -> String {
        let label = format!("label=com.docker.compose.project={}", self.name);
        let mut out = String::new();
        for what in [
            &["ps", "-aq"][..],
            &["network", "ls", "-q"],
            &["volume", "ls", "-q"],
        ] {
            let o = Command::new("docker")
                .args(what)
                .args(["--filter", &label])
                .output()
                .unwrap();
            out += String::from_utf8_lossy(&o.stdout).trim();
        }
        out
    }
}

impl Drop for Project {
    fn drop(&mut self) {
        let _ = self.compose(&["down", "-v", "--remove-orphans", "-t", "5"]);
    }
}

/// The reverse proxy of the stack: its port, CA and the viewer's password.
struct Proxy {
    port: u16,
    ca: PathBuf,
    password: String,
}

impl Proxy {
    /// `curl` through the proxy with `credentials` (`user:password`, or none): the HTTP status
    /// and the body.
    fn request(&self, method: &str, path: &str, credentials: Option<&str>) -> (u16, Vec<u8>) {
        let mut c = Command::new("curl");
        c.args(["-s", "--max-time", "5", "-X", method, "--cacert"])
            .arg(&self.ca)
            .args(["-w", "\n%{http_code}"]);
        if let Some(user) = credentials {
            c.args(["-u", user]);
        }
        let out = c
            .arg(format!("https://localhost:{}{path}", self.port))
            .output()
            .unwrap();
        let mut body = out.stdout;
        let split = body.iter().rposition(|&b| b == b'\n').unwrap_or(0);
        let code = String::from_utf8_lossy(&body[split..])
            .trim()
            .parse()
            .unwrap_or(0);
        body.truncate(split);
        (code, body)
    }

    /// A GET as the viewer, as JSON.
    fn get(&self, path: &str) -> Option<serde_json::Value> {
        let (code, body) = self.request("GET", path, Some(&format!("viewer:{}", self.password)));
        if code != 200 {
            return None;
        }
        serde_json::from_slice(&body).ok()
    }
}

#[test]
fn the_compose_stack_trains_survives_a_lost_simulator_and_leaves_nothing() {
    if !docker_runs() {
        eprintln!(
            "SKIPPED: no Docker engine runs here (docker info failed); the compose test needs one"
        );
        return;
    }
    let dir = scratch("compose");
    let t = Instant::now();
    let build = succeeded(
        Command::new(repo().join("deploy/build-images"))
            .arg("--binary")
            .arg(openvln_bin()),
        "deploy/build-images",
    );
    let version = String::from_utf8_lossy(&build.stdout).trim().to_string();
    eprintln!(
        "images built in {:.0} s:\n{}",
        t.elapsed().as_secs_f64(),
        String::from_utf8_lossy(&build.stderr)
            .lines()
            .filter(|l| l.starts_with("build-images:"))
            .collect::<Vec<_>>()
            .join("\n")
    );
    let data = training_dataset(&dir, 16);
    let (checkpoints, recordings) = (dir.join("checkpoints"), dir.join("recordings"));
    std::fs::create_dir_all(&checkpoints).unwrap();
    std::fs::create_dir_all(&recordings).unwrap();
    let (rest, dashboard) = (free_port(), free_port());
    let secrets = dir.join("proxy-secrets");
    let made = succeeded(
        Command::new(repo().join("scripts/make-proxy-secrets")).arg(&secrets),
        "scripts/make-proxy-secrets",
    );
    let proxy = Proxy {
        port: free_port(),
        ca: secrets.join("ca.pem"),
        password: String::from_utf8_lossy(&made.stdout).trim().to_string(),
    };
    let p = Project {
        name: format!("openvlntest{}", std::process::id()),
        env: vec![
            ("OPENVLN_VERSION".into(), version),
            ("OPENVLN_DATA".into(), s(&data)),
            ("OPENVLN_CHECKPOINTS".into(), s(&checkpoints)),
            ("OPENVLN_RECORDINGS".into(), s(&recordings)),
            ("OPENVLN_REST_PORT".into(), rest.to_string()),
            ("OPENVLN_ZENOH_PORT".into(), free_port().to_string()),
            ("OPENVLN_DASHBOARD_PORT".into(), dashboard.to_string()),
            ("OPENVLN_REST_IP".into(), "127.0.0.1".into()),
            ("OPENVLN_PROXY_BIND".into(), "127.0.0.1".into()),
            ("OPENVLN_PROXY_PORT".into(), proxy.port.to_string()),
            ("OPENVLN_PROXY_SECRETS".into(), s(&secrets)),
        ],
        file: repo().join("deploy/docker-compose.yml"),
    };
    let t = Instant::now();
    p.compose_ok(&["up", "-d", "--scale", "simulator=2"]);
    eprintln!("stack up in {:.1} s", t.elapsed().as_secs_f64());

    // Training proceeds: curves arrive through the proxy.
    let curves_url = "/openvln/metrics/curves/stack";
    // The last iteration with curves (0: the validation before the first update).
    let iterations = |v: &serde_json::Value| -> Option<u64> {
        v.as_array()
            .and_then(|replies| replies.first())
            .and_then(|r| r["value"].as_array())
            .and_then(|points| points.iter().filter_map(|p| p["iteration"].as_u64()).max())
    };
    wait_for(
        "the curves of RL iteration 2 (of 8) over REST",
        Duration::from_secs(600),
        || {
            std::thread::sleep(Duration::from_millis(500));
            let failed = p.failed();
            assert!(failed.is_empty(), "{failed:?}{}", p.logs());
            proxy.get(curves_url).and_then(|v| iterations(&v)) >= Some(2)
        },
    );
    eprintln!(
        "iteration 2's curves after {:.0} s",
        t.elapsed().as_secs_f64()
    );

    // The dashboard's container serves its page on the published loopback port, and through
    // the proxy to the viewer only.
    wait_for("the dashboard's page", Duration::from_secs(60), || {
        Command::new("curl")
            .args(["-sf", "--max-time", "5"])
            .arg(format!("http://127.0.0.1:{dashboard}/"))
            .output()
            .is_ok_and(|o| {
                o.status.success() && String::from_utf8_lossy(&o.stdout).contains("<html")
            })
    });
    let viewer = format!("viewer:{}", proxy.password);
    let (code, page) = proxy.request("GET", "/", Some(&viewer));
    assert!(
        code == 200 && String::from_utf8_lossy(&page).contains("<html"),
        "the dashboard through the proxy: {code}"
    );
    for (method, path, who, expect) in [
        ("GET", "/", None, 401),
        ("GET", curves_url, None, 401),
        ("GET", curves_url, Some("viewer:wrong"), 401),
        // Read only: a put through the proxy never reaches the bus.
        ("PUT", "/openvln/policy/weights", Some(viewer.as_str()), 403),
        // Readers' keys only: no lease, no hand-in, through the proxy.
        ("GET", "/openvln/eval/x/lease", Some(viewer.as_str()), 403),
    ] {
        let (code, _) = proxy.request(method, path, who);
        assert_eq!(code, expect, "{method} {path} as {who:?}");
    }
    // REST itself is on the router's loopback: its published port leads nowhere.
    let direct = Command::new("curl")
        .args(["-sf", "--max-time", "3"])
        .arg(format!("http://127.0.0.1:{rest}/openvln/metrics/**"))
        .output()
        .unwrap();
    assert!(!direct.status.success(), "REST answered outside the proxy");

    // One simulator container goes; the other carries on and the run completes.
    let sims = p.containers("simulator");
    assert_eq!(sims.len(), 2, "two simulators: {sims:?}");
    let killed = Command::new("docker")
        .args(["kill", &sims[0]])
        .output()
        .unwrap();
    assert!(killed.status.success());
    let trainer = p.containers("trainer");
    assert_eq!(trainer.len(), 1);
    let waited = Command::new("docker")
        .args(["wait", &trainer[0]])
        .output()
        .unwrap();
    assert_eq!(
        String::from_utf8_lossy(&waited.stdout).trim(),
        "0",
        "the trainer's exit status{}",
        p.logs()
    );
    let curves = proxy
        .get(curves_url)
        .expect("the curves through the proxy after the run");
    let points = curves[0]["value"].as_array().map_or(0, Vec::len);
    assert_eq!(
        (iterations(&curves), points),
        (Some(8), 9),
        "the curves of iterations 0 (validation) to 8: {curves}"
    );
    assert!(
        checkpoints.join("stack/rl/model.safetensors").is_file(),
        "the final checkpoint"
    );
    let table = proxy.get("/openvln/metrics/**");
    assert!(table.is_some_and(|v| v.as_array().is_some_and(|a| !a.is_empty())));

    p.compose_ok(&["down", "-v", "--remove-orphans", "-t", "10"]);
    // The recorder, stopped by `down`, wrote a whole file: the rollouts' live poses and episodes,
    // the curves, every message valid against its schema.
    let mcap = recordings.join("stack.mcap");
    let report = validate_mcap(&mcap, false);
    let count = |prefix: &str| -> u64 {
        report["by_topic"]
            .as_object()
            .unwrap()
            .iter()
            .filter(|(t, _)| t.starts_with(prefix))
            .map(|(_, n)| n.as_u64().unwrap())
            .sum()
    };
    for prefix in [
        "openvln/poses/",
        "openvln/episodes/",
        "openvln/train/stack/curves",
        "/scene",
    ] {
        assert!(count(prefix) > 0, "{prefix} in the recording: {report}");
    }
    eprintln!(
        "recording: {} messages, {} bytes",
        report["messages"],
        std::fs::metadata(&mcap).unwrap().len()
    );
    assert_eq!(p.leftovers(), "", "containers, networks or volumes left");
}
