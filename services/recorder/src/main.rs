//! `openvln-recorder`: the recorder in its own process (the same as `openvln serve recorder`).

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    openvln_recorder::cli::main(openvln_recorder::cli::Args::parse())
}
