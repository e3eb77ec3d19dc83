//! Stage 4, RL fine-tuning: the paper's Eq. 4, PPO's clipped surrogate plus beta * KL(pi || pi_ref),
//! with advantages by GAE over the verifier's rewards (or, as a switch, the paper's literal form:
//! the ratio times the step reward R_t). Every line of the update is in [`update`], CleanRL style.

use candle_core::{Device, Tensor};
use openvln_nn::NonFiniteKind;
use openvln_nn::distribution::ActionDist;
use openvln_nn::features::Batch;
use openvln_nn::optim::{Adam, AdamConfig};
use openvln_nn::policy::PolicyModel;
use openvln_schemas::AssistanceLevel;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::config::{
    CAP, CLIP, Checks, LOG_STD, MAX_BATCH, MAX_EPISODES, MAX_EPOCHS, MAX_STEPS, NON_NEGATIVE, UNIT,
};
use crate::guard::{TrainStep, check_value, grad_norm_alone, optimise};
use crate::rollout::Rollout;
use crate::verifier::RewardConfig;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Objective {
    /// Clipped surrogate on GAE advantages (with the critic head as baseline).
    Gae,
    /// The paper's literal Eq. 4: the clipped ratio times the step's reward R_t.
    Literal,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RlConfig {
    /// Adam (default lr 1e-4, the paper's; global gradient norm clipped at 0.5; ranges on
    /// [`AdamConfig`], lr in (0, 1]). A partial `[rl.adam]` table keeps these defaults for the
    /// keys it leaves out.
    pub adam: AdamConfig,
    /// KL(pi || pi_ref) weight beta (default 0.1, the paper's). Finite and >= 0.
    pub beta: f64,
    /// PPO clip range epsilon (default 0.2). Range (0, 1].
    pub clip: f64,
    /// Discount (default 0.99). Range [0, 1].
    pub gamma: f64,
    /// GAE lambda (default 0.95). Range [0, 1].
    pub gae_lambda: f64,
    /// `gae` (default) or `literal`.
    pub objective: Objective,
    /// Normalise GAE advantages over each iteration's batch (default true; never applied to the
    /// literal objective, whose R_t enter as they are).
    pub normalize_advantages: bool,
    /// Critic loss weight (default 0.5). Finite and >= 0.
    pub value_coef: f64,
    /// The critic head reads the backbone's features detached (default false): its regression
    /// on the returns then trains only the head and cannot move the backbone the actor shares.
    pub detach_critic: bool,
    /// Return scaling (default false): every reward is divided by the running standard
    /// deviation of the discounted returns flown so far ([`ReturnMoments`]) before advantages
    /// and critic targets are formed, so the critic regresses targets of order 1.
    pub scale_returns: bool,
    /// Entropy bonus weight (default 0). Finite and >= 0.
    pub entropy_coef: f64,
    /// Optimisation passes over each iteration's rollouts (default 4). Range [1, 1000].
    pub update_epochs: usize,
    /// Steps per minibatch (default 64). Range [2, 65536].
    pub minibatch: usize,
    /// Iterations of rollouts + update (default 20). Range [1, 100000].
    pub iterations: usize,
    /// First iterations that train only the critic head (default 0). SFT leaves the critic
    /// untrained, so the first advantages are noise; warming it up keeps them from moving the
    /// policy. Range [0, `iterations`].
    pub critic_warmup_iterations: usize,
    /// Episodes flown per iteration (default 16). Range [1, 10000].
    pub episodes_per_iteration: usize,
    /// Decision steps after which a rollout is cut (bootstrapped), default 60 (expert paths take
    /// about 25 at small scale). Range [1, 10000].
    pub max_steps: usize,
    /// Exploration noise: sets the log-std of both the policy and pi_ref at the start of RL
    /// (default none: keep SFT's, about -1.4, i.e. 2.5 m of horizontal noise per waypoint).
    /// Range [-10, 2] when set.
    pub exploration_log_std: Option<f64>,
    /// Assistance level of the rollouts (default L1).
    pub level: AssistanceLevel,
    /// Reward terms (defaults and ranges on [`RewardConfig`]).
    pub rewards: RewardConfig,
    /// Validate (deterministic policy, SR) every this many iterations (default 5; 0 = never).
    /// Range [0, 100000]; without validation episodes nothing is validated.
    pub eval_every: usize,
    /// Episodes of the validation slice (default 24), taken from the training split outside the
    /// 25% partition, never from a test split. Range [0, 100000].
    pub validation_episodes: usize,
    /// Seed of episode sampling and action sampling (default 0).
    pub seed: u64,
    /// Write a resumable checkpoint (`OUT/checkpoints/`) every this many iterations (default 5).
    /// Range [1, 100000].
    pub checkpoint_every: usize,
    /// Asynchronous collection (default false): rollouts are flown on a thread of their own
    /// while the updates run, so workers do not wait for updates (see [`crate::ahead`]); PPO's
    /// ratio uses the log-probs recorded when a rollout was flown. No intermediate checkpoints;
    /// not resumable.
    pub asynchronous: bool,
    /// Asynchronous only: how many batches collection may run ahead of the update that learns
    /// from them (default 1, range [1, 16]). With 1 every batch is exactly one weights version
    /// old and runs are reproducible; with more, a batch flies with the newest weights at its
    /// start, so how old it is depends on timing.
    pub async_depth: usize,
    /// Asynchronous only: a batch more than this many weights versions older than the policy
    /// it would update is dropped (counted in the curves and the summary) and the next one is
    /// taken. Default: none (nothing is dropped). Range [1, 1000].
    pub max_staleness: Option<usize>,
}

impl Default for RlConfig {
    fn default() -> Self {
        Self {
            adam: AdamConfig::default(),
            beta: 0.1,
            clip: 0.2,
            gamma: 0.99,
            gae_lambda: 0.95,
            objective: Objective::Gae,
            normalize_advantages: true,
            value_coef: 0.5,
            detach_critic: false,
            scale_returns: false,
            entropy_coef: 0.0,
            update_epochs: 4,
            minibatch: 64,
            iterations: 20,
            critic_warmup_iterations: 0,
            episodes_per_iteration: 16,
            max_steps: 60,
            exploration_log_std: None,
            level: AssistanceLevel::L1,
            rewards: RewardConfig::default(),
            eval_every: 5,
            validation_episodes: 24,
            seed: 0,
            checkpoint_every: 5,
            asynchronous: false,
            async_depth: 1,
            max_staleness: None,
        }
    }
}

impl RlConfig {
    /// The ranges documented on the fields (see [`crate::config`]).
    pub fn check(&self, c: &mut Checks) {
        c.adam("adam", &self.adam);
        c.real("beta", self.beta, NON_NEGATIVE);
        c.real("clip", self.clip, CLIP);
        c.real("gamma", self.gamma, UNIT);
        c.real("gae_lambda", self.gae_lambda, UNIT);
        c.real("value_coef", self.value_coef, NON_NEGATIVE);
        c.real("entropy_coef", self.entropy_coef, NON_NEGATIVE);
        c.count("update_epochs", self.update_epochs, 1, 1000);
        c.count("minibatch", self.minibatch, 2, MAX_BATCH);
        c.count("iterations", self.iterations, 1, MAX_EPOCHS);
        if self.critic_warmup_iterations > self.iterations {
            c.fail(
                "critic_warmup_iterations",
                self.critic_warmup_iterations,
                format!("<= rl.iterations ({})", self.iterations),
            );
        }
        c.count(
            "episodes_per_iteration",
            self.episodes_per_iteration,
            1,
            10_000,
        );
        c.count("max_steps", self.max_steps, 1, MAX_STEPS);
        if let Some(s) = self.exploration_log_std {
            c.real("exploration_log_std", s, LOG_STD);
        }
        c.section("rewards", |c| {
            let r = &self.rewards;
            c.real("r_level", r.r_level, CAP);
            c.real("verifier_weight", r.verifier_weight, NON_NEGATIVE);
            c.real("value_weight", r.value_weight, NON_NEGATIVE);
            c.real("success_bonus", r.success_bonus, NON_NEGATIVE);
            c.real("collision_penalty", r.collision_penalty, NON_NEGATIVE);
            c.real("miss_penalty", r.miss_penalty, NON_NEGATIVE);
            c.real("progress_weight", r.progress_weight, NON_NEGATIVE);
        });
        c.count("eval_every", self.eval_every, 0, MAX_EPOCHS);
        c.count("checkpoint_every", self.checkpoint_every, 1, MAX_EPOCHS);
        c.count("async_depth", self.async_depth, 1, 16);
        if let Some(s) = self.max_staleness {
            c.count("max_staleness", s, 1, 1000);
        }
        // Settings that would silently do nothing.
        if !self.asynchronous && self.async_depth != 1 {
            c.fail(
                "async_depth",
                self.async_depth,
                "1 (or left out) unless rl.asynchronous = true",
            );
        }
        if let (false, Some(s)) = (self.asynchronous, self.max_staleness) {
            c.fail("max_staleness", s, "left out unless rl.asynchronous = true");
        }
        c.count(
            "validation_episodes",
            self.validation_episodes,
            0,
            MAX_EPISODES,
        );
    }
}

/// Generalised advantage estimation over one rollout. `bootstrap` is the critic's value after
/// the last step when it was cut short (ignored when the last step is terminal).
pub fn gae(
    rewards: &[f64],
    values: &[f64],
    last_terminal: bool,
    bootstrap: f64,
    gamma: f64,
    lambda: f64,
) -> (Vec<f64>, Vec<f64>) {
    let n = rewards.len();
    let mut adv = vec![0.0; n];
    let mut running = 0.0;
    for t in (0..n).rev() {
        let next_value = if t + 1 < n {
            values[t + 1]
        } else if last_terminal {
            0.0
        } else {
            bootstrap
        };
        let delta = rewards[t] + gamma * next_value - values[t];
        running = delta + gamma * lambda * running;
        adv[t] = running;
    }
    let returns = adv.iter().zip(values).map(|(a, v)| a + v).collect();
    (adv, returns)
}

/// PPO's clipped surrogate loss, mean over the batch: max(-A r, -A clip(r, 1-e, 1+e)).
/// Returns the loss and the fraction of samples where clipping was active.
pub fn clipped_surrogate(
    log_ratio: &Tensor,
    advantages: &Tensor,
    clip: f64,
) -> Result<(Tensor, f64), LearnError> {
    let ratio = log_ratio.exp()?;
    let unclipped = (advantages.neg()? * &ratio)?;
    let clipped = (advantages.neg()? * ratio.clamp(1.0 - clip, 1.0 + clip)?)?;
    let loss = unclipped.maximum(&clipped)?.mean_all()?;
    let frac = ((&ratio - 1.0)?
        .abs()?
        .gt(clip)?
        .to_dtype(candle_core::DType::F32)?
        .mean_all()?)
    .to_scalar::<f32>()? as f64;
    Ok((loss, frac))
}

/// What one update measured (means over minibatches).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct UpdateStats {
    pub policy_loss: f64,
    pub kl_ref: f64,
    pub approx_kl: f64,
    pub clip_fraction: f64,
    pub entropy: f64,
    pub value_loss: f64,
    pub grad_norm: f64,
    /// Gradient norms of the actor's terms (surrogate, KL, entropy) and of the weighted critic
    /// loss, each alone, on the update's first minibatch (0 in a critic-only update).
    pub actor_grad_norm: f64,
    pub critic_grad_norm: f64,
    /// Standard deviation of the batch's advantages before normalisation.
    pub advantage_std: f64,
}

