//! Stage 3, the reward verifier and the other reward terms of RL fine-tuning.
//!
//! - **Verifier** (the paper's): R = min(r_level, 1 / (1 - cos(F_s, F_w))). F_s are the frozen
//!   encoder's features (the reference policy's backbone: images + instruction + state) of the
//!   state reached; F_w the same features of the ground-truth waypoint's view, i.e. the expert's
//!   recorded observation at the reference waypoint the expert would fly to from where the UAV
//!   was. `r_level` is 5 by default; 1, 3 and infinity (no cap) are the ablation.
//! - **Value progress**: gamma V(s_t+1) - V(s_t), the paper's Eq. 1 read as a dense reward, in
//!   potential-based shaping form (with the discount, so it cannot change which policy is optimal;
//!   it only makes progress visible at every step).
//! - **Outcome**: a success bonus at the end of a successful episode and a collision penalty.
//!
//! Each term has a weight; the reward of a step is the weighted sum. Which terms are paid is the
//! [`RewardArm`]: the paper's as written ([`RewardArm::Literal`], the default) pays the verifier's
//! score at every step, so a policy that hovers near the goal earns more than one that stops
//! there. The other arms keep the optimum at stopping at the goal: every dense term is a
//! potential difference gamma * Phi(s') - Phi(s) (Ng et al. 1999), Phi of a terminal state 0,
//! and every failed end (a STOP outside the radius, out of bounds, stuck, or the time limit,
//! which is terminal in these arms) costs its distance to the target.

use std::collections::HashMap;

use openvln_measures::{PathLength, distance};
use openvln_nn::features::{InstructionFeatures, ObsFeatures};
use openvln_nn::policy::PolicyModel;
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::samples::Trajectory;

/// Which reward a rollout is paid (see the module's documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardArm {
    /// The paper's reward as written: the verifier's score at every step, value progress, the
    /// success bonus and the collision penalty; a rollout cut at its step limit is bootstrapped.
    #[default]
    Literal,
    /// The verifier as a potential: Phi = S, the verifier's score of the state reached against a
    /// reference waypoint that only moves forward (picked from the state reached, never behind
    /// the previous one); value progress; the terminal terms.
    Potential,
    /// Only the terminal terms: the success bonus, the miss and collision penalties.
    Outcome,
    /// An oracle potential, Phi = minus the distance left along the expert's path over the path's
    /// length (from where the UAV is, through the forward-only reference waypoint); the terminal
    /// terms. Not a method: the upper bound any dense term can hope for, since it reads the
    /// ground truth.
    Oracle,
}

impl RewardArm {
    /// Every arm but the literal one: terminal time limit, miss penalty, potential terms.
    pub fn keeps_the_optimum(self) -> bool {
        self != RewardArm::Literal
    }
}

/// Reward weights and the verifier cap (defaults and ranges documented per field; checked by
/// `RlConfig::check`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardConfig {
    /// Which reward is paid: `literal` (default), `potential`, `outcome` or `oracle`.
    pub arm: RewardArm,
    /// Cap of the verifier reward (default 5; the ablation uses 1, 3 and `inf`). Range > 0,
    /// `inf` allowed (no cap).
    pub r_level: f64,
    /// Weight of the verifier term (default 0.2: one capped step is worth as much as the success
    /// bonus / 5). Finite and >= 0.
    pub verifier_weight: f64,
    /// Weight of the value-progress term (default 5: a full expert trajectory gains about 1 in
    /// value). Finite and >= 0.
    pub value_weight: f64,
    /// Reward at the end of a successful episode (default 5). Finite and >= 0.
    pub success_bonus: f64,
    /// Penalty when the UAV collides (default 2). Finite and >= 0.
    pub collision_penalty: f64,
    /// Penalty per 100 m between the UAV and the target at a failed end other than a collision
    /// (default 2: a STOP 100 m short costs as much as a crash). Every arm but `literal`.
    /// Finite and >= 0.
    pub miss_penalty: f64,
    /// Weight of the oracle arm's potential (default 5, as value progress: a whole expert path
    /// gains 1). Finite and >= 0.
    pub progress_weight: f64,
    /// Compare features after removing the mean expert feature (default true; see
    /// [`ExpertReferences`]). False is the literal cosine of the raw features.
    pub center_features: bool,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            arm: RewardArm::Literal,
            r_level: 5.0,
            verifier_weight: 0.2,
            value_weight: 5.0,
            success_bonus: 5.0,
            collision_penalty: 2.0,
            miss_penalty: 2.0,
            progress_weight: 5.0,
            center_features: true,
        }
    }
}

