//! `openvln flood`: junk at the services, bounded in count and time, for the endurance script and
//! its test. Round-robin over six kinds: undecodable and wrongly encoded queries at the policy
//! service's `act` and `sample` keys, undecodable weights updates (policy and value services),
//! results of the wrong shape (metrics service, recorder), and queries of the metrics service's
//! table with a junk payload. Queries are not waited for one by one: at most `--in-flight` at a
//! time, each reply counted. At the end it prints what it sent and what every service says it
//! refused (its status `rejects`).

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use clap::Args;
use openvln_bus::{Bus, BusArgs};
use openvln_schemas::{ServiceStatus, keys};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[derive(Args)]
pub struct FloodArgs {
    #[command(flatten)]
    pub bus: BusArgs,
    /// Messages to send in all.
    #[arg(long, default_value_t = 100_000)]
    pub count: u64,
    /// Stop sending after this many seconds, whatever is left of --count.
    #[arg(long, default_value_t = 120.0)]
    pub seconds: f64,
    /// The run whose results key gets the junk results.
    #[arg(long, default_value = "flood")]
    pub run: String,
    /// Seed of the junk bytes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Queries in flight at most.
    #[arg(long, default_value_t = 256)]
    pub in_flight: u64,
}

/// What one kind of junk is and where it goes.
struct Kind {
    name: &'static str,
    key: String,
    mime: &'static str,
    query: bool,
}

#[derive(Default)]
struct Tally {
    sent: AtomicU64,
    replies: AtomicU64,
    errors: AtomicU64,
}

/// Decrements the in-flight count when its query is over.
struct Landed(Arc<AtomicU64>);

impl Drop for Landed {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

pub fn run(a: FloodArgs) -> Result<()> {
    if !(a.seconds.is_finite() && a.seconds > 0.0) || a.in_flight == 0 {
        bail!("--seconds must be positive and --in-flight at least 1");
    }
    openvln_schemas::check_name("--run", &a.run).map_err(anyhow::Error::msg)?;
    let bus = Bus::open(&a.bus.config()?)?;
    let kinds = [
        Kind {
            name: "act: undecodable CBOR",
            key: keys::POLICY_ACT.into(),
            mime: "application/cbor",
            query: true,
        },
        Kind {
            name: "act: JSON, not CBOR",
            key: keys::POLICY_ACT.into(),
            mime: "application/json",
            query: true,
        },
        Kind {
            name: "sample: undecodable CBOR",
            key: keys::POLICY_SAMPLE.into(),
            mime: "application/cbor",
            query: true,
        },
        Kind {
            name: "weights update: undecodable",
            key: keys::POLICY_WEIGHTS_UPDATE.into(),
            mime: "application/cbor",
            query: false,
        },
        Kind {
            name: "result: wrong shape",
            key: keys::result(&a.run, "flood"),
            mime: "application/json",
            query: false,
        },
        Kind {
            name: "metrics table: junk payload",
            key: keys::metrics(&a.run, "table"),
            mime: "application/octet-stream",
            query: true,
        },
    ];
    let tallies: Vec<Arc<Tally>> = kinds.iter().map(|_| Arc::default()).collect();
    let in_flight = Arc::new(AtomicU64::new(0));
    let mut rng = ChaCha8Rng::seed_from_u64(a.seed);
    let (start, limit) = (Instant::now(), Duration::from_secs_f64(a.seconds));
    let bar = indicatif::ProgressBar::new(a.count);
    for i in 0..a.count {
        if start.elapsed() > limit {
            break;
        }
        let (kind, tally) = (&kinds[(i % 6) as usize], &tallies[(i % 6) as usize]);
        let len = rng.random_range(0..256);
        let mut bytes: Vec<u8> = (0..len).map(|_| rng.random()).collect();
        if kind.mime == "application/json" {
            bytes = format!("{{\"junk\":{i}}}").into_bytes();
        }
        if kind.query {
            while in_flight.load(Ordering::SeqCst) >= a.in_flight {
                if start.elapsed() > limit {
                    break;
                }
                std::thread::sleep(Duration::from_micros(200));
            }
            in_flight.fetch_add(1, Ordering::SeqCst);
            let t = tally.clone();
            bus.query_detached(
                &kind.key,
                bytes,
                kind.mime,
                Duration::from_secs(5),
                move |ok| {
                    t.replies.fetch_add(1, Ordering::Relaxed);
                    if !ok {
                        t.errors.fetch_add(1, Ordering::Relaxed);
                    }
                },
                Landed(in_flight.clone()),
            )?;
        } else {
            bus.put_bytes(&kind.key, bytes, kind.mime)?;
        }
        tally.sent.fetch_add(1, Ordering::Relaxed);
        if i % 1000 == 0 {
            bar.set_position(i);
        }
    }
    let sending = start.elapsed();
    // The last queries' replies, then the services' own count.
    let drain = Instant::now();
    while in_flight.load(Ordering::SeqCst) > 0 && drain.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(20));
    }
    bar.finish_and_clear();
    let sent: u64 = tallies.iter().map(|t| t.sent.load(Ordering::Relaxed)).sum();
    println!(
        "sent {sent} junk messages in {:.1} s ({:.0}/s)",
        sending.as_secs_f64(),
        sent as f64 / sending.as_secs_f64().max(1e-9)
    );
    println!("\n| junk | key | sent | replies | error replies |\n|---|---|---:|---:|---:|");
    for (k, t) in kinds.iter().zip(&tallies) {
        let load = |c: &AtomicU64| c.load(Ordering::Relaxed);
        let (replies, errors) = if k.query {
            (load(&t.replies).to_string(), load(&t.errors).to_string())
        } else {
            ("-".into(), "-".into())
        };
        println!(
            "| {} | `{}` | {} | {replies} | {errors} |",
            k.name,
            k.key,
            load(&t.sent)
        );
    }
    println!("\n| service | refused (status `rejects`) |\n|---|---|");
    for r in bus.query_all(keys::STATUS_ALL, Some(Duration::from_secs(3)))? {
        let Ok(payload) = r.payload else { continue };
        let Ok(s) = serde_json::from_slice::<ServiceStatus>(&payload) else {
            continue;
        };
        if !s.rejects.is_empty() {
            let rejects: Vec<String> = s.rejects.iter().map(|(k, n)| format!("{k}: {n}")).collect();
            println!("| {}/{} | {} |", s.service, s.id, rejects.join(", "));
        }
    }
    bus.close();
    Ok(())
}