struct Flat<'a> {
    rollout: &'a Rollout,
    step: usize,
    advantage: f64,
    ret: f64,
}

/// What one [`update`] does besides its config.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateStep {
    /// Apply only the critic's loss (the warm-up).
    pub critic_only: bool,
    /// Seeds the minibatch order.
    pub seed: u64,
    /// Every reward is divided by this before advantages and returns are formed (1: as paid;
    /// see [`ReturnMoments`]).
    pub reward_scale: f64,
}

impl UpdateStep {
    pub fn new(seed: u64) -> Self {
        Self {
            critic_only: false,
            seed,
            reward_scale: 1.0,
        }
    }
}

/// Running moments of the discounted reward-to-go of every step flown, for return scaling
/// (`rl.scale_returns`): rewards divided by their standard deviation give the critic targets of
/// order 1 whatever the reward weights, as CleanRL's reward normalisation does. Kept in the
/// trainer's checkpoint, so a resumed run scales as one never interrupted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ReturnMoments {
    pub count: f64,
    pub mean: f64,
    /// Sum of squared deviations from the mean.
    pub m2: f64,
}

impl ReturnMoments {
    /// Adds the reward-to-go of every step of `rollouts` (discounted by `gamma`, up to the end
    /// of what was flown), merging the batch's moments into the running ones.
    pub fn observe(&mut self, rollouts: &[Rollout], gamma: f64) {
        let mut returns = Vec::new();
        for r in rollouts {
            let mut g = 0.0;
            let start = returns.len();
            for s in r.steps.iter().rev() {
                g = s.reward + gamma * g;
                returns.push(g);
            }
            returns[start..].reverse();
        }
        if returns.is_empty() {
            return;
        }
        let n = returns.len() as f64;
        let mean = returns.iter().sum::<f64>() / n;
        let m2 = returns.iter().map(|g| (g - mean).powi(2)).sum::<f64>();
        let total = self.count + n;
        let delta = mean - self.mean;
        self.m2 += m2 + delta * delta * self.count * n / total;
        self.mean += delta * n / total;
        self.count = total;
    }

