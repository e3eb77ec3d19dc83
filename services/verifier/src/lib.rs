//! The reward verifier service: answers `openvln/verifier/reward` with the reward terms of every
//! step of a flown rollout, weighted as the training config's `[rl.rewards]` says.
//!
//! It holds the expert references (positions and frozen features of every expert step of the
//! training episodes): it flies the expert trajectories itself on the world library and asks the
//! value service for their frozen features, so nothing is shared through memory with the trainer
//! or the value service. For each rollout it asks the value service for the features and V of its
//! states (in the chunks the in-process run encodes them in) and scores them with
//! `openvln_learning::verifier::score_episode`, the function the in-process run uses.

pub mod cli;

use std::sync::mpsc::{Receiver, channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use anyhow::Result;
use openvln_bus::{Bus, Counters, Pending, Presence, Served, Shutdown};
use openvln_learning::LearnError;
use openvln_learning::samples::Trajectory;
use openvln_learning::value::FROZEN_CHUNK;
use openvln_learning::verifier::{
    ExpertReferences, RewardConfig, expert_references_with, score_episode,
};
use openvln_learning::wire::{
    check_reward_request, instruction_to_wire, obs_to_wire, rewards_to_wire,
};
use openvln_schemas::{
    FeaturesReply, FeaturesRequest, InstructionInputs, ObsInputs, RewardReply, RewardRequest,
    WireEncoding, keys,
};

pub const SERVICE: &str = "verifier";

/// Frozen features (`[n, dim]`) and values of `observations`, from the value service, asked in
/// the chunks the in-process run encodes them in (a batched product may round differently from
/// one of another size, so the features are the same bits).
pub fn value_features(
    bus: &Bus,
    observations: &[ObsInputs],
    instruction: &InstructionInputs,
) -> Result<(Vec<Vec<f32>>, Vec<f32>), String> {
    let (mut features, mut values) = (Vec::new(), Vec::new());
    for chunk in observations.chunks(FROZEN_CHUNK) {
        let n = chunk.len();
        let reply: FeaturesReply = bus
            .query(
                keys::VALUE_FEATURES,
                &FeaturesRequest {
                    observations: chunk.to_vec(),
                    instruction: instruction.clone(),
                },
                WireEncoding::Cbor,
                WireEncoding::Cbor,
            )
            .map_err(|e| e.to_string())?;
        let dim = reply.dim as usize;
        if dim == 0 || reply.features.len() != n * dim || reply.values.len() != n {
            return Err(format!(
                "the value service answered {} feature values of width {dim} and {} values for {n} observations",
                reply.features.len(),
                reply.values.len()
            ));
        }
        features.extend(reply.features.chunks(dim).map(|c| c.to_vec()));
        values.extend(reply.values);
    }
    Ok((features, values))
}

/// The expert references of `trajectories`, their features from the value service.
// The learning library's error type, as its `expert_references_with` asks of the closure.
#[allow(clippy::result_large_err)]
pub fn expert_references_of(
    bus: &Bus,
    trajectories: &[Trajectory],
) -> Result<ExpertReferences, LearnError> {
    expert_references_with(trajectories, |t| {
        let obs: Vec<_> = t.steps.iter().map(|s| obs_to_wire(&s.obs)).collect();
        value_features(bus, &obs, &instruction_to_wire(&t.instruction))
            .map(|(f, _)| f)
            .map_err(|e| LearnError::Data(format!("expert {}: {e}", t.spec.id)))
    })
}

/// What the verifier scores with.
pub struct Verifier {
    pub experts: ExpertReferences,
    pub rewards: RewardConfig,
    /// The RL discount (of the value-progress term).
    pub gamma: f64,
}

impl Verifier {
    /// Scores every step of a rollout, asking `bus`'s value service for its states (which checks
    /// and decodes their inputs; the verifier itself only reads how each step ended).
    pub fn rewards(&self, bus: &Bus, req: RewardRequest) -> Result<RewardReply, String> {
        check_reward_request(&req)?;
        let (features, values) = value_features(bus, &req.observations, &req.instruction)?;
        let scored = score_episode(
            &self.experts,
            &self.rewards,
            self.gamma,
            &req.episode_id,
            req.start,
            &req.steps,
            &features,
            &values,
        )
        .map_err(|e| e.to_string())?;
        Ok(rewards_to_wire(&scored))
    }
}

/// A running verifier; dropping it withdraws it.
pub struct VerifierService {
    _reward: Served,
    stop: Shutdown,
    threads: Vec<JoinHandle<()>>,
    pub counters: Arc<Counters>,
}

type Job = (RewardRequest, Pending);

impl VerifierService {
    /// Answers on `bus` with `threads` scorers (each waits on the value service in turn).
    pub fn start(bus: &Bus, id: &str, verifier: Verifier, threads: usize) -> Result<Self> {
        openvln_schemas::check_name("verifier id", id).map_err(anyhow::Error::msg)?;
        let presence = Arc::new(Presence::start(
            bus,
            SERVICE,
            id,
            env!("CARGO_PKG_VERSION"),
        )?);
        presence.set_detail("episodes", verifier.experts.episodes.len().to_string());
        presence.set_detail("r_level", verifier.rewards.r_level.to_string());
        presence.set_detail("arm", format!("{:?}", verifier.rewards.arm).to_lowercase());
        let counters = presence.counters.clone();
        let (tx, rx) = channel::<Job>();
        // The handler only queues: answering asks the value service, which must not happen on
        // Zenoh's callback thread.
        let reward = bus.serve_deferred(
            keys::VERIFIER_REWARD,
            WireEncoding::Cbor,
            WireEncoding::Cbor,
            move |req: RewardRequest, pending| {
                let _ = tx.send((req, pending));
            },
        )?;
        let (rx, verifier, stop) = (
            Arc::new(Mutex::new(rx)),
            Arc::new(verifier),
            Shutdown::new(),
        );
        let threads = (0..threads.max(1))
            .map(|k| {
                let (rx, verifier, stop, bus, counters, presence) = (
                    rx.clone(),
                    verifier.clone(),
                    stop.clone(),
                    bus.clone(),
                    counters.clone(),
                    presence.clone(),
                );
                std::thread::Builder::new()
                    .name(format!("verifier-{k}"))
                    .spawn(move || {
                        score_until(&rx, &verifier, &bus, &counters, &stop);
                        drop(presence);
                    })
            })
            .collect::<std::io::Result<Vec<_>>>()?;
        Ok(Self {
            _reward: reward,
            stop,
            threads,
            counters,
        })
    }

    pub fn stop(mut self) {
        self.halt();
    }

    fn halt(&mut self) {
        self.stop.request();
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

impl Drop for VerifierService {
    fn drop(&mut self) {
        self.halt();
    }
}

fn score_until(
    rx: &Mutex<Receiver<Job>>,
    verifier: &Verifier,
    bus: &Bus,
    counters: &Counters,
    stop: &Shutdown,
) {
    while !stop.requested() {
        let job = rx
            .lock()
            .expect("verifier queue")
            .recv_timeout(Duration::from_millis(50));
        let Ok((req, pending)) = job else { continue };
        let steps = req.steps.len() as u64;
        let answer = verifier.rewards(bus, req);
        match &answer {
            Ok(_) => {
                counters.add("rollouts", 1);
                counters.add("steps", steps);
            }
            Err(e) => {
                counters.add("refused", 1);
                tracing::warn!("reward request refused: {e}");
            }
        }
        pending.reply(answer);
    }
}
