//! Episode specifications, outcomes and metrics.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::{AssistanceLevel, Hint, Pose, Vec3};

/// The object an episode sends the UAV to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TargetObject {
    /// Instance id in the scene (the id its pixels carry in the instance channel).
    pub instance_id: u32,
    pub category: String,
    /// Centre of the object, world frame.
    pub position: Vec3,
}

/// Which evaluation split an episode belongs to.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    Train,
    TestSeen,
    TestUnseenMap,
    TestUnseenObject,
}

/// One navigation task: where the UAV starts, what it is told, what it must reach and the expert's
/// reference path (the first point is the start position, the last the end of the expert flight).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct EpisodeSpec {
    pub id: String,
    pub scene: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split: Option<Split>,
    pub start: Pose,
    pub instruction: String,
    pub target: TargetObject,
    pub reference_path: Vec<Vec3>,
}

/// Why an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    /// The policy chose STOP.
    Stop,
    /// The UAV touched something other than its take-off pad.
    Collision,
    /// The UAV left the scene's volume.
    OutOfBounds,
    /// No progress over several decision steps.
    Stuck,
    /// The decision-step limit was reached.
    StepLimit,
    /// The policy could not produce a valid action (non-finite output, unusable input, a failed
    /// model call); the result's `error` says why. Never a success, never counted as a stop.
    PolicyError,
}

/// The rules an episode is flown and scored under.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Protocol {
    /// Ours: STOP ends the episode; SPL over the decision-step positions.
    #[default]
    Openvln,
    /// TravelUAV's closed-loop rules: a STOP beyond the success radius ends the episode only
    /// once the UAV has come within it (before or after; success is then impossible), an episode
    /// ends when the distance to the target has not fallen for 10 decision steps, and SPL's path
    /// length is the dense flight log's (every physics step).
    Traveluav,
}

impl Protocol {
    /// The name `--protocol` and the config take.
    pub fn name(self) -> &'static str {
        match self {
            Protocol::Openvln => "openvln",
            Protocol::Traveluav => "traveluav",
        }
    }
}

impl std::str::FromStr for Protocol {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        [Protocol::Openvln, Protocol::Traveluav]
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| format!("{s:?} is not a protocol (openvln or traveluav)"))
    }
}

/// What an episode flown under [`Protocol::Traveluav`] records beyond ours.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TravelUavRecord {
    /// The decision step of the first STOP beyond the success radius (none: no such STOP).
    pub early_stop_step: Option<u32>,
    /// Length of the dense flight log (every physics step), metres: the path length of SPL.
    pub dense_path_length_m: f64,
}

/// TravelUAV's split of episodes by reference path length (Easy under 250 m).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Difficulty {
    Easy,
    Hard,
}

/// Per-episode metrics with TravelUAV's definitions (see the `openvln-measures` crate).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct EpisodeMetrics {
    pub success: bool,
    pub oracle_success: bool,
    /// Distance from the final position to the end of the reference path, metres.
    pub navigation_error_m: f64,
    /// Success weighted by path length, in [0, 1].
    pub spl: f64,
    /// Length of the flown path, metres.
    pub path_length_m: f64,
    /// Length of the reference path, metres.
    pub reference_length_m: f64,
    pub difficulty: Difficulty,
}

/// Extra facts about one decision step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct StepInfo {
    /// Euclidean distance from the UAV to the target object's centre, metres.
    pub distance_to_target_m: f64,
    /// Metres flown during this step.
    pub flown_m: f64,
    /// Physics steps simulated during this step.
    pub physics_steps: u32,
    /// What the long-horizon planner did with the commanded waypoint.
    pub plan: PlanOutcome,
    /// Instance id the UAV hit, when it collided.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub collided_with: Option<u32>,
}

/// How the long-horizon planner handled a commanded waypoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum PlanOutcome {
    /// Flown as commanded.
    Direct,
    /// Re-planned around an obstacle (climb, shortened or side-stepped).
    Replanned,
    /// No collision-free trajectory was found; the UAV held its position.
    Blocked,
    /// Nothing to fly (STOP, or the episode had already ended).
    None,
}

/// The outcome of one episode, as written one JSON line per episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct EpisodeResult {
    pub episode_id: String,
    pub scene: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split: Option<Split>,
    pub level: AssistanceLevel,
    pub steps: u32,
    pub end_reason: EndReason,
    pub metrics: EpisodeMetrics,
    /// UAV position after reset and after every decision step. Every simulator writes it; an
    /// outcome-only record (a kept result file, stripped to its metrics) leaves it out.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub trajectory: Vec<Vec3>,
    /// Hints given, one per decision step (None where the level gave none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub hints: Vec<Option<Hint>>,
    /// Why the policy failed, when `end_reason` is `policy_error`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Set when the episode was flown under TravelUAV's rules (`--protocol traveluav`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub traveluav: Option<TravelUavRecord>,
}

impl EpisodeResult {
    /// The rules the episode was flown under.
    pub fn protocol(&self) -> Protocol {
        match self.traveluav {
            Some(_) => Protocol::Traveluav,
            None => Protocol::Openvln,
        }
    }
}

/// What a policy is told when an episode starts. It holds no privileged data: the reference path
/// and the target stay with the simulator (only the in-process oracle reads them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct EpisodeStart {
    pub episode_id: String,
    pub scene: u32,
    pub instruction: String,
    pub start: Pose,
    pub level: AssistanceLevel,
    /// Seeds a stochastic policy for this episode (the harness derives it from the episode id).
    pub seed: u64,
}

impl EpisodeStart {
    pub fn of(spec: &EpisodeSpec, level: AssistanceLevel, seed: u64) -> Self {
        Self {
            episode_id: spec.id.clone(),
            scene: spec.scene,
            instruction: spec.instruction.clone(),
            start: spec.start,
            level,
            seed,
        }
    }
}
