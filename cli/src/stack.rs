//! Ways to run the services: `openvln serve SERVICE` (one per process) and `openvln up eval`
//! (every service of an evaluation in this process, each on its own Zenoh session over loopback,
//! the same code as the distributed run), and `openvln metrics get`.

use std::time::Duration;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use openvln_bus::{Bus, BusArgs, BusConfig, Shutdown};

use crate::eval::EvalArgs;
use crate::view::{Dashboard, ViewArgs, linger};

#[derive(Subcommand)]
pub enum ServeCommand {
    /// A simulator worker: flies leased episodes, asking the policy service for every action.
    Simulator(openvln_simulator::cli::Args),
    /// The policy service: answers openvln/policy/act, batching requests that arrive together.
    Policy(openvln_policy::cli::Args),
    /// The metrics service: tables, live counters and training curves on openvln/metrics/**.
    Metrics(openvln_metrics::cli::Args),
    /// The value service: frozen features and V(s) on openvln/value/features.
    Value(openvln_value::cli::Args),
    /// The reward verifier: answers openvln/verifier/reward for rollout workers.
    Verifier(openvln_verifier::cli::Args),
    /// The trainer: RL fine-tuning through the services (`openvln train rl --connect`).
    Trainer(crate::train::RlArgs),
    /// The recorder: what is put on the bus, into an MCAP file (Foxglove opens it).
    Recorder(openvln_recorder::cli::Args),
}

pub fn serve(c: ServeCommand) -> Result<()> {
    let shutdown = Shutdown::on_signals()?;
    match c {
        ServeCommand::Simulator(a) => openvln_simulator::cli::run(&a, &shutdown),
        ServeCommand::Policy(a) => openvln_policy::cli::run(&a, &shutdown),
        ServeCommand::Metrics(a) => openvln_metrics::cli::run(&a, &shutdown),
        ServeCommand::Value(a) => openvln_value::cli::run(&a, &shutdown),
        ServeCommand::Verifier(a) => openvln_verifier::cli::run(&a, &shutdown),
        ServeCommand::Recorder(a) => openvln_recorder::cli::run(&a, &shutdown),
        ServeCommand::Trainer(a) => {
            if a.services.bus.connect.is_none() && a.services.bus.bus_config.is_none() {
                anyhow::bail!(
                    "the trainer trains through the services of a network: give --connect ENDPOINT (or run `openvln up train rl` for an embedded stack)"
                );
            }
            let s = crate::train::rl(&a, None, &|_, _, _| {})?;
            println!("{}", serde_json::to_string_pretty(&s)?);
            Ok(())
        }
    }
}

#[derive(Subcommand)]
pub enum UpCommand {
    /// `openvln eval` on an embedded stack: metrics, policy and simulator services over loopback.
    Eval(UpEvalArgs),
    /// `openvln train` on an embedded stack: metrics, policy, value, verifier and simulator
    /// services over loopback, the trainer in front.
    #[command(subcommand)]
    Train(UpTrainCommand),
}

#[derive(Subcommand)]
pub enum UpTrainCommand {
    /// RL fine-tuning through the services.
    Rl {
        #[command(flatten)]
        rl: crate::train::RlArgs,
        #[command(flatten)]
        stack: TrainStackArgs,
    },
    /// SFT and the value model in this process, then RL through the services.
    All {
        #[command(flatten)]
        all: crate::train::AllArgs,
        #[command(flatten)]
        stack: TrainStackArgs,
    },
}

#[derive(Args)]
pub struct TrainStackArgs {
    /// Simulator workers (1 to 64).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub workers: u32,
    /// The value service's batching window, ms (0 = no batching: bit-identical to in-process).
    #[arg(long, default_value_t = 0.0)]
    pub value_batch_window_ms: f64,
    /// Loopback port the stack's hub session listens on (0: a free one).
    #[arg(long, default_value_t = 0)]
    pub port: u16,
    #[command(flatten)]
    pub view: ViewArgs,
}

