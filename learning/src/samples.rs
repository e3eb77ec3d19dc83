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
use openvln_schemas::{AssistanceLevel, EpisodeResult, EpisodeSpec, Pose};
use openvln_simulator::config::{EpisodeConfig, SimConfig};
use openvln_simulator::env::Env;
use openvln_simulator::scripted::follow_reference;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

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
    let bounds = env.config().episode.clone();
    let scale = action_scale(&bounds);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut obs = env.reset(spec.clone(), level)?;
    let mut context = EpisodeContext {
        start: obs.state.pose,
        previous: [0.0; ACTION_DIM],
    };
    let mut steps = Vec::new();
    loop {
        let features = observation_features(&obs, &context)?;
        let expert = expert_label(spec, &obs.state, &bounds);
        let mask = target_mask(&obs.frames, spec.target.instance_id)?;
        let flown = match learner {
            Some((l, beta)) if rng.random_bool(beta) => l(&features, &instruction, rng.random())?,
            _ => expert,
        };
        let action = clamp_action(scale.action(&flown.u, flown.stop), &bounds)?;
        steps.push(Step {
            obs: features,
            target_mask: mask,
            expert,
            pose: obs.state.pose,
        });
        if !action.stop {
            context.previous = scale.normalise(&action);
        }
        let out = env.step(action)?;
        if out.done {
            return Ok(Trajectory {
                spec: spec.clone(),
                instruction,
                steps,
                result: env.result()?,
            });
        }
        obs = out.observation;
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
    let mut order: Vec<usize> = (0..episodes.len()).collect();
    order.sort_by_key(|&i| (episodes[i].scene, i));
    let mut out: Vec<(usize, Trajectory)> = order
        .par_iter()
        .with_min_len(2)
        .map_init(
            || Env::new(config.clone()),
            |env, &i| {
                let env = env.as_mut().map_err(|e| LearnError::Data(e.to_string()))?;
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
                Ok((i, t))
            },
        )
        .collect::<Result<_, LearnError>>()?;
    out.sort_by_key(|(i, _)| *i);
    Ok(out.into_iter().map(|(_, t)| t).collect())
}
