//! The coordinator of a distributed evaluation: `openvln eval --connect` (and `openvln up`) hand
//! the episodes of each (split, level) to the simulator workers they find on the network, under
//! leases (`openvln_benchmark::leases`), accept each episode's result once, publish it for the
//! metrics service and hand it to the same result log as an in-process run.

use std::sync::mpsc::channel;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use openvln_benchmark::eval::{EvalError, Evaluation, episode_seed};
use openvln_benchmark::leases::{Accept, Grant, LeaseBook};
use openvln_bus::Bus;
use openvln_schemas::{
    AcceptedResult, Assignment, AssistanceLevel, EpisodeResult, EpisodeSpec, LeaseReply,
    LeaseRequest, ServiceStatus, Split, Submission, SubmitReply, WireEncoding, keys,
};
use openvln_world::config::SimConfig;

/// How the coordinator runs.
#[derive(Debug, Clone)]
pub struct Coordination {
    pub run: String,
    pub method: String,
    /// A lease not renewed for this long goes to another worker.
    pub lease: Duration,
    /// Give up when no result arrives and no simulator worker is alive for this long.
    pub idle_timeout: Duration,
}

/// Checks that a policy service serving `policy` answers on the network, waiting up to `wait`
/// for one to come up (a checkpoint policy takes a while to load).
pub fn check_policy_service(bus: &Bus, policy: &str, wait: Duration) -> Result<()> {
    let since = Instant::now();
    let status: Vec<ServiceStatus> = loop {
        let replies = bus.query_all("openvln/policy/*/status", Some(Duration::from_secs(2)))?;
        let status: Vec<ServiceStatus> = replies
            .into_iter()
            .filter_map(|r| r.payload.ok())
            .filter_map(|p| serde_json::from_slice(&p).ok())
            .collect();
        if !status.is_empty() {
            break status;
        }
        if since.elapsed() > wait {
            bail!(
                "no policy service answered on the network within {:.0} s (start one: openvln serve policy --policy {policy} --connect ...)",
                wait.as_secs_f64()
            );
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    let serving: Vec<String> = status
        .iter()
        .map(|s| {
            format!(
                "{} serves {}",
                s.id,
                s.detail.get("policy").map_or("?", |p| p.as_str())
            )
        })
        .collect();
    if let Some(other) = status
        .iter()
        .find(|s| s.detail.get("policy").map(String::as_str) != Some(policy))
    {
        bail!(
            "--policy {policy}, but policy service {} serves {} ({}); every policy service on the network must serve the evaluated policy",
            other.id,
            other
                .detail
                .get("policy")
                .map_or("an unnamed policy", |p| p.as_str()),
            serving.join(", ")
        );
    }
    Ok(())
}

struct Book {
    book: LeaseBook,
    /// Results accepted but not yet recorded by the main thread.
    accepted: Vec<(usize, String, EpisodeResult)>,
}

/// Evaluates `episodes` at `level` through the services on `bus`; the same contract as
/// `openvln_benchmark::eval::evaluate` (results in input order, `on_done` per accepted result).
#[allow(clippy::too_many_arguments)]
pub fn evaluate_remote(
    bus: &Bus,
    c: &Coordination,
    config: &SimConfig,
    episodes: &[EpisodeSpec],
    split: Option<Split>,
    level: AssistanceLevel,
    seed: u64,
    group: &[EpisodeSpec],
    on_done: &dyn Fn(&EpisodeResult) -> Result<(), String>,
) -> Result<Evaluation> {
    if episodes.is_empty() {
        return Ok(Evaluation {
            results: vec![],
            failures: vec![],
        });
    }
    // One key space per (split, level) job, so a late worker of a finished job cannot hand a
    // result to the next.
    let job = format!(
        "{}-{}-{:?}",
        c.run,
        split.map_or("none".into(), |s| format!("{s:?}").to_lowercase()),
        level
    )
    .to_lowercase();
    let state = Arc::new(Mutex::new(Book {
        book: LeaseBook::new(episodes.iter().map(|e| e.scene).collect(), c.lease),
        accepted: Vec::new(),
    }));
    let specs: Arc<Vec<EpisodeSpec>> = Arc::new(episodes.to_vec());
    let sim_config = config.to_toml();
    let (wake, woken) = channel::<()>();
    // The coordinator is visible like a service: its status counts what it refused.
    let presence =
        openvln_bus::Presence::start(bus, "coordinator", &job, env!("CARGO_PKG_VERSION"))?;
    presence.set_detail("episodes", episodes.len().to_string());
    let _lease = {
        let (state, specs, job, lease_ms) = (
            state.clone(),
            specs.clone(),
            job.clone(),
            c.lease.as_millis() as u64,
        );
        bus.serve(
            &keys::lease(&job),
            WireEncoding::Json,
            WireEncoding::Json,
            move |req: LeaseRequest| {
                let mut s = state.lock().expect("lease book");
                let now = Instant::now();
                if let Some(lease) = req.renew {
                    return Ok(if s.book.renew(&req.worker, lease, now) {
                        LeaseReply::Renewed { lease_ms }
                    } else {
                        LeaseReply::Lost
                    });
                }
                Ok(match s.book.grant(&req.worker, now) {
                    Grant::Granted { index, lease } => LeaseReply::Granted(Box::new(Assignment {
                        run: job.clone(),
                        lease,
                        lease_ms,
                        episode: specs[index].clone(),
                        level,
                        seed: episode_seed(&specs[index].id, seed),
                        sim_config: sim_config.clone(),
                    })),
                    Grant::Wait => LeaseReply::Wait { retry_ms: 100 },
                    Grant::Done => LeaseReply::Done,
                })
            },
        )?
    };
    let _submit = {
        let (state, specs, wake) = (state.clone(), specs.clone(), wake.clone());
        bus.serve(
            &keys::submit(&job),
            WireEncoding::Json,
            WireEncoding::Json,
            move |sub: Submission| {
                let mut s = state.lock().expect("lease book");
                // A result must be of the leased episode at this level: anything else is refused
                // before it can count.
                let Some(index) = s.book.episode_of(sub.lease) else {
                    return Ok(SubmitReply::Unknown);
                };
                if sub.result.episode_id != specs[index].id || sub.result.level != level {
                    return Ok(SubmitReply::Unknown);
                }
                Ok(match s.book.accept(sub.lease) {
                    Accept::Accepted { index } => {
                        s.accepted.push((index, sub.worker, sub.result));
                        let _ = wake.send(());
                        SubmitReply::Accepted
                    }
                    Accept::Duplicate => SubmitReply::Duplicate,
                    Accept::Unknown => SubmitReply::Unknown,
                })
            },
        )?
    };
    let _gone = {
        let state = state.clone();
        bus.watch_alive(
            &keys::alive_all(openvln_simulator::SERVICE),
            move |key, alive| {
                if !alive {
                    let worker = key.rsplit('/').next().unwrap_or_default();
                    let n = state.lock().expect("lease book").book.worker_gone(worker);
                    if n > 0 {
                        tracing::warn!(
                            "simulator {worker} left; its {n} episode(s) go to another worker"
                        );
                    }
                }
            },
        )?
    };
    let mut results: Vec<Option<EpisodeResult>> = vec![None; episodes.len()];
    let mut failures = Vec::new();
    let mut last_progress = Instant::now();
    loop {
        let drained: Vec<_> = std::mem::take(&mut state.lock().expect("lease book").accepted);
        if !drained.is_empty() {
            last_progress = Instant::now();
        }
        for (index, worker, result) in drained {
            let position = group
                .iter()
                .position(|e| e.id == result.episode_id)
                .unwrap_or(index) as u64;
            let accepted = AcceptedResult {
                run: c.run.clone(),
                method: c.method.clone(),
                worker: worker.clone(),
                split,
                group_size: group.len() as u64,
                index: position,
                result,
            };
            if let Err(e) = bus.put(
                &keys::result(&c.run, &worker),
                &accepted,
                WireEncoding::Json,
            ) {
                tracing::warn!(
                    "publishing the result of {}: {e}",
                    accepted.result.episode_id
                );
            }
            match on_done(&accepted.result) {
                Ok(()) => results[index] = Some(accepted.result),
                Err(message) => failures.push(EvalError::Record {
                    episode: accepted.result.episode_id.clone(),
                    message,
                }),
            }
        }
        if state.lock().expect("lease book").book.is_done() {
            break;
        }
        // Woken by each accepted result; the timeout only paces the idle check.
        let _ = woken.recv_timeout(Duration::from_millis(200));
        if last_progress.elapsed() > c.idle_timeout {
            let alive = bus.alive(
                &keys::alive_all(openvln_simulator::SERVICE),
                Duration::from_secs(2),
            )?;
            if alive.is_empty() {
                let done = state.lock().expect("lease book").book.done_count();
                bail!(
                    "no simulator worker is alive and no result came for {:.0} s ({done} of {} episodes done); start workers with `openvln serve simulator --connect ...`",
                    c.idle_timeout.as_secs_f64(),
                    episodes.len()
                );
            }
            last_progress = Instant::now();
        }
    }
    let reclaimed = state.lock().expect("lease book").book.reclaimed;
    if reclaimed > 0 {
        tracing::info!(
            "{job}: {reclaimed} lease(s) were taken back from workers that left or went silent"
        );
    }
    Ok(Evaluation {
        results: results.into_iter().flatten().collect(),
        failures,
    })
}
