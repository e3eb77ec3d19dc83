//! `openvln-simulator`: the simulator service's binary. Until the Zenoh adapter lands it serves
//! over standard streams: one episode spec per input line (JSON Lines), flown by the scripted
//! reference follower, one episode result per output line. The logic lives in the library.
//!
//! A bad input line (not UTF-8, longer than [`MAX_LINE_BYTES`], not an episode spec, or an
//! episode that cannot be flown) is reported on stderr as `stdin:N: ...` and skipped: the
//! service keeps serving. Only a failure to start (bad config) or to read stdin / write stdout
//! ends it, with one `error: ...` line and exit code 1.

use std::io::{BufRead, IsTerminal, Write};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;
use openvln_schemas::lines::{BoundedLines, Line, MAX_LINE_BYTES};
use openvln_schemas::{AssistanceLevel, EpisodeSpec};
use openvln_simulator::config::SimConfig;
use openvln_simulator::env::Env;
use openvln_simulator::scripted::fly_scripted;

#[derive(Parser)]
// Negative numbers are values, so a bad one is reported as a bad value, not as an unknown flag.
#[command(
    name = "openvln-simulator",
    version,
    about = "Fly episode specs read from stdin; write results to stdout",
    allow_negative_numbers = true
)]
struct Args {
    /// Simulator config (TOML); OPENVLN_SIM__* environment variables override it.
    #[arg(long)]
    config: Option<std::path::PathBuf>,
    #[arg(long, default_value = "L1")]
    level: AssistanceLevel,
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    // A usage error exits 1 like every other error (clap's own choice would be 2); help and
    // version still print to stdout and exit 0.
    let args = match Args::try_parse() {
        Ok(args) => args,
        Err(e) if e.use_stderr() => {
            let _ = e.print();
            return ExitCode::FAILURE;
        }
        Err(e) => e.exit(),
    };
    // Printed here rather than returned from main: a returned anyhow error prints its backtrace
    // when RUST_BACKTRACE is set, and a user needs the message, not our stack.
    match serve(&args, std::io::stdin().lock(), std::io::stdout().lock()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", openvln_schemas::error_chain(e.as_ref()));
            ExitCode::FAILURE
        }
    }
}

fn serve(args: &Args, input: impl BufRead, mut out: impl Write) -> Result<()> {
    let config = SimConfig::load(args.config.as_deref())?;
    let mut env = Env::new(config)?;
    for item in BoundedLines::new(input, MAX_LINE_BYTES) {
        let (k, line) = item.context("reading stdin")?;
        let text = match line {
            Line::Text(text) => text,
            Line::NotUtf8 { valid_up_to } => {
                tracing::error!(
                    "stdin:{k}: not valid UTF-8 (first bad byte at offset {valid_up_to}); line skipped"
                );
                continue;
            }
            Line::TooLong { bytes } => {
                tracing::error!(
                    "stdin:{k}: line longer than {MAX_LINE_BYTES} bytes ({bytes} bytes); line skipped"
                );
                continue;
            }
        };
        if text.trim().is_empty() {
            continue;
        }
        let spec: EpisodeSpec = match serde_json::from_str(&text) {
            Ok(s) => s,
            Err(e) => {
                tracing::error!("stdin:{k}: malformed episode: {e}");
                continue;
            }
        };
        match fly_scripted(
            &mut env,
            spec,
            args.level,
            |_, _| Ok::<_, anyhow::Error>(()),
        ) {
            Ok(result) => {
                writeln!(out, "{}", serde_json::to_string(&result)?).context("writing stdout")?
            }
            Err(e) => tracing::error!("stdin:{k}: {}", openvln_schemas::error_chain(e.as_ref())),
        }
    }
    out.flush().context("writing stdout")
}
