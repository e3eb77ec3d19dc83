//! Ways to run the services: `openvln serve SERVICE` (one per process) and `openvln up eval`
//! (every service of an evaluation in this process, each on its own Zenoh session over loopback,
//! the same code as the distributed run), and `openvln metrics get`.

use std::time::Duration;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use openvln_bus::{Bus, BusArgs, BusConfig, Shutdown};

use crate::eval::EvalArgs;

#[derive(Subcommand)]
pub enum ServeCommand {
    /// A simulator worker: flies leased episodes, asking the policy service for every action.
    Simulator(openvln_simulator::cli::Args),
    /// The policy service: answers openvln/policy/act, batching requests that arrive together.
    Policy(openvln_policy::cli::Args),
    /// The metrics service: tables and live counters on openvln/metrics/**.
    Metrics(openvln_metrics::cli::Args),
}

pub fn serve(c: ServeCommand) -> Result<()> {
    let shutdown = Shutdown::on_signals()?;
    match c {
        ServeCommand::Simulator(a) => openvln_simulator::cli::run(&a, &shutdown),
        ServeCommand::Policy(a) => openvln_policy::cli::run(&a, &shutdown),
        ServeCommand::Metrics(a) => openvln_metrics::cli::run(&a, &shutdown),
    }
}

#[derive(Subcommand)]
pub enum UpCommand {
    /// `openvln eval` on an embedded stack: metrics, policy and simulator services over loopback.
    Eval(UpEvalArgs),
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
    /// zenoh CLI, `openvln metrics get`) connect there.
    #[arg(long, default_value_t = 0)]
    pub port: u16,
}

fn free_port() -> Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

pub fn up(c: UpCommand) -> Result<()> {
    let UpCommand::Eval(a) = c;
    if a.eval.bus.connect.is_some() {
        anyhow::bail!(
            "`openvln up` runs its own stack; to use the services of a network, run `openvln eval --connect ...`"
        );
    }
    let port = if a.port == 0 { free_port()? } else { a.port };
    let hub_endpoint = format!("tcp/127.0.0.1:{port}");
    // Every session is a loopback peer; the others connect to the hub and meet each other by
    // gossip. Multicast scouting stays off, so two stacks on one machine never meet.
    let hub = Bus::open(&BusConfig::peer(vec![hub_endpoint.clone()], vec![]))
        .with_context(|| format!("listening on {hub_endpoint} (is the port taken? pass --port)"))?;
    let member = || {
        Bus::open(&BusConfig::peer(
            vec!["tcp/127.0.0.1:0".into()],
            vec![hub_endpoint.clone()],
        ))
    };
    let stop = Shutdown::new();
    let metrics_bus = member()?;
    let metrics = openvln_metrics::MetricsService::start(&metrics_bus, "metrics-0")?;
    let policy_args = openvln_policy::cli::Args {
        bus: BusArgs::default(),
        policy: a.eval.policy.clone(),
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
    let mut workers = Vec::new();
    for k in 0..a.workers {
        let bus = member()?;
        let stop = stop.clone();
        let id = format!("sim-{k}");
        workers.push((
            bus.clone(),
            std::thread::Builder::new()
                .name(id.clone())
                .spawn(move || openvln_simulator::serve(bus, &id, Default::default(), &stop))?,
        ));
    }
    println!(
        "openvln up: {} simulator worker(s), policy {}, metrics; hub at {hub_endpoint}",
        a.workers, a.eval.policy
    );
    println!("metrics while it runs: openvln metrics get --connect {hub_endpoint}");
    let result = crate::eval::run_eval_on(a.eval, Some(&hub));
    stop.request();
    for (bus, t) in workers {
        let _ = t.join();
        bus.close();
    }
    policy.stop();
    policy_bus.close();
    drop(metrics);
    metrics_bus.close();
    hub.close();
    result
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

#[derive(Args)]
pub struct RouterArgs {
    /// Zenoh endpoint to listen on; repeat for several. `tcp/0.0.0.0:7447` serves other hosts.
    #[arg(long, value_name = "ENDPOINT", default_value = openvln_router::DEFAULT_LISTEN)]
    pub listen: Vec<String>,
    /// HTTP port of the REST API (GET /openvln/metrics/** ...); 0 turns REST off.
    #[arg(long, value_name = "PORT", default_value_t = openvln_router::DEFAULT_REST_PORT)]
    pub rest_port: u16,
}

pub fn router(a: RouterArgs) -> Result<()> {
    let options = openvln_router::RouterOptions {
        listen: a.listen,
        rest_port: (a.rest_port != 0).then_some(a.rest_port),
    };
    Ok(openvln_router::run(options)?)
}
