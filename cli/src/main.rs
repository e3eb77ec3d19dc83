//! `openvln`: the command-line tool of the openvln platform.

mod bench;
mod bus_bench;
mod compare;
mod dataset;
mod eval;
mod flood;
mod paths;
mod probe;
mod remote;
mod replay;
mod report;
mod sim;
mod stack;
mod train;
mod train_bench;
mod view;

use anyhow::Result;
use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "openvln",
    version,
    about = "Aerial vision-language navigation: simulate, benchmark, train"
)]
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
    /// Recompute the summary table from per-episode result lines, or `metrics get` the live
    /// tables from a metrics service.
    Metrics(eval::MetricsArgs),
    /// Run one service of the platform in this process, on Zenoh.
    #[command(subcommand)]
    Serve(stack::ServeCommand),
    /// Run every service of a job in this process (each on its own loopback Zenoh session).
    #[command(subcommand)]
    Up(stack::UpCommand),
    /// A Zenoh router with the REST plugin (curl http://HOST:PORT/openvln/metrics/**).
    Router(openvln_router::RouterArgs),
    /// Publish a recording (`openvln serve recorder`) back onto the bus, at its own pace or faster.
    Replay(replay::ReplayArgs),
    /// Junk at the services (bounded in count and time): undecodable queries at the policy,
    /// bad weights and results, junk-payload metrics queries; then what each service refused.
    Flood(flood::FloodArgs),
    /// Draw training curves (curves.csv of one or more runs) as PNG plots and an index.md.
    Report(report::ReportArgs),
    /// Two methods' results on the same episodes, paired: differences of SR / OSR / SPL / NE
    /// with bootstrap 95% intervals over episodes and seeds, and McNemar's test of SR.
    Compare(compare::CompareArgs),
    /// Linear probes of the frozen MiniLM instruction features: how well they give the sector,
    /// bearing and distance each instruction states (fitted on train, scored on the test splits).
    Probe(probe::ProbeArgs),
    /// Train the learned policies: sft, value, rl, cma, or all (sft + value + rl).
    #[command(subcommand)]
    Train(train::TrainCommand),
}

/// Errors print once, as `error: ...` with their causes, and exit 1; never a backtrace (even with
/// RUST_BACKTRACE set) and no colour codes unless stderr is a terminal.
fn main() -> std::process::ExitCode {
    openvln_learning::malloc::settle_malloc();
    openvln_learning::threads::settle_thread_counts();
    // `openvln router` and the embedded stack run a router: its ACL refusals are logged too.
    openvln_router::init_logging("info");
    let matches = allow_negative_numbers(Cli::command()).get_matches();
    let cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    match run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", openvln_schemas::error_chain(e.as_ref()));
            std::process::ExitCode::FAILURE
        }
    }
}

/// On every subcommand: `--seed -1` reaches the value parser, which says what is wrong with the
/// value, instead of clap reading `-1` as an unknown flag.
fn allow_negative_numbers(cmd: clap::Command) -> clap::Command {
    let names: Vec<String> = cmd
        .get_subcommands()
        .map(|s| s.get_name().to_string())
        .collect();
    names
        .into_iter()
        .fold(cmd.allow_negative_numbers(true), |cmd, name| {
            cmd.mut_subcommand(name, allow_negative_numbers)
        })
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Sim(c) => sim::run(c),
        Command::Bench(c) => bench::run(c),
        Command::Dataset(c) => dataset::run(c),
        Command::Eval(a) => eval::run_eval(a),
        Command::Metrics(a) => eval::run_metrics(a),
        Command::Serve(c) => stack::serve(c),
        Command::Up(c) => stack::up(c),
        Command::Router(a) => stack::router(a),
        Command::Train(c) => train::run(c),
        Command::Report(a) => report::run(a),
        Command::Compare(a) => compare::run(a),
        Command::Probe(a) => probe::run(a),
        Command::Replay(a) => replay::run(a),
        Command::Flood(a) => flood::run(a),
    }
}
