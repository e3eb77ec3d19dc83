//! The service's command line, shared by its binary and `openvln serve policy`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use openvln_benchmark::policy::{Builtin, PolicyFactory};
use openvln_benchmark::store::{DatasetDir, EMBEDDINGS_DIR};
use openvln_bus::{Bus, BusArgs, Shutdown};
use openvln_learning::learned::StopRule;
use openvln_learning::policy_spec::{PolicyInputs, PolicySpec, make_factory};
use openvln_nn::checkpoint::write_files;
use openvln_schemas::EpisodeSpec;
use openvln_world::config::SimConfig;

use openvln_learning::samples::action_scale;
use openvln_nn::default_device;
use openvln_nn::policy::PolicyModel;

use crate::{PolicyService, PolicyServiceConfig, Reloader, Sampler};

#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "openvln-policy",
    version,
    about = "The policy service: answers openvln/policy/act for every simulator worker"
)]
pub struct Args {
    #[command(flatten)]
    pub bus: BusArgs,
    /// random, fixed, or checkpoint:PATH (the oracle reads privileged data and runs in-process only).
    #[arg(
        long,
        required_unless_present = "from_run",
        conflicts_with = "from_run"
    )]
    pub policy: Option<String>,
    /// Serve the SFT checkpoint of training run RUN: wait until its trainer hands it out over the
    /// bus (`openvln train all --connect`), unpack it under --fetch-dir, serve it.
    #[arg(long)]
    pub from_run: Option<String>,
    /// Where --from-run unpacks checkpoints: DIR/ID/RUN/STAGE.
    #[arg(long, default_value = "out/fetched")]
    pub fetch_dir: PathBuf,
    /// Dataset whose instructions a checkpoint policy encodes up front (every split it has).
    #[arg(long, default_value = "data/openvln-city")]
    pub data: PathBuf,
    /// Value-model checkpoint for value-guided selection (policy checkpoints only).
    #[arg(long)]
    pub value: Option<PathBuf>,
    /// Candidates per step for value-guided selection (1 to 256).
    #[arg(long, default_value_t = 8)]
    pub candidates: usize,
    /// MiniLM directory (default: $OPENVLN_MINILM_DIR or the wheel).
    #[arg(long)]
    pub model_dir: Option<PathBuf>,
    /// Simulator config whose action bounds the policy uses (OPENVLN_SIM__* overrides apply).
    #[arg(long)]
    pub sim_config: Option<PathBuf>,
    /// Service config (TOML: batch_window_ms, max_batch, max_workers); OPENVLN_POLICY__* override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Dynamic batching window in ms, over the config (0 = no batching).
    #[arg(long)]
    pub batch_window_ms: Option<f64>,
    /// This instance's id. Default: policy-<pid>.
    #[arg(long)]
    pub id: Option<String>,
}

pub const ENV_PREFIX: &str = "OPENVLN_POLICY__";

/// Every episode the dataset holds (for a checkpoint's instruction embeddings).
pub fn dataset_episodes(data: &std::path::Path, sim: &SimConfig) -> Result<Vec<EpisodeSpec>> {
    let dataset = DatasetDir::open(data)?;
    let mut all = Vec::new();
    let stems: Vec<String> = dataset
        .summary()
        .files
        .keys()
        .map(|f| f.trim_end_matches(".jsonl").to_string())
        .collect();
    for stem in stems {
        all.extend(dataset.read(&stem, sim, "")?);
    }
    Ok(all)
}

/// The `[policy]` settings of `file` (or the defaults), with `OPENVLN_POLICY__*` overrides and
/// the batching window, when given, over them.
pub fn service_config(
    file: Option<&std::path::Path>,
    batch_window_ms: Option<f64>,
) -> Result<PolicyServiceConfig> {
    Ok(openvln_settings::load_checked(
        &PolicyServiceConfig::default(),
        file,
        ENV_PREFIX,
        |c| {
            if let Some(w) = batch_window_ms {
                c.batch_window_ms = w;
            }
        },
        PolicyServiceConfig::validate,
    )?)
}

impl Args {
    /// `--policy`, or what `--from-run` resolved to.
    pub fn policy(&self) -> Result<&str> {
        self.policy
            .as_deref()
            .ok_or_else(|| anyhow::anyhow!("no policy: give --policy or --from-run"))
    }

