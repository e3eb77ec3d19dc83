//! RL rollouts: the current policy flies training episodes; every step records what PPO needs
//! (inputs, sampled action, its log-prob, the critic's estimate, the reference policy's
//! distribution for the KL term) and the reward terms of the verifier.

use std::collections::HashMap;
use std::sync::Arc;

use openvln_benchmark::eval::{clamp_action, episode_seed};
use openvln_nn::action::{ACTION_DIM, ActionScale};
use openvln_nn::distribution::{ActionSample, DistRow};
use openvln_nn::features::{Batch, EpisodeContext, InstructionFeatures, ObsFeatures, observation_features};
use openvln_nn::policy::PolicyModel;
use openvln_schemas::{AssistanceLevel, EpisodeResult, EpisodeSpec};
use openvln_simulator::config::SimConfig;
use openvln_simulator::env::Env;
use rayon::prelude::*;

use crate::LearnError;
use crate::instructions::InstructionBank;
use crate::learned::{model_device, policy_row};
use crate::samples::Trajectory;
use crate::value::ValueModel;
use crate::verifier::{RewardConfig, RewardTerms, reference_waypoint, step_terms};

/// The expert's trajectory of an episode, as the verifier sees it.
#[derive(Debug, Clone)]
pub struct ExpertReference {
    pub positions: Vec<[f64; 3]>,
    /// Frozen-encoder features of the expert's observation at each step.
    pub features: Vec<Vec<f32>>,
}

/// The verifier's view of the expert data: a reference per episode, and the mean expert feature.
pub struct ExpertReferences {
    pub episodes: HashMap<String, ExpertReference>,
    /// Mean frozen feature over all expert steps. The encoder's features share a large common
    /// component (cosines between unrelated states are about 0.8), so the verifier compares
    /// features with this mean removed when `RewardConfig::center_features` is set.
    pub mean: Vec<f32>,
}

impl ExpertReferences {
    /// `f` centred (when configured) for the verifier's cosine.
    pub fn prepare(&self, f: &[f32], config: &RewardConfig) -> Vec<f32> {
        if config.center_features { f.iter().zip(&self.mean).map(|(a, m)| a - m).collect() } else { f.to_vec() }
    }
}

/// Expert references of `trajectories` (features from the frozen `encoder`).
pub fn expert_references(encoder: &PolicyModel, trajectories: &[Trajectory]) -> Result<ExpertReferences, LearnError> {
    let device = model_device(encoder);
    let episodes: HashMap<String, ExpertReference> = trajectories
        .iter()
        .filter(|t| !t.steps.is_empty())
        .map(|t| {
            let f = crate::value::trajectory_features(encoder, t, &device)?.to_vec2::<f32>()?;
            let positions = t.steps.iter().map(|s| s.pose.position).collect();
            Ok((t.spec.id.clone(), ExpertReference { positions, features: f }))
        })
        .collect::<Result<_, LearnError>>()?;
    let dim = encoder.config.backbone.dim;
    let mut mean = vec![0f32; dim];
    let mut n = 0usize;
    for e in episodes.values() {
        for f in &e.features {
            mean.iter_mut().zip(f).for_each(|(m, v)| *m += v);
            n += 1;
        }
    }
    mean.iter_mut().for_each(|m| *m /= n.max(1) as f32);
    Ok(ExpertReferences { episodes, mean })
}

#[derive(Debug, Clone)]
pub struct RolloutStep {
    pub obs: ObsFeatures,
    pub sample: ActionSample,
    pub log_prob: f32,
    pub critic: f32,
    pub reference: DistRow,
    pub terms: RewardTerms,
    pub reward: f64,
    /// The episode ended at this step (a terminal state: no bootstrap).
    pub terminal: bool,
}

#[derive(Debug, Clone)]
pub struct Rollout {
    pub instruction: Arc<InstructionFeatures>,
    pub steps: Vec<RolloutStep>,
    /// Critic estimate after the last step when the rollout was cut short (0 if terminal).
    pub bootstrap: f32,
    pub result: EpisodeResult,
}

/// Everything a rollout worker reads.
pub struct RolloutModels<'a> {
    pub policy: &'a PolicyModel,
    pub reference: &'a PolicyModel,
    pub value: &'a ValueModel,
    pub experts: &'a ExpertReferences,
    pub rewards: RewardConfig,
    pub scale: ActionScale,
}

