//! Messages between services (see [`crate::keys`] for where each travels and
//! [`crate::codec`] for how it is encoded).

use std::collections::BTreeMap;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::{
    Action, AssistanceLevel, EndReason, EpisodeResult, EpisodeSpec, EpisodeStart, Hint,
    Observation, Pose, Split, Vec3, Waypoint,
};

/// A simulator worker asks a coordinator for an episode, or renews the lease it holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LeaseRequest {
    /// The worker's id (its liveliness token is `openvln/alive/simulator/{worker}`).
    pub worker: String,
    /// Renew this lease instead of asking for a new episode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub renew: Option<u64>,
}

/// One episode handed to one worker until `lease_ms` passes without a renewal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Assignment {
    pub run: String,
    pub lease: u64,
    pub lease_ms: u64,
    pub episode: EpisodeSpec,
    pub level: AssistanceLevel,
    /// The policy's seed for this episode.
    pub seed: u64,
    /// The coordinator's simulator config as TOML, so every worker flies the same world.
    pub sim_config: String,
    /// Set by a trainer: fly the episode as an RL rollout (hand in a `RolloutSubmission`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rollout: Option<Box<crate::RolloutJob>>,
}

impl Assignment {
    /// Where the worker renews this lease (an evaluation's or a training run's queue).
    pub fn lease_key(&self) -> String {
        match self.rollout {
            Some(_) => crate::keys::train_lease(&self.run),
            None => crate::keys::lease(&self.run),
        }
    }

    /// Where the worker hands in what it flew.
    pub fn submit_key(&self) -> String {
        match self.rollout {
            Some(_) => crate::keys::train_submit(&self.run),
            None => crate::keys::submit(&self.run),
        }
    }
}

/// The coordinator's answer to a [`LeaseRequest`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum LeaseReply {
    Granted(Box<Assignment>),
    /// The lease was renewed until `lease_ms` from now.
    Renewed {
        lease_ms: u64,
    },
    /// Nothing to hand out now (every open episode is leased); ask again after `retry_ms`.
    Wait {
        retry_ms: u64,
    },
    /// The lease is no longer this worker's (it expired and was handed on, or the episode is
    /// done): drop the episode.
    Lost,
    /// Every episode of the run is done.
    Done,
}

/// A worker hands in the result of its lease.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Submission {
    pub worker: String,
    pub lease: u64,
    pub result: EpisodeResult,
}

/// Whether a [`Submission`] counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum SubmitReply {
    Accepted,
    /// The episode already has a result (from an earlier lease); this one is dropped.
    Duplicate,
    /// The run has no such episode or lease.
    Unknown,
}

/// An accepted result as the coordinator publishes it, exactly once per episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct AcceptedResult {
    pub run: String,
    pub method: String,
    pub worker: String,
    pub split: Option<Split>,
    /// Episodes in this run's (split, level) group, so a listener knows when it is complete.
    pub group_size: u64,
    /// The episode's place in its group (the dataset's order): tables average in this order,
    /// so they are the same bits as the in-process ones.
    pub index: u64,
    pub result: EpisodeResult,
}

/// A simulator worker asks the policy for its next action.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ActRequest {
    pub worker: String,
    pub episode_id: String,
    /// Set on an episode's first request: the policy resets its state for this worker.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<EpisodeStart>,
    pub observation: Observation,
}

/// The policy's answer: an action, or why there is none (the worker ends the episode with
/// `policy_error`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ActReply {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action: Option<Action>,
    /// Log-probability of the action under the policy, when the policy is stochastic.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub log_prob: Option<f64>,
    /// The version of the weights that chose it (0 for built-in policies).
    pub version: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Under value guidance: the waypoints the policy weighed, with V at each (for dashboards).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub candidates: Vec<ScoredWaypoint>,
}

/// New weights for the policy services: a checkpoint directory every policy host can read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct WeightsAnnouncement {
    /// Increases with every publication; a service ignores a version it has already passed.
    pub version: u64,
    pub checkpoint: String,
}

