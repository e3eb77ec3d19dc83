//! The coordinator of a distributed evaluation: `openvln eval --connect` (and `openvln up`) hand
//! the episodes of each (split, level) to the simulator workers they find on the network, under
//! leases (`openvln_benchmark::leases`), accept each episode's result once, publish it for the
//! metrics service and hand it to the same result log as an in-process run.

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use openvln_benchmark::eval::{EvalError, Evaluation, episode_seed};
use openvln_bus::Bus;
use openvln_coordinator::{Queue, Work, coordinate};
use openvln_schemas::{
    AcceptedResult, Assignment, AssistanceLevel, EpisodeResult, EpisodeSpec, ServiceStatus, Split,
    Submission, WireEncoding, keys,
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

/// An evaluation's episodes as a work queue.
struct EvalWork {
    job: String,
    specs: Vec<EpisodeSpec>,
    level: AssistanceLevel,
    seed: u64,
    sim_config: String,
}

impl Work for EvalWork {
    type Submission = Submission;
    type Accepted = EpisodeResult;
    const SUBMIT_ENCODING: WireEncoding = WireEncoding::Json;

    fn assign(&self, index: usize, lease: u64, lease_ms: u64) -> Assignment {
        Assignment {
            run: self.job.clone(),
            lease,
            lease_ms,
            episode: self.specs[index].clone(),
            level: self.level,
            seed: episode_seed(&self.specs[index].id, self.seed),
            sim_config: self.sim_config.clone(),
            rollout: None,
        }
    }

    fn lease_of(s: &Submission) -> u64 {
        s.lease
    }

    fn worker_of(s: &Submission) -> &str {
        &s.worker
    }

    fn check(&self, index: usize, s: Submission) -> Result<(String, EpisodeResult), String> {
        // A result must be of the leased episode at this level.
        if s.result.episode_id != self.specs[index].id || s.result.level != self.level {
            return Err(format!(
                "a result of {} at {:?} for a lease of {}",
                s.result.episode_id, s.result.level, self.specs[index].id
            ));
        }
        Ok((s.worker, s.result))
    }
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
    // One key space per (split, level) job, so a late worker of a finished job cannot hand a
    // result to the next.
    let job = format!(
        "{}-{}-{:?}",
        c.run,
        split.map_or("none".into(), |s| format!("{s:?}").to_lowercase()),
        level
    )
    .to_lowercase();
    let queue = Queue {
        job: job.clone(),
        lease_key: keys::lease(&job),
        submit_key: keys::submit(&job),
        lease: c.lease,
        idle_timeout: c.idle_timeout,
        scenes: episodes.iter().map(|e| e.scene).collect(),
    };
    let work = Arc::new(EvalWork {
        job,
        specs: episodes.to_vec(),
        level,
        seed,
        sim_config: config.to_toml(),
    });
    let mut results: Vec<Option<EpisodeResult>> = vec![None; episodes.len()];
    let mut failures = Vec::new();
    coordinate(bus, &queue, work, |index, worker, result| {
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
        Ok(())
    })?;
    Ok(Evaluation {
        results: results.into_iter().flatten().collect(),
        failures,
    })
}
