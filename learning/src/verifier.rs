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
//! Each term has a weight; the reward of a step is the weighted sum.

use std::collections::HashMap;

use openvln_nn::features::{InstructionFeatures, ObsFeatures};
use openvln_nn::policy::PolicyModel;
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::samples::Trajectory;

/// Reward weights and the verifier cap (defaults and ranges documented per field; checked by
/// `RlConfig::check`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardConfig {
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
    /// Compare features after removing the mean expert feature (default true; see
    /// [`ExpertReferences`]). False is the literal cosine of the raw features.
    pub center_features: bool,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            r_level: 5.0,
            verifier_weight: 0.2,
            value_weight: 5.0,
            success_bonus: 5.0,
            collision_penalty: 2.0,
            center_features: true,
        }
    }
}

/// The unweighted terms of one step's reward.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct RewardTerms {
    pub verifier: f64,
    pub value: f64,
    pub success: f64,
    pub collision: f64,
}

impl RewardTerms {
    pub fn total(&self, c: &RewardConfig) -> f64 {
        c.verifier_weight * self.verifier
            + c.value_weight * self.value
            + c.success_bonus * self.success
            - c.collision_penalty * self.collision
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

/// How a step ended, as the verifier scores it.
#[derive(Debug, Clone, Copy)]
pub struct StepEnd<'a> {
    pub episode: &'a str,
    /// Where the UAV was when it chose the step (the reference waypoint is picked from there).
    pub position: [f64; 3],
    /// V of the state the step left.
    pub value_before: f64,
    /// The episode ended in a terminal state (nothing follows: V after is 0).
    pub terminal: bool,
    pub success: bool,
    pub collided: bool,
}

/// One step as a rollout asks for its reward: how it ended and the state it reached (whose
/// frozen features and value the verifier needs).
#[derive(Debug, Clone, Copy)]
pub struct StepInput<'a> {
    pub end: StepEnd<'a>,
    /// Network inputs of the state reached.
    pub next: &'a ObsFeatures,
    pub instruction: &'a InstructionFeatures,
}

/// A scored step: the unweighted terms, their weighted sum and V of the state reached.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scored {
    pub terms: RewardTerms,
    pub reward: f64,
    pub value_next: f64,
}

/// The verifier's score of `step`, given the frozen features and value of the state reached.
pub fn score(
    experts: &ExpertReferences,
    rewards: &RewardConfig,
    gamma: f64,
    step: &StepEnd,
    f_next: &[f32],
    value_next: f64,
) -> Result<Scored, LearnError> {
    let expert = experts.episodes.get(step.episode).ok_or_else(|| {
        LearnError::Data(format!("no expert reference for episode {}", step.episode))
    })?;
    let waypoint = reference_waypoint(&expert.positions, &step.position);
    let (fs, fw) = (
        experts.prepare(f_next, rewards),
        experts.prepare(&expert.features[waypoint], rewards),
    );
    let outcome = StepOutcome {
        f_next: &fs,
        f_waypoint: &fw,
        value_before: step.value_before,
        value_after: if step.terminal { 0.0 } else { value_next },
        success: step.success,
        collided: step.collided,
    };
    let terms = step_terms(&outcome, gamma, rewards);
    Ok(Scored {
        terms,
        reward: terms.total(rewards),
        value_next,
    })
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
}