/// Frozen features and value of one observation.
fn frozen(models: &RolloutModels, obs: &ObsFeatures, ins: &InstructionFeatures) -> Result<(Vec<f32>, f64, DistRow), LearnError> {
    let out = models.reference.net.forward(&Batch::new(&[(obs, ins)], &model_device(models.reference))?)?;
    let v = models.value.values(&out.backbone.features)?[0] as f64;
    Ok((out.backbone.features.flatten_all()?.to_vec1()?, v, out.dist.rows()?[0]))
}

/// Flies one episode with the stochastic policy, for at most `max_steps` decisions.
pub fn rollout_episode(
    env: &mut Env,
    models: &RolloutModels,
    spec: &EpisodeSpec,
    instruction: Arc<InstructionFeatures>,
    level: AssistanceLevel,
    max_steps: usize,
    seed: u64,
) -> Result<Rollout, LearnError> {
    use rand::SeedableRng;
    let expert = models.experts.episodes.get(&spec.id).ok_or_else(|| LearnError::Data(format!("no expert reference for episode {}", spec.id)))?;
    let bounds = env.config().episode.clone();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut obs = env.reset(spec.clone(), level)?;
    let mut context = EpisodeContext { start: obs.state.pose, previous: [0.0; ACTION_DIM] };
    let mut features = observation_features(&obs, &context)?;
    let (_, mut v_now, mut ref_now) = frozen(models, &features, &instruction)?;
    let mut steps = Vec::new();
    loop {
        let (row, critic) = policy_row(models.policy, &features, &instruction)?;
        let sample = row.sample(&mut rng);
        let action = clamp_action(models.scale.action(&sample.u, sample.stop), &bounds);
        let waypoint = reference_waypoint(&expert.positions, &obs.state.pose.position);
        let out = env.step(action)?;
        if !action.stop {
            context.previous = models.scale.normalise(&action);
        }
        let next = observation_features(&out.observation, &context)?;
        let (f_next, v_next, ref_next) = frozen(models, &next, &instruction)?;
        let success = out.done && env.result()?.metrics.success;
        let (fs, fw) = (models.experts.prepare(&f_next, &models.rewards), models.experts.prepare(&expert.features[waypoint], &models.rewards));
        let terms = step_terms(&fs, &fw, v_now, v_next, success, out.collided, &models.rewards);
        steps.push(RolloutStep {
            obs: features,
            log_prob: row.log_prob(&sample) as f32,
            sample,
            critic,
            reference: ref_now,
            reward: terms.total(&models.rewards),
            terms,
            terminal: out.done,
        });
        if out.done || steps.len() >= max_steps {
            let bootstrap = if out.done { 0.0 } else { policy_row(models.policy, &next, &instruction)?.1 };
            return Ok(Rollout { instruction, steps, bootstrap, result: env.result()? });
        }
        (features, v_now, ref_now, obs) = (next, v_next, ref_next, out.observation);
    }
}

/// Flies `episodes` in parallel; rollout `k` of iteration `iteration` is seeded from both.
#[allow(clippy::too_many_arguments)]
pub fn collect_rollouts(
    sim: &SimConfig,
    models: &RolloutModels,
    episodes: &[EpisodeSpec],
    bank: &InstructionBank,
    level: AssistanceLevel,
    max_steps: usize,
    seed: u64,
) -> Result<Vec<Rollout>, LearnError> {
    let mut order: Vec<usize> = (0..episodes.len()).collect();
    order.sort_by_key(|&i| (episodes[i].scene, i));
    let mut out: Vec<(usize, Rollout)> = order
        .par_iter()
        .map_init(
            || Env::new(sim.clone()),
            |env, &i| {
                let env = env.as_mut().map_err(|e| LearnError::Data(e.to_string()))?;
                let spec = &episodes[i];
                let r = rollout_episode(env, models, spec, bank.get(&spec.instruction)?, level, max_steps, episode_seed(&spec.id, seed ^ i as u64))?;
                Ok((i, r))
            },
        )
        .collect::<Result<_, LearnError>>()?;
    out.sort_by_key(|(i, _)| *i);
    Ok(out.into_iter().map(|(_, r)| r).collect())
}
