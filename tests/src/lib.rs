//! Helpers of the end-to-end tests: the `openvln` binary, free ports, a small benchmark, and a
//! guard that stops every process a test started, pass or fail.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use openvln_benchmark::dataset::{DatasetConfig, DatasetSummary, generate_plans};
use openvln_benchmark::splits::SplitPlan;
use openvln_benchmark::store::write_dataset;
use openvln_schemas::{EpisodeResult, Split, jsonl};
use openvln_world::config::SimConfig;

/// The `openvln` binary of this build (cargo builds it for `cargo test --workspace`, beside the
/// test executables).
pub fn openvln_bin() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>");
    let bin = dir.join("openvln");
    assert!(
        bin.is_file(),
        "{} is missing: run `cargo build -p openvln-cli` (or the whole `cargo test --workspace`) first",
        bin.display()
    );
    bin
}

pub fn openvln() -> Command {
    let mut c = Command::new(openvln_bin());
    c.env_remove("RUST_LOG").env("RUST_LOG", "warn");
    c
}

/// Runs `cmd` to the end; panics with its stderr, naming it `what`, unless it succeeds.
pub fn succeeded(cmd: &mut Command, what: &str) -> Output {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("{what} does not start: {e}"));
    assert!(
        out.status.success(),
        "{what} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs `openvln ARGS` to the end; panics with its stderr unless it succeeds.
pub fn run_ok(args: &[&str]) -> Output {
    succeeded(openvln().args(args), &format!("openvln {args:?}"))
}

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Processes of one test, killed (SIGKILL) and reaped when it drops, however the test ends.
#[derive(Default)]
pub struct Procs(pub Vec<(String, Child)>);

impl Procs {
    /// Starts `openvln ARGS` in the background (stderr kept in `log_dir/NAME.log`).
    pub fn spawn(&mut self, name: &str, log_dir: &Path, args: &[&str]) -> &mut Child {
        self.spawn_cmd(name, log_dir, openvln().args(args))
    }

    pub fn spawn_cmd(&mut self, name: &str, log_dir: &Path, cmd: &mut Command) -> &mut Child {
        let log = std::fs::File::create(log_dir.join(format!("{name}.log"))).unwrap();
        let child = cmd
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .unwrap_or_else(|e| panic!("starting {name}: {e}"));
        self.0.push((name.to_string(), child));
        &mut self.0.last_mut().unwrap().1
    }

    pub fn kill(&mut self, name: &str) {
        if let Some((_, c)) = self.0.iter_mut().find(|(n, _)| n == name) {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Procs {
    /// SIGTERM to `name`, then waits (30 s at most) for it to exit; its exit status.
    pub fn terminate(&mut self, name: &str) -> std::process::ExitStatus {
        let child = &mut self.0.iter_mut().find(|(n, _)| n == name).expect(name).1;
        let pid = child.id().to_string();
        assert!(
            Command::new("kill")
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
        status.unwrap()
    }
}

impl Drop for Procs {
    fn drop(&mut self) {
        for (_, c) in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

pub fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("openvln-e2e-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `n` generated episodes of `split` over scenes 2 and 3.
fn episodes_of(split: Split, n: usize) -> Vec<openvln_schemas::EpisodeSpec> {
    episodes_in(split, n, &[2, 3])
}

fn episodes_in(split: Split, n: usize, scenes: &[u32]) -> Vec<openvln_schemas::EpisodeSpec> {
    let plans = [SplitPlan {
        split,
        episodes: n,
        scenes: scenes.to_vec(),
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
}

/// Writes `files` (stem, episodes) as the dataset `dir/data`.
fn dataset_of(dir: &Path, files: &[(String, Vec<openvln_schemas::EpisodeSpec>)]) -> PathBuf {
    let out = dir.join("data");
    write_dataset(&out, files, DatasetSummary::default()).unwrap();
    out
}

/// A small benchmark: `n` Test-Seen episodes over scenes 2 and 3, written as a dataset.
pub fn small_dataset(dir: &Path, n: usize) -> PathBuf {
    small_dataset_in(dir, n, &[2, 3])
}

/// As [`small_dataset`], over `scenes`.
pub fn small_dataset_in(dir: &Path, n: usize, scenes: &[u32]) -> PathBuf {
    dataset_of(
        dir,
        &[("test_seen".into(), episodes_in(Split::TestSeen, n, scenes))],
    )
}

/// An untrained policy checkpoint (seeded): a real network that acts deterministically.
pub fn checkpoint(dir: &Path) -> PathBuf {
    let ckpt = dir.join("ckpt");
    let model =
        openvln_nn::policy::PolicyModel::new(Default::default(), 0, &openvln_nn::default_device())
            .unwrap();
    let scale = openvln_learning::samples::action_scale(&SimConfig::default().episode);
    model
        .save(&ckpt, 0, serde_json::json!({ "action_scale": scale }), None)
        .unwrap();
    ckpt
}

/// The result lines of a file, by episode id (the order episodes finish in differs between runs).
pub fn results_by_id(path: &Path) -> Vec<(String, serde_json::Value)> {
    let results: Vec<EpisodeResult> =
        jsonl::read(path, "results").unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut v: Vec<(String, serde_json::Value)> = results
        .into_iter()
        .map(|r| (r.episode_id.clone(), serde_json::to_value(&r).unwrap()))
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

/// The in-process reference of a distributed evaluation: `n` small episodes in `dir`, evaluated
/// with the random policy into `dir/local` (name `m`). Returns the data directory (as an
/// argument) and the output directory.
pub fn random_reference(dir: &Path, n: usize) -> (String, PathBuf) {
    let data = s(&small_dataset(dir, n));
    let local = dir.join("local");
    run_ok(&[
        "eval",
        "--policy",
        "random",
        "--data",
        &data,
        "--out",
        &s(&local),
        "--name",
        "m",
    ]);
    (data, local)
}

/// Waits until `f` holds, for at most `limit`.
pub fn wait_for(what: &str, limit: Duration, f: impl FnMut() -> bool) {
    wait_for_or(what, limit, f, String::new);
}

/// [`wait_for`], adding `explain()` (what the test can say of the state it waited on) to the
/// timeout's message.
pub fn wait_for_or(
    what: &str,
    limit: Duration,
    mut f: impl FnMut() -> bool,
    explain: impl FnOnce() -> String,
) {
    let t = Instant::now();
    while !f() {
        if t.elapsed() >= limit {
            panic!(
                "timed out after {limit:?} waiting for {what}\n{}",
                explain()
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// A distributed stack on loopback: our router and the named services as processes.
pub struct Stack {
    pub procs: Procs,
    pub endpoint: String,
    pub rest_port: u16,
    pub logs: PathBuf,
}

impl Stack {
    /// A router with REST on loopback, plus `workers` simulators, a policy and a metrics service.
    pub fn start(logs: &Path, workers: usize, policy: &[&str]) -> Stack {
        Self::start_with(logs, workers, Some(policy))
    }

    /// As [`Stack::start`]; `policy` None starts no policy service (the test brings its own).
    pub fn start_with(logs: &Path, workers: usize, policy: Option<&[&str]>) -> Stack {
        let (port, rest_port) = (free_port(), free_port());
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let mut s = Stack {
            procs: Procs::default(),
            endpoint: endpoint.clone(),
            rest_port,
            logs: logs.to_path_buf(),
        };
        let rest = rest_port.to_string();
        s.procs.spawn(
            "router",
            logs,
            &["router", "--listen", &endpoint, "--rest-port", &rest],
        );
        wait_for("the router", Duration::from_secs(30), || {
            std::net::TcpStream::connect(("127.0.0.1", port)).is_ok()
        });
        for k in 0..workers {
            let id = format!("sim-{k}");
            s.procs.spawn(
                &id,
                logs,
                &["serve", "simulator", "--connect", &endpoint, "--id", &id],
            );
        }
        if let Some(policy) = policy {
            let mut args = vec![
                "serve",
                "policy",
                "--connect",
                &endpoint,
                "--id",
                "policy-0",
            ];
            args.extend_from_slice(policy);
            s.procs.spawn("policy", logs, &args);
        }
        s.procs.spawn(
            "metrics",
            logs,
            &[
                "serve",
                "metrics",
                "--connect",
                &endpoint,
                "--id",
                "metrics-0",
            ],
        );
        s
    }

    /// Waits until `n` simulator workers hold liveliness, so a test that checks every worker
    /// took part does not race a worker that is still starting.
    pub fn wait_for_simulators(&self, n: usize) {
        let bus = client(&self.endpoint);
        wait_for("the simulator workers", Duration::from_secs(60), || {
            bus.alive(
                &openvln_schemas::keys::alive_all("simulator"),
                Duration::from_secs(1),
            )
            .is_ok_and(|a| a.len() >= n)
        });
    }

    /// `openvln eval ... --connect` against this stack.
    pub fn eval(&self, args: &[&str]) -> Output {
        let mut a = args.to_vec();
        a.extend_from_slice(&["--connect", &self.endpoint]);
        let out = openvln().args(&a).output().unwrap();
        if !out.status.success() {
            let mut logs = String::new();
            for (name, _) in &self.procs.0 {
                logs += &format!(
                    "\n--- {name} ---\n{}",
                    std::fs::read_to_string(self.logs.join(format!("{name}.log")))
                        .unwrap_or_default()
                );
            }
            panic!(
                "eval --connect failed: {}{logs}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        out
    }
}

/// A bus client of `endpoint` for tests that speak to the services directly.
pub fn client(endpoint: &str) -> openvln_bus::Bus {
    openvln_bus::Bus::open(&openvln_bus::BusConfig::default().client_of(endpoint)).unwrap()
}

/// A path as a command-line argument.
pub fn s(p: &Path) -> String {
    p.to_str().unwrap().to_string()
}

/// The repository's root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// The project's Python venv (the pins of `scripts/install-python`, which makes it).
pub fn venv() -> PathBuf {
    let out = succeeded(
        &mut Command::new(repo().join("scripts/install-python")),
        "scripts/install-python",
    );
    PathBuf::from(String::from_utf8_lossy(&out.stdout).trim())
}

/// A small training benchmark: `n` training episodes over scenes 2 and 3 (`train.jsonl`) and a
/// half of them as the partition RL trains on (`train_25pct.jsonl`), the rest for validation.
pub fn training_dataset(dir: &Path, n: usize) -> PathBuf {
    let train = episodes_of(Split::Train, n);
    let part = openvln_benchmark::partition::partition(&train, 0.5, 0).unwrap();
    dataset_of(
        dir,
        &[("train".into(), train), ("train_25pct".into(), part)],
    )
}

/// A training config small enough for a test: a few RL iterations of a few short rollouts.
pub const TRAIN_CONFIG: &str = r#"
[sft]
epochs = 1
batch_size = 32
dagger_rounds = 0

[value]
epochs = 1

[rl]
iterations = 4
episodes_per_iteration = 4
max_steps = 6
minibatch = 16
update_epochs = 1
eval_every = 4
validation_episodes = 1
checkpoint_every = 2
exploration_log_std = -1.0
seed = 3
# The reward arm whose dense terms carry potentials and a reference waypoint from step to step
# (through the verifier service's requests and replies in a distributed run). Inline, so that
# tests appending `[rl]` keys still append them to `[rl]`.
rewards = { arm = "potential" }
"#;

/// `openvln train sft` and `train value` on `data` with [`TRAIN_CONFIG`]: (config, sft, value).
pub fn sft_and_value(dir: &Path, data: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let config = dir.join("train.toml");
    std::fs::write(&config, TRAIN_CONFIG).unwrap();
    let (sft, value) = (dir.join("sft"), dir.join("value"));
    let s = |p: &Path| p.to_str().unwrap().to_string();
    run_ok(&[
        "train",
        "sft",
        "--data",
        &s(data),
        "--config",
        &s(&config),
        "--out",
        &s(&sft),
    ]);
    run_ok(&[
        "train",
        "value",
        "--data",
        &s(data),
        "--config",
        &s(&config),
        "--policy",
        &s(&sft),
        "--out",
        &s(&value),
    ]);
    (config, sft, value)
}

impl Stack {
    /// Starts the training services against this stack's router: a value service with `value`
    /// (`--value DIR` or `--from-run RUN`) and a verifier reading `data` and `config` (the policy
    /// service comes with [`Stack::start`]).
    pub fn start_training(&mut self, value: &[&str], data: &Path, config: &Path) {
        let logs = self.logs.clone();
        let e = self.endpoint.clone();
        let s = |p: &Path| p.to_str().unwrap().to_string();
        let mut args = vec!["serve", "value", "--connect", &e, "--id", "value-0"];
        args.extend_from_slice(value);
        self.procs.spawn("value", &logs, &args);
        self.procs.spawn(
            "verifier",
            &logs,
            &[
                "serve",
                "verifier",
                "--connect",
                &e,
                "--id",
                "verifier-0",
                "--data",
                &s(data),
                "--config",
                &s(config),
            ],
        );
    }

    /// Every process's log, for a failure message.
    pub fn logs(&self) -> String {
        let mut logs = String::new();
        for (name, _) in &self.procs.0 {
            logs += &format!(
                "\n--- {name} ---\n{}",
                std::fs::read_to_string(self.logs.join(format!("{name}.log"))).unwrap_or_default()
            );
        }
        logs
    }
}

/// The status of service instance `service/id` on `bus`, if it answers.
pub fn status_of(
    bus: &openvln_bus::Bus,
    service: &str,
    id: &str,
) -> Option<openvln_schemas::ServiceStatus> {
    let replies = bus
        .query_all(
            &openvln_schemas::keys::status(service, id),
            Some(Duration::from_secs(2)),
        )
        .ok()?;
    replies
        .into_iter()
        .find_map(|r| r.payload.ok())
        .and_then(|p| serde_json::from_slice(&p).ok())
}

/// `tests/python/validate_mcap.py` on a recording: its report (messages per topic, schemas);
/// panics when a message does not fit its schema or the file does not read.
pub fn validate_mcap(file: &Path, truncated_ok: bool) -> serde_json::Value {
    let mut cmd = std::process::Command::new(venv().join("bin/python"));
    cmd.arg(repo().join("tests/python/validate_mcap.py"))
        .arg(file);
    if truncated_ok {
        cmd.arg("--truncated-ok");
    }
    let out = cmd.output().expect("runs python");
    assert!(
        out.status.success(),
        "validate_mcap.py {}: {}{}",
        file.display(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The secrets of a secured stack, made by the project's scripts in a test's scratch directory:
/// a password per identity of `deploy/acl.toml` and the router's dictionary
/// (`scripts/make-credentials`), and with [`Secrets::with_certs`] a test CA and certificates
/// (`scripts/make-certs`).
pub struct Secrets {
    pub dir: PathBuf,
    pub certs: Option<PathBuf>,
}

impl Secrets {
    pub fn make(dir: &Path) -> Secrets {
        succeeded(
            Command::new(repo().join("scripts/make-credentials")).arg(dir),
            "scripts/make-credentials",
        );
        Secrets {
            dir: dir.to_path_buf(),
            certs: None,
        }
    }

    /// Adds a CA, the router's certificate for `router_sans` (`IP:10.0.0.1,...`) and one client
    /// certificate every host shows under mutual TLS.
    pub fn with_certs(mut self, router_sans: &str) -> Secrets {
        let certs = self.dir.join("certs");
        succeeded(
            Command::new(repo().join("scripts/make-certs")).args([
                s(&certs),
                format!("router={router_sans}"),
                "host=DNS:host".to_string(),
            ]),
            "scripts/make-certs",
        );
        self.certs = Some(certs);
        self
    }

    pub fn acl_table(&self) -> PathBuf {
        repo().join("deploy/acl.toml")
    }

    pub fn dictionary(&self) -> PathBuf {
        self.dir.join("router.credentials")
    }

    pub fn password(&self, identity: &str) -> String {
        let p = std::fs::read_to_string(self.dir.join(format!("{identity}.password"))).unwrap();
        p.trim().to_string()
    }

    /// The router's flags: access control, the dictionary, and with certificates mutual TLS.
    pub fn router_args(&self) -> Vec<String> {
        let mut a = vec![
            "--acl".to_string(),
            s(&self.acl_table()),
            "--credentials".to_string(),
            s(&self.dictionary()),
        ];
        a.extend(self.tls_router_args());
        a
    }

    /// The router's mutual-TLS flags (none without certificates).
    pub fn tls_router_args(&self) -> Vec<String> {
        let Some(c) = &self.certs else {
            return vec![];
        };
        vec![
            "--tls-certificate".to_string(),
            s(&c.join("router.pem")),
            "--tls-private-key".to_string(),
            s(&c.join("router.key")),
            "--tls-root-ca".to_string(),
            s(&c.join("ca.pem")),
            "--tls-mutual".to_string(),
        ]
    }

    /// The environment a service logging in as `identity` runs with (the password by file).
    pub fn env(&self, identity: &str) -> Vec<(String, String)> {
        let mut e = vec![
            ("OPENVLN_BUS__USER".to_string(), identity.to_string()),
            (
                "OPENVLN_BUS__PASSWORD_FILE".to_string(),
                s(&self.dir.join(format!("{identity}.password"))),
            ),
        ];
        if let Some(c) = &self.certs {
            for (k, f) in [
                ("ROOT_CA", "ca.pem"),
                ("CERTIFICATE", "host.pem"),
                ("PRIVATE_KEY", "host.key"),
            ] {
                e.push((format!("OPENVLN_BUS__TLS__{k}"), s(&c.join(f))));
            }
            e.push(("OPENVLN_BUS__TLS__MUTUAL".into(), "true".into()));
        }
        e
    }

    /// A client session of `endpoint` logged in as `identity` (no TLS).
    pub fn client(&self, endpoint: &str, identity: &str) -> openvln_bus::Bus {
        let config = openvln_bus::BusConfig::default()
            .client_of(endpoint)
            .with_login(identity, &self.password(identity));
        openvln_bus::Bus::open(&config).unwrap()
    }
}