/// The unweighted terms of one step's reward.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct RewardTerms {
    /// The verifier's score (literal arm) or its potential difference (potential arm).
    pub verifier: f64,
    pub value: f64,
    pub success: f64,
    pub collision: f64,
    /// Distance to the target over 100 m at a failed end (0 otherwise).
    pub miss: f64,
    /// The oracle potential's difference.
    pub progress: f64,
}

impl RewardTerms {
    pub fn total(&self, c: &RewardConfig) -> f64 {
        c.verifier_weight * self.verifier
            + c.value_weight * self.value
            + c.success_bonus * self.success
            - c.collision_penalty * self.collision
            - c.miss_penalty * self.miss
            + c.progress_weight * self.progress
    }
}

pub fn cosine(a: &[f32], b: &[f32]) -> f64 {
    let (mut ab, mut aa, mut bb) = (0f64, 0f64, 0f64);
    for (x, y) in a.iter().zip(b) {
        ab += (*x as f64) * (*y as f64);
        aa += (*x as f64).powi(2);
        bb += (*y as f64).powi(2);
    }
    ab / (aa.sqrt() * bb.sqrt()).max(1e-12)
}

/// min(r_level, 1 / (1 - cos(F_s, F_w))). Identical features give `r_level` (infinity if uncapped).
pub fn verifier_reward(state_features: &[f32], waypoint_features: &[f32], r_level: f64) -> f64 {
    let gap = 1.0 - cosine(state_features, waypoint_features);
    if gap <= 0.0 {
        r_level
    } else {
        (1.0 / gap).min(r_level)
    }
}

/// The reference waypoint for a UAV at `position`: the expert state after the one nearest to it.
pub fn reference_waypoint(expert_positions: &[[f64; 3]], position: &[f64; 3]) -> usize {
    let d = |p: &[f64; 3]| (0..3).map(|i| (p[i] - position[i]).powi(2)).sum::<f64>();
    let nearest = (0..expert_positions.len())
        .min_by(|&a, &b| d(&expert_positions[a]).total_cmp(&d(&expert_positions[b])))
        .unwrap_or(0);
    (nearest + 1).min(expert_positions.len().saturating_sub(1))
}

/// The forward-only reference waypoint at `position`: the waypoint after the nearest expert
/// state, never behind `previous`.
pub fn forward_waypoint(
    expert_positions: &[[f64; 3]],
    position: &[f64; 3],
    previous: usize,
) -> usize {
    let last = expert_positions.len().saturating_sub(1);
    reference_waypoint(expert_positions, position).max(previous.min(last))
}

/// The distance left along `path` from `position` through waypoint `k`: straight to it, then
/// along the path to its end.
pub fn distance_left(path: &[[f64; 3]], position: &[f64; 3], k: usize) -> f64 {
    let Some(first) = path.get(k) else {
        return 0.0;
    };
    distance(*position, *first) + PathLength::compute(&path[k..])
}

/// What one step's reward is computed from.
#[derive(Debug, Clone, Copy)]
pub struct StepOutcome<'a> {
    /// Frozen features of the state reached.
    pub f_next: &'a [f32],
    /// Frozen features of the reference waypoint.
    pub f_waypoint: &'a [f32],
    pub value_before: f64,
    /// V of the state reached (0 after a terminal step: nothing follows it).
    pub value_after: f64,
    pub success: bool,
    pub collided: bool,
}

