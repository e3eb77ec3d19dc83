//! `openvln-simulator`: one simulator worker per process (the same as `openvln serve simulator`).

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    openvln_learning::malloc::settle_malloc();
    openvln_learning::threads::settle_thread_counts();
    openvln_simulator::cli::main(openvln_simulator::cli::Args::parse())
}