#[derive(Args)]
pub struct UpEvalArgs {
    #[command(flatten)]
    pub eval: EvalArgs,
    /// Simulator workers (1 to 64).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub workers: u32,
    /// The policy service's batching window, ms (0 = no batching).
    #[arg(long, default_value_t = 2.0)]
    pub batch_window_ms: f64,
    /// Loopback port the stack's hub session listens on (0: a free one). Other processes (the
    /// zenoh CLI, `openvln metrics get`, the dashboard) connect there.
    #[arg(long, default_value_t = 0)]
    pub port: u16,
    #[command(flatten)]
    pub view: ViewArgs,
}

/// The embedded recorder of `--record FILE`, on its own session.
fn recorder(
    stack: &Embedded,
    file: Option<&std::path::Path>,
) -> Result<Option<(Bus, openvln_recorder::RecorderService)>> {
    let Some(file) = file else { return Ok(None) };
    let bus = stack.member()?;
    let service = openvln_recorder::RecorderService::start(
        &bus,
        "recorder-0",
        openvln_recorder::RecorderConfig::everything(file.to_path_buf()),
    )?;
    println!("recording into {}", file.display());
    Ok(Some((bus, service)))
}

/// Stops the embedded recorder and says what it wrote.
fn stop_recorder(r: Option<(Bus, openvln_recorder::RecorderService)>) -> Result<()> {
    if let Some((bus, service)) = r {
        let stats = service.stop()?;
        bus.close();
        println!(
            "recorded {} samples ({} bytes) as {} MCAP messages",
            stats.samples, stats.sample_bytes, stats.messages
        );
    }
    Ok(())
}

fn free_port() -> Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

/// An embedded stack's sessions: every session is a loopback peer; the others connect to the hub
/// and meet each other by gossip. Multicast scouting stays off, so two stacks on one machine
/// never meet.
struct Embedded {
    hub: Bus,
    endpoint: String,
    /// With `--rest-port`: a router (REST API on) in place of the hub's listening session.
    _router: Option<openvln_router::Router>,
}

impl Embedded {
    fn open(port: u16, view: &ViewArgs) -> Result<Self> {
        let port = if port == 0 { free_port()? } else { port };
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let Some(rest) = view.rest_port else {
            let hub =
                Bus::open(&BusConfig::peer(vec![endpoint.clone()], vec![])).with_context(|| {
                    format!("listening on {endpoint} (is the port taken? pass --port)")
                })?;
            return Ok(Self {
                hub,
                endpoint,
                _router: None,
            });
        };
        let router = openvln_router::start(openvln_router::RouterOptions {
            listen: vec![endpoint.clone()],
            rest_port: Some(rest),
            ..Default::default()
        })
        .with_context(|| format!("a router on {endpoint} with REST on port {rest}"))?;
        println!("REST API: curl http://127.0.0.1:{rest}/openvln/metrics/**");
        let hub = Bus::open(&BusConfig::peer(
            vec!["tcp/127.0.0.1:0".into()],
            vec![endpoint.clone()],
        ))?;
        Ok(Self {
            hub,
            endpoint,
            _router: Some(router),
        })
    }

    fn member(&self) -> Result<Bus> {
        Ok(Bus::open(&BusConfig::peer(
            vec!["tcp/127.0.0.1:0".into()],
            vec![self.endpoint.clone()],
        ))?)
    }

    /// `n` simulator workers, each on its own session and thread, until `stop`.
    fn workers(
        &self,
        n: u32,
        stop: &Shutdown,
    ) -> Result<Vec<(Bus, std::thread::JoinHandle<Result<()>>)>> {
        let mut workers = Vec::new();
        let config = openvln_simulator::WorkerConfig::load(None)?;
        for k in 0..n {
            let bus = self.member()?;
            let stop = stop.clone();
            let (id, config) = (format!("sim-{k}"), config.clone());
            workers.push((
                bus.clone(),
                std::thread::Builder::new()
                    .name(id.clone())
                    .spawn(move || openvln_simulator::serve(bus, &id, config, &stop))?,
            ));
        }
        Ok(workers)
    }
}

fn join_workers(workers: Vec<(Bus, std::thread::JoinHandle<Result<()>>)>) {
    for (bus, t) in workers {
        let _ = t.join();
        bus.close();
    }
}

