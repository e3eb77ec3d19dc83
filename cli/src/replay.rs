//! `openvln replay FILE`: a recording's puts back onto the bus, on their own keys with their own
//! encodings and bytes, paced as recorded (`--speed`), so a dashboard shows an old run as if live.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use clap::Args;
use openvln_bus::{Bus, BusArgs, Shutdown};
use openvln_recording::read_recording;

#[derive(Args)]
pub struct ReplayArgs {
    /// The MCAP file written by `openvln serve recorder`.
    pub file: PathBuf,
    #[command(flatten)]
    pub bus: BusArgs,
    /// 1 = as recorded, 10 = ten times faster, 0 = as fast as the network takes it.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
}

pub fn run(a: ReplayArgs) -> Result<()> {
    if !(a.speed.is_finite() && a.speed >= 0.0) {
        bail!("--speed {} must be 0 or more", a.speed);
    }
    let rec = read_recording(&a.file)?;
    if let Some(why) = &rec.truncated {
        tracing::warn!(
            "{} ends in a partial chunk ({why}); replaying the {} puts before it",
            a.file.display(),
            rec.puts.len()
        );
    }
    let shutdown = Shutdown::on_signals()?;
    let bus = Bus::open(&a.bus.config()?)?;
    // Let the session meet its peers before the first put.
    std::thread::sleep(Duration::from_millis(500));
    let total = rec.puts.len();
    let bar = indicatif::ProgressBar::new(total as u64);
    let t0 = rec.puts.first().map_or(0, |p| p.log_time_ns);
    let start = Instant::now();
    let mut sent = 0u64;
    for p in rec.puts {
        if a.speed > 0.0 {
            let due =
                Duration::from_secs_f64(p.log_time_ns.saturating_sub(t0) as f64 / 1e9 / a.speed);
            if let Some(wait) = due.checked_sub(start.elapsed())
                && shutdown.sleep(wait)
            {
                break;
            }
        }
        if shutdown.requested() {
            break;
        }
        bus.put_bytes(&p.key, p.payload, &p.encoding)?;
        sent += 1;
        bar.inc(1);
    }
    bar.finish_and_clear();
    bus.close();
    println!(
        "{}",
        serde_json::json!({
            "puts": sent,
            "of": total,
            "seconds": start.elapsed().as_secs_f64(),
            "truncated": rec.truncated,
        })
    );
    Ok(())
}
