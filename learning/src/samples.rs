//! Trajectories as training data: every decision step's network inputs with the expert's label.
//!
//! The expert is the benchmark's Oracle (`follow_reference` from the *current* state), so a label
//! is correct wherever the UAV is. With `learner_mix = beta > 0` (DAgger), each step flies the
//! learner's action with probability beta instead of the expert's; the label stays the expert's.

use std::sync::Arc;

use openvln_benchmark::eval::{clamp_action, episode_seed};
use openvln_nn::action::{ACTION_DIM, ActionScale};
use openvln_nn::distribution::ActionSample;
use openvln_nn::features::{
    EpisodeContext, InstructionFeatures, ObsFeatures, observation_features, target_mask,
};
use openvln_schemas::{AssistanceLevel, EpisodeResult, EpisodeSpec, Observation, Pose};
use openvln_world::config::{EpisodeConfig, SimConfig};
use openvln_world::driver::by_scene;
use openvln_world::env::{Env, SimError};
use openvln_world::episode_loop::{Decision, Pilot, fly};
use openvln_world::scripted::follow_reference;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::LearnError;
use crate::instructions::InstructionBank;

/// One decision step.
#[derive(Debug, Clone)]
pub struct Step {
    pub obs: ObsFeatures,
    /// Per-patch fraction of target pixels (grounding supervision).
    pub target_mask: Vec<f32>,
    /// The expert's action at this state, normalised.
    pub expert: ActionSample,
    pub pose: Pose,
}

/// One flown episode.
#[derive(Debug, Clone)]
pub struct Trajectory {
    pub spec: EpisodeSpec,
    pub instruction: Arc<InstructionFeatures>,
    pub steps: Vec<Step>,
    pub result: EpisodeResult,
}

/// The action bounds of a simulator config as the networks' scale.
pub fn action_scale(bounds: &EpisodeConfig) -> ActionScale {
    ActionScale {
        horizontal_m: bounds.max_horizontal_m,
        vertical_m: bounds.max_vertical_m,
        yaw_rad: bounds.max_yaw_change_deg.to_radians(),
    }
}

/// The inverse of [`action_scale`]: the episode bounds that `clamp_action` reads (the other
/// fields keep their defaults; only the bounds matter to it).
pub fn action_bounds(scale: &ActionScale) -> EpisodeConfig {
    EpisodeConfig {
        max_horizontal_m: scale.horizontal_m,
        max_vertical_m: scale.vertical_m,
        max_yaw_change_deg: scale.yaw_rad.to_degrees(),
        ..EpisodeConfig::default()
    }
}

/// The expert's label at a state.
pub fn expert_label(
    spec: &EpisodeSpec,
    state: &openvln_schemas::UavState,
    bounds: &EpisodeConfig,
) -> ActionSample {
    let a = follow_reference(state, &spec.reference_path, bounds);
    let scale = action_scale(bounds);
    if a.stop {
        ActionSample {
            u: [0.0; ACTION_DIM],
            stop: true,
        }
    } else {
        ActionSample {
            u: scale.normalise(&a),
            stop: false,
        }
    }
}

/// The learner used for DAgger mixing: features in, action out.
pub type Learner<'a> =
    dyn Fn(&ObsFeatures, &InstructionFeatures, u64) -> Result<ActionSample, LearnError> + Sync + 'a;

/// Flies one episode, recording every step (the final observation after the last step is not
/// recorded: it has no action).
pub fn fly_episode(
    env: &mut Env,
    spec: &EpisodeSpec,
    instruction: Arc<InstructionFeatures>,
    level: AssistanceLevel,
    learner: Option<(&Learner, f64)>,
    seed: u64,
) -> Result<Trajectory, LearnError> {
    let mut recorder = Recorder {
        spec,
        instruction: &instruction,
        learner,
        rng: ChaCha8Rng::seed_from_u64(seed),
        // Set from the first observation in `start`.
        context: EpisodeContext {
            start: spec.start,
            previous: [0.0; ACTION_DIM],
        },
        steps: Vec::new(),
    };
    let result = fly(env, spec.clone(), level, &mut recorder)?;
    let steps = recorder.steps;
    Ok(Trajectory {
        spec: spec.clone(),
        instruction,
        steps,
        result,
    })
}

/// The pilot behind [`fly_episode`]: flies the expert's action (or, mixed in with probability
/// beta, the learner's) and records each step's inputs with the expert's label.
struct Recorder<'a, 'l> {
    spec: &'a EpisodeSpec,
    instruction: &'a InstructionFeatures,
    learner: Option<(&'a Learner<'l>, f64)>,
    rng: ChaCha8Rng,
    context: EpisodeContext,
    steps: Vec<Step>,
}

impl Pilot for Recorder<'_, '_> {
    type Error = LearnError;

    fn start(&mut self, _env: &Env, observation: &Observation) -> Result<(), LearnError> {
        self.context.start = observation.state.pose;
        Ok(())
    }

    fn act(&mut self, env: &Env, obs: &Observation) -> Result<Decision, LearnError> {
        let bounds = &env.config().episode;
        let scale = action_scale(bounds);
        let features = observation_features(obs, &self.context)?;
        let expert = expert_label(self.spec, &obs.state, bounds);
        let truth = env.privileged().ok_or(SimError::NoEpisode)?;
        let mask = target_mask(&truth.frames, self.spec.target.instance_id)?;
        let flown = match self.learner {
            Some((l, beta)) if self.rng.random_bool(beta) => {
                l(&features, self.instruction, self.rng.random())?
            }
            _ => expert,
        };
        let action = clamp_action(scale.action(&flown.u, flown.stop), bounds)?;
        self.steps.push(Step {
            obs: features,
            target_mask: mask,
            expert,
            pose: obs.state.pose,
        });
        if !action.stop {
            self.context.previous = scale.normalise(&action);
        }
        Ok(Decision::Act(action))
    }
}

/// Flies `episodes` in parallel (grouped by scene), expert-only or DAgger-mixed.
pub fn collect(
    config: &SimConfig,
    episodes: &[EpisodeSpec],
    bank: &InstructionBank,
    level: AssistanceLevel,
    learner: Option<(&Learner, f64)>,
    seed: u64,
    on_done: &(dyn Fn() + Sync),
) -> Result<Vec<Trajectory>, LearnError> {
    by_scene(
        config,
        episodes,
        2,
        || (),
        |env, _, i| {
            let spec = &episodes[i];
            let t = fly_episode(
                env,
                spec,
                bank.get(&spec.instruction)?,
                level,
                learner,
                episode_seed(&spec.id, seed),
            )?;
            on_done();
            Ok(t)
        },
    )
}
