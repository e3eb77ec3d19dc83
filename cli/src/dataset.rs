//! `openvln dataset ...`

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Subcommand;
use openvln_benchmark::dataset::{DatasetConfig, PartitionRecord, generate};
use openvln_benchmark::episodes::read_episodes;
use openvln_benchmark::partition::{check_fraction, partition};
use openvln_benchmark::splits::{Scale, file_stem};
use openvln_benchmark::store::{DatasetDir, EMBEDDINGS_DIR, write_dataset};
use openvln_schemas::{Split, jsonl};
use openvln_world::config::SimConfig;

use crate::paths::refuse_overlap;

#[derive(Subcommand)]
pub enum DatasetCommand {
    /// Generate the OpenVLN-City episodes (JSON Lines per split) and a summary.
    Generate {
        #[arg(long, default_value = "data/openvln-city")]
        out: PathBuf,
        /// full (the paper's counts) or small (about a twentieth).
        #[arg(long, default_value = "small")]
        scale: Scale,
        /// Dataset seed (default: the config file's `seed`, else 0).
        #[arg(long)]
        seed: Option<u64>,
        /// Also write the data-scarce partition of the training split, a fraction in (0, 1] (e.g. 0.25).
        #[arg(long)]
        fraction: Option<f64>,
        /// Dataset settings (TOML, `DatasetConfig`; `OPENVLN_DATASET__*` variables override it);
        /// the simulator's come from --sim-config.
        #[arg(long)]
        config: Option<PathBuf>,
        #[arg(long)]
        sim_config: Option<PathBuf>,
    },
    /// Encode every instruction of a dataset once with the frozen MiniLM encoder and cache the
    /// embeddings under DATA/embeddings (later runs read them back instead of encoding).
    Embed {
        #[arg(long, default_value = "data/openvln-city")]
        data: PathBuf,
        /// Model directory (default: $OPENVLN_MINILM_DIR, else the installed wheel).
        #[arg(long)]
        model_dir: Option<PathBuf>,
        #[arg(long, default_value_t = 32)]
        batch: usize,
        /// Simulator config the dataset was generated with (its flight volume checks the episodes).
        #[arg(long)]
        sim_config: Option<PathBuf>,
    },
    /// Write a fraction of an episode file, per scene, with a fixed seed (a stand-alone file;
    /// training reads the partition that `generate --fraction` writes into the dataset).
    Partition {
        #[arg(long)]
        episodes: PathBuf,
        #[arg(long)]
        fraction: f64,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long)]
        out: PathBuf,
        /// Simulator config the episodes were generated with (its flight volume checks them).
        #[arg(long)]
        sim_config: Option<PathBuf>,
    },
}

/// `train_25pct` for fraction 0.25 (the file is `train_25pct.jsonl`).
fn partition_stem(fraction: f64) -> String {
    format!("train_{}pct", (fraction * 100.0).round() as u32)
}

/// The dataset config: a TOML file (or the defaults) with `OPENVLN_DATASET__*` overrides, checked.
fn dataset_config(path: Option<&Path>) -> Result<DatasetConfig> {
    let (cfg, origin): (DatasetConfig, String) =
        openvln_world::config::load_toml_with_env(path, "OPENVLN_DATASET__", std::env::vars())?;
    cfg.validate()
        .with_context(|| format!("invalid dataset config ({origin})"))?;
    Ok(cfg)
}

