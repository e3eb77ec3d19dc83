//! `openvln train sft|value|rl|cma|all`: the training stages, each configured by one TOML file
//! (`--config`, sections `[sft]`, `[value]`, `[rl]`, `[cma]`; see `configs/`).

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Result;
use clap::{Args, Subcommand};
use openvln_bus::{Bus, BusArgs};
use openvln_learning::config::TrainConfig;
use openvln_learning::pipeline::{
    Progress, RlSummary, RunData, run_cma, run_rl, run_sft, run_value, train_rl,
};
use openvln_trainer::{RemoteCollector, TrainerOptions};
use openvln_world::config::SimConfig;

use crate::paths::refuse_overlap;

#[derive(Args, Clone)]
pub struct Common {
    /// Directory written by `openvln dataset generate`.
    #[arg(long, default_value = "data/openvln-city")]
    pub data: PathBuf,
    /// Training config (TOML); defaults apply to everything it leaves out. Every setting is
    /// checked against its documented range before any work starts.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Simulator config (TOML).
    #[arg(long)]
    pub sim_config: Option<PathBuf>,
    /// MiniLM model directory (default: $OPENVLN_MINILM_DIR or the installed wheel).
    #[arg(long)]
    pub model_dir: Option<PathBuf>,
    /// Override the seed of every stage.
    #[arg(long)]
    pub seed: Option<u64>,
    /// RL: continue from the last checkpoint under OUT (`checkpoints/LATEST`) instead of starting
    /// over; the finished run is bit-identical to one never interrupted.
    #[arg(long)]
    pub resume: bool,
}

/// How RL runs through services (with `--connect`, or inside `openvln up train`).
#[derive(Args, Clone)]
pub struct Services {
    #[command(flatten)]
    pub bus: BusArgs,
    /// Through services: the run's name in keys (default: the last component of --out).
    #[arg(long)]
    pub run: Option<String>,
    /// Through services: a worker's lease on a rollout ends if not renewed for this many ms.
    #[arg(long, default_value_t = 10_000)]
    pub lease_ms: u64,
    /// Through services: give up after this many seconds without a rollout and without a live
    /// simulator worker.
    #[arg(long, default_value_t = 120)]
    pub idle_timeout_s: u64,
    /// Through services: give up when the policy services do not load new weights within this
    /// many seconds.
    #[arg(long, default_value_t = 120)]
    pub weights_timeout_s: u64,
}

#[derive(Args, Clone)]
pub struct RlArgs {
    #[command(flatten)]
    pub common: Common,
    /// The SFT checkpoint (start and reference policy).
    #[arg(long)]
    pub policy: PathBuf,
    /// The value-model checkpoint (in-process; through services the value service holds it).
    #[arg(long)]
    pub value: Option<PathBuf>,
    #[arg(long, default_value = "out/train/rl")]
    pub out: PathBuf,
    #[command(flatten)]
    pub services: Services,
}

#[derive(Args, Clone)]
pub struct AllArgs {
    #[command(flatten)]
    pub common: Common,
    #[arg(long, default_value = "out/train")]
    pub out: PathBuf,
    #[command(flatten)]
    pub services: Services,
}

impl AllArgs {
    /// The RL stage of `train all`: OUT/sft and OUT/value into OUT/rl; through services the
    /// run is named after OUT unless --run names it.
    pub fn rl(&self) -> RlArgs {
        let mut services = self.services.clone();
        services.run = services.run.or_else(|| file_name(&self.out));
        RlArgs {
            common: self.common.clone(),
            policy: self.out.join("sft"),
            value: Some(self.out.join("value")),
            out: self.out.join("rl"),
            services,
        }
    }
}