/// The unweighted terms of one step; `gamma` is the RL discount of the shaping term.
pub fn step_terms(o: &StepOutcome, gamma: f64, config: &RewardConfig) -> RewardTerms {
    let (success, collided) = (o.success, o.collided);
    RewardTerms {
        verifier: verifier_reward(o.f_next, o.f_waypoint, config.r_level),
        value: gamma * o.value_after - o.value_before,
        success: if success { 1.0 } else { 0.0 },
        collision: if collided { 1.0 } else { 0.0 },
        ..RewardTerms::default()
    }
}

/// The expert's trajectory of an episode, as the verifier sees it.
#[derive(Debug, Clone)]
pub struct ExpertReference {
    pub positions: Vec<[f64; 3]>,
    /// Frozen-encoder features of the expert's observation at each step.
    pub features: Vec<Vec<f32>>,
}

/// The verifier's view of the expert data: a reference per episode, and the mean expert feature.
#[derive(Debug, Clone)]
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
    expert_references_with(trajectories, |t| {
        Ok(crate::value::trajectory_features(encoder, t, &device)?.to_vec2::<f32>()?)
    })
}

/// Expert references of `trajectories`, their frozen features per step from `features_of`
/// (in-process, [`expert_references`]; the verifier service asks the value service).
pub fn expert_references_with(
    trajectories: &[Trajectory],
    mut features_of: impl FnMut(&Trajectory) -> Result<Vec<Vec<f32>>, LearnError>,
) -> Result<ExpertReferences, LearnError> {
    let mut sum: Vec<f64> = Vec::new();
    let mut n = 0usize;
    let mut episodes = HashMap::new();
    // Summed in trajectory order (not map order) so the mean is the same bits in every run.
    for t in trajectories.iter().filter(|t| !t.steps.is_empty()) {
        let features = features_of(t)?;
        if features.len() != t.steps.len() {
            return Err(LearnError::Data(format!(
                "expert {}: {} feature rows for {} steps",
                t.spec.id,
                features.len(),
                t.steps.len()
            )));
        }
        for f in &features {
            if sum.is_empty() {
                sum = vec![0f64; f.len()];
            }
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

pub use openvln_schemas::StepEnd;

/// What a rollout carries from one scored state to the next.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Carried {
    /// V of the state (frozen encoder, value head).
    pub value: f64,
    /// The arm's potential Phi of the state (0 in the literal and outcome arms).
    pub potential: f64,
    /// The forward-only reference waypoint of the state.
    pub reference: usize,
}

/// A flown rollout as its rewards are asked for, once it has ended (nothing it flies depends on
/// them): how each step ended and the network inputs of every state.
#[derive(Debug, Clone, Copy)]
pub struct Flown<'a> {
    pub episode: &'a str,
    /// Where the UAV started.
    pub start: [f64; 3],
    /// The first state, then the state each step reached: `steps.len() + 1`.
    pub observations: &'a [&'a ObsFeatures],
    pub instruction: &'a InstructionFeatures,
    pub steps: &'a [StepEnd],
}

/// A scored step: the unweighted terms, their weighted sum, and whether the reward treats the
/// state reached as terminal (no bootstrap).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scored {
    pub terms: RewardTerms,
    pub reward: f64,
    pub terminal: bool,
}

