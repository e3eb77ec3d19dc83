//! A leased work queue on the bus, the one coordinator loop of the platform: `openvln eval
//! --connect` hands out evaluation episodes with it, the trainer its rollouts.
//!
//! Items `0..n` (episodes, with their scenes) are handed to whichever simulator worker asks on
//! `lease_key`, under leases ([`openvln_benchmark::leases::LeaseBook`]). A worker hands in on
//! `submit_key`; [`Work::check`] validates the submission against its item before it can count,
//! and the first valid one per item is accepted: [`coordinate`] gives it to `on_accepted` on the
//! caller's thread, and returns when every item is accepted. Leases of a worker whose liveliness
//! token vanishes, or that are not renewed in time, are reopened for any worker, so no item is
//! lost or counted twice whatever the order of deaths and late deliveries.

use std::sync::mpsc::channel;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use openvln_benchmark::leases::{Accept, Grant, LeaseBook};
use openvln_bus::{Bus, Presence};
use openvln_schemas::{Assignment, LeaseReply, LeaseRequest, SubmitReply, WireEncoding, keys};
use serde::de::DeserializeOwned;

/// The simulator service's name in liveliness keys.
pub const SIMULATOR: &str = "simulator";

/// One queue's keys and timing.
#[derive(Debug, Clone)]
pub struct Queue {
    /// The job's name (a key segment): the coordinator's status id.
    pub job: String,
    pub lease_key: String,
    pub submit_key: String,
    /// A lease not renewed for this long goes to another worker.
    pub lease: Duration,
    /// Give up when no result arrives and no simulator worker is alive for this long.
    pub idle_timeout: Duration,
    /// The scene of each item (a worker is preferably given its last scene again).
    pub scenes: Vec<u32>,
}

/// What a queue hands out and takes back.
pub trait Work: Send + Sync + 'static {
    /// What a worker hands in.
    type Submission: DeserializeOwned + Send + 'static;
    /// What an accepted submission becomes.
    type Accepted: Send + 'static;
    /// The encoding of submissions (replies are JSON).
    const SUBMIT_ENCODING: WireEncoding;
    /// The assignment of item `index` under `lease`.
    fn assign(&self, index: usize, lease: u64, lease_ms: u64) -> Assignment;
    /// The lease a submission names.
    fn lease_of(s: &Self::Submission) -> u64;
    /// The worker a submission says it is from.
    fn worker_of(s: &Self::Submission) -> &str;
    /// Checks a submission for item `index`: the accepted value and the worker's id, or why it
    /// is refused (answered `Unknown`, counted in the coordinator's status).
    fn check(&self, index: usize, s: Self::Submission) -> Result<(String, Self::Accepted), String>;
}

struct Book<A> {
    book: LeaseBook,
    accepted: Vec<(usize, String, A)>,
}

/// What a queue saw. The coordinator's status (`openvln/coordinator/{job}/status`) counts the
/// same, with `refused` split into `refused_unknown_lease` (a lease never granted),
/// `refused_wrong_item` (refused by [`Work::check`]: another episode, level or rollout than the
/// lease's) and `refused_forged` (a lease granted to another worker).
#[derive(Debug, Clone, Copy, Default)]
pub struct QueueStats {
    /// Leases taken back from workers that left or went silent.
    pub reclaimed: u64,
    /// Submissions refused: forged, replayed under an unknown lease, or of another item.
    pub refused: u64,
    /// Second results of an item, dropped.
    pub duplicates: u64,
}