pub fn up(c: UpCommand) -> Result<()> {
    let a = match c {
        UpCommand::Eval(a) => a,
        UpCommand::Train(t) => return up_train(t),
    };
    if a.eval.bus.connect.is_some() {
        anyhow::bail!(
            "`openvln up` runs its own stack; to use the services of a network, run `openvln eval --connect ...`"
        );
    }
    let stack = Embedded::open(a.port, &a.view)?;
    let (hub, hub_endpoint) = (&stack.hub, stack.endpoint.clone());
    let member = || stack.member();
    let stop = Shutdown::new();
    let metrics_bus = member()?;
    let metrics = openvln_metrics::MetricsService::start(&metrics_bus, "metrics-0")?;
    let recording = recorder(&stack, a.view.record.as_deref())?;
    let policy_args = openvln_policy::cli::Args {
        bus: BusArgs::default(),
        policy: Some(a.eval.policy.clone()),
        from_run: None,
        fetch_dir: Default::default(),
        data: a.eval.data.clone(),
        value: a.eval.value.clone(),
        candidates: a.eval.candidates,
        model_dir: a.eval.model_dir.clone(),
        sim_config: a.eval.config.clone(),
        config: None,
        batch_window_ms: Some(a.batch_window_ms),
        id: Some("policy-0".into()),
    };
    let (factory, reload) = embedded_factory(&policy_args, &a.eval)?;
    let policy_bus = member()?;
    let policy = openvln_policy::PolicyService::start(
        &policy_bus,
        "policy-0",
        &a.eval.policy,
        factory,
        reload,
        policy_args.service_config()?,
    )?;
    let workers = stack.workers(a.workers, &stop)?;
    println!(
        "openvln up: {} simulator worker(s), policy {}, metrics; hub at {hub_endpoint}",
        a.workers, a.eval.policy
    );
    println!("metrics while it runs: openvln metrics get --connect {hub_endpoint}");
    let dashboard = Dashboard::start(&a.view, &hub_endpoint)?;
    let result = crate::eval::run_eval_on(a.eval, Some(hub));
    if result.is_ok() {
        linger(&a.view)?;
    }
    drop(dashboard);
    stop.request();
    join_workers(workers);
    policy.stop();
    policy_bus.close();
    let recorded = stop_recorder(recording);
    drop(metrics);
    metrics_bus.close();
    hub.close();
    recorded?;
    result
}