/// Every step of a rollout of `episode` from `start`, scored in order, given the frozen features
/// and values of its states (`features[0]` of the first, `features[t + 1]` of the state step `t`
/// reached): each step carries V, the potential and the reference waypoint from the one before.
#[allow(clippy::too_many_arguments)]
pub fn score_episode(
    experts: &ExpertReferences,
    rewards: &RewardConfig,
    gamma: f64,
    episode: &str,
    start: [f64; 3],
    steps: &[StepEnd],
    features: &[Vec<f32>],
    values: &[f32],
) -> Result<Vec<Scored>, LearnError> {
    if features.len() != steps.len() + 1 || values.len() != features.len() {
        return Err(LearnError::Data(format!(
            "episode {episode}: {} features and {} values for {} steps (one more of each wanted)",
            features.len(),
            values.len(),
            steps.len()
        )));
    }
    let expert = experts
        .episodes
        .get(episode)
        .ok_or_else(|| LearnError::Data(format!("no expert reference for episode {episode}")))?;
    let scorer = Scorer {
        experts,
        rewards,
        gamma,
        expert,
        length: PathLength::compute(&expert.positions),
    };
    let mut before = scorer.start(start, &features[0], values[0] as f64);
    let mut from = start;
    let mut scored = Vec::with_capacity(steps.len());
    for (t, step) in steps.iter().enumerate() {
        let (s, next) = scorer.step(&before, from, step, &features[t + 1], values[t + 1] as f64);
        (before, from) = (next, step.reached);
        scored.push(s);
    }
    Ok(scored)
}

/// What one episode's steps are scored against: its expert reference (and that path's length).
struct Scorer<'a> {
    experts: &'a ExpertReferences,
    rewards: &'a RewardConfig,
    gamma: f64,
    expert: &'a ExpertReference,
    length: f64,
}

