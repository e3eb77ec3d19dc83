//! `openvln`: the command-line tool of the openvln platform.

mod bench;
mod dataset;
mod eval;
mod report;
mod sim;
mod train;

use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "openvln", version, about = "Aerial vision-language navigation: simulate, benchmark, train")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The simulator: scenes, camera renders, scripted flights.
    #[command(subcommand)]
    Sim(sim::SimCommand),
    /// Speed benchmarks that print a table.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// The benchmark's episodes: generate, partition.
    #[command(subcommand)]
    Dataset(dataset::DatasetCommand),
    /// Evaluate a policy on benchmark splits and assistance levels; prints the summary table.
    Eval(eval::EvalArgs),
    /// Recompute the summary table from per-episode result lines.
    Metrics(eval::MetricsArgs),
    /// Draw training curves (curves.csv of one or more runs) as PNG plots and an index.md.
    Report(report::ReportArgs),
    /// Train the learned policies: sft, value, rl, cma, or all (sft + value + rl).
    #[command(subcommand)]
    Train(train::TrainCommand),
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()))
        .with_writer(std::io::stderr)
        .init();
    match Cli::parse().command {
        Command::Sim(c) => sim::run(c),
        Command::Bench(c) => bench::run(c),
        Command::Dataset(c) => dataset::run(c),
        Command::Eval(a) => eval::run_eval(a),
        Command::Metrics(a) => eval::run_metrics(a),
        Command::Train(c) => train::run(c),
        Command::Report(a) => report::run(a),
    }
}