/// Runs `q` until every item is accepted (see the crate docs).
pub fn coordinate<W: Work>(
    bus: &Bus,
    q: &Queue,
    work: Arc<W>,
    mut on_accepted: impl FnMut(usize, String, W::Accepted) -> Result<()>,
) -> Result<QueueStats> {
    if q.scenes.is_empty() {
        return Ok(QueueStats::default());
    }
    let state = Arc::new(Mutex::new(Book {
        book: LeaseBook::new(q.scenes.clone(), q.lease),
        accepted: Vec::new(),
    }));
    let (wake, woken) = channel::<()>();
    // The coordinator is visible like a service: its status counts what it refused.
    let presence = Presence::start(bus, "coordinator", &q.job, env!("CARGO_PKG_VERSION"))?;
    presence.set_detail("items", q.scenes.len().to_string());
    let counters = presence.counters.clone();
    let lease_ms = q.lease.as_millis() as u64;
    let _lease = {
        let (state, work) = (state.clone(), work.clone());
        bus.serve(
            &q.lease_key,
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
                    Grant::Granted { index, lease } => {
                        LeaseReply::Granted(Box::new(work.assign(index, lease, lease_ms)))
                    }
                    Grant::Wait => LeaseReply::Wait { retry_ms: 100 },
                    Grant::Done => LeaseReply::Done,
                })
            },
        )?
    };
    let _submit = {
        let (state, work, wake, counters) =
            (state.clone(), work.clone(), wake.clone(), counters.clone());
        bus.serve(
            &q.submit_key,
            W::SUBMIT_ENCODING,
            WireEncoding::Json,
            move |sub: W::Submission| {
                let lease = W::lease_of(&sub);
                let refuse = |counter: &str, why: String| {
                    tracing::warn!("submission under lease {lease} refused: {why}");
                    counters.add("refused", 1);
                    counters.add(counter, 1);
                    Ok(SubmitReply::Unknown)
                };
                let holder = {
                    let s = state.lock().expect("lease book");
                    s.book
                        .holder(lease)
                        .map(|(i, w)| (i, w == W::worker_of(&sub)))
                };
                let index = match holder {
                    None => return refuse("refused_unknown_lease", "no such lease".into()),
                    // Before the item check: a forger gets no conversion of its rollout.
                    Some((_, false)) => {
                        return refuse(
                            "refused_forged",
                            format!(
                                "{} hands in under another worker's lease",
                                W::worker_of(&sub)
                            ),
                        );
                    }
                    Some((index, true)) => index,
                };
                // Checked outside the lock: converting a rollout takes a while.
                let (worker, accepted) = match work.check(index, sub) {
                    Ok(v) => v,
                    Err(why) => return refuse("refused_wrong_item", why),
                };
                let mut s = state.lock().expect("lease book");
                match s.book.accept(lease, &worker) {
                    Accept::Accepted { index } => {
                        s.accepted.push((index, worker, accepted));
                        let _ = wake.send(());
                        Ok(SubmitReply::Accepted)
                    }
                    Accept::Duplicate => {
                        counters.add("duplicates", 1);
                        Ok(SubmitReply::Duplicate)
                    }
                    Accept::Forged => {
                        drop(s);
                        refuse(
                            "refused_forged",
                            format!("{worker} hands in under another worker's lease"),
                        )
                    }
                    Accept::Unknown => refuse("refused_unknown_lease", "no such lease".into()),
                }
            },
        )?
    };
    let _gone = {
        let state = state.clone();
        bus.watch_alive(&keys::alive_all(SIMULATOR), move |key, alive| {
            if !alive {
                let worker = key.rsplit('/').next().unwrap_or_default();
                let n = state.lock().expect("lease book").book.worker_gone(worker);
                if n > 0 {
                    tracing::warn!(
                        "simulator {worker} left; its {n} episode(s) go to another worker"
                    );
                }
            }
        })?
    };
    let mut last_progress = Instant::now();
    loop {
        // Taken together under the lock the submit handler accepts under: a result accepted
        // between the two would otherwise end the run without being handed on.
        let (drained, done) = {
            let mut s = state.lock().expect("lease book");
            (std::mem::take(&mut s.accepted), s.book.is_done())
        };
        if !drained.is_empty() {
            last_progress = Instant::now();
        }
        for (index, worker, accepted) in drained {
            on_accepted(index, worker, accepted)?;
        }
        if done {
            break;
        }
        // Woken by each accepted result; the timeout only paces the idle check.
        let _ = woken.recv_timeout(Duration::from_millis(200));
        if last_progress.elapsed() > q.idle_timeout {
            let alive = bus.alive(&keys::alive_all(SIMULATOR), Duration::from_secs(2))?;
            if alive.is_empty() {
                let done = state.lock().expect("lease book").book.done_count();
                bail!(
                    "no simulator worker is alive and no result came for {:.0} s ({done} of {} episodes done); start workers with `openvln serve simulator --connect ...`",
                    q.idle_timeout.as_secs_f64(),
                    q.scenes.len()
                );
            }
            last_progress = Instant::now();
        }
    }
    let reclaimed = state.lock().expect("lease book").book.reclaimed;
    if reclaimed > 0 {
        tracing::info!(
            "{}: {reclaimed} lease(s) were taken back from workers that left or went silent",
            q.job
        );
    }
    Ok(QueueStats {
        reclaimed,
        refused: counters.get("refused"),
        duplicates: counters.get("duplicates"),
    })
}