impl Scorer<'_> {
    /// The episode's first state as the rewards carry it (its V, potential and reference
    /// waypoint), given its frozen features and value; `position` is where the UAV starts.
    fn start(&self, position: [f64; 3], f: &[f32], value: f64) -> Carried {
        let reference = forward_waypoint(&self.expert.positions, &position, 0);
        Carried {
            value,
            potential: self.potential(&position, reference, f),
            reference,
        }
    }

    /// Phi of the arm at a state at `position` with reference waypoint `k` and frozen features
    /// `f`.
    fn potential(&self, position: &[f64; 3], k: usize, f: &[f32]) -> f64 {
        let (experts, expert, rewards) = (self.experts, self.expert, self.rewards);
        match rewards.arm {
            RewardArm::Literal | RewardArm::Outcome => 0.0,
            RewardArm::Potential => verifier_reward(
                &experts.prepare(f, rewards),
                &experts.prepare(&expert.features[k], rewards),
                rewards.r_level,
            ),
            RewardArm::Oracle => {
                -distance_left(&expert.positions, position, k) / self.length.max(1.0)
            }
        }
    }

    /// The score of `step`, chosen at `from` and carrying `before` from the state it left, given
    /// the frozen features and value of the state reached, and what the state reached carries.
    fn step(
        &self,
        before: &Carried,
        from: [f64; 3],
        step: &StepEnd,
        f_next: &[f32],
        value_next: f64,
    ) -> (Scored, Carried) {
        let (experts, expert, rewards, gamma) =
            (self.experts, self.expert, self.rewards, self.gamma);
        if !rewards.arm.keeps_the_optimum() {
            let waypoint = reference_waypoint(&expert.positions, &from);
            let (fs, fw) = (
                experts.prepare(f_next, rewards),
                experts.prepare(&expert.features[waypoint], rewards),
            );
            let outcome = StepOutcome {
                f_next: &fs,
                f_waypoint: &fw,
                value_before: before.value,
                value_after: if step.terminal { 0.0 } else { value_next },
                success: step.success,
                collided: step.collided,
            };
            let terms = step_terms(&outcome, gamma, rewards);
            let scored = Scored {
                terms,
                reward: terms.total(rewards),
                terminal: step.terminal,
            };
            let next = Carried {
                value: value_next,
                ..Carried::default()
            };
            return (scored, next);
        }
        let terminal = step.terminal || step.time_limit;
        let reference = forward_waypoint(&expert.positions, &step.reached, before.reference);
        let phi = self.potential(&step.reached, reference, f_next);
        // Phi (and V) of a terminal state is 0, so the dense terms of an episode sum to -Phi(s_0)
        // whatever the policy does: they move credit in time but cannot change the optimum.
        let after = |x: f64| if terminal { 0.0 } else { gamma * x };
        let shaped = after(phi) - before.potential;
        let failed = terminal && !step.success && !step.collided;
        let (verifier, value, progress) = match rewards.arm {
            RewardArm::Potential => (shaped, after(value_next) - before.value, 0.0),
            RewardArm::Oracle => (0.0, 0.0, shaped),
            RewardArm::Literal | RewardArm::Outcome => (0.0, 0.0, 0.0),
        };
        let terms = RewardTerms {
            verifier,
            value,
            success: if step.success { 1.0 } else { 0.0 },
            collision: if step.collided { 1.0 } else { 0.0 },
            miss: if failed { step.distance / 100.0 } else { 0.0 },
            progress,
        };
        let scored = Scored {
            terms,
            reward: terms.total(rewards),
            terminal,
        };
        let next = Carried {
            value: value_next,
            potential: phi,
            reference,
        };
        (scored, next)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn verifier_follows_the_formula_and_its_cap() {
        // cos = 0.5 -> 1 / 0.5 = 2.
        let a = [1.0f32, 0.0];
        let b = [0.5f32, 0.75f32.sqrt()];
        assert!((verifier_reward(&a, &b, 5.0) - 2.0).abs() < 1e-6);
        assert_eq!(verifier_reward(&a, &b, 1.0), 1.0, "capped at r_level 1");
        // Orthogonal -> 1; opposite -> 0.5.
        assert!((verifier_reward(&a, &[0.0, 1.0], 5.0) - 1.0).abs() < 1e-9);
        assert!((verifier_reward(&a, &[-1.0, 0.0], 5.0) - 0.5).abs() < 1e-9);
        // Identical: the cap, or infinity when uncapped; nearly identical and uncapped: large.
        assert_eq!(verifier_reward(&a, &a, 3.0), 3.0);
        assert_eq!(verifier_reward(&a, &a, f64::INFINITY), f64::INFINITY);
        let c = [1.0f32, 0.01];
        assert!(verifier_reward(&a, &c, f64::INFINITY) > 1000.0);
    }

    #[test]
    fn value_and_outcome_terms() {
        let c = RewardConfig::default();
        let o = StepOutcome {
            f_next: &[1.0],
            f_waypoint: &[1.0],
            value_before: 0.25,
            value_after: 0.5,
            success: true,
            collided: false,
        };
        let t = step_terms(&o, 0.9, &c);
        assert!((t.value - (0.9 * 0.5 - 0.25)).abs() < 1e-12);
        assert_eq!(t.success, 1.0);
        assert!((t.total(&c) - (0.2 * 5.0 + 5.0 * 0.2 + 5.0)).abs() < 1e-12);
        let crash = StepOutcome {
            f_next: &[1.0, 0.0],
            f_waypoint: &[0.0, 1.0],
            value_before: 0.5,
            value_after: 0.4,
            success: false,
            collided: true,
        };
        assert!(
            (step_terms(&crash, 1.0, &c).total(&c) - (0.2 * 1.0 - 5.0 * 0.1 - 2.0)).abs() < 1e-9
        );
    }

    #[test]
    fn the_waypoint_is_the_expert_state_after_the_nearest() {
        let path = [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [20.0, 0.0, 0.0]];
        assert_eq!(reference_waypoint(&path, &[1.0, 2.0, 0.0]), 1);
        assert_eq!(reference_waypoint(&path, &[11.0, 0.0, 0.0]), 2);
        assert_eq!(
            reference_waypoint(&path, &[50.0, 0.0, 0.0]),
            2,
            "clamped at the end"
        );
    }

    /// An expert flying along x to the target at x = 40, one step per 10 m; a state's frozen
    /// feature turns with x (so the expert's last view is the one at the target) and its value
    /// rises from 0 to 1 along the path.
    fn straight_expert() -> ExpertReferences {
        let positions: Vec<[f64; 3]> = (0..5).map(|k| [10.0 * k as f64, 0.0, 5.0]).collect();
        let features = positions.iter().map(feature).collect();
        ExpertReferences {
            episodes: HashMap::from([(
                "e".to_string(),
                ExpertReference {
                    positions,
                    features,
                },
            )]),
            mean: vec![0.0; 2],
        }
    }

    fn feature(p: &[f64; 3]) -> Vec<f32> {
        let a = (p[0] / 40.0).clamp(-1.0, 2.0) * std::f64::consts::FRAC_PI_2;
        vec![a.cos() as f32, a.sin() as f32]
    }

    fn value(p: &[f64; 3]) -> f64 {
        (p[0] / 40.0).clamp(0.0, 1.0)
    }

    /// How a flight ends: STOP at its last position (a success when within 5 m of x = 40), or
    /// the time limit.
    #[derive(Clone, Copy)]
    enum End {
        Stop,
        TimeLimit,
    }

    /// The discounted return of a flight from x = 0 through `reached` under `config`.
    fn flown(config: &RewardConfig, reached: &[[f64; 3]], end: End) -> f64 {
        let (gamma, experts) = (0.99, straight_expert());
        let start = [0.0, 0.0, 5.0];
        let steps: Vec<StepEnd> = reached
            .iter()
            .enumerate()
            .map(|(t, p)| {
                let last = t + 1 == reached.len();
                let distance = distance(*p, [40.0, 0.0, 5.0]);
                let stop = last && matches!(end, End::Stop);
                StepEnd {
                    reached: *p,
                    distance,
                    terminal: stop,
                    time_limit: last && matches!(end, End::TimeLimit),
                    success: stop && distance <= 5.0,
                    collided: false,
                }
            })
            .collect();
        let states: Vec<[f64; 3]> = std::iter::once(start)
            .chain(reached.iter().copied())
            .collect();
        let features: Vec<Vec<f32>> = states.iter().map(feature).collect();
        let values: Vec<f32> = states.iter().map(|p| value(p) as f32).collect();
        let scored = score_episode(
            &experts, config, gamma, "e", start, &steps, &features, &values,
        )
        .unwrap();
        let (mut ret, mut discount) = (0.0, 1.0);
        for (step, s) in steps.iter().zip(&scored) {
            let last = step.terminal || step.time_limit;
            assert_eq!(
                s.terminal,
                step.terminal || (last && config.arm.keeps_the_optimum())
            );
            ret += discount * s.reward;
            discount *= gamma;
        }
        ret
    }

    #[test]
    fn an_episode_needs_one_state_more_than_steps() {
        let c = arm(RewardArm::Potential);
        let e = score_episode(&straight_expert(), &c, 0.99, "e", [0.0; 3], &[], &[], &[]);
        assert!(
            e.unwrap_err()
                .to_string()
                .contains("0 features and 0 values for 0 steps")
        );
        let start = [0.0, 0.0, 5.0];
        let none = score_episode(
            &straight_expert(),
            &c,
            0.99,
            "e",
            start,
            &[],
            &[feature(&start)],
            &[0.0],
        );
        assert!(none.unwrap().is_empty());
    }

    fn arm(arm: RewardArm) -> RewardConfig {
        // The small preset's weights (configs/small.toml).
        RewardConfig {
            arm,
            verifier_weight: 0.1,
            success_bonus: 10.0,
            center_features: false,
            ..RewardConfig::default()
        }
    }

    fn line(xs: impl IntoIterator<Item = f64>) -> Vec<[f64; 3]> {
        xs.into_iter().map(|x| [x, 0.0, 5.0]).collect()
    }

    #[test]
    fn hovering_at_the_goal_pays_more_than_stopping_only_under_the_literal_reward() {
        let to_goal = line([10.0, 20.0, 30.0, 40.0]);
        let hover: Vec<_> = to_goal.iter().copied().chain(line([40.0; 56])).collect();
        let short = line([10.0, 20.0]);
        for a in [
            RewardArm::Literal,
            RewardArm::Potential,
            RewardArm::Outcome,
            RewardArm::Oracle,
        ] {
            let c = arm(a);
            let (stop, hover, short) = (
                flown(&c, &to_goal, End::Stop),
                flown(&c, &hover, End::TimeLimit),
                flown(&c, &short, End::Stop),
            );
            if a == RewardArm::Literal {
                // The finding: 56 steps of the capped verifier beat the success bonus.
                assert!(hover > stop, "{a:?}: hover {hover} vs stop {stop}");
            } else {
                assert!(stop > hover, "{a:?}: stop {stop} vs hover {hover}");
                assert!(stop > short, "{a:?}: stop {stop} vs stop short {short}");
                // 20 m short costs 0.2 x miss_penalty more than hovering at the goal.
                assert!(hover > short, "{a:?}: hover {hover} vs stop short {short}");
            }
        }
    }

    #[test]
    fn a_time_limit_is_terminal_and_a_miss_costs_its_distance() {
        let c = arm(RewardArm::Outcome);
        // Outcome only: the whole return is the miss at the end, 20 m / 100 m x 2.
        let r = flown(&c, &line([10.0, 20.0]), End::TimeLimit);
        assert!((r - 0.99 * -0.4).abs() < 1e-12, "{r}");
        let r = flown(&c, &line([10.0, 20.0, 30.0, 40.0]), End::Stop);
        assert!((r - 0.99f64.powi(3) * 10.0).abs() < 1e-12, "{r}");
    }

    #[test]
    fn the_forward_reference_never_goes_back() {
        let path = [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [20.0, 0.0, 0.0]];
        assert_eq!(forward_waypoint(&path, &[1.0, 0.0, 0.0], 0), 1);
        assert_eq!(
            forward_waypoint(&path, &[1.0, 0.0, 0.0], 2),
            2,
            "flown back"
        );
        assert_eq!(forward_waypoint(&path, &[1.0, 0.0, 0.0], 9), 2, "clamped");
        assert!((distance_left(&path, &[10.0, 5.0, 0.0], 1) - 5.0 - 10.0).abs() < 1e-12);
        assert!((distance_left(&path, &[10.0, 5.0, 0.0], 2) - 125f64.sqrt()).abs() < 1e-12);
        assert!((distance_left(&path, &[0.0, 0.0, 0.0], 0) - 20.0).abs() < 1e-12);
    }

    proptest::proptest! {
        /// Whatever is flown, the dense terms of a potential arm sum (discounted) to minus their
        /// potentials at the start: going back or circling cannot earn them.
        #[test]
        fn potential_terms_sum_to_minus_the_start_potential(
            xs in proptest::collection::vec((-20.0f64..60.0, -20.0f64..20.0), 1..40),
            stop in proptest::bool::ANY,
            oracle in proptest::bool::ANY,
        ) {
            let c = arm(if oracle { RewardArm::Oracle } else { RewardArm::Potential });
            let zero = RewardConfig { success_bonus: 0.0, miss_penalty: 0.0, ..c };
            let reached: Vec<[f64; 3]> = xs.iter().map(|&(x, y)| [x, y, 5.0]).collect();
            let r = flown(&zero, &reached, if stop { End::Stop } else { End::TimeLimit });
            let start = [0.0, 0.0, 5.0];
            let experts = straight_expert();
            let expert = &experts.episodes["e"];
            let scorer = Scorer {
                experts: &experts,
                rewards: &zero,
                gamma: 0.99,
                expert,
                length: PathLength::compute(&expert.positions),
            };
            let s0 = scorer.start(start, &feature(&start), value(&start));
            let expected = if oracle {
                -zero.progress_weight * s0.potential
            } else {
                -zero.verifier_weight * s0.potential - zero.value_weight * s0.value
            };
            proptest::prop_assert!((r - expected).abs() < 1e-9, "{} vs {}", r, expected);
        }
    }
}
