//! The service's command line, shared by its binary and `openvln serve value`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use openvln_bus::{Bus, BusArgs, Shutdown};
use openvln_learning::value::ValueModel;
use openvln_nn::default_device;
use openvln_nn::policy::PolicyModel;

use crate::{ValueService, ValueServiceConfig};

#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "openvln-value",
    version,
    about = "The value service: frozen features and V(s) on openvln/value/features"
)]
pub struct Args {
    #[command(flatten)]
    pub bus: BusArgs,
    /// The value-model checkpoint (its sidecar names the frozen encoder, the SFT policy).
    #[arg(long)]
    pub value: PathBuf,
    /// Service config (TOML: batch_window_ms, max_batch); OPENVLN_VALUE__* override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Batching window in ms, over the config (0 = no batching).
    #[arg(long)]
    pub batch_window_ms: Option<f64>,
    /// This instance's id. Default: value-<pid>.
    #[arg(long)]
    pub id: Option<String>,
}

pub const ENV_PREFIX: &str = "OPENVLN_VALUE__";

impl Args {
    pub fn service_config(&self) -> Result<ValueServiceConfig> {
        let (mut c, origin) = openvln_settings::load_over_defaults(
            &ValueServiceConfig::default(),
            self.config.as_deref(),
            ENV_PREFIX,
            std::env::vars(),
        )?;
        if let Some(w) = self.batch_window_ms {
            c.batch_window_ms = w;
        }
        c.validate()
            .map_err(|e| anyhow::anyhow!("invalid value service config ({origin}): {e}"))?;
        Ok(c)
    }

    pub fn id(&self) -> String {
        self.id
            .clone()
            .unwrap_or_else(|| format!("value-{}", std::process::id()))
    }
}

/// The value model of `dir` and its frozen encoder.
pub fn load_models(dir: &std::path::Path) -> Result<(PolicyModel, ValueModel)> {
    let device = default_device();
    let value = ValueModel::load(dir, &device)
        .with_context(|| format!("loading the value model {}", dir.display()))?;
    let (encoder, _) = PolicyModel::load(&value.encoder_dir, &device).with_context(|| {
        format!(
            "loading the frozen encoder {} named by {}",
            value.encoder_dir.display(),
            dir.display()
        )
    })?;
    Ok((encoder, value))
}

/// Serves until `shutdown`.
pub fn run(args: &Args, shutdown: &Shutdown) -> Result<()> {
    let config = args.service_config()?;
    let (encoder, value) = load_models(&args.value)?;
    let bus = Bus::open(&args.bus.config()?)?;
    let service = ValueService::start(&bus, &args.id(), encoder, value, config)?;
    tracing::info!(
        "value service {} answering openvln/value/features",
        args.id()
    );
    while !shutdown.sleep(std::time::Duration::from_millis(200)) {}
    service.stop();
    bus.close();
    Ok(())
}

pub fn main(args: Args) -> ExitCode {
    openvln_bus::service_main(|shutdown| {
        run(&args, shutdown).map_err(|e| openvln_schemas::error_chain(e.as_ref()))
    })
}
