//! RL rollouts: the current policy flies training episodes; every step records what PPO needs
//! (inputs, sampled action, its log-prob, the critic's estimate) and the reward terms of the
//! verifier. (The reference policy's distribution for the KL term is computed at update time, in
//! batches.)
//!
//! What a rollout asks (the policy's distribution at each step; the rewards of all its steps once
//! it has ended, as nothing it flies depends on them) goes through a [`Brain`]: [`LocalBrain`]
//! answers in-process, the simulator service's brain asks the policy and verifier services. The
//! pilot, its sampling and its bookkeeping are the same code either way, so both give the same
//! rollouts bit for bit.

use std::ops::ControlFlow;
use std::sync::Arc;
use std::time::Instant;

use openvln_benchmark::eval::{clamp_action, episode_seed};
use openvln_nn::action::{ACTION_DIM, ActionScale};
use openvln_nn::distribution::{ActionSample, DistRow};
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
use crate::value::{FROZEN_CHUNK, ValueModel};
use crate::verifier::{
    ExpertReferences, Flown, RewardConfig, RewardTerms, Scored, StepEnd, score_episode,
};

#[derive(Debug, Clone)]
pub struct RolloutStep {
    pub obs: ObsFeatures,
    pub sample: ActionSample,
    pub log_prob: f32,
    pub critic: f32,
    pub terms: RewardTerms,
    pub reward: f64,
    /// The episode ended at this step in a terminal state (STOP, collision, out of bounds, stuck;
    /// in every reward arm but the literal one also a time limit): no bootstrap.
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

/// Frozen features `[B, D]` (of the clock-free inputs) and values of observations (each with
/// its instruction), in one forward pass of the frozen encoder (the reference policy's backbone)
/// and the value head.
pub fn frozen_batch(
    encoder: &PolicyModel,
    value: &ValueModel,
    observations: &[(&ObsFeatures, &InstructionFeatures)],
) -> Result<(Vec<Vec<f32>>, Vec<f32>), LearnError> {
    let inputs: Vec<ObsFeatures> = observations
        .iter()
        .map(|(o, _)| o.without_clock())
        .collect();
    let items: Vec<_> = inputs
        .iter()
        .zip(observations)
        .map(|(o, (_, ins))| (o, *ins))
        .collect();
    let f = encoder
        .net
        .backbone
        .forward(&Batch::new(&items, &encoder.device())?)?
        .features;
    let v = value.values(&f)?;
    Ok((f.to_vec2()?, v))
}

/// What a rollout asks. Implementations must answer each question as [`LocalBrain`] does for
/// the same models (the services do).
pub trait Brain {
    /// The policy's distribution at `obs` and its critic's estimate.
    fn policy(
        &mut self,
        obs: &ObsFeatures,
        ins: &InstructionFeatures,
    ) -> Result<(DistRow, f32), LearnError>;
    /// The reward terms of every step of a rollout that has ended, their weighted sums and
    /// whether each is terminal, in order.
    fn rewards(&mut self, flown: &Flown) -> Result<Vec<Scored>, LearnError>;
    /// A step took the UAV to `reached` (for those watching).
    fn moved(&mut self, _reached: [f64; 3]) {}
}

/// The in-process brain: the models themselves.
pub struct LocalBrain<'a> {
    pub models: &'a RolloutModels<'a>,
}

impl Brain for LocalBrain<'_> {
    fn policy(
        &mut self,
        obs: &ObsFeatures,
        ins: &InstructionFeatures,
    ) -> Result<(DistRow, f32), LearnError> {
        policy_row(self.models.policy, obs, ins)
    }

    fn rewards(&mut self, flown: &Flown) -> Result<Vec<Scored>, LearnError> {
        let m = self.models;
        // In the chunks the verifier asks the value service in: a batched product may round
        // differently from one of another size.
        let (mut f, mut v) = (Vec::new(), Vec::new());
        for chunk in flown.observations.chunks(FROZEN_CHUNK) {
            let items: Vec<_> = chunk.iter().map(|o| (*o, flown.instruction)).collect();
            let (cf, cv) = frozen_batch(m.reference, m.value, &items)?;
            f.extend(cf);
            v.extend(cv);
        }
        score_episode(
            m.experts,
            &m.rewards,
            m.gamma,
            flown.episode,
            flown.start,
            flown.steps,
            &f,
            &v,
        )
    }
}

