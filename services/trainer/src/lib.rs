//! The trainer through services: a [`Collector`] for the learning library's RL loop
//! (`openvln_learning::pipeline::train_rl`) whose rollouts are flown by simulator workers.
//!
//! Before each iteration it publishes the policy's weights (safetensors bytes, version = the
//! iteration) on `openvln/policy/weights/update` and waits until every policy service reports
//! that version (one batch, one policy version; asynchronous runs publish from their collection
//! thread before the first batch of a version, `openvln_learning::ahead`). Then it hands the
//! iteration's episodes out under leases on `openvln/train/{run}-it{iteration}/...` (the one
//! coordinator loop, `openvln_coordinator`), each assignment carrying the rollout's seed, step
//! limit, weights version and instruction features (the weights themselves are served on
//! `openvln/train/{job}/weights` to workers that sample rollouts themselves), and accepts each
//! episode's rollout once,
//! from whichever worker delivers it first. Curves go to `openvln/train/{run}/curves` for the
//! metrics service. The updates, checkpoints and curves files are the library's, so a run
//! through services is the in-process run. The checkpoints it starts from are handed out to
//! services that start without them ([`serve_checkpoints`]).

mod checkpoints;

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Result;
use openvln_benchmark::eval::episode_seed;
use openvln_bus::{Bus, Presence};
use openvln_coordinator::{Queue, Work, coordinate};
use openvln_learning::LearnError;
use openvln_learning::pipeline::{Collector, RolloutBatch, RunData};
use openvln_learning::rollout::Rollout;
use openvln_learning::samples::action_scale;
use openvln_learning::wire::{instruction_to_wire, rollout_from_wire};
use openvln_nn::features::InstructionFeatures;
use openvln_nn::policy::PolicyModel;
use openvln_schemas::{
    Assignment, AssistanceLevel, CurvePoint, EpisodeSpec, RolloutJob, RolloutSubmission,
    ServiceStatus, WeightsRequest, WeightsUpdate, WireEncoding, keys,
};

pub use checkpoints::serve_checkpoints;

pub const SERVICE: &str = "trainer";

/// How the trainer coordinates.
#[derive(Debug, Clone)]
pub struct TrainerOptions {
    /// The run's name (a key segment).
    pub run: String,
    /// A lease not renewed for this long goes to another worker.
    pub lease: Duration,
    /// Give up when no rollout arrives and no simulator worker is alive for this long.
    pub idle_timeout: Duration,
    /// Give up when the policy services do not load new weights within this.
    pub weights_timeout: Duration,
}

/// One iteration's episodes as a work queue.
struct RolloutWork {
    job: String,
    specs: Vec<EpisodeSpec>,
    instructions: Vec<Arc<InstructionFeatures>>,
    level: AssistanceLevel,
    seed: u64,
    max_steps: usize,
    version: u64,
    sim_config: String,
}

impl Work for RolloutWork {
    type Submission = RolloutSubmission;
    type Accepted = Rollout;
    const SUBMIT_ENCODING: WireEncoding = WireEncoding::Cbor;

    fn assign(&self, index: usize, lease: u64, lease_ms: u64) -> Assignment {
        let spec = &self.specs[index];
        Assignment {
            run: self.job.clone(),
            lease,
            lease_ms,
            episode: spec.clone(),
            level: self.level,
            // As `collect_rollouts` seeds rollout `index` of an iteration.
            seed: episode_seed(&spec.id, self.seed ^ index as u64),
            sim_config: self.sim_config.clone(),
            rollout: Some(Box::new(RolloutJob {
                version: self.version,
                max_steps: self.max_steps as u32,
                instruction: instruction_to_wire(&self.instructions[index]),
            })),
        }
    }

    fn lease_of(s: &RolloutSubmission) -> u64 {
        s.lease
    }

    fn worker_of(s: &RolloutSubmission) -> &str {
        &s.worker
    }

    fn check(&self, index: usize, s: RolloutSubmission) -> Result<(String, Rollout), String> {
        let spec = &self.specs[index];
        if s.result.episode_id != spec.id || s.result.level != self.level {
            return Err(format!(
                "a rollout of {} at {:?} for a lease of {}",
                s.result.episode_id, s.result.level, spec.id
            ));
        }
        if s.version != self.version {
            return Err(format!(
                "a rollout of weights version {} in iteration {}",
                s.version, self.version
            ));
        }
        if s.steps.len() > self.max_steps {
            return Err(format!(
                "a rollout of {} steps (the limit is {})",
                s.steps.len(),
                self.max_steps
            ));
        }
        let worker = s.worker.clone();
        Ok((
            worker,
            rollout_from_wire(&s, self.instructions[index].clone())?,
        ))
    }
}

/// Flies RL rollouts through the services on a bus.
pub struct RemoteCollector<'a> {
    bus: &'a Bus,
    options: TrainerOptions,
    data: &'a RunData,
    sim_config: String,
    presence: Presence,
    /// Seconds from publishing weights until every policy service held them, per version.
    broadcast_seconds: std::sync::Mutex<Vec<f64>>,
    /// The latest versions published, served to the workers of the jobs that fly them.
    published: std::sync::Mutex<Vec<Arc<WeightsUpdate>>>,
}