    /// What rewards are divided by: the standard deviation of the returns seen (1 before two
    /// have been seen; never below 1e-3, so a run that has only seen zeros is not blown up).
    pub fn scale(&self) -> f64 {
        if self.count < 2.0 {
            return 1.0;
        }
        (self.m2 / self.count).sqrt().max(1e-3)
    }
}

/// One PPO update of `policy` on `rollouts`, with the KL term toward the frozen `reference`
/// (the whole algorithm, top to bottom). With `step.critic_only`, only the critic's loss is
/// applied. Stops with [`LearnError::NonFinite`] (stage `rl`: rollout and step for a reward,
/// update epoch and minibatch for a loss, gradient or parameter) at the first non-finite value;
/// the caller adds the iteration with [`LearnError::within`].
pub fn update(
    policy: &PolicyModel,
    reference: &PolicyModel,
    adam: &mut Adam,
    rollouts: &[Rollout],
    config: &RlConfig,
    step: UpdateStep,
) -> Result<UpdateStats, LearnError> {
    let UpdateStep {
        critic_only,
        seed,
        reward_scale,
    } = step;
    if config.update_epochs == 0 {
        return Err(LearnError::Data(
            "rl.update_epochs must be at least 1".into(),
        ));
    }
    let device: Device = policy.device();
    // 1. Advantages and returns per rollout.
    let mut flat = Vec::new();
    for (k, r) in rollouts.iter().enumerate() {
        for (t, s) in r.steps.iter().enumerate() {
            check_value(s.reward, NonFiniteKind::Value, "reward", || {
                TrainStep::new("rl", &[("rollout", k + 1), ("step", t + 1)])
            })?;
        }
        let rewards: Vec<f64> = r.steps.iter().map(|s| s.reward / reward_scale).collect();
        let values: Vec<f64> = r.steps.iter().map(|s| s.critic as f64).collect();
        let terminal = r.steps.last().is_some_and(|s| s.terminal);
        let (adv, ret) = match config.objective {
            Objective::Gae => gae(
                &rewards,
                &values,
                terminal,
                r.bootstrap as f64,
                config.gamma,
                config.gae_lambda,
            ),
            Objective::Literal => (
                rewards.clone(),
                gae(
                    &rewards,
                    &values,
                    terminal,
                    r.bootstrap as f64,
                    config.gamma,
                    1.0,
                )
                .1,
            ),
        };
        for (k, (a, g)) in adv.into_iter().zip(ret).enumerate() {
            flat.push(Flat {
                rollout: r,
                step: k,
                advantage: a,
                ret: g,
            });
        }
    }
    if flat.is_empty() {
        return Err(LearnError::Data("no rollout steps to learn from".into()));
    }
    let advantage_std = {
        let n = flat.len() as f64;
        let mean = flat.iter().map(|f| f.advantage).sum::<f64>() / n;
        let ss = flat
            .iter()
            .map(|f| (f.advantage - mean).powi(2))
            .sum::<f64>();
        let std = (ss / (n - 1.0).max(1.0)).sqrt();
        if config.normalize_advantages && config.objective == Objective::Gae && flat.len() > 1 {
            flat.iter_mut()
                .for_each(|f| f.advantage = (f.advantage - mean) / (std + 1e-8));
        }
        std
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut order: Vec<usize> = (0..flat.len()).collect();
    let (mut stats, mut n) = (UpdateStats::default(), 0.0);
    for epoch in 1..=config.update_epochs {
        order.shuffle(&mut rng);
        for (minibatch, chunk) in order.chunks(config.minibatch.max(2)).enumerate() {
            let mb: Vec<&Flat> = chunk.iter().map(|&i| &flat[i]).collect();
            let steps: Vec<_> = mb.iter().map(|f| &f.rollout.steps[f.step]).collect();
            let items: Vec<_> = mb
                .iter()
                .map(|f| (&f.rollout.steps[f.step].obs, f.rollout.instruction.as_ref()))
                .collect();
            let batch = Batch::new(&items, &device)?;
            let b = mb.len();
            let u = Tensor::from_vec(
                steps.iter().flat_map(|s| s.sample.u).collect::<Vec<f32>>(),
                (b, 4),
                &device,
            )?;
            let stop = Tensor::from_vec(
                steps
                    .iter()
                    .map(|s| if s.sample.stop { 1f32 } else { 0.0 })
                    .collect::<Vec<_>>(),
                b,
                &device,
            )?;
            let old_log_prob = Tensor::from_vec(
                steps.iter().map(|s| s.log_prob).collect::<Vec<_>>(),
                b,
                &device,
            )?;
            let adv = Tensor::from_vec(
                mb.iter().map(|f| f.advantage as f32).collect::<Vec<_>>(),
                b,
                &device,
            )?;
            let returns = Tensor::from_vec(
                mb.iter().map(|f| f.ret as f32).collect::<Vec<_>>(),
                b,
                &device,
            )?;
            let reference = reference.net.forward(&batch)?.dist;
            let reference = ActionDist {
                mean: reference.mean.detach(),
                log_std: reference.log_std.detach(),
                stop_logit: reference.stop_logit.detach(),
            };
            // 2. The new policy's log-probs of the rollout's actions.
            let out = policy.net.forward(&batch)?;
            let log_ratio = (out.dist.log_prob(&u, &stop)? - &old_log_prob)?;
            // 3. Clipped surrogate, KL to the reference policy, critic regression, entropy.
            let (policy_loss, clip_fraction) = clipped_surrogate(&log_ratio, &adv, config.clip)?;
            let kl_ref = out.dist.kl(&reference)?.mean_all()?;
            let critic = if critic_only || config.detach_critic {
                policy.net.critic_of(&out.backbone.features.detach())?
            } else {
                out.critic.clone()
            };
            let value_loss = ((&critic - &returns)?.sqr()?.mean_all()? * 0.5)?;
            let entropy = out.dist.entropy()?.mean_all()?;
            let critic_loss = (&value_loss * config.value_coef)?;
            let actor_loss =
                ((&policy_loss + (&kl_ref * config.beta)?)? - (&entropy * config.entropy_coef)?)?;
            let loss = if critic_only {
                critic_loss.clone()
            } else {
                (&actor_loss + &critic_loss)?
            };
            let s = |t: &Tensor| -> Result<f64, LearnError> { Ok(t.to_scalar::<f32>()? as f64) };
            // Diagnostics: how hard the actor's and the critic's terms pull on the shared
            // weights, measured apart on each update's first minibatch (before any step).
            let at = || TrainStep::new("rl", &[("epoch", epoch), ("minibatch", minibatch + 1)]);
            // (A non-finite loss is left to `optimise`, which names it.)
            if epoch == 1 && minibatch == 0 && !critic_only && s(&loss)?.is_finite() {
                stats.actor_grad_norm = grad_norm_alone(adam, &actor_loss, at)?;
                stats.critic_grad_norm = grad_norm_alone(adam, &critic_loss, at)?;
            }
            // 4. One clipped Adam step (refused when anything is non-finite).
            let grad_norm =
                optimise(adam, &loss, if critic_only { "critic" } else { "ppo" }, at)?.grad_norm;
            // Diagnostics: approx KL(old || new) = E[(r - 1) - log r] (Schulman's k3).
            let approx_kl = s(&((log_ratio.exp()? - 1.0)? - &log_ratio)?.mean_all()?)?;
            stats.policy_loss += s(&policy_loss)?;
            stats.kl_ref += s(&kl_ref)?;
            stats.approx_kl += approx_kl;
            stats.clip_fraction += clip_fraction;
            stats.entropy += s(&entropy)?;
            stats.value_loss += s(&value_loss)?;
            stats.grad_norm += grad_norm;
            n += 1.0;
        }
    }
    for v in [
        &mut stats.policy_loss,
        &mut stats.kl_ref,
        &mut stats.approx_kl,
        &mut stats.clip_fraction,
        &mut stats.entropy,
        &mut stats.value_loss,
        &mut stats.grad_norm,
    ] {
        *v /= n;
    }
    stats.advantage_std = advantage_std;
    Ok(stats)
}

/// What the rollouts scored: the first of [`rl_columns`].
const RL_OUTCOME_COLUMNS: [&str; 9] = [
    "reward",
    "reward_verifier",
    "reward_value",
    "reward_success",
    "reward_collision",
    "reward_miss",
    "reward_progress",
    "episode_length",
    "train_sr",
];
/// What the update measured, the validation, the asynchronous figures: the last of [`rl_columns`].
const RL_UPDATE_COLUMNS: [&str; 15] = [
    "policy_loss",
    "kl",
    "approx_kl",
    "clip_fraction",
    "entropy",
    "value_loss",
    "grad_norm",
    "actor_grad_norm",
    "critic_grad_norm",
    // Of the GAE advantages before normalisation.
    "advantage_std",
    // What the rewards were divided by (1 without rl.scale_returns).
    "return_scale",
    "val_sr",
    "val_spl",
    // Asynchronous runs only: how many versions older than the updated policy the batch was,
    // and how many rollouts were dropped as too old before it.
    "staleness",
    "dropped_rollouts",
];

/// The columns of RL's `curves.csv`: the rollouts' outcomes, their diagnostics
/// ([`crate::diagnostics::DIAGNOSTIC_COLUMNS`]), the update's figures.
pub fn rl_columns() -> Vec<&'static str> {
    [
        &RL_OUTCOME_COLUMNS[..],
        &crate::diagnostics::DIAGNOSTIC_COLUMNS,
        &RL_UPDATE_COLUMNS,
    ]
    .concat()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learned::policy_row;
    use crate::rollout::RolloutStep;
    use crate::synthetic::synthetic_trajectories;
    use crate::verifier::RewardTerms;

    /// Rollouts of `policy` on synthetic observations, with the policy's own log-probs.
    fn rollouts(policy: &PolicyModel) -> Vec<Rollout> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        synthetic_trajectories(3, 5, 7)
            .into_iter()
            .map(|t| {
                let steps = t
                    .steps
                    .iter()
                    .enumerate()
                    .map(|(k, s)| {
                        let (row, critic) = policy_row(policy, &s.obs, &t.instruction).unwrap();
                        let sample = row.sample(&mut rng);
                        RolloutStep {
                            obs: s.obs.clone(),
                            sample,
                            log_prob: row.log_prob(&sample) as f32,
                            critic,
                            terms: RewardTerms::default(),
                            reward: if sample.u[0] > 0.0 { 1.0 } else { -1.0 },
                            terminal: k == 4,
                        }
                    })
                    .collect();
                Rollout {
                    instruction: t.instruction.clone(),
                    steps,
                    bootstrap: 0.0,
                    result: t.result.clone(),
                    timing: Default::default(),
                }
            })
            .collect()
    }

    #[test]
    fn the_first_minibatch_sees_ratio_one_and_zero_kl() {
        let policy = PolicyModel::new(Default::default(), 4, &Device::Cpu).unwrap();
        let config = RlConfig {
            update_epochs: 1,
            minibatch: 64,
            adam: AdamConfig {
                lr: 0.0,
                ..Default::default()
            },
            ..Default::default()
        };
        let mut adam = Adam::new(&policy.varmap, config.adam).unwrap();
        let s = update(
            &policy,
            &policy.duplicate().unwrap(),
            &mut adam,
            &rollouts(&policy),
            &config,
            UpdateStep::new(0),
        )
        .unwrap();
        assert!(
            s.approx_kl.abs() < 1e-5 && s.clip_fraction == 0.0 && s.kl_ref.abs() < 1e-5,
            "{s:?}"
        );
    }

    #[test]
    fn return_moments_match_a_hand_computed_case_in_any_batching() {
        let policy = PolicyModel::new(Default::default(), 4, &Device::Cpu).unwrap();
        let mut data = rollouts(&policy);
        data.truncate(1);
        data[0].steps.truncate(3);
        for (s, r) in data[0].steps.iter_mut().zip([1.0, 0.0, 2.0]) {
            s.reward = r;
        }
        // gamma 0.5: returns-to-go 2, 0 + 0.5 * 2 = 1, 1 + 0.5 * 1 = 1.5; mean 1.5, m2 0.5.
        let mut m = ReturnMoments::default();
        assert_eq!(m.scale(), 1.0, "nothing seen yet");
        m.observe(&data, 0.5);
        assert_eq!((m.count, m.mean, m.m2), (3.0, 1.5, 0.5));
        assert!((m.scale() - (0.5f64 / 3.0).sqrt()).abs() < 1e-12);
        // Two batches at once, or one after the other: the same moments.
        let all = rollouts(&policy);
        let mut once = ReturnMoments::default();
        once.observe(&all, 0.9);
        let mut twice = ReturnMoments::default();
        twice.observe(&all[..1], 0.9);
        twice.observe(&all[1..], 0.9);
        assert!(
            (once.mean - twice.mean).abs() < 1e-12 && (once.m2 - twice.m2).abs() < 1e-9,
            "{once:?} {twice:?}"
        );
    }

    #[test]
    fn scaled_rewards_update_as_the_unscaled_ones() {
        // Rewards 4r divided by 4 are r exactly: the same advantages, returns and statistics.
        let policy = PolicyModel::new(Default::default(), 4, &Device::Cpu).unwrap();
        let data = rollouts(&policy);
        let mut scaled = rollouts(&policy);
        scaled
            .iter_mut()
            .flat_map(|r| r.steps.iter_mut())
            .for_each(|s| s.reward *= 4.0);
        let config = RlConfig {
            update_epochs: 1,
            ..Default::default()
        };
        let run = |data: &[Rollout], reward_scale: f64| {
            let p = policy.duplicate().unwrap();
            let mut adam = Adam::new(&p.varmap, config.adam).unwrap();
            let step = UpdateStep {
                reward_scale,
                ..UpdateStep::new(0)
            };
            update(&p, &policy, &mut adam, data, &config, step).unwrap()
        };
        let (a, b, c) = (run(&data, 1.0), run(&scaled, 4.0), run(&scaled, 1.0));
        assert_eq!(
            (a.value_loss, a.policy_loss, a.advantage_std),
            (b.value_loss, b.policy_loss, b.advantage_std)
        );
        assert!(
            c.value_loss > a.value_loss,
            "unscaled 4r regresses larger targets: {} vs {}",
            c.value_loss,
            a.value_loss
        );
    }

    #[test]
    fn updates_raise_the_probability_of_rewarded_actions() {
        let policy = PolicyModel::new(Default::default(), 4, &Device::Cpu).unwrap();
        let data = rollouts(&policy);
        let config = RlConfig {
            update_epochs: 4,
            minibatch: 64,
            beta: 0.0,
            adam: AdamConfig {
                lr: 1e-3,
                ..Default::default()
            },
            ..Default::default()
        };
        let mut adam = Adam::new(&policy.varmap, config.adam).unwrap();
        update(
            &policy,
            &policy.duplicate().unwrap(),
            &mut adam,
            &data,
            &config,
            UpdateStep::new(0),
        )
        .unwrap();
        // Sum over steps of sign(reward) * (new log-prob - old log-prob) must be positive.
        let mut gain = 0.0;
        for r in &data {
            for s in &r.steps {
                let (row, _) = policy_row(&policy, &s.obs, &r.instruction).unwrap();
                gain += s.reward.signum() * (row.log_prob(&s.sample) - s.log_prob as f64);
            }
        }
        assert!(gain > 0.0, "{gain}");
    }

    #[test]
    fn critic_warmup_leaves_the_policy_alone() {
        let policy = PolicyModel::new(Default::default(), 4, &Device::Cpu).unwrap();
        let data = rollouts(&policy);
        let config = RlConfig {
            update_epochs: 3,
            adam: AdamConfig {
                lr: 1e-2,
                ..Default::default()
            },
            ..Default::default()
        };
        let mut adam = Adam::new(&policy.varmap, config.adam).unwrap();
        let probe =
            |p: &PolicyModel| policy_row(p, &data[0].steps[0].obs, &data[0].instruction).unwrap();
        let (before, critic_before) = probe(&policy);
        update(
            &policy,
            &policy.duplicate().unwrap(),
            &mut adam,
            &data,
            &config,
            UpdateStep {
                critic_only: true,
                ..UpdateStep::new(0)
            },
        )
        .unwrap();
        let (after, critic_after) = probe(&policy);
        assert_eq!(before, after);
        assert_ne!(critic_before, critic_after);
    }

    #[test]
    fn gae_matches_hand_computation() {
        // Two steps, terminal: delta1 = 1 - 0.5 = 0.5; delta0 = 0 + 0.9 * 0.5 - 0.2 = 0.25;
        // A1 = 0.5; A0 = 0.25 + 0.9 * 0.8 * 0.5 = 0.61.
        let (a, r) = gae(&[0.0, 1.0], &[0.2, 0.5], true, 99.0, 0.9, 0.8);
        assert!((a[1] - 0.5).abs() < 1e-12 && (a[0] - 0.61).abs() < 1e-12);
        assert!((r[0] - 0.81).abs() < 1e-12);
        // Cut short: the bootstrap value enters the last delta.
        let (a, _) = gae(&[1.0], &[0.0], false, 2.0, 0.5, 1.0);
        assert!((a[0] - 2.0).abs() < 1e-12);
    }

    #[test]
    fn clipped_surrogate_matches_hand_values() {
        let d = Device::Cpu;
        // ratios 1.5, 0.5, 1.1 with advantages +1, +1, -2 and clip 0.2:
        // sample 0: max(-1.5, -1.2) = -1.2 (clipped); sample 1: max(-0.5, -0.8) = -0.5;
        // sample 2: max(2.2, 2.2) = 2.2. Mean = 0.5 / 3. Clipped: samples 0 and 1 (|r - 1| > 0.2).
        let lr = Tensor::new(&[1.5f32.ln(), 0.5f32.ln(), 1.1f32.ln()], &d).unwrap();
        let adv = Tensor::new(&[1f32, 1.0, -2.0], &d).unwrap();
        let (loss, frac) = clipped_surrogate(&lr, &adv, 0.2).unwrap();
        assert!((loss.to_scalar::<f32>().unwrap() as f64 - 0.5 / 3.0).abs() < 1e-5);
        assert!((frac - 2.0 / 3.0).abs() < 1e-6);
    }

    #[test]
    fn the_literal_objective_uses_the_step_rewards_as_advantages() {
        let policy = PolicyModel::new(Default::default(), 4, &Device::Cpu).unwrap();
        let data = rollouts(&policy);
        let config = RlConfig {
            objective: Objective::Literal,
            update_epochs: 1,
            adam: AdamConfig {
                lr: 0.0,
                ..Default::default()
            },
            ..Default::default()
        };
        let mut adam = Adam::new(&policy.varmap, config.adam).unwrap();
        // At ratio 1 the clipped surrogate is -mean(A); literal A = R_t (not normalised).
        let s = update(
            &policy,
            &policy.duplicate().unwrap(),
            &mut adam,
            &data,
            &config,
            UpdateStep::new(0),
        )
        .unwrap();
        let rewards: Vec<f64> = data
            .iter()
            .flat_map(|r| r.steps.iter().map(|s| s.reward))
            .collect();
        let want = -rewards.iter().sum::<f64>() / rewards.len() as f64;
        assert!(
            (s.policy_loss - want).abs() < 1e-5,
            "{} vs {want}",
            s.policy_loss
        );
    }

    #[test]
    fn a_detached_critic_pulls_only_on_its_head() {
        let run = |detach_critic| {
            let policy = PolicyModel::new(Default::default(), 4, &Device::Cpu).unwrap();
            let data = rollouts(&policy);
            let reference = policy.duplicate().unwrap();
            let mut adam = Adam::new(&policy.varmap, AdamConfig::default()).unwrap();
            let config = RlConfig {
                detach_critic,
                ..RlConfig::default()
            };
            update(
                &policy,
                &reference,
                &mut adam,
                &data,
                &config,
                UpdateStep::new(0),
            )
            .unwrap()
        };
        let (attached, detached) = (run(false), run(true));
        assert!(
            detached.critic_grad_norm > 0.0
                && detached.critic_grad_norm < attached.critic_grad_norm,
            "{detached:?} vs {attached:?}"
        );
        assert_eq!(detached.actor_grad_norm, attached.actor_grad_norm);
    }

    #[test]
    fn a_non_finite_loss_stops_the_update_naming_stage_step_and_tensor() {
        let policy = PolicyModel::new(Default::default(), 4, &Device::Cpu).unwrap();
        let data = rollouts(&policy);
        let reference = policy.duplicate().unwrap();
        let var = policy.varmap.data().lock().unwrap()["log_std"].clone();
        var.set(&(var.as_tensor() * f64::NAN).unwrap()).unwrap();
        let mut adam = Adam::new(&policy.varmap, AdamConfig::default()).unwrap();
        let e = update(
            &policy,
            &reference,
            &mut adam,
            &data,
            &RlConfig::default(),
            UpdateStep::new(0),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("rl") && e.contains("epoch 1, minibatch 1") && e.contains("loss `ppo`"),
            "{e}"
        );
        assert_eq!(adam.steps(), 0);
        // An infinite reward (r_level = inf on identical features) is named before any update.
        let policy = PolicyModel::new(Default::default(), 4, &Device::Cpu).unwrap();
        let mut data = rollouts(&policy);
        data[1].steps[2].reward = f64::INFINITY;
        let mut adam = Adam::new(&policy.varmap, AdamConfig::default()).unwrap();
        let e = update(
            &policy,
            &reference,
            &mut adam,
            &data,
            &RlConfig::default(),
            UpdateStep::new(0),
        )
        .unwrap_err()
        .within("iteration", 7)
        .to_string();
        assert!(e.starts_with("rl training stopped at iteration 7, rollout 2, step 3: value `reward` is not finite (inf)"), "{e}");
    }
}
