//! `openvln-metrics`: the metrics service in its own process (the same as `openvln serve metrics`).

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    openvln_metrics::cli::main(openvln_metrics::cli::Args::parse())
}
