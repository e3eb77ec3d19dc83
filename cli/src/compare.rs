//! `openvln compare A B`: two methods' per-episode results as a paired table (differences with
//! bootstrap 95% intervals and McNemar's test; see `openvln_benchmark::paired`).

use std::path::PathBuf;

use anyhow::{Context, Result};
use openvln_benchmark::paired::{markdown, paired_table};
use openvln_benchmark::results::read_results;
use openvln_benchmark::stats::{RESAMPLES, SeedPairing};

#[derive(Debug, clap::Args)]
pub struct CompareArgs {
    /// Method A's result files (JSON Lines from `openvln eval`), comma-separated, of any splits
    /// and levels; the files that hold the same split and level are A's training seeds there.
    #[arg(value_delimiter = ',', num_args = 1, required = true)]
    a: Vec<PathBuf>,
    /// Method B's result files, as A's.
    #[arg(value_delimiter = ',', num_args = 1, required = true)]
    b: Vec<PathBuf>,
    /// A's i-th file of a split and level was trained from B's i-th (an RL fine-tuning of that
    /// SFT seed): the bootstrap draws the seeds in pairs, as they share that seed's luck, and A
    /// and B need as many files there. Default: the seeds are drawn independently.
    #[arg(long)]
    matched_seeds: bool,
    /// Names of A and B in the table. Default: the first files' names.
    #[arg(long, num_args = 2, value_names = ["A", "B"])]
    names: Option<Vec<String>>,
    /// Bootstrap replicates (at least 100).
    #[arg(long, default_value_t = RESAMPLES as u32, value_parser = clap::value_parser!(u32).range(100..=1_000_000))]
    resamples: u32,
    /// Seed of the bootstrap's random draws.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also write the rows as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

pub fn run(a: CompareArgs) -> Result<()> {
    let read = |files: &[PathBuf]| -> Result<Vec<_>> {
        files
            .iter()
            .map(|f| read_results(f).with_context(|| format!("reading {}", f.display())))
            .collect()
    };
    let (runs_a, runs_b) = (read(&a.a)?, read(&a.b)?);
    let pairing = if a.matched_seeds {
        SeedPairing::Matched
    } else {
        SeedPairing::Independent
    };
    let rows = paired_table(&runs_a, &runs_b, pairing, a.resamples as usize, a.seed)?;
    let stem = |f: &PathBuf| {
        f.file_stem()
            .map_or_else(|| f.display().to_string(), |s| s.to_string_lossy().into())
    };
    let (name_a, name_b) = match &a.names {
        Some(n) => (n[0].clone(), n[1].clone()),
        None => (stem(&a.a[0]), stem(&a.b[0])),
    };
    print!("{}", markdown(&name_a, &name_b, pairing, &rows));
    if let Some(path) = &a.json {
        std::fs::write(path, serde_json::to_string_pretty(&rows)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