/// Where a worker's UAV is, for dashboards (about 10 Hz).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LivePose {
    pub worker: String,
    pub episode_id: String,
    /// The scene the episode flies in (its geometry: `openvln/scene/{scene}`).
    #[serde(default)]
    pub scene: u32,
    pub step: u32,
    pub pose: Pose,
    /// The waypoint the policy commanded from this pose (none on STOP or when it failed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub waypoint: Option<Waypoint>,
    /// Under value guidance: the waypoints the policy weighed, with V at each.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub candidates: Vec<ScoredWaypoint>,
    /// The assistance level's hint at this step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hint: Option<Hint>,
    /// Straight-line distance from the UAV to the target object's centre, metres.
    #[serde(default)]
    pub distance_to_target: f64,
}

/// A waypoint a policy weighed, with the value model's V of the state it leads to.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ScoredWaypoint {
    pub waypoint: Waypoint,
    pub value: f32,
}

/// What a worker flies, for dashboards: put when an episode starts (`end` none) and again when
/// it ends. It carries privileged data (the reference path and the target) that policies never
/// see; only observers subscribe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LiveEpisode {
    pub worker: String,
    pub episode_id: String,
    pub scene: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split: Option<Split>,
    pub level: AssistanceLevel,
    pub instruction: String,
    /// The target object: its category and centre, world frame.
    pub target_category: String,
    pub target: Vec3,
    pub reference_path: Vec<Vec3>,
    /// Why it ended, once it has.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end: Option<EndReason>,
    /// Decision steps flown (0 at the start).
    pub steps: u32,
    /// Whether it succeeded (false until it ended).
    pub success: bool,
}

/// What a service's status queryable answers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ServiceStatus {
    pub service: String,
    pub id: String,
    /// The crate version of the binary.
    pub version: String,
    pub uptime_s: f64,
    /// Service-specific counters (episodes flown, requests served, ...).
    pub counters: BTreeMap<String, u64>,
    /// Messages refused because they did not decode, by key expression.
    pub rejects: BTreeMap<String, u64>,
    /// Service-specific facts (the policy's name, the run being served, ...).
    #[serde(default)]
    pub detail: BTreeMap<String, String>,
}

/// What a worker's cameras see, for dashboards and recordings (about 2 Hz).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LiveFrames {
    pub worker: String,
    pub episode_id: String,
    pub scene: u32,
    pub step: u32,
    /// One frame per camera, in [`crate::CameraView::ALL`] order.
    pub frames: Vec<crate::CameraFrame>,
}

/// The shape of a [`ScenePrimitive`]: cylinders and cones stand on their local `z` axis (a cone's
/// apex at `+half_extents[2]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum PrimitiveShape {
    Cuboid,
    Cylinder,
    Cone,
    Ball,
}

/// One solid piece of a scene as the cameras see it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ScenePrimitive {
    pub shape: PrimitiveShape,
    /// Centre, world frame, metres.
    pub center: [f32; 3],
    /// Half extents of the shape's local bounding box (cylinders, cones: radius, radius, half
    /// height; balls: the radius thrice).
    pub half_extents: [f32; 3],
    /// Orientation, `Rz(yaw) * Ry(pitch) * Rx(roll)`, radians.
    pub roll: f32,
    pub pitch: f32,
    pub yaw: f32,
    /// Albedo, sRGB.
    pub color: [u8; 3],
    /// What the primitive belongs to: ground, road, building, park, square, water, object.
    pub kind: String,
}

/// A request for a scene's geometry (no fields: the key names the scene).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct SceneRequest {}

/// The static geometry of one scene, for dashboards and recordings (`openvln/scene/{scene}`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SceneGeometry {
    pub scene: u32,
    /// Extent along x and y; the scene spans `[0, size[0]] x [0, size[1]]`.
    pub size: [f32; 2],
    pub primitives: Vec<ScenePrimitive>,
}
