//! The service's command line, shared by its binary and `openvln serve verifier`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use openvln_bus::{Bus, BusArgs, Shutdown};
use openvln_learning::config::TrainConfig;
use openvln_learning::pipeline::{RunData, expert_trajectories};
use openvln_world::config::SimConfig;

use crate::{Verifier, VerifierService, expert_references_of};

#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "openvln-verifier",
    version,
    about = "The reward verifier: answers openvln/verifier/reward for rollout workers"
)]
pub struct Args {
    #[command(flatten)]
    pub bus: BusArgs,
    /// Dataset written by `openvln dataset generate` (its 25% partition are the RL episodes).
    #[arg(long, default_value = "data/openvln-city")]
    pub data: PathBuf,
    /// Training config (TOML): `[rl]` gives the rewards' weights, r_level, gamma, level, seed.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Simulator config (TOML).
    #[arg(long)]
    pub sim_config: Option<PathBuf>,
    /// MiniLM model directory (default: $OPENVLN_MINILM_DIR or the installed wheel).
    #[arg(long)]
    pub model_dir: Option<PathBuf>,
    /// Override the seed of every stage (as `openvln train --seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Scoring threads (1 to 64).
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub threads: u32,
    /// How long to wait for a value service at start, s.
    #[arg(long, default_value_t = 120)]
    pub wait_s: u64,
    /// This instance's id. Default: verifier-<pid>.
    #[arg(long)]
    pub id: Option<String>,
}

impl Args {
    pub fn id(&self) -> String {
        self.id
            .clone()
            .unwrap_or_else(|| format!("verifier-{}", std::process::id()))
    }
}

/// Flies the expert trajectories and builds the references through the value service on `bus`.
pub fn load_verifier(args: &Args, bus: &Bus, shutdown: &Shutdown) -> Result<Verifier> {
    let mut config = TrainConfig::load(args.config.as_deref())?;
    if let Some(s) = args.seed {
        config.set_seed(s);
    }
    let sim = SimConfig::load(args.sim_config.as_deref())?;
    let data = RunData::load(
        &args.data,
        sim,
        false,
        config.rl.validation_episodes,
        args.model_dir.as_deref(),
    )?;
    let rl = &config.rl;
    tracing::info!("verifier: flying {} expert trajectories", data.train.len());
    let trajs = expert_trajectories(&data, rl.level, rl.seed, &|_, _, _| {})
        .context("flying the expert trajectories")?;
    let since = Instant::now();
    let experts = loop {
        match expert_references_of(bus, &trajs) {
            Ok(e) => break e,
            Err(e) if since.elapsed() < Duration::from_secs(args.wait_s) => {
                tracing::info!("waiting for the value service: {e}");
                if shutdown.sleep(Duration::from_millis(500)) {
                    bail!("stopped while waiting for the value service");
                }
            }
            Err(e) => {
                return Err(e).context(format!(
                    "no value service answered within {} s (start one: openvln serve value --value DIR --connect ...)",
                    args.wait_s
                ));
            }
        }
    };
    Ok(Verifier {
        experts,
        rewards: rl.rewards,
        gamma: rl.gamma,
    })
}

/// Serves until `shutdown`.
pub fn run(args: &Args, shutdown: &Shutdown) -> Result<()> {
    let bus = Bus::open(&args.bus.config()?)?;
    let verifier = load_verifier(args, &bus, shutdown)?;
    let service = VerifierService::start(&bus, &args.id(), verifier, args.threads as usize)?;
    tracing::info!("verifier {} answering openvln/verifier/reward", args.id());
    while !shutdown.sleep(Duration::from_millis(200)) {}
    service.stop();
    bus.close();
    Ok(())
}

pub fn main(args: Args) -> ExitCode {
    openvln_bus::service_main(|shutdown| {
        run(&args, shutdown).map_err(|e| openvln_schemas::error_chain(e.as_ref()))
    })
}