/// A rollout flown and not yet scored ([`Flight::score`] asks for its rewards). Nothing it flew
/// depends on them, so a simulator worker scores it while it flies its next episode; in-process
/// the two follow each other. Either way the rollout is the same.
pub struct Flight {
    episode: String,
    instruction: Arc<InstructionFeatures>,
    /// Where the UAV started.
    start: [f64; 3],
    steps: Vec<RolloutStep>,
    ends: Vec<StepEnd>,
    /// The features of the state the last step reached.
    last: Option<ObsFeatures>,
    pub result: EpisodeResult,
    timing: RolloutTiming,
    started: Instant,
}

/// Flies one episode with the stochastic policy, for at most `max_steps` decisions; the rollout
/// pilot, in-process and in the simulator service.
#[allow(clippy::too_many_arguments)]
pub fn fly_unscored(
    env: &mut Env,
    brain: &mut dyn Brain,
    scale: ActionScale,
    spec: &EpisodeSpec,
    instruction: Arc<InstructionFeatures>,
    level: AssistanceLevel,
    max_steps: usize,
    seed: u64,
) -> Result<Flight, LearnError> {
    let started = Instant::now();
    let mut pilot = Roller {
        brain,
        scale,
        instruction: &instruction,
        max_steps,
        rng: ChaCha8Rng::seed_from_u64(seed),
        // Set from the first observation in `start`.
        context: EpisodeContext {
            start: spec.start,
            previous: [0.0; ACTION_DIM],
        },
        start: spec.start.position,
        now: None,
        pending: None,
        steps: Vec::new(),
        ends: Vec::new(),
        timing: RolloutTiming::default(),
        started,
        clock: started,
    };
    let result = fly(env, spec.clone(), level, &mut pilot)?;
    let Roller {
        steps,
        ends,
        start,
        now: last,
        timing,
        ..
    } = pilot;
    Ok(Flight {
        episode: spec.id.clone(),
        instruction,
        start,
        steps,
        ends,
        last,
        result,
        timing,
        started,
    })
}

impl Flight {
    /// Asks `brain` for the rewards of every step and, if the rollout was cut short, the
    /// critic's estimate of the state it reached.
    pub fn score(self, brain: &mut dyn Brain) -> Result<Rollout, LearnError> {
        let Flight {
            episode,
            instruction,
            start,
            mut steps,
            ends,
            last,
            result,
            mut timing,
            started,
        } = self;
        let clock = Instant::now();
        let mut bootstrap = 0.0;
        if let Some(last) = &last {
            let observations: Vec<&ObsFeatures> =
                steps.iter().map(|s| &s.obs).chain([last]).collect();
            let scored = brain.rewards(&Flown {
                episode: &episode,
                start,
                observations: &observations,
                instruction: &instruction,
                steps: &ends,
            })?;
            if scored.len() != steps.len() {
                return Err(LearnError::Data(format!(
                    "{} rewards for the {} steps of {episode}",
                    scored.len(),
                    steps.len(),
                )));
            }
            for (step, s) in steps.iter_mut().zip(scored) {
                (step.terms, step.reward, step.terminal) = (s.terms, s.reward, s.terminal);
            }
            if steps.last().is_some_and(|s| !s.terminal) {
                bootstrap = brain.policy(last, &instruction)?.1;
            }
        }
        timing.inference += clock.elapsed().as_secs_f64();
        timing.total = started.elapsed().as_secs_f64();
        Ok(Rollout {
            steps,
            bootstrap,
            instruction,
            result,
            timing,
        })
    }
}