fn up_train(c: UpTrainCommand) -> Result<()> {
    let (bar, progress) = crate::train::bar();
    let (rl, stack) = match c {
        UpTrainCommand::Rl { rl, stack } => (rl, stack),
        UpTrainCommand::All { all, stack } => {
            if all.services.bus.connect.is_some() {
                anyhow::bail!("`openvln up` runs its own stack; drop --connect");
            }
            crate::train::sft_and_value(&all, &progress)?;
            (all.rl(), stack)
        }
    };
    if rl.services.bus.connect.is_some() {
        anyhow::bail!(
            "`openvln up` runs its own stack; to use the services of a network, run `openvln train rl --connect ...`"
        );
    }
    let value_dir = rl.value.clone().ok_or_else(|| {
        anyhow::anyhow!("--value is required: the embedded value service serves it")
    })?;
    let embedded = Embedded::open(stack.port, &stack.view)?;
    let stop = Shutdown::new();
    let mut sessions = Vec::new();
    let mut member = || -> Result<Bus> {
        let b = embedded.member()?;
        sessions.push(b.clone());
        Ok(b)
    };
    let metrics = openvln_metrics::MetricsService::start(&member()?, "metrics-0")?;
    let recording = recorder(&embedded, stack.view.record.as_deref())?;
    let policy_args = openvln_policy::cli::Args {
        bus: BusArgs::default(),
        policy: Some(format!("checkpoint:{}", rl.policy.display())),
        from_run: None,
        fetch_dir: Default::default(),
        data: rl.common.data.clone(),
        value: None,
        candidates: 8,
        model_dir: rl.common.model_dir.clone(),
        sim_config: rl.common.sim_config.clone(),
        config: None,
        batch_window_ms: Some(0.0),
        id: Some("policy-0".into()),
    };
    let (factory, reload) = policy_args.factory()?;
    let policy = openvln_policy::PolicyService::start_sampling(
        &member()?,
        "policy-0",
        policy_args.policy()?,
        factory,
        reload,
        policy_args.service_config()?,
        policy_args.sampler()?,
    )?;
    let (encoder, value_model) = openvln_value::cli::load_models(&value_dir, None)?;
    let value = openvln_value::ValueService::start(
        &member()?,
        "value-0",
        encoder,
        value_model,
        openvln_value::cli::service_config(None, Some(stack.value_batch_window_ms))?,
    )?;
    let verifier_args = openvln_verifier::cli::Args {
        bus: BusArgs::default(),
        data: rl.common.data.clone(),
        config: rl.common.config.clone(),
        sim_config: rl.common.sim_config.clone(),
        model_dir: rl.common.model_dir.clone(),
        seed: rl.common.seed,
        threads: 4,
        wait_s: 120,
        id: Some("verifier-0".into()),
    };
    let verifier_bus = member()?;
    let verifier = openvln_verifier::VerifierService::start(
        &verifier_bus,
        "verifier-0",
        openvln_verifier::cli::load_verifier(&verifier_args, &verifier_bus, &stop)?,
        verifier_args.threads as usize,
    )?;
    let workers = embedded.workers(stack.workers, &stop)?;
    println!(
        "openvln up train: {} simulator worker(s), policy, value, verifier, metrics; hub at {}",
        stack.workers, embedded.endpoint
    );
    let dashboard = Dashboard::start(&stack.view, &embedded.endpoint)?;
    let result = crate::train::rl(&rl, Some(&embedded.hub), &progress);
    bar.finish_and_clear();
    if result.is_ok() {
        linger(&stack.view)?;
    }
    drop(dashboard);
    stop.request();
    join_workers(workers);
    verifier.stop();
    value.stop();
    policy.stop();
    let recorded = stop_recorder(recording);
    drop(metrics);
    for s in sessions {
        s.close();
    }
    embedded.hub.close();
    recorded?;
    let s = result?;
    println!("{}", serde_json::to_string_pretty(&s)?);
    Ok(())
}

/// The embedded policy service may serve the oracle: it runs in this process, which already
/// holds the reference paths (nothing privileged crosses the wire).
fn embedded_factory(
    p: &openvln_policy::cli::Args,
    eval: &EvalArgs,
) -> Result<(
    Box<dyn openvln_benchmark::policy::PolicyFactory>,
    Option<openvln_policy::Reloader>,
)> {
    use openvln_benchmark::policy::{Builtin, BuiltinFactory};
    if eval.policy.eq_ignore_ascii_case("oracle") {
        let sim = openvln_world::config::SimConfig::load(eval.config.as_deref())?;
        let all = openvln_policy::cli::dataset_episodes(&eval.data, &sim)?;
        return Ok((
            Box::new(BuiltinFactory::new(
                Builtin::Oracle,
                sim.episode.clone(),
                &all,
            )),
            None,
        ));
    }
    p.factory()
}

#[derive(Args)]
pub struct MetricsGetArgs {
    /// Key expression to query (default: every run's tables and counters).
    #[arg(default_value = "openvln/metrics/**")]
    pub keyexpr: String,
    #[command(flatten)]
    pub bus: BusArgs,
    /// How long to wait for replies, ms.
    #[arg(long, default_value_t = 3000)]
    pub timeout_ms: u64,
}

/// Prints every reply as `KEY VALUE` (JSON on one line).
pub fn metrics_get(a: MetricsGetArgs) -> Result<()> {
    let bus = Bus::open(&a.bus.config()?)?;
    let replies = bus.query_all(&a.keyexpr, Some(Duration::from_millis(a.timeout_ms)));
    bus.close();
    let replies = replies?;
    if replies.is_empty() {
        anyhow::bail!(
            "nothing answered {} within {} ms (is a metrics service on this network?)",
            a.keyexpr,
            a.timeout_ms
        );
    }
    for r in replies {
        match r.payload {
            Ok(p) => println!("{} {}", r.key, String::from_utf8_lossy(&p)),
            Err(e) => eprintln!("{}: error: {e}", r.key),
        }
    }
    Ok(())
}

pub fn router(a: openvln_router::RouterArgs) -> Result<()> {
    Ok(openvln_router::run(a.options()?)?)
}
