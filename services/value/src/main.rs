//! `openvln-value`: the value service in its own process (the same as `openvln serve value`).

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    openvln_learning::malloc::settle_malloc();
    openvln_learning::threads::settle_thread_counts();
    openvln_value::cli::main(openvln_value::cli::Args::parse())
}
