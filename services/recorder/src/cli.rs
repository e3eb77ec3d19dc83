//! The service's command line, shared by its binary and `openvln serve recorder`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use openvln_bus::{Bus, BusArgs, Shutdown};

use crate::RecorderConfig;

#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "openvln-recorder",
    version,
    about = "The recorder: writes what is put on the bus into an MCAP file (Foxglove opens it; `openvln replay` plays it back)"
)]
pub struct Args {
    #[command(flatten)]
    pub bus: BusArgs,
    /// What to record: a Zenoh key expression.
    #[arg(long, default_value = "openvln/**")]
    pub keys: String,
    /// The MCAP file to write (replaced if it exists).
    #[arg(long, default_value = "out/run.mcap")]
    pub out: PathBuf,
    /// A chunk ends (and reaches the disk) at least this often, ms: what a crash can lose.
    #[arg(long, default_value_t = crate::DEFAULT_FLUSH_MS)]
    pub flush_ms: u64,
    /// How often to ask the metrics service for its tables, counters and curves, ms (0: never).
    #[arg(long, default_value_t = crate::DEFAULT_METRICS_EVERY_MS)]
    pub metrics_every_ms: u64,
    /// This instance's id. Default: recorder-<pid>.
    #[arg(long)]
    pub id: Option<String>,
}

impl Args {
    pub fn id(&self) -> String {
        self.id
            .clone()
            .unwrap_or_else(|| format!("recorder-{}", std::process::id()))
    }

    pub fn config(&self) -> RecorderConfig {
        RecorderConfig {
            keys: self.keys.clone(),
            out: self.out.clone(),
            flush_ms: self.flush_ms,
            metrics_every_ms: self.metrics_every_ms,
        }
    }
}

pub fn run(args: &Args, shutdown: &Shutdown) -> Result<()> {
    let bus = Bus::open(&args.bus.config()?)?;
    let stats = crate::run(&bus, &args.id(), args.config(), shutdown)?;
    bus.close();
    println!("{}", serde_json::to_string(&stats)?);
    Ok(())
}

pub fn main(args: Args) -> ExitCode {
    openvln_bus::service_main(|shutdown| {
        run(&args, shutdown).map_err(|e| openvln_schemas::error_chain(e.as_ref()))
    })
}
