//! `openvln bench ...`

use anyhow::Result;
use clap::Subcommand;
use openvln_world::bench::{BenchOptions, markdown, run as run_bench};

#[derive(Subcommand)]
pub enum BenchCommand {
    /// Ray casts, rendering, physics and decision steps per second (1 thread and all cores).
    Sim {
        #[arg(long, default_value_t = 0)]
        scene: u32,
        /// Camera poses per rendering measurement.
        #[arg(long, default_value_t = 200)]
        poses: usize,
        /// Scripted episodes per thread for the decision-step measurement.
        #[arg(long, default_value_t = 4)]
        episodes: usize,
        /// Also write the rows as JSON here.
        #[arg(long)]
        json: Option<std::path::PathBuf>,
    },
    /// Evaluation: decision steps/s in-process vs through Zenoh (1, 2, 4 simulator processes),
    /// policy service latency and throughput with batching, bytes per observation on the wire.
    /// Training: RL rollout steps/s in-process vs through the services, weight broadcast times,
    /// each service's latency per step.
    Bus {
        /// `eval`, `training` or `all`.
        #[arg(long, default_value = "all", value_parser = ["eval", "training", "all"])]
        part: String,
        /// Rollouts of the training part (scripted episodes on scene 0).
        #[arg(long, default_value_t = 32)]
        rollouts: usize,
        /// Training part: fly with `episode.fresh_world` (rollouts independent of each Env's
        /// history, so all bit-identical to in-process).
        #[arg(long)]
        fresh_world: bool,
        /// Training part: the services and simulator processes join the router as Zenoh peers
        /// (linked to each other directly, as gossip tells them) instead of as its clients
        /// (everything through the router).
        #[arg(long)]
        peers: bool,
        /// Episodes of the evaluation (two scenes).
        #[arg(long, default_value_t = 24)]
        episodes: usize,
        /// Simulator process counts to measure.
        #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
        workers: Vec<u32>,
        /// Training part: rounds per simulator process count, each in-process then through
        /// Zenoh (the ratios are taken within a round; their median is reported).
        #[arg(long, default_value_t = 3)]
        repeats: usize,
        /// Requests for the policy latency measurement.
        #[arg(long, default_value_t = 500)]
        requests: usize,
        /// Also write the rows as JSON here.
        #[arg(long)]
        json: Option<std::path::PathBuf>,
    },
    /// SFT samples/s, RL environment steps/s, policy inference latency (1 thread and all cores).
    Learn {
        /// Also write the rows as JSON here.
        #[arg(long)]
        json: Option<std::path::PathBuf>,
    },
}

pub fn run(command: BenchCommand) -> Result<()> {
    match command {
        BenchCommand::Learn { json } => {
            let bar = indicatif::ProgressBar::new_spinner();
            bar.enable_steady_tick(std::time::Duration::from_millis(200));
            let rows = openvln_learning::bench::run(|what| bar.set_message(what.to_string()))?;
            bar.finish_and_clear();
            println!("{}", markdown(&rows));
            if let Some(path) = json {
                std::fs::write(&path, serde_json::to_string_pretty(&rows)?)?;
            }
            Ok(())
        }
        BenchCommand::Bus {
            part,
            rollouts,
            fresh_world,
            peers,
            episodes,
            workers,
            repeats,
            requests,
            json,
        } => {
            let bar = indicatif::ProgressBar::new_spinner();
            bar.enable_steady_tick(std::time::Duration::from_millis(200));
            let mut rows = Vec::new();
            if part != "training" {
                let options = crate::bus_bench::BusBenchOptions {
                    episodes,
                    workers: workers.clone(),
                    requests,
                };
                rows.extend(crate::bus_bench::run(&options, |what| {
                    bar.set_message(what.to_string())
                })?);
            }
            if part != "eval" {
                rows.extend(crate::train_bench::run(
                    rollouts,
                    &workers,
                    repeats,
                    fresh_world,
                    peers,
                    |what| bar.set_message(what.to_string()),
                )?);
            }
            bar.finish_and_clear();
            println!("{}", markdown(&rows));
            if let Some(path) = json {
                std::fs::write(&path, serde_json::to_string_pretty(&rows)?)?;
            }
            Ok(())
        }
        BenchCommand::Sim {
            scene,
            poses,
            episodes,
            json,
        } => {
            let options = BenchOptions {
                scene,
                poses,
                episodes,
                ..Default::default()
            };
            let bar = indicatif::ProgressBar::new_spinner();
            bar.enable_steady_tick(std::time::Duration::from_millis(200));
            let rows = run_bench(&options, |what| bar.set_message(what.to_string()))?;
            bar.finish_and_clear();
            println!("{}", markdown(&rows));
            if let Some(path) = json {
                std::fs::write(&path, serde_json::to_string_pretty(&rows)?)?;
            }
            Ok(())
        }
    }
}
