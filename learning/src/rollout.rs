//! RL rollouts: the current policy flies training episodes; every step records what PPO needs
//! (inputs, sampled action, its log-prob, the critic's estimate) and the reward terms of the
//! verifier. (The reference policy's distribution for the KL term is computed at update time, in
//! batches.)

use std::collections::HashMap;
use std::ops::ControlFlow;
use std::sync::Arc;
use std::time::Instant;

use openvln_benchmark::eval::{clamp_action, episode_seed};
use openvln_nn::action::{ACTION_DIM, ActionScale};
use openvln_nn::distribution::ActionSample;
use openvln_nn::features::{
    Batch, EpisodeContext, InstructionFeatures, ObsFeatures, observation_features,
};
use openvln_nn::policy::PolicyModel;
use openvln_schemas::{AssistanceLevel, EndReason, EpisodeResult, EpisodeSpec, Observation};
use openvln_world::config::SimConfig;
use openvln_world::driver::by_scene;
use openvln_world::env::{Env, StepOutcome as EnvOutcome};
use openvln_world::episode_loop::{Decision, Pilot, fly};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::LearnError;
use crate::instructions::InstructionBank;
use crate::learned::policy_row;
use crate::samples::Trajectory;
use crate::value::ValueModel;
use crate::verifier::{RewardConfig, RewardTerms, StepOutcome, reference_waypoint, step_terms};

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
        if config.center_features {
            f.iter().zip(&self.mean).map(|(a, m)| a - m).collect()
        } else {
            f.to_vec()
        }
    }
}

/// Expert references of `trajectories` (features from the frozen `encoder`).
pub fn expert_references(
    encoder: &PolicyModel,
    trajectories: &[Trajectory],
) -> Result<ExpertReferences, LearnError> {
    let device = encoder.device();
    let dim = encoder.config.backbone.dim;
    let mut sum = vec![0f64; dim];
    let mut n = 0usize;
    let mut episodes = HashMap::new();
    // Summed in trajectory order (not map order) so the mean is the same bits in every run.
    for t in trajectories.iter().filter(|t| !t.steps.is_empty()) {
        let features = crate::value::trajectory_features(encoder, t, &device)?.to_vec2::<f32>()?;
        for f in &features {
            sum.iter_mut().zip(f).for_each(|(m, v)| *m += *v as f64);
            n += 1;
        }
        let positions = t.steps.iter().map(|s| s.pose.position).collect();
        episodes.insert(
            t.spec.id.clone(),
            ExpertReference {
                positions,
                features,
            },
        );
    }
    let mean = sum.iter().map(|m| (m / n.max(1) as f64) as f32).collect();
    Ok(ExpertReferences { episodes, mean })
}

#[derive(Debug, Clone)]
pub struct RolloutStep {
    pub obs: ObsFeatures,
    pub sample: ActionSample,
    pub log_prob: f32,
    pub critic: f32,
    pub terms: RewardTerms,
    pub reward: f64,
    /// The episode ended at this step in a terminal state (STOP, collision, out of bounds, stuck):
    /// no bootstrap. A cut at `max_steps` or at the simulator's step limit is not terminal.
    pub terminal: bool,
}

/// Where a rollout's time went, seconds.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct RolloutTiming {
    /// `Env::reset` and `Env::step`: planning, physics, rendering, assistance.
    pub simulation: f64,
    /// Pooling camera frames into patches and building state vectors.
    pub features: f64,
    /// Forward passes: the policy, the frozen encoder and the value head.
    pub inference: f64,
    /// Everything from the first reset to the end.
    pub total: f64,
}

#[derive(Debug, Clone)]
pub struct Rollout {
    pub instruction: Arc<InstructionFeatures>,
    pub steps: Vec<RolloutStep>,
    /// Critic estimate after the last step when the rollout was cut short (0 if terminal).
    pub bootstrap: f32,
    pub result: EpisodeResult,
    pub timing: RolloutTiming,
}

/// Everything a rollout worker reads.
pub struct RolloutModels<'a> {
    pub policy: &'a PolicyModel,
    pub reference: &'a PolicyModel,
    pub value: &'a ValueModel,
    pub experts: &'a ExpertReferences,
    pub rewards: RewardConfig,
    pub scale: ActionScale,
    /// The RL discount (for the value-shaping term).
    pub gamma: f64,
}

/// Frozen features (of the clock-free inputs) and value of one observation.
fn frozen(
    models: &RolloutModels,
    obs: &ObsFeatures,
    ins: &InstructionFeatures,
) -> Result<(Vec<f32>, f64), LearnError> {
    let input = obs.without_clock();
    let f = models
        .reference
        .net
        .backbone
        .forward(&Batch::new(&[(&input, ins)], &models.reference.device())?)?
        .features;
    let v = models.value.values(&f)?[0] as f64;
    Ok((f.flatten_all()?.to_vec1()?, v))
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
    let expert =
        models.experts.episodes.get(&spec.id).ok_or_else(|| {
            LearnError::Data(format!("no expert reference for episode {}", spec.id))
        })?;
    let started = Instant::now();
    let mut pilot = Roller {
        models,
        expert,
        instruction: &instruction,
        max_steps,
        rng: ChaCha8Rng::seed_from_u64(seed),
        // Set from the first observation in `start`.
        context: EpisodeContext {
            start: spec.start,
            previous: [0.0; ACTION_DIM],
        },
        now: None,
        pending: None,
        steps: Vec::new(),
        bootstrap: 0.0,
        timing: RolloutTiming::default(),
        started,
        clock: started,
    };
    let result = fly(env, spec.clone(), level, &mut pilot)?;
    let mut timing = pilot.timing;
    timing.total = started.elapsed().as_secs_f64();
    Ok(Rollout {
        steps: pilot.steps,
        bootstrap: pilot.bootstrap,
        instruction,
        result,
        timing,
    })
}

