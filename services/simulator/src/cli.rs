//! The service's command line, shared by its binary and `openvln serve simulator`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use openvln_bus::{Bus, BusArgs, Shutdown};

use crate::WorkerConfig;

#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "openvln-simulator",
    version,
    about = "A simulator worker: flies leased episodes, asking the policy service for every action"
)]
pub struct Args {
    #[command(flatten)]
    pub bus: BusArgs,
    /// This worker's id (its keys are openvln/alive/simulator/ID, openvln/simulator/ID/status).
    /// Default: sim-<pid>, or sim-<hostname> in a container (pid 1), so that the workers of a
    /// scaled compose service differ.
    #[arg(long)]
    pub id: Option<String>,
    /// Worker config (TOML: pose_hz, frames_hz, idle_ms, pace_hz, episodes_at_once, rollout_policy); OPENVLN_WORKER__* variables override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

pub const ENV_PREFIX: &str = "OPENVLN_WORKER__";

impl Args {
    pub fn id(&self) -> String {
        self.id.clone().unwrap_or_else(|| {
            let host = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default();
            let host: String = host
                .trim()
                .chars()
                .filter(|c| c.is_ascii_alphanumeric() || *c == '-')
                .collect();
            match std::process::id() {
                1 if !host.is_empty() => format!("sim-{host}"),
                pid => format!("sim-{pid}"),
            }
        })
    }

    pub fn worker_config(&self) -> Result<WorkerConfig> {
        WorkerConfig::load(self.config.as_deref())
    }
}

pub fn run(args: &Args, shutdown: &Shutdown) -> Result<()> {
    let bus = Bus::open(&args.bus.config()?)?;
    let out = crate::serve(bus.clone(), &args.id(), args.worker_config()?, shutdown);
    bus.close();
    out
}

/// A binary's main: logs to stderr, stops on SIGINT/SIGTERM, prints `error: ...` and exits 1 on
/// failure.
pub fn main(args: Args) -> ExitCode {
    openvln_bus::service_main(|shutdown| {
        run(&args, shutdown).map_err(|e| openvln_schemas::error_chain(e.as_ref()))
    })
}