/// The pilot behind [`fly_unscored`]: samples each action from the policy and records how
/// each step ended.
struct Roller<'a> {
    brain: &'a mut dyn Brain,
    scale: ActionScale,
    instruction: &'a InstructionFeatures,
    max_steps: usize,
    rng: ChaCha8Rng,
    context: EpisodeContext,
    /// Where the UAV started.
    start: [f64; 3],
    /// The current observation's features (after the last step: of the state it reached).
    now: Option<ObsFeatures>,
    /// What was chosen at the current observation: the sample, its log-prob and critic estimate.
    pending: Option<(ActionSample, f32, f32)>,
    /// The steps so far, their rewards still to come, and how each ended.
    steps: Vec<RolloutStep>,
    ends: Vec<StepEnd>,
    timing: RolloutTiming,
    /// When the rollout began (`reset` follows) and when the latest step began.
    started: Instant,
    clock: Instant,
}

impl Roller<'_> {
    /// Network inputs of an observation, timed.
    fn features(&mut self, obs: &Observation) -> Result<ObsFeatures, LearnError> {
        let clock = Instant::now();
        let features = observation_features(obs, &self.context)?;
        self.timing.features += clock.elapsed().as_secs_f64();
        Ok(features)
    }
}

impl Pilot for Roller<'_> {
    type Error = LearnError;

    fn start(&mut self, _env: &Env, obs: &Observation) -> Result<(), LearnError> {
        self.timing.simulation += self.started.elapsed().as_secs_f64();
        self.context.start = obs.state.pose;
        self.start = obs.state.pose.position;
        self.now = Some(self.features(obs)?);
        Ok(())
    }

    fn act(&mut self, env: &Env, _obs: &Observation) -> Result<Decision, LearnError> {
        let features = self.now.as_ref().expect("start or the last step set it");
        let clock = Instant::now();
        let (row, critic) = self.brain.policy(features, self.instruction)?;
        self.timing.inference += clock.elapsed().as_secs_f64();
        let sample = row.sample(&mut self.rng);
        let action = clamp_action(
            self.scale.action(&sample.u, sample.stop),
            &env.config().episode,
        )?;
        self.pending = Some((sample, row.log_prob(&sample) as f32, critic));
        if !action.stop {
            self.context.previous = self.scale.normalise(&action);
        }
        self.clock = Instant::now();
        Ok(Decision::Act(action))
    }

    fn stepped(&mut self, env: &Env, out: &EnvOutcome) -> Result<ControlFlow<()>, LearnError> {
        self.timing.simulation += self.clock.elapsed().as_secs_f64();
        let features = self.now.take().expect("start or the last step set it");
        let (sample, log_prob, critic) = self.pending.take().expect("act set it");
        self.now = Some(self.features(&out.observation)?);
        let reached = out.observation.state.pose.position;
        self.brain.moved(reached);
        let step_limit = out.end_reason == Some(EndReason::StepLimit);
        let cut = !out.done && self.steps.len() + 1 >= self.max_steps;
        self.ends.push(StepEnd {
            reached,
            distance: out.info.distance_to_target_m,
            terminal: out.done && !step_limit,
            time_limit: step_limit || cut,
            success: out.done && env.result()?.metrics.success,
            collided: out.collided,
        });
        self.steps.push(RolloutStep {
            obs: features,
            log_prob,
            sample,
            critic,
            // Scored once the rollout has ended.
            terms: RewardTerms::default(),
            reward: 0.0,
            terminal: false,
        });
        Ok(if out.done || cut {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        })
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
            let mut brain = LocalBrain { models };
            fly_unscored(
                env,
                &mut brain,
                models.scale,
                spec,
                bank.get(&spec.instruction)?,
                level,
                max_steps,
                episode_seed(&spec.id, seed ^ i as u64),
            )?
            .score(&mut brain)
        },
    )
}
