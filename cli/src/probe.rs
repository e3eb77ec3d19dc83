//! `openvln probe`: linear probes of the frozen MiniLM instruction features (the sector, bearing
//! and distance each instruction states), fitted on the training split, scored on the test
//! splits (see `openvln_learning::probe`).

use std::path::PathBuf;

use anyhow::{Context, Result};
use openvln_benchmark::report::split_name;
use openvln_benchmark::splits::file_stem;
use openvln_benchmark::store::{DatasetDir, EMBEDDINGS_DIR};
use openvln_learning::instructions::InstructionBank;
use openvln_learning::probe::{markdown, probe};
use openvln_schemas::Split;
use openvln_world::config::SimConfig;

#[derive(Debug, clap::Args)]
pub struct ProbeArgs {
    /// Directory written by `openvln dataset generate` (its embedding cache is used and filled).
    #[arg(long, default_value = "data/openvln-city")]
    data: PathBuf,
    /// Simulator config TOML the episodes are checked against (default: built-in).
    #[arg(long)]
    config: Option<PathBuf>,
    /// MiniLM model directory (default: $OPENVLN_MINILM_DIR or the wheel).
    #[arg(long)]
    model_dir: Option<PathBuf>,
    /// Also write the rows as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

pub fn run(a: ProbeArgs) -> Result<()> {
    let config = SimConfig::load(a.config.as_deref())?;
    let dataset = DatasetDir::open(&a.data)?;
    let read = |split: Split| {
        let hint = format!("the dataset has no {} split", split_name(Some(split)));
        dataset.read(file_stem(split), &config, &hint)
    };
    let train = read(Split::Train)?;
    let tests = [
        Split::TestSeen,
        Split::TestUnseenMap,
        Split::TestUnseenObject,
    ]
    .into_iter()
    .map(|s| Ok((split_name(Some(s)).to_string(), read(s)?)))
    .collect::<Result<Vec<_>>>()?;
    let texts: Vec<&str> = train
        .iter()
        .chain(tests.iter().flat_map(|(_, e)| e))
        .map(|e| e.instruction.as_str())
        .collect();
    let bank =
        InstructionBank::encode(&texts, a.model_dir.as_deref(), &a.data.join(EMBEDDINGS_DIR))
            .context("encoding the instructions")?;
    let rows = probe(&train, &tests, &bank)?;
    println!(
        "Linear probes of the frozen MiniLM features, fitted on {} training instructions:\n",
        train.len()
    );
    print!("{}", markdown(&rows));
    if let Some(path) = &a.json {
        std::fs::write(path, serde_json::to_string_pretty(&rows)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
