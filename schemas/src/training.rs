//! Messages of training through services (see [`crate::keys`]): a rollout lease, the policy's
//! distribution, frozen features and values, a step's reward terms, a flown rollout, weights and
//! curves. Network inputs travel as the bytes and floats the networks read (a step's inputs are
//! 20 KB), never as camera frames; every float is carried bit for bit (CBOR byte strings), so a
//! rollout through services is the same as one in-process.

use std::collections::BTreeMap;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::EpisodeResult;
use crate::codec::f32_bytes;

/// One observation as network inputs: pooled patch bytes and the state vector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ObsInputs {
    #[serde(with = "serde_bytes")]
    #[schemars(with = "Vec<u8>")]
    pub patches: Vec<u8>,
    #[serde(with = "f32_bytes")]
    #[schemars(with = "Vec<u8>")]
    pub state: Vec<f32>,
}

/// An instruction's frozen MiniLM features: token vectors (flattened, each as long as
/// `sentence`) and the sentence vector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct InstructionInputs {
    #[serde(with = "f32_bytes")]
    #[schemars(with = "Vec<u8>")]
    pub tokens: Vec<f32>,
    #[serde(with = "f32_bytes")]
    #[schemars(with = "Vec<u8>")]
    pub sentence: Vec<f32>,
}

/// What a training lease adds to an [`crate::Assignment`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RolloutJob {
    /// The policy weights version to fly (the policy service must answer with it).
    pub version: u64,
    /// Decisions after which the rollout is cut (and bootstrapped).
    pub max_steps: u32,
    pub instruction: InstructionInputs,
}

/// A worker asks the policy service for the policy's distribution at one observation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SampleRequest {
    /// The weights version the rollout flies; another version is refused with `Stale`.
    pub version: u64,
    pub obs: ObsInputs,
    pub instruction: InstructionInputs,
}

/// The policy's distribution (the worker samples from it with its episode's RNG) and critic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum SampleReply {
    Row {
        version: u64,
        mean: Vec<f32>,
        log_std: Vec<f32>,
        stop_logit: f32,
        critic: f32,
    },
    /// The service holds weights `version`, not the asked one (new weights are on their way):
    /// ask again shortly.
    Stale { version: u64 },
}

/// Frozen-encoder features and values of observations of one instruction (one forward pass).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FeaturesRequest {
    pub observations: Vec<ObsInputs>,
    pub instruction: InstructionInputs,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FeaturesReply {
    /// The value head's weights version.
    pub version: u64,
    /// Width of one feature row.
    pub dim: u32,
    /// Row-major `[observations, dim]`.
    #[serde(with = "f32_bytes")]
    #[schemars(with = "Vec<u8>")]
    pub features: Vec<f32>,
    #[serde(with = "f32_bytes")]
    #[schemars(with = "Vec<u8>")]
    pub values: Vec<f32>,
}

/// A flown rollout for the verifier to score, every step at once (asked once the rollout has
/// ended: nothing it flies depends on its rewards). The verifier carries the state from step to
/// step (V, the reward arm's potential, the forward-only reference waypoint) itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RewardRequest {
    pub episode_id: String,
    /// Where the UAV started (its first observation's position).
    pub start: [f64; 3],
    /// Network inputs of the first state, then of the state each step reached:
    /// `steps.len() + 1` of them.
    pub observations: Vec<ObsInputs>,
    pub instruction: InstructionInputs,
    pub steps: Vec<StepEnd>,
}

/// How one step of a rollout ended, as the verifier scores it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct StepEnd {
    /// Where the step left the UAV (the next step is chosen there; the first is chosen at the
    /// request's `start`).
    pub reached: [f64; 3],
    /// From `reached` to the target, metres.
    pub distance: f64,
    /// Ended in a terminal state (STOP, collision, out of bounds, stuck: nothing follows, V after
    /// is 0).
    pub terminal: bool,
    /// Ended at a time limit (the simulator's step limit or the rollout's own): a terminal state
    /// in every reward arm but `literal`, which bootstraps it.
    pub time_limit: bool,
    pub success: bool,
    pub collided: bool,
}

/// The unweighted reward terms of one step.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct RewardTermsWire {
    pub verifier: f64,
    pub value: f64,
    pub success: f64,
    pub collision: f64,
    pub miss: f64,
    pub progress: f64,
}

/// The verifier's score of one step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ScoredWire {
    pub terms: RewardTermsWire,
    /// The terms weighted as the verifier's config says.
    pub reward: f64,
    /// The reward treats the state reached as terminal (no bootstrap).
    pub terminal: bool,
}

/// Every step of a [`RewardRequest`] scored, in order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RewardReply {
    pub steps: Vec<ScoredWire>,
}

/// One step of a flown rollout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RolloutStepWire {
    pub obs: ObsInputs,
    /// The sampled waypoint (normalised).
    pub u: Vec<f32>,
    pub stop: bool,
    pub log_prob: f32,
    pub critic: f32,
    pub terms: RewardTermsWire,
    pub reward: f64,
    pub terminal: bool,
}

/// A worker hands in the rollout of its training lease.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RolloutSubmission {
    pub worker: String,
    pub lease: u64,
    /// The weights version that flew it.
    pub version: u64,
    pub steps: Vec<RolloutStepWire>,
    /// The critic's estimate after the last step when the rollout was cut (0 if terminal).
    pub bootstrap: f32,
    pub result: EpisodeResult,
    /// Where the worker's time went, seconds.
    #[serde(default)]
    pub timing: RolloutTimes,
}

/// A rollout's time on its worker, seconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct RolloutTimes {
    /// Planning, physics, cameras, assistance.
    pub simulation: f64,
    /// Pooling frames into network inputs.
    pub features: f64,
    /// Waiting for the policy, value and verifier services.
    pub services: f64,
    pub total: f64,
}

/// New weights, carried whole: safetensors bytes of a model of `architecture`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct WeightsUpdate {
    /// The training run that published them.
    pub run: String,
    /// The iteration they fly (a service loads any (run, version) it does not hold).
    pub version: u64,
    /// The model's architecture config (the checkpoint sidecar's `config`); a service serving
    /// another architecture refuses the update and keeps its weights.
    pub architecture: serde_json::Value,
    /// The action bounds the policy was trained for (policy weights only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action_scale: Option<serde_json::Value>,
    #[serde(with = "serde_bytes")]
    #[schemars(with = "Vec<u8>")]
    pub safetensors: Vec<u8>,
}

/// A worker that samples rollouts itself asks for the policy weights of its training job.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct WeightsRequest {
    /// The version the job's rollouts fly (its `RolloutJob`'s); another is refused.
    pub version: u64,
}

/// A request for one stage's checkpoint of a training run (no fields: the key names it).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct CheckpointRequest {}

/// A checkpoint directory carried whole, for services that start before their models exist
/// (`openvln train all --connect`): the files of the directory (weights and sidecar; never the
/// optimizer state), each by its file name.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CheckpointFiles {
    pub run: String,
    /// "sft" (the start and reference policy, also the value model's frozen encoder) or
    /// "value".
    pub stage: String,
    #[schemars(with = "BTreeMap<String, Vec<u8>>")]
    pub files: BTreeMap<String, serde_bytes::ByteBuf>,
}

/// One row of a run's training curves (iteration 0: before training).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CurvePoint {
    pub run: String,
    pub iteration: u64,
    pub values: BTreeMap<String, f64>,
}