#[derive(Subcommand)]
pub enum TrainCommand {
    /// Stage 1: supervised pre-training on the 25% partition (train_25pct.jsonl).
    Sft {
        #[command(flatten)]
        common: Common,
        #[arg(long, default_value = "out/train/sft")]
        out: PathBuf,
    },
    /// Stage 2: the value model on the frozen features of an SFT policy.
    Value {
        #[command(flatten)]
        common: Common,
        /// The SFT checkpoint (the frozen encoder).
        #[arg(long)]
        policy: PathBuf,
        #[arg(long, default_value = "out/train/value")]
        out: PathBuf,
    },
    /// Stage 3+4: PPO + KL fine-tuning with the reward verifier and the value model; with
    /// --connect, through the simulator, policy, value and verifier services of a network.
    Rl(RlArgs),
    /// The CMA baseline: imitation on the full training split (train.jsonl).
    Cma {
        #[command(flatten)]
        common: Common,
        #[arg(long, default_value = "out/train/cma")]
        out: PathBuf,
    },
    /// SFT, value model and RL in sequence into OUT/sft, OUT/value, OUT/rl; with --connect the RL
    /// stage runs through the services of a network, whose policy and value services were started
    /// with --from-run RUN (default RUN: the last component of OUT) and wait for these checkpoints.
    All(AllArgs),
}

/// Config, data and instruction embeddings for a stage writing to `out`, after checking that `out`
/// overwrites none of the inputs (`checkpoints`: the stage's input models).
fn load(
    common: &Common,
    full_train: bool,
    out: &Path,
    checkpoints: &[(&str, &Path)],
) -> Result<(TrainConfig, RunData)> {
    let mut inputs: Vec<(&str, &Path)> = vec![("--data", &common.data)];
    inputs.extend(common.config.as_deref().map(|c| ("--config", c)));
    inputs.extend(common.sim_config.as_deref().map(|c| ("--sim-config", c)));
    inputs.extend_from_slice(checkpoints);
    refuse_overlap("--out", out, &inputs)?;
    let mut config = TrainConfig::load(common.config.as_deref())?;
    if let Some(s) = common.seed {
        config.set_seed(s);
    }
    let sim = SimConfig::load(common.sim_config.as_deref())?;
    let data = RunData::load(
        &common.data,
        sim,
        full_train,
        config.rl.validation_episodes,
        common.model_dir.as_deref(),
    )?;
    Ok((config, data))
}

pub fn bar() -> (indicatif::ProgressBar, impl Fn(&str, u64, u64) + Sync) {
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len}, eta {eta}")
            .expect("template"),
    );
    let b = bar.clone();
    (bar, move |what: &str, done: u64, total: u64| {
        if b.message() != what {
            b.set_message(what.to_string());
            b.reset();
        }
        b.set_length(total);
        b.set_position(done);
    })
}

fn file_name(p: &Path) -> Option<String> {
    p.file_name().map(|n| n.to_string_lossy().into_owned())
}

fn report(out: &Path) {
    println!(
        "checkpoint, curves.csv and summary.json in {}",
        out.display()
    );
}

/// Stages 1 and 2 of `train all`, in this process.
pub fn sft_and_value(a: &AllArgs, progress: Progress) -> Result<()> {
    let (config, data) = load(&a.common, false, &a.out, &[])?;
    let (sft, value) = (a.out.join("sft"), a.out.join("value"));
    let s = run_sft(&data, &config.sft, &sft, progress)?;
    println!("sft: {}", serde_json::to_string(&s)?);
    let v = run_value(
        &data,
        &sft,
        &config.value,
        config.sft.level,
        &value,
        progress,
    )?;
    println!("value: {}", serde_json::to_string(&v)?);
    Ok(())
}

