//! `openvln-policy`: the policy service in its own process (the same as `openvln serve policy`).

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    openvln_learning::malloc::settle_malloc();
    openvln_learning::threads::settle_thread_counts();
    openvln_policy::cli::main(openvln_policy::cli::Args::parse())
}
