//! `openvln-verifier`: the verifier service in its own process (the same as `openvln serve verifier`).

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    openvln_learning::malloc::settle_malloc();
    openvln_learning::threads::settle_thread_counts();
    openvln_verifier::cli::main(openvln_verifier::cli::Args::parse())
}