/// RL in this process, or through the services of `hub` (`openvln up train`) or of
/// `--connect`.
pub fn rl(a: &RlArgs, hub: Option<&Bus>, progress: Progress) -> Result<RlSummary> {
    let mut inputs: Vec<(&str, &Path)> = vec![("--policy", &a.policy)];
    inputs.extend(a.value.as_deref().map(|v| ("--value", v)));
    let (config, data) = load(&a.common, false, &a.out, &inputs)?;
    let remote = hub.is_some() || a.services.bus.connect.is_some();
    if !remote {
        let value = a.value.as_deref().ok_or_else(|| {
            anyhow::anyhow!("--value is required in-process (through services, with --connect, the value service holds it)")
        })?;
        return Ok(run_rl(
            &data,
            &a.policy,
            value,
            &config.rl,
            &a.out,
            a.common.resume,
            progress,
        )?);
    }
    let opened;
    let bus = match hub {
        Some(b) => b,
        None => {
            opened = Bus::open(&a.services.bus.config()?)?;
            &opened
        }
    };
    let run = a
        .services
        .run
        .clone()
        .or_else(|| file_name(&a.out))
        .unwrap_or_else(|| "rl".into());
    // Services started with --from-run RUN load the checkpoints this run starts from.
    let mut stages = vec![("sft", a.policy.as_path())];
    stages.extend(a.value.as_deref().map(|v| ("value", v)));
    let _handed_out = openvln_trainer::serve_checkpoints(bus, &run, &stages)?;
    let options = TrainerOptions {
        run: run.clone(),
        lease: Duration::from_millis(a.services.lease_ms.max(1)),
        idle_timeout: Duration::from_secs(a.services.idle_timeout_s),
        weights_timeout: Duration::from_secs(a.services.weights_timeout_s),
    };
    let collector = RemoteCollector::new(bus, options, &data)?;
    println!(
        "run {run}: policy and value services started with --from-run {run} load its checkpoints; its curves: openvln metrics get 'openvln/metrics/curves/{run}' (plus --connect)"
    );
    // The same sidecar info as in-process, so the checkpoints compare byte for byte.
    let info = match &a.value {
        Some(v) => serde_json::json!({"value": v.display().to_string()}),
        None => serde_json::json!({}),
    };
    let s = train_rl(
        &data,
        &a.policy,
        &config.rl,
        &a.out,
        a.common.resume,
        info,
        &collector,
        progress,
    )?;
    let b = collector.broadcast_seconds();
    if !b.is_empty() {
        tracing::info!(
            "weights broadcast: mean {:.1} ms over {} iterations",
            1e3 * b.iter().sum::<f64>() / b.len() as f64,
            b.len()
        );
    }
    if hub.is_none() {
        bus.close();
    }
    Ok(s)
}

pub fn run(command: TrainCommand) -> Result<()> {
    let (bar, progress) = bar();
    let progress: Progress = &progress;
    match command {
        TrainCommand::Sft { common, out } => {
            let (config, data) = load(&common, false, &out, &[])?;
            let s = run_sft(&data, &config.sft, &out, progress)?;
            bar.finish_and_clear();
            println!("{}", serde_json::to_string_pretty(&s)?);
            report(&out);
        }
        TrainCommand::Value {
            common,
            policy,
            out,
        } => {
            let (config, data) = load(&common, false, &out, &[("--policy", &policy)])?;
            let s = run_value(
                &data,
                &policy,
                &config.value,
                config.sft.level,
                &out,
                progress,
            )?;
            bar.finish_and_clear();
            println!("{}", serde_json::to_string_pretty(&s)?);
            report(&out);
        }
        TrainCommand::Rl(a) => {
            let s = rl(&a, None, progress)?;
            bar.finish_and_clear();
            println!("{}", serde_json::to_string_pretty(&s)?);
            report(&a.out);
        }
        TrainCommand::Cma { common, out } => {
            let (config, data) = load(&common, true, &out, &[])?;
            let s = run_cma(&data, &config.cma, &out, progress)?;
            bar.finish_and_clear();
            println!("{}", serde_json::to_string_pretty(&s)?);
            report(&out);
        }
        TrainCommand::All(a) => {
            sft_and_value(&a, progress)?;
            let r = rl(&a.rl(), None, progress)?;
            bar.finish_and_clear();
            println!("rl: {}", serde_json::to_string(&r)?);
            report(&a.out);
        }
    }
    Ok(())
}
