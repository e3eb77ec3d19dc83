//! `openvln dataset ...`

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Subcommand;
use openvln_benchmark::dataset::{DatasetConfig, generate};
use openvln_benchmark::partition::partition;
use openvln_benchmark::splits::{Scale, file_stem};
use openvln_schemas::{EpisodeSpec, Split, jsonl};
use openvln_simulator::config::SimConfig;

#[derive(Subcommand)]
pub enum DatasetCommand {
    /// Generate the OpenVLN-City episodes (JSON Lines per split) and a summary.
    Generate {
        #[arg(long, default_value = "data/openvln-city")]
        out: PathBuf,
        /// full (the paper's counts) or small (about a twentieth).
        #[arg(long, default_value = "small")]
        scale: Scale,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Also write the data-scarce partition of the training split (e.g. 0.25).
        #[arg(long)]
        fraction: Option<f64>,
        /// Dataset settings (TOML, `DatasetConfig`); the simulator's come from --sim-config.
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
    },
    /// Write a fraction of an episode file, per scene, with a fixed seed.
    Partition {
        #[arg(long)]
        episodes: PathBuf,
        #[arg(long)]
        fraction: f64,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long)]
        out: PathBuf,
    },
}

/// `train_25pct.jsonl` for fraction 0.25.
pub fn partition_file_name(fraction: f64) -> String {
    format!("train_{}pct.jsonl", (fraction * 100.0).round() as u32)
}

pub fn run(command: DatasetCommand) -> Result<()> {
    match command {
        DatasetCommand::Generate { out, scale, seed, fraction, config, sim_config } => {
            let mut cfg: DatasetConfig = match &config {
                Some(p) => toml::from_str(&std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?)
                    .with_context(|| format!("invalid dataset config {}", p.display()))?,
                None => DatasetConfig::default(),
            };
            cfg.seed = seed;
            let sim = SimConfig::load(sim_config.as_deref())?;
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let total: usize = openvln_benchmark::splits::split_plans(scale).iter().map(|p| p.episodes).sum();
            let bar = indicatif::ProgressBar::new(total as u64);
            bar.set_style(indicatif::ProgressStyle::with_template("generating [{bar:30}] {pos}/{len} episodes, {per_sec}, eta {eta}")?);
            let dataset = generate(&cfg, &sim, scale, &|| bar.inc(1))?;
            bar.finish_and_clear();
            for (split, episodes) in &dataset.splits {
                jsonl::write(&out.join(format!("{}.jsonl", file_stem(*split))), episodes)?;
            }
            if let Some(f) = fraction {
                let train = &dataset.splits.iter().find(|(s, _)| *s == Split::Train).expect("train split").1;
                let part = partition(train, f, seed).map_err(anyhow::Error::msg)?;
                jsonl::write(&out.join(partition_file_name(f)), &part)?;
                println!("partition {}: {} of {} training episodes", partition_file_name(f), part.len(), train.len());
            }
            std::fs::write(out.join("summary.json"), serde_json::to_string_pretty(&dataset.summary)?)?;
            println!("| split | episodes | easy | hard | mean length (m) | rejected draws |");
            println!("|---|---:|---:|---:|---:|---:|");
            for (name, s) in &dataset.summary.splits {
                println!("| {name} | {} | {} | {} | {:.0} | {} |", s.episodes, s.easy, s.hard, s.mean_length_m, s.rejected.values().sum::<usize>());
            }
            println!("\nlength histogram (50 m bins from 0): ");
            for (name, s) in &dataset.summary.splits {
                println!("  {name}: {:?}", s.length_histogram);
            }
            println!("generated in {:.1} s; episodes and summary.json in {}", dataset.summary.seconds, out.display());
            Ok(())
        }
        DatasetCommand::Embed { data, model_dir, batch } => {
            let dir = openvln_text_encoder::resolve_model_dir(model_dir.as_deref())?;
            let encoder = openvln_text_encoder::TextEncoder::load(&dir)?;
            let mut texts: Vec<String> = Vec::new();
            for split in [Split::Train, Split::TestSeen, Split::TestUnseenMap, Split::TestUnseenObject] {
                let path = data.join(format!("{}.jsonl", file_stem(split)));
                if path.exists() {
                    let episodes: Vec<EpisodeSpec> = jsonl::read(&path, "episode")?;
                    texts.extend(episodes.into_iter().map(|e| e.instruction));
                }
            }
            anyhow::ensure!(!texts.is_empty(), "no episode files under {} (run `openvln dataset generate` first)", data.display());
            texts.sort();
            texts.dedup();
            let mut cache = openvln_text_encoder::EmbeddingCache::open(data.join("embeddings"))?;
            let bar = indicatif::ProgressBar::new(texts.len() as u64);
            bar.set_style(indicatif::ProgressStyle::with_template("embedding [{bar:30}] {pos}/{len} instructions, eta {eta}")?);
            let start = std::time::Instant::now();
            for chunk in texts.chunks(batch.max(1)) {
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
        DatasetCommand::Partition { episodes, fraction, seed, out } => {
            let all: Vec<EpisodeSpec> = jsonl::read(&episodes, "episode")?;
            let part = partition(&all, fraction, seed).map_err(anyhow::Error::msg)?;
            jsonl::write(&out, &part)?;
            println!("wrote {} of {} episodes to {}", part.len(), all.len(), out.display());
            Ok(())
        }
    }
}
