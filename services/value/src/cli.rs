//! The service's command line, shared by its binary and `openvln serve value`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use openvln_bus::{Bus, BusArgs, Shutdown};
use openvln_learning::value::ValueModel;
use openvln_nn::checkpoint::write_files;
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
    #[arg(
        long,
        required_unless_present = "from_run",
        conflicts_with = "from_run"
    )]
    pub value: Option<PathBuf>,
    /// Serve the value model of training run RUN: wait until its trainer hands out the value and
    /// SFT (frozen encoder) checkpoints over the bus (`openvln train all --connect`), unpack them
    /// under --fetch-dir, serve them.
    #[arg(long)]
    pub from_run: Option<String>,
    /// Where --from-run unpacks checkpoints: DIR/ID/RUN/STAGE.
    #[arg(long, default_value = "out/fetched")]
    pub fetch_dir: PathBuf,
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

/// The `[value]` settings of `file` (or the defaults), with `OPENVLN_VALUE__*` overrides and
/// the batching window, when given, over them.
pub fn service_config(
    file: Option<&std::path::Path>,
    batch_window_ms: Option<f64>,
) -> Result<ValueServiceConfig> {
    Ok(openvln_settings::load_checked(
        &ValueServiceConfig::default(),
        file,
        ENV_PREFIX,
        |c| {
            if let Some(w) = batch_window_ms {
                c.batch_window_ms = w;
            }
        },
        ValueServiceConfig::validate,
    )?)
}

impl Args {
    pub fn service_config(&self) -> Result<ValueServiceConfig> {
        service_config(self.config.as_deref(), self.batch_window_ms)
    }

    pub fn id(&self) -> String {
        self.id
            .clone()
            .unwrap_or_else(|| format!("value-{}", std::process::id()))
    }
}

/// The value model of `dir` and its frozen encoder: the one its sidecar names, or `encoder`.
pub fn load_models(dir: &Path, encoder: Option<&Path>) -> Result<(PolicyModel, ValueModel)> {
    let device = default_device();
    let mut value = ValueModel::load(dir, &device)
        .with_context(|| format!("loading the value model {}", dir.display()))?;
    if let Some(e) = encoder {
        value.encoder_dir = e.to_path_buf();
    }
    let (encoder, _) = PolicyModel::load(&value.encoder_dir, &device).with_context(|| {
        format!(
            "loading the frozen encoder {} of {}",
            value.encoder_dir.display(),
            dir.display()
        )
    })?;
    Ok((encoder, value))
}

/// The models `--value` names, or those `--from-run` fetches from the run's trainer on `bus`
/// (None if `shutdown` came first).
fn models(
    args: &Args,
    bus: &Bus,
    shutdown: &Shutdown,
) -> Result<Option<(PolicyModel, ValueModel)>> {
    let Some(run) = &args.from_run else {
        let dir = args
            .value
            .as_deref()
            .ok_or_else(|| anyhow::anyhow!("no value model: give --value or --from-run"))?;
        return load_models(dir, None).map(Some);
    };
    let mut dirs = Vec::new();
    for stage in ["value", "sft"] {
        let Some(files) = bus.checkpoint_of(run, stage, shutdown) else {
            return Ok(None);
        };
        let dir = args.fetch_dir.join(args.id()).join(run).join(stage);
        write_files(
            &dir,
            &files.files,
            &format!("the {stage} checkpoint of run {run}"),
        )?;
        dirs.push(dir);
    }
    load_models(&dirs[0], Some(&dirs[1])).map(Some)
}

/// Serves until `shutdown`.
pub fn run(args: &Args, shutdown: &Shutdown) -> Result<()> {
    let config = args.service_config()?;
    let bus = Bus::open(&args.bus.config()?)?;
    let Some((encoder, value)) = models(args, &bus, shutdown)? else {
        bus.close();
        return Ok(());
    };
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