    /// These arguments with `--from-run` resolved: waits for the run's SFT checkpoint on `bus`
    /// and unpacks it. None if `shutdown` came first.
    pub fn fetched(&self, bus: &Bus, shutdown: &Shutdown) -> Result<Option<Args>> {
        let Some(run) = &self.from_run else {
            return Ok(Some(self.clone()));
        };
        let Some(files) = bus.checkpoint_of(run, "sft", shutdown) else {
            return Ok(None);
        };
        let dir = self.fetch_dir.join(self.id()).join(run).join("sft");
        write_files(
            &dir,
            &files.files,
            &format!("the sft checkpoint of run {run}"),
        )?;
        Ok(Some(Args {
            policy: Some(format!("checkpoint:{}", dir.display())),
            from_run: None,
            ..self.clone()
        }))
    }

    pub fn service_config(&self) -> Result<PolicyServiceConfig> {
        service_config(self.config.as_deref(), self.batch_window_ms)
    }

    /// The factory `--policy` names, and a loader for checkpoints published later.
    pub fn factory(&self) -> Result<(Box<dyn PolicyFactory>, Option<Reloader>)> {
        let spec: PolicySpec = self.policy()?.parse().map_err(anyhow::Error::msg)?;
        if spec == PolicySpec::Builtin(Builtin::Oracle) {
            bail!(
                "the oracle reads the reference paths (privileged data), so it runs in-process only: use `openvln eval --policy oracle` without --connect"
            );
        }
        let sim = SimConfig::load(self.sim_config.as_deref())?;
        let episodes = match spec {
            PolicySpec::Checkpoint(_) => dataset_episodes(&self.data, &sim)
                .with_context(|| format!("reading the instructions of {}", self.data.display()))?,
            PolicySpec::Builtin(_) => Vec::new(),
        };
        let (value, candidates, model_dir, embeddings) = (
            self.value.clone(),
            self.candidates,
            self.model_dir.clone(),
            self.data.join(EMBEDDINGS_DIR),
        );
        let bounds = sim.episode.clone();
        let load = move |spec: &PolicySpec| -> Result<Box<dyn PolicyFactory>> {
            Ok(make_factory(
                spec,
                &PolicyInputs {
                    value: value.as_deref(),
                    candidates,
                    // The service decides by the mode (`openvln eval --stop-rule` is in-process).
                    stop_rule: StopRule::Mode,
                    model_dir: model_dir.as_deref(),
                    embeddings: &embeddings,
                    episodes: &episodes,
                    bounds: &bounds,
                },
            )?)
        };
        let factory = load(&spec)?;
        let reload: Option<Reloader> = match spec {
            PolicySpec::Checkpoint(_) => Some(Box::new(move |dir: &std::path::Path| {
                load(&PolicySpec::Checkpoint(dir.to_path_buf()))
            })),
            PolicySpec::Builtin(_) => None,
        };
        Ok((factory, reload))
    }

    /// A checkpoint policy's network for rollouts (`openvln/policy/sample`); None for built-ins.
    pub fn sampler(&self) -> Result<Option<Sampler>> {
        let spec: PolicySpec = self.policy()?.parse().map_err(anyhow::Error::msg)?;
        let PolicySpec::Checkpoint(dir) = spec else {
            return Ok(None);
        };
        let sim = SimConfig::load(self.sim_config.as_deref())?;
        let (model, _) = PolicyModel::load(&dir, &default_device())
            .with_context(|| format!("loading {}", dir.display()))?;
        Ok(Some(Sampler::new(model, action_scale(&sim.episode))))
    }

    pub fn id(&self) -> String {
        self.id
            .clone()
            .unwrap_or_else(|| format!("policy-{}", std::process::id()))
    }
}

/// Serves until `shutdown`.
pub fn run(args: &Args, shutdown: &Shutdown) -> Result<()> {
    let config = args.service_config()?;
    let bus = Bus::open(&args.bus.config()?)?;
    let Some(args) = &args.fetched(&bus, shutdown)? else {
        bus.close();
        return Ok(());
    };
    let (factory, reload) = args.factory()?;
    let sampler = args.sampler()?;
    let service = PolicyService::start_sampling(
        &bus,
        &args.id(),
        args.policy()?,
        factory,
        reload,
        config,
        sampler,
    )?;
    tracing::info!(
        "policy service {} serving {} on openvln/policy/act",
        args.id(),
        args.policy()?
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
