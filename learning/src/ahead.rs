//! Asynchronous collection: a thread of its own flies batches of rollouts while the updates run,
//! at most `rl.async_depth` batches ahead of the update that learns from them.
//!
//! The update loop says when it has taken a batch and hands over each new policy after its
//! update; batch `b` may start once `b + 1 - depth` batches have been taken. With depth 1 it
//! flies with the newest policy handed over before the last take: the one the update in
//! progress started from, so every batch is exactly one version old and runs are reproducible.
//! With more it takes the newest policy there is; a batch that waited in the queue while slow
//! updates ran is older, and one older than `rl.max_staleness` versions is dropped (counted) and
//! the next one taken. The collector publishes each version before the first batch that flies
//! it, on this thread, so one batch is in flight at a time and a policy service holds one
//! version.

use std::sync::Arc;
use std::sync::mpsc::{Receiver, Sender, TryRecvError, channel};

use openvln_nn::policy::PolicyModel;
use openvln_schemas::EpisodeSpec;

use crate::LearnError;
use crate::pipeline::{Collector, RolloutBatch};
use crate::rollout::Rollout;

/// What the update loop tells the collection thread, in order.
enum Said {
    /// A policy version, from now on the newest.
    Policy(u64, Arc<PolicyModel>),
    /// A batch was taken: collection may go one further.
    Taken,
}

impl Said {
    fn hear(self, current: &mut (u64, Arc<PolicyModel>), taken: &mut usize) {
        match self {
            Said::Policy(v, m) => *current = (v, m),
            Said::Taken => *taken += 1,
        }
    }
}

/// One batch, flown.
pub struct Flown {
    /// The weights version that flew it.
    pub version: u64,
    pub rollouts: Vec<Rollout>,
}

/// The batch an update learns from, and what was dropped before it.
pub struct Next {
    pub flown: Flown,
    /// Versions between the policy being updated and the one that flew the batch.
    pub staleness: u64,
    /// Rollouts and steps of the batches dropped as too old before this one.
    pub dropped_rollouts: usize,
    pub dropped_steps: usize,
}

/// The update loop's end of the collection thread.
pub struct Ahead {
    tell: Option<Sender<Said>>,
    flown: Receiver<Result<Flown, LearnError>>,
    max_staleness: Option<u64>,
}

