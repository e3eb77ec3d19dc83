//! `openvln train sft|value|rl|cma|all`: the training stages, each configured by one TOML file
//! (`--config`, sections `[sft]`, `[value]`, `[rl]`, `[cma]`; see `configs/`).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use openvln_benchmark::store::{DatasetDir, EMBEDDINGS_DIR};
use openvln_learning::config::TrainConfig;
use openvln_learning::instructions::InstructionBank;
use openvln_learning::pipeline::{Progress, RunData, run_cma, run_rl, run_sft, run_value};
use openvln_schemas::EpisodeSpec;
use openvln_world::config::SimConfig;

use crate::paths::refuse_overlap;

#[derive(Args, Clone)]
pub struct Common {
    /// Directory written by `openvln dataset generate`.
    #[arg(long, default_value = "data/openvln-city")]
    data: PathBuf,
    /// Training config (TOML); defaults apply to everything it leaves out. Every setting is
    /// checked against its documented range before any work starts.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Simulator config (TOML).
    #[arg(long)]
    sim_config: Option<PathBuf>,
    /// MiniLM model directory (default: $OPENVLN_MINILM_DIR or the installed wheel).
    #[arg(long)]
    model_dir: Option<PathBuf>,
    /// Override the seed of every stage.
    #[arg(long)]
    seed: Option<u64>,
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
    /// Stage 3+4: PPO + KL fine-tuning with the reward verifier and the value model.
    Rl {
        #[command(flatten)]
        common: Common,
        /// The SFT checkpoint (start and reference policy).
        #[arg(long)]
        policy: PathBuf,
        /// The value-model checkpoint.
        #[arg(long)]
        value: PathBuf,
        #[arg(long, default_value = "out/train/rl")]
        out: PathBuf,
    },
    /// The CMA baseline: imitation on the full training split (train.jsonl).
    Cma {
        #[command(flatten)]
        common: Common,
        #[arg(long, default_value = "out/train/cma")]
        out: PathBuf,
    },
    /// SFT, value model and RL in sequence into RUN/sft, RUN/value, RUN/rl.
    All {
        #[command(flatten)]
        common: Common,
        #[arg(long, default_value = "out/train")]
        out: PathBuf,
    },
}

/// Validation slice: training-split episodes outside the partition, first `n` by id order.
fn validation_slice(
    train: Vec<EpisodeSpec>,
    partition: &[EpisodeSpec],
    n: usize,
) -> Vec<EpisodeSpec> {
    let used: std::collections::HashSet<&str> = partition.iter().map(|e| e.id.as_str()).collect();
    let mut rest: Vec<EpisodeSpec> = train
        .into_iter()
        .filter(|e| !used.contains(e.id.as_str()))
        .collect();
    rest.sort_by(|a, b| a.id.cmp(&b.id));
    rest.truncate(n);
    rest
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
        config.sft.seed = s;
        config.value.seed = s;
        config.rl.seed = s;
        config.cma.seed = s;
    }
    let sim = SimConfig::load(common.sim_config.as_deref())?;
    let dataset = DatasetDir::open(&common.data)?;
    let all = dataset.read("train", &sim, "the dataset has no training split")?;
    let (train, validation) = if full_train {
        (all, Vec::new())
    } else {
        let hint = format!(
            "generate the dataset with `--fraction 0.25`: `openvln dataset generate --out {} --fraction 0.25`",
            common.data.display()
        );
        let part = dataset.read("train_25pct", &sim, &hint)?;
        let validation = validation_slice(all, &part, config.rl.validation_episodes);
        (part, validation)
    };
    let texts: Vec<&str> = train
        .iter()
        .chain(&validation)
        .map(|e| e.instruction.as_str())
        .collect();
    let bank = InstructionBank::encode(
        &texts,
        common.model_dir.as_deref(),
        &common.data.join(EMBEDDINGS_DIR),
    )
    .context("encoding the instructions")?;
    Ok((
        config,
        RunData {
            sim,
            train,
            validation,
            bank: Arc::new(bank),
        },
    ))
}

fn bar() -> (indicatif::ProgressBar, impl Fn(&str, u64, u64) + Sync) {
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

fn report(out: &Path) {
    println!(
        "checkpoint, curves.csv and summary.json in {}",
        out.display()
    );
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
        TrainCommand::Rl {
            common,
            policy,
            value,
            out,
        } => {
            let (config, data) = load(
                &common,
                false,
                &out,
                &[("--policy", &policy), ("--value", &value)],
            )?;
            let s = run_rl(&data, &policy, &value, &config.rl, &out, progress)?;
            bar.finish_and_clear();
            println!("{}", serde_json::to_string_pretty(&s)?);
            report(&out);
        }
        TrainCommand::Cma { common, out } => {
            let (config, data) = load(&common, true, &out, &[])?;
            let s = run_cma(&data, &config.cma, &out, progress)?;
            bar.finish_and_clear();
            println!("{}", serde_json::to_string_pretty(&s)?);
            report(&out);
        }
        TrainCommand::All { common, out } => {
            let (config, data) = load(&common, false, &out, &[])?;
            let (sft, value, rl) = (out.join("sft"), out.join("value"), out.join("rl"));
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
            let r = run_rl(&data, &sft, &value, &config.rl, &rl, progress)?;
            bar.finish_and_clear();
            println!("rl: {}", serde_json::to_string(&r)?);
            report(&out);
        }
    }
    Ok(())
}
