//! The service's command line, shared by its binary and `openvln serve metrics`.

use std::process::ExitCode;

use anyhow::Result;
use openvln_bus::{Bus, BusArgs, Shutdown};

use crate::MetricsService;

#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "openvln-metrics",
    version,
    about = "The metrics service: tables and live counters of every evaluation, on openvln/metrics/**"
)]
pub struct Args {
    #[command(flatten)]
    pub bus: BusArgs,
    /// This instance's id. Default: metrics-<pid>.
    #[arg(long)]
    pub id: Option<String>,
}

impl Args {
    pub fn id(&self) -> String {
        self.id
            .clone()
            .unwrap_or_else(|| format!("metrics-{}", std::process::id()))
    }
}

pub fn run(args: &Args, shutdown: &Shutdown) -> Result<()> {
    let bus = Bus::open(&args.bus.config()?)?;
    let service = MetricsService::start(&bus, &args.id())?;
    tracing::info!("metrics service {} answering openvln/metrics/**", args.id());
    while !shutdown.sleep(std::time::Duration::from_millis(200)) {}
    drop(service);
    bus.close();
    Ok(())
}

pub fn main(args: Args) -> ExitCode {
    openvln_bus::service_main(|shutdown| {
        run(&args, shutdown).map_err(|e| openvln_schemas::error_chain(e.as_ref()))
    })
}