impl Ahead {
    /// Starts collection on `scope`, `start` (version `version`) flying first; batch `b` is
    /// made by `batch(b, episodes, version)` from the episodes `draw` gives it (called in batch
    /// order).
    #[allow(clippy::too_many_arguments)]
    pub fn start<'scope, 'env, D, B>(
        scope: &'scope std::thread::Scope<'scope, 'env>,
        collector: &'env dyn Collector,
        depth: usize,
        max_staleness: Option<usize>,
        version: u64,
        start: &PolicyModel,
        mut draw: D,
        batch: B,
    ) -> Result<Self, LearnError>
    where
        D: FnMut() -> Vec<EpisodeSpec> + Send + 'env,
        B: for<'e> Fn(usize, &'e [EpisodeSpec], u64) -> RolloutBatch<'e> + Send + 'env,
    {
        let (tell, told) = channel::<Said>();
        let (done, flown) = channel();
        let mut current = (version, Arc::new(start.duplicate()?));
        scope.spawn(move || {
            let mut taken = 0usize;
            let mut published = None;
            for b in 0usize.. {
                while taken + depth < b + 1 {
                    match told.recv() {
                        Ok(said) => said.hear(&mut current, &mut taken),
                        Err(_) => return,
                    }
                }
                // With depth 1, what was said after the take that let this batch go belongs
                // to the next one (that is what makes depth 1 reproducible).
                if depth > 1 {
                    loop {
                        match told.try_recv() {
                            Ok(said) => said.hear(&mut current, &mut taken),
                            Err(TryRecvError::Empty) => break,
                            Err(TryRecvError::Disconnected) => return,
                        }
                    }
                }
                let episodes = draw();
                let (version, model) = &current;
                let result = (|| {
                    if published != Some(*version) {
                        collector.publish(*version, model)?;
                        published = Some(*version);
                    }
                    let rollouts = collector.collect(model, &batch(b, &episodes, *version))?;
                    Ok(Flown {
                        version: *version,
                        rollouts,
                    })
                })();
                let failed = result.is_err();
                if done.send(result).is_err() || failed {
                    return;
                }
            }
        });
        Ok(Self {
            tell: Some(tell),
            flown,
            max_staleness: max_staleness.map(|s| s as u64),
        })
    }

    fn say(&self, said: Said) {
        if let Some(t) = &self.tell {
            // A collection thread that stopped has sent its error, which `next` returns.
            let _ = t.send(said);
        }
    }

    /// The batch the update of policy version `version` learns from: the next one flown that
    /// is at most `max_staleness` versions older. `last`: no batch is needed after it.
    pub fn next(&mut self, version: u64, last: bool) -> Result<Next, LearnError> {
        let (mut dropped_rollouts, mut dropped_steps) = (0, 0);
        loop {
            let flown = self.flown.recv().unwrap_or_else(|_| {
                Err(LearnError::Data(
                    "the collection thread ended without a batch".into(),
                ))
            })?;
            let staleness = version.saturating_sub(flown.version);
            let keep = self.max_staleness.is_none_or(|s| staleness <= s);
            if keep && last {
                // The thread stops before its next batch.
                self.tell = None;
            } else {
                self.say(Said::Taken);
            }
            if keep {
                return Ok(Next {
                    flown,
                    staleness,
                    dropped_rollouts,
                    dropped_steps,
                });
            }
            tracing::info!(
                "dropped a batch of weights version {} ({staleness} versions older than {version}, more than rl.max_staleness)",
                flown.version
            );
            dropped_rollouts += flown.rollouts.len();
            dropped_steps += flown.rollouts.iter().map(|r| r.steps.len()).sum::<usize>();
        }
    }

    /// Hands over `policy`, version `version`, for the batches that start from now on.
    pub fn updated(&self, version: u64, policy: &PolicyModel) -> Result<(), LearnError> {
        self.say(Said::Policy(version, Arc::new(policy.duplicate()?)));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use openvln_schemas::AssistanceLevel;
    use std::sync::Mutex;
    use std::sync::mpsc::SyncSender;
    use std::time::{Duration, Instant};

    /// Records which batch flew with which version; with a gate, each flight waits for a token.
    struct Recorder {
        gate: Option<Mutex<Receiver<()>>>,
        /// Batches whose flight began (their version chosen).
        began: Mutex<usize>,
        log: Mutex<Vec<(usize, u64)>>,
        published: Mutex<Vec<u64>>,
    }

    impl Recorder {
        fn new(gated: bool) -> (Self, Option<SyncSender<()>>) {
            let (tx, rx) = std::sync::mpsc::sync_channel(16);
            let r = Self {
                gate: gated.then(|| Mutex::new(rx)),
                began: Mutex::new(0),
                log: Mutex::new(Vec::new()),
                published: Mutex::new(Vec::new()),
            };
            (r, gated.then_some(tx))
        }

        /// Waits (bounded) until `n` batches have flown.
        fn flown(&self, n: usize) {
            until(|| self.log.lock().unwrap().len() >= n);
            // A thread that flies further than it may would show here.
            std::thread::sleep(Duration::from_millis(20));
            assert_eq!(self.log.lock().unwrap().len(), n, "flew too far ahead");
        }
    }

    fn until(f: impl Fn() -> bool) {
        let t = Instant::now();
        while !f() {
            assert!(t.elapsed() < Duration::from_secs(20), "timed out");
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    impl Collector for Recorder {
        fn publish(&self, version: u64, _policy: &PolicyModel) -> Result<(), LearnError> {
            self.published.lock().unwrap().push(version);
            Ok(())
        }
        fn collect(
            &self,
            _policy: &PolicyModel,
            batch: &RolloutBatch,
        ) -> Result<Vec<Rollout>, LearnError> {
            *self.began.lock().unwrap() += 1;
            if let Some(g) = &self.gate {
                g.lock()
                    .unwrap()
                    .recv()
                    .map_err(|_| LearnError::Data("the gate closed".into()))?;
            }
            self.log
                .lock()
                .unwrap()
                .push((batch.iteration, batch.version));
            Ok(Vec::new())
        }
    }

    fn batch(b: usize, episodes: &[EpisodeSpec], version: u64) -> RolloutBatch<'_> {
        RolloutBatch {
            iteration: b,
            version,
            episodes,
            level: AssistanceLevel::L1,
            max_steps: 1,
            seed: 0,
        }
    }

    fn policy() -> PolicyModel {
        PolicyModel::new(Default::default(), 0, &openvln_nn::default_device()).unwrap()
    }

    #[test]
    fn depth_one_flies_each_batch_with_the_policy_the_update_in_progress_started_from() {
        let p = policy();
        // Updates slow or fast against flights: the same versions.
        for pause in [Duration::ZERO, Duration::from_millis(30)] {
            let (c, _) = Recorder::new(false);
            let mut seen = Vec::new();
            std::thread::scope(|scope| {
                let mut a = Ahead::start(scope, &c, 1, None, 1, &p, Vec::new, batch).unwrap();
                for it in 1..=5u64 {
                    let n = a.next(it, it == 5).unwrap();
                    seen.push((n.flown.version, n.staleness));
                    std::thread::sleep(pause);
                    a.updated(it + 1, &p).unwrap();
                }
            });
            assert_eq!(seen, [(1, 0), (1, 1), (2, 1), (3, 1), (4, 1)], "{pause:?}");
            // Nothing flew that was not learned from; each version published once.
            assert_eq!(c.log.lock().unwrap().len(), 5);
            assert_eq!(*c.published.lock().unwrap(), [1, 2, 3, 4]);
        }
    }

    #[test]
    fn deeper_collection_runs_ahead_of_slow_updates_and_old_batches_are_dropped() {
        let p = policy();
        let (c, _) = Recorder::new(false);
        std::thread::scope(|scope| {
            let mut a = Ahead::start(scope, &c, 3, Some(2), 1, &p, Vec::new, batch).unwrap();
            // Three batches fly before the first update.
            c.flown(3);
            let n = a.next(1, false).unwrap();
            assert_eq!((n.flown.version, n.staleness), (1, 0));
            c.flown(4);
            a.updated(2, &p).unwrap();
            let n = a.next(2, false).unwrap();
            assert_eq!((n.flown.version, n.staleness), (1, 1));
            c.flown(5);
            a.updated(3, &p).unwrap();
            let n = a.next(3, false).unwrap();
            assert_eq!(
                (n.flown.version, n.staleness, n.dropped_rollouts),
                (1, 2, 0)
            );
            c.flown(6);
            a.updated(4, &p).unwrap();
            // Batch 3 flew version 1, three older than 4: dropped; batch 4 (version 2) is kept.
            let n = a.next(4, true).unwrap();
            assert_eq!((n.flown.version, n.staleness), (2, 2));
        });
        // The drop let batch 6 go; it may have stopped before it when the run ended.
        let log = c.log.lock().unwrap();
        assert_eq!(log[..6], [(0, 1), (1, 1), (2, 1), (3, 1), (4, 2), (5, 3)]);
        assert!(log.len() == 6 || log[6] == (6, 4), "{log:?}");
    }

    #[test]
    fn deeper_collection_under_slow_flights_stays_one_version_old() {
        let p = policy();
        let (c, gate) = Recorder::new(true);
        let gate = gate.unwrap();
        let mut seen = Vec::new();
        std::thread::scope(|scope| {
            let mut a = Ahead::start(scope, &c, 2, Some(1), 1, &p, Vec::new, batch).unwrap();
            gate.send(()).unwrap();
            for it in 1..=4u64 {
                // The next batch began (with the newest version there was) and is in flight.
                until(|| *c.began.lock().unwrap() > it as usize);
                let n = a.next(it, it == 4).unwrap();
                seen.push((n.flown.version, n.staleness, n.dropped_rollouts));
                a.updated(it + 1, &p).unwrap();
                // That flight ends only now, after the update.
                gate.send(()).unwrap();
            }
            drop(gate);
        });
        assert_eq!(seen, [(1, 0, 0), (1, 1, 0), (2, 1, 0), (3, 1, 0)]);
    }
}