/// The pilot behind [`rollout_episode`]: samples each action from the policy and scores each
/// step with the verifier's reward terms.
struct Roller<'a> {
    models: &'a RolloutModels<'a>,
    expert: &'a ExpertReference,
    instruction: &'a InstructionFeatures,
    max_steps: usize,
    rng: ChaCha8Rng,
    context: EpisodeContext,
    /// The current observation's features and frozen value.
    now: Option<(ObsFeatures, f64)>,
    /// What was chosen at the current observation: the sample, its log-prob and critic estimate,
    /// and the expert waypoint the verifier compares the next state with.
    pending: Option<(ActionSample, f32, f32, usize)>,
    steps: Vec<RolloutStep>,
    bootstrap: f32,
    timing: RolloutTiming,
    /// When the rollout began (`reset` follows) and when the latest step began.
    started: Instant,
    clock: Instant,
}

impl Roller<'_> {
    /// Features and frozen value of an observation, timed.
    fn features(&mut self, obs: &Observation) -> Result<(ObsFeatures, Vec<f32>, f64), LearnError> {
        let clock = Instant::now();
        let features = observation_features(obs, &self.context)?;
        self.timing.features += clock.elapsed().as_secs_f64();
        let clock = Instant::now();
        let (f, v) = frozen(self.models, &features, self.instruction)?;
        self.timing.inference += clock.elapsed().as_secs_f64();
        Ok((features, f, v))
    }
}

impl Pilot for Roller<'_> {
    type Error = LearnError;

    fn start(&mut self, _env: &Env, obs: &Observation) -> Result<(), LearnError> {
        self.timing.simulation += self.started.elapsed().as_secs_f64();
        self.context.start = obs.state.pose;
        let (features, _, v) = self.features(obs)?;
        self.now = Some((features, v));
        Ok(())
    }

    fn act(&mut self, env: &Env, obs: &Observation) -> Result<Decision, LearnError> {
        let (features, _) = self.now.as_ref().expect("start or the last step set it");
        let clock = Instant::now();
        let (row, critic) = policy_row(self.models.policy, features, self.instruction)?;
        self.timing.inference += clock.elapsed().as_secs_f64();
        let sample = row.sample(&mut self.rng);
        let action = clamp_action(
            self.models.scale.action(&sample.u, sample.stop),
            &env.config().episode,
        )?;
        let waypoint = reference_waypoint(&self.expert.positions, &obs.state.pose.position);
        self.pending = Some((sample, row.log_prob(&sample) as f32, critic, waypoint));
        if !action.stop {
            self.context.previous = self.models.scale.normalise(&action);
        }
        self.clock = Instant::now();
        Ok(Decision::Act(action))
    }

    fn stepped(&mut self, env: &Env, out: &EnvOutcome) -> Result<ControlFlow<()>, LearnError> {
        self.timing.simulation += self.clock.elapsed().as_secs_f64();
        let (models, expert) = (self.models, self.expert);
        let (features, v_now) = self.now.take().expect("start or the last step set it");
        let (sample, log_prob, critic, waypoint) = self.pending.take().expect("act set it");
        let (next, f_next, v_next) = self.features(&out.observation)?;
        let terminal = out.done && out.end_reason != Some(EndReason::StepLimit);
        let success = out.done && env.result()?.metrics.success;
        let (fs, fw) = (
            models.experts.prepare(&f_next, &models.rewards),
            models
                .experts
                .prepare(&expert.features[waypoint], &models.rewards),
        );
        let outcome = StepOutcome {
            f_next: &fs,
            f_waypoint: &fw,
            value_before: v_now,
            value_after: if terminal { 0.0 } else { v_next },
            success,
            collided: out.collided,
        };
        let terms = step_terms(&outcome, models.gamma, &models.rewards);
        self.steps.push(RolloutStep {
            obs: features,
            log_prob,
            sample,
            critic,
            reward: terms.total(&models.rewards),
            terms,
            terminal,
        });
        if out.done || self.steps.len() >= self.max_steps {
            if !terminal {
                self.bootstrap = policy_row(models.policy, &next, self.instruction)?.1;
            }
            return Ok(ControlFlow::Break(()));
        }
        self.now = Some((next, v_next));
        Ok(ControlFlow::Continue(()))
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
    by_scene(
        sim,
        episodes,
        1,
        || (),
        |env, _, i| {
            let spec = &episodes[i];
            rollout_episode(
                env,
                models,
                spec,
                bank.get(&spec.instruction)?,
                level,
                max_steps,
                episode_seed(&spec.id, seed ^ i as u64),
            )
        },
    )
}