impl<'a> RemoteCollector<'a> {
    pub fn new(bus: &'a Bus, options: TrainerOptions, data: &'a RunData) -> Result<Self> {
        openvln_schemas::check_name("run", &options.run).map_err(anyhow::Error::msg)?;
        let presence = Presence::start(bus, SERVICE, &options.run, env!("CARGO_PKG_VERSION"))?;
        Ok(Self {
            bus,
            sim_config: data.sim.to_toml(),
            options,
            data,
            presence,
            broadcast_seconds: Default::default(),
            published: Default::default(),
        })
    }

    /// Seconds from publishing weights until every policy service held them, per version.
    pub fn broadcast_seconds(&self) -> Vec<f64> {
        self.broadcast_seconds.lock().expect("not poisoned").clone()
    }

    /// Waits until a value service and a verifier are up (the verifier declares itself once it
    /// holds the expert references), so no rollout is handed out that cannot be scored.
    fn wait_for_services(&self) -> Result<(), String> {
        let since = Instant::now();
        for service in ["value", "verifier"] {
            loop {
                let alive = self
                    .bus
                    .alive(&keys::alive_all(service), Duration::from_secs(2))
                    .map_err(|e| e.to_string())?;
                if !alive.is_empty() {
                    break;
                }
                if since.elapsed() > self.options.weights_timeout {
                    return Err(format!(
                        "no {service} service came up within {:.0} s (start one: `openvln serve {service} ... --connect ...`)",
                        self.options.weights_timeout.as_secs_f64()
                    ));
                }
                std::thread::sleep(Duration::from_millis(100));
            }
        }
        Ok(())
    }

    /// The policy services' status: (id, `detail.weights`) of each that samples rollouts.
    fn policy_weights(&self) -> Result<Vec<(String, String)>, String> {
        let replies = self
            .bus
            .query_all("openvln/policy/*/status", Some(Duration::from_secs(2)))
            .map_err(|e| e.to_string())?;
        Ok(replies
            .into_iter()
            .filter_map(|r| r.payload.ok())
            .filter_map(|p| serde_json::from_slice::<ServiceStatus>(&p).ok())
            .filter_map(|s| s.detail.get("weights").map(|w| (s.id.clone(), w.clone())))
            .collect())
    }
}