pub fn run(command: DatasetCommand) -> Result<()> {
    match command {
        DatasetCommand::Generate {
            out,
            scale,
            seed,
            fraction,
            config,
            sim_config,
        } => {
            // Every argument is checked before generation starts.
            let mut cfg = dataset_config(config.as_deref())?;
            if let Some(seed) = seed {
                cfg.seed = seed;
            }
            if let Some(f) = fraction {
                check_fraction(f).map_err(|e| anyhow::anyhow!("--fraction: {e}"))?;
            }
            let sim = SimConfig::load(sim_config.as_deref())?;
            let inputs: Vec<(&str, &Path)> = [("--config", &config), ("--sim-config", &sim_config)]
                .into_iter()
                .filter_map(|(n, p)| p.as_deref().map(|p| (n, p)))
                .collect();
            refuse_overlap("--out", &out, &inputs)?;
            let total: usize = openvln_benchmark::splits::split_plans(scale)
                .iter()
                .map(|p| p.episodes)
                .sum();
            let bar = indicatif::ProgressBar::new(total as u64);
            bar.set_style(indicatif::ProgressStyle::with_template(
                "generating [{bar:30}] {pos}/{len} episodes, {per_sec}, eta {eta}",
            )?);
            let mut dataset = generate(&cfg, &sim, scale, &|| bar.inc(1))?;
            bar.finish_and_clear();
            let mut files: Vec<(String, Vec<_>)> = dataset
                .splits
                .iter()
                .map(|(s, e)| (file_stem(*s).to_string(), e.clone()))
                .collect();
            if let Some(f) = fraction {
                let train = &dataset
                    .splits
                    .iter()
                    .find(|(s, _)| *s == Split::Train)
                    .context("the dataset has no training split")?
                    .1;
                let part = partition(train, f, cfg.seed).map_err(anyhow::Error::msg)?;
                println!(
                    "partition {}.jsonl: {} of {} training episodes",
                    partition_stem(f),
                    part.len(),
                    train.len()
                );
                files.push((partition_stem(f), part));
                dataset.summary.partition = Some(PartitionRecord {
                    fraction: f,
                    seed: cfg.seed,
                });
            }
            write_dataset(&out, &files, dataset.summary.clone())?;
            println!("| split | episodes | easy | hard | mean length (m) | rejected draws |");
            println!("|---|---:|---:|---:|---:|---:|");
            for (name, s) in &dataset.summary.splits {
                println!(
                    "| {name} | {} | {} | {} | {:.0} | {} |",
                    s.episodes,
                    s.easy,
                    s.hard,
                    s.mean_length_m,
                    s.rejected.values().sum::<usize>()
                );
            }
            println!("\nlength histogram (50 m bins from 0): ");
            for (name, s) in &dataset.summary.splits {
                println!("  {name}: {:?}", s.length_histogram);
            }
            println!(
                "generated in {:.1} s; episodes and summary.json in {}",
                dataset.summary.seconds,
                out.display()
            );
            Ok(())
        }
        DatasetCommand::Embed {
            data,
            model_dir,
            batch,
            sim_config,
        } => {
            if batch == 0 {
                bail!("--batch must be at least 1");
            }
            let dataset = DatasetDir::open(&data)?;
            let sim = SimConfig::load(sim_config.as_deref())?;
            let mut texts: Vec<String> = Vec::new();
            for split in [
                Split::Train,
                Split::TestSeen,
                Split::TestUnseenMap,
                Split::TestUnseenObject,
            ] {
                if dataset.has(file_stem(split)) {
                    texts.extend(
                        dataset
                            .read(file_stem(split), &sim, "")?
                            .into_iter()
                            .map(|e| e.instruction),
                    );
                }
            }
            anyhow::ensure!(
                !texts.is_empty(),
                "the dataset in {} lists no episode files",
                data.display()
            );
            let dir = openvln_text_encoder::resolve_model_dir(model_dir.as_deref())?;
            let encoder = openvln_text_encoder::TextEncoder::load(&dir)?;
            texts.sort();
            texts.dedup();
            let mut cache = openvln_text_encoder::EmbeddingCache::open(data.join(EMBEDDINGS_DIR))?;
            let bar = indicatif::ProgressBar::new(texts.len() as u64);
            bar.set_style(indicatif::ProgressStyle::with_template(
                "embedding [{bar:30}] {pos}/{len} instructions, eta {eta}",
            )?);
            let start = std::time::Instant::now();
            for chunk in texts.chunks(batch) {
                let refs: Vec<&str> = chunk.iter().map(String::as_str).collect();
                cache.get_or_compute(&encoder, &refs)?;
                bar.inc(chunk.len() as u64);
            }
            bar.finish_and_clear();
            println!(
                "{} distinct instructions: {} encoded now, {} read from the cache, in {:.1} s; cache in {}",
                texts.len(),
                cache.computed(),
                texts.len() - cache.computed(),
                start.elapsed().as_secs_f64(),
                cache.dir().display()
            );
            Ok(())
        }
        DatasetCommand::Partition {
            episodes,
            fraction,
            seed,
            out,
            sim_config,
        } => {
            check_fraction(fraction).map_err(|e| anyhow::anyhow!("--fraction: {e}"))?;
            refuse_overlap("--out", &out, &[("--episodes", &episodes)])?;
            let all = read_episodes(&episodes, &SimConfig::load(sim_config.as_deref())?)?;
            let part = partition(&all, fraction, seed).map_err(anyhow::Error::msg)?;
            jsonl::write(&out, &part)?;
            println!(
                "wrote {} of {} episodes to {}",
                part.len(),
                all.len(),
                out.display()
            );
            Ok(())
        }
    }
}
