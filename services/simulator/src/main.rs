//! `openvln-simulator`: the simulator service's binary. Until the Zenoh adapter lands it serves
//! over standard streams: one episode spec per input line (JSON Lines), flown by the scripted
//! reference follower, one episode result per output line. The logic lives in the library.

use std::io::{BufRead, Write};

use anyhow::{Context, Result};
use clap::Parser;
use openvln_schemas::{AssistanceLevel, EpisodeSpec};
use openvln_simulator::config::SimConfig;
use openvln_simulator::env::Env;
use openvln_simulator::scripted::fly_scripted;

#[derive(Parser)]
#[command(name = "openvln-simulator", version, about = "Fly episode specs read from stdin; write results to stdout")]
struct Args {
    /// Simulator config (TOML); OPENVLN_SIM__* environment variables override it.
    #[arg(long)]
    config: Option<std::path::PathBuf>,
    #[arg(long, default_value = "L1")]
    level: AssistanceLevel,
}

fn main() -> Result<()> {
    tracing_subscriber::fmt().with_writer(std::io::stderr).init();
    let args = Args::parse();
    let config = SimConfig::load(args.config.as_deref())?;
    let mut env = Env::new(config)?;
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    for (k, line) in std::io::stdin().lock().lines().enumerate() {
        let line = line.context("reading stdin")?;
        if line.trim().is_empty() {
            continue;
        }
        // A bad line is reported and skipped: the service keeps serving.
        let spec: EpisodeSpec = match serde_json::from_str(&line) {
            Ok(s) => s,
            Err(e) => {
                tracing::error!("stdin:{}: malformed episode: {e}", k + 1);
                continue;
            }
        };
        match fly_scripted(&mut env, spec, args.level, |_, _| Ok::<_, anyhow::Error>(())) {
            Ok(result) => writeln!(out, "{}", serde_json::to_string(&result)?)?,
            Err(e) => tracing::error!("stdin:{}: {e}", k + 1),
        }
    }
    Ok(())
}