impl Collector for RemoteCollector<'_> {
    fn publish(&self, version: u64, policy: &PolicyModel) -> Result<(), LearnError> {
        let update = WeightsUpdate {
            run: self.options.run.clone(),
            version,
            architecture: serde_json::to_value(policy.config).expect("configs serialise"),
            action_scale: Some(
                serde_json::to_value(action_scale(&self.data.sim.episode)).expect("serialises"),
            ),
            safetensors: openvln_nn::checkpoint::weights_bytes(&policy.varmap)?,
        };
        if self.broadcast_seconds().is_empty() {
            self.wait_for_services().map_err(LearnError::Data)?;
        }
        let want = format!("version {version} of run {}", self.options.run);
        let refused = format!("refused version {version} of run {}", self.options.run);
        let since = Instant::now();
        let mut last_put: Option<Instant> = None;
        loop {
            // Re-put now and then: a policy service that (re)started after a put missed it.
            if last_put.is_none_or(|t| t.elapsed() > Duration::from_secs(1)) {
                self.bus
                    .put(keys::POLICY_WEIGHTS_UPDATE, &update, WireEncoding::Cbor)
                    .map_err(|e| LearnError::Data(e.to_string()))?;
                last_put = Some(Instant::now());
            }
            std::thread::sleep(Duration::from_millis(10));
            let status = self.policy_weights().map_err(LearnError::Data)?;
            if let Some((id, why)) = status.iter().find(|(_, w)| w.starts_with(&refused)) {
                return Err(LearnError::Data(format!("policy service {id} {why}")));
            }
            if !status.is_empty() && status.iter().all(|(_, w)| *w == want) {
                break;
            }
            if since.elapsed() > self.options.weights_timeout {
                return Err(LearnError::Data(format!(
                    "the policy services did not load weights {want} within {:.0} s (status: {status:?}; start one with `openvln serve policy --policy checkpoint:SFT --connect ...`)",
                    self.options.weights_timeout.as_secs_f64()
                )));
            }
        }
        let s = since.elapsed().as_secs_f64();
        self.broadcast_seconds.lock().expect("not poisoned").push(s);
        {
            // Asynchronous collection flies at most a few versions behind the newest.
            let mut published = self.published.lock().expect("not poisoned");
            published.push(Arc::new(update));
            let old = published.len().saturating_sub(8);
            published.drain(..old);
        }
        self.presence
            .set_detail("weights_version", version.to_string());
        tracing::info!(
            "weights version {version} on every policy service after {:.1} ms",
            s * 1e3
        );
        Ok(())
    }

    fn collect(
        &self,
        _policy: &PolicyModel,
        batch: &RolloutBatch,
    ) -> Result<Vec<Rollout>, LearnError> {
        let job = format!("{}-it{}", self.options.run, batch.iteration);
        let instructions = batch
            .episodes
            .iter()
            .map(|e| {
                self.data
                    .bank
                    .get(&e.instruction)
                    .map_err(|e| e.to_string())
            })
            .collect::<Result<Vec<_>, String>>()
            .map_err(LearnError::Data)?;
        let queue = Queue {
            job: job.clone(),
            lease_key: keys::train_lease(&job),
            submit_key: keys::train_submit(&job),
            lease: self.options.lease,
            idle_timeout: self.options.idle_timeout,
            scenes: batch.episodes.iter().map(|e| e.scene).collect(),
        };
        let update = self
            .published
            .lock()
            .expect("not poisoned")
            .iter()
            .find(|u| u.version == batch.version)
            .cloned()
            .ok_or_else(|| {
                LearnError::Data(format!(
                    "iteration {}: weights version {} were never published",
                    batch.iteration, batch.version
                ))
            })?;
        // For workers that sample the rollouts themselves (`worker.rollout_policy = "local"`).
        let _weights = self
            .bus
            .serve(
                &keys::train_weights(&job),
                WireEncoding::Json,
                WireEncoding::Cbor,
                move |req: WeightsRequest| {
                    if req.version == update.version {
                        Ok(update.as_ref().clone())
                    } else {
                        Err(format!(
                            "this job flies weights version {}, not {}",
                            update.version, req.version
                        ))
                    }
                },
            )
            .map_err(|e| LearnError::Data(e.to_string()))?;
        let work = Arc::new(RolloutWork {
            job,
            specs: batch.episodes.to_vec(),
            instructions,
            level: batch.level,
            seed: batch.seed,
            max_steps: batch.max_steps,
            version: batch.version,
            sim_config: self.sim_config.clone(),
        });
        self.presence
            .set_detail("iteration", batch.iteration.to_string());
        let mut rollouts: Vec<Option<Rollout>> = vec![None; batch.episodes.len()];
        let counters = self.presence.counters.clone();
        let stats = coordinate(self.bus, &queue, work, |index, _worker, rollout| {
            counters.add("episodes", 1);
            counters.add("steps", rollout.steps.len() as u64);
            rollouts[index] = Some(rollout);
            Ok(())
        })
        .map_err(|e| LearnError::Data(format!("iteration {}: {e:#}", batch.iteration)))?;
        counters.add("reclaimed", stats.reclaimed);
        counters.add("refused", stats.refused);
        counters.add("duplicates", stats.duplicates);
        let rollouts: Vec<Rollout> = rollouts.into_iter().flatten().collect();
        // One line per iteration, read by scripts/endurance: every episode counted once, and the
        // trainer's resident memory at the same point of every iteration (all rollouts in, no
        // update yet), so that its trend is not blurred by where a sample falls in an update, and
        // its peak so far, which only an update that needs more than every earlier one raises.
        tracing::info!(
            iteration = batch.iteration,
            "iteration {}: {} of {} rollouts accepted once each ({} duplicates dropped, {} leases reclaimed, {} refused); resident {}",
            batch.iteration,
            rollouts.len(),
            batch.episodes.len(),
            stats.duplicates,
            stats.reclaimed,
            stats.refused,
            resident().map_or("unknown".into(), |(now, peak)| format!(
                "{now} KiB (peak so far {peak} KiB)"
            ))
        );
        Ok(rollouts)
    }

    fn curves(&self, iteration: usize, row: &[(&str, f64)]) {
        let point = CurvePoint {
            run: self.options.run.clone(),
            iteration: iteration as u64,
            values: row.iter().map(|(k, v)| (k.to_string(), *v)).collect(),
        };
        if let Err(e) = self.bus.put(
            &keys::train_curves(&self.options.run),
            &point,
            WireEncoding::Json,
        ) {
            tracing::warn!("publishing curves: {e}");
        }
    }
}

/// This process's resident set size now and its peak so far (`VmRSS`, `VmHWM`), where the system
/// tells them (Linux).
fn resident() -> Option<(u64, u64)> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let kib = |field: &str| -> Option<u64> {
        status
            .lines()
            .find_map(|l| l.strip_prefix(field))?
            .trim()
            .strip_suffix("kB")?
            .trim()
            .parse()
            .ok()
    };
    Some((kib("VmRSS:")?, kib("VmHWM:")?))
}

#[cfg(test)]
mod tests {
    #[cfg(target_os = "linux")]
    #[test]
    fn resident_memory_is_read_on_linux() {
        // A test binary holds at least its own code and stack; more than a terabyte would be a
        // unit mistake.
        let (now, peak) = super::resident().expect("VmRSS and VmHWM in /proc/self/status");
        assert!((100..1 << 30).contains(&now), "{now} KiB");
        assert!(peak >= now, "peak {peak} KiB below {now} KiB");
    }
}
