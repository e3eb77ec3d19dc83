//! What an iteration's rollouts say beyond their mean reward, for the RL curves: how the episodes
//! ended, whether the policy stops when it is near the target (stop precision: SR / OSR, and how
//! often it chose STOP at each distance from the target), how many successes the iteration's
//! steps bought, and how spread out the step rewards are.

use openvln_measures::distance;
use openvln_schemas::{EndReason, EpisodeResult, Vec3};

/// One rollout as the diagnostics read it.
pub struct RolloutView<'a> {
    pub result: &'a EpisodeResult,
    /// The target object's centre.
    pub target: Vec3,
    /// Each decision's reward and whether it was STOP (decision t was taken at
    /// `result.trajectory[t]`).
    pub steps: Vec<(f64, bool)>,
}

/// Distance bands of the STOP rate, in success radii: within it, one to three, beyond.
const BANDS: [(&str, f64, f64); 3] = [
    ("stop_rate_within_radius", 0.0, 1.0),
    ("stop_rate_1_to_3_radii", 1.0, 3.0),
    ("stop_rate_beyond_3_radii", 3.0, f64::INFINITY),
];

/// The columns [`rollout_diagnostics`] fills, in the curves' order.
pub const DIAGNOSTIC_COLUMNS: [&str; 12] = [
    "train_osr",
    "stop_precision",
    "successes_per_1k_steps",
    "reward_std",
    "ends_stop",
    "ends_collision",
    "ends_out_of_bounds",
    "ends_stuck",
    "ends_step_limit",
    "stop_rate_within_radius",
    "stop_rate_1_to_3_radii",
    "stop_rate_beyond_3_radii",
];

/// Percentages of rollouts (OSR, ends by reason; a rollout cut at `rl.max_steps` ends by
/// `step_limit`); stop precision, the percentage of the rollouts that came within `radius` of the
/// target which also stopped there (left out when none came); successes per 1,000 decision steps;
/// the standard deviation of the step rewards; and, per distance band, the percentage of the
/// decisions taken that far from the target that chose STOP (the sampling policy's p(STOP) there;
/// left out for a band without decisions).
pub fn rollout_diagnostics(rollouts: &[RolloutView], radius: f64) -> Vec<(&'static str, f64)> {
    let n = rollouts.len();
    if n == 0 {
        return Vec::new();
    }
    let count =
        |f: &dyn Fn(&EpisodeResult) -> bool| rollouts.iter().filter(|r| f(r.result)).count();
    let (oracle, success) = (
        count(&|r| r.metrics.oracle_success),
        count(&|r| r.metrics.success),
    );
    let pct = |k: usize, of: usize| 100.0 * k as f64 / of as f64;
    let mut row = vec![("train_osr", pct(oracle, n))];
    if oracle > 0 {
        row.push(("stop_precision", pct(success, oracle)));
    }
    let rewards: Vec<f64> = rollouts
        .iter()
        .flat_map(|r| r.steps.iter().map(|(w, _)| *w))
        .collect();
    if !rewards.is_empty() {
        let m = rewards.len() as f64;
        let mean = rewards.iter().sum::<f64>() / m;
        let var = rewards.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / m;
        row.push(("successes_per_1k_steps", 1000.0 * success as f64 / m));
        row.push(("reward_std", var.sqrt()));
    }
    for (column, end) in [
        ("ends_stop", EndReason::Stop),
        ("ends_collision", EndReason::Collision),
        ("ends_out_of_bounds", EndReason::OutOfBounds),
        ("ends_stuck", EndReason::Stuck),
        ("ends_step_limit", EndReason::StepLimit),
    ] {
        row.push((column, pct(count(&|r| r.end_reason == end), n)));
    }
    let mut bands = [(0usize, 0usize); BANDS.len()];
    for r in rollouts {
        for (position, (_, stop)) in r.result.trajectory.iter().zip(&r.steps) {
            let d = distance(*position, r.target) / radius.max(f64::MIN_POSITIVE);
            if let Some(k) = BANDS.iter().position(|(_, lo, hi)| (*lo..*hi).contains(&d)) {
                bands[k].0 += 1;
                bands[k].1 += usize::from(*stop);
            }
        }
    }
    for ((column, _, _), (decisions, stops)) in BANDS.iter().zip(bands) {
        if decisions > 0 {
            row.push((column, pct(stops, decisions)));
        }
    }
    row
}

#[cfg(test)]
mod tests {
    use super::*;
    use openvln_schemas::{AssistanceLevel, Difficulty, EpisodeMetrics};

    fn result(end: EndReason, success: bool, oracle: bool, trajectory: Vec<Vec3>) -> EpisodeResult {
        EpisodeResult {
            episode_id: "e".into(),
            scene: 0,
            split: None,
            level: AssistanceLevel::L1,
            steps: trajectory.len() as u32 - 1,
            end_reason: end,
            metrics: EpisodeMetrics {
                success,
                oracle_success: oracle,
                navigation_error_m: 0.0,
                spl: 0.0,
                path_length_m: 0.0,
                reference_length_m: 1.0,
                difficulty: Difficulty::Easy,
            },
            trajectory,
            hints: Vec::new(),
            error: None,
            traveluav: None,
        }
    }

    /// A rollout whose decisions were taken `d` metres from the target at the origin.
    fn flown(end: EndReason, success: bool, oracle: bool, d: &[f64]) -> EpisodeResult {
        let mut trajectory: Vec<Vec3> = d.iter().map(|d| [*d, 0.0, 0.0]).collect();
        trajectory.push([0.0; 3]);
        result(end, success, oracle, trajectory)
    }

    #[test]
    fn hand_counted_iteration() {
        // Four rollouts (radius 20 m, target at the origin): a success (STOP at 10 m), a STOP at
        // 100 m after passing within 15 m, a collision, a cut. 10 decisions; rewards 1 x 5 and
        // 3 x 5: mean 2, std 1.
        let results = [
            flown(EndReason::Stop, true, true, &[100.0, 10.0]),
            flown(EndReason::Stop, false, true, &[100.0, 15.0, 50.0, 100.0]),
            flown(EndReason::Collision, false, false, &[100.0, 90.0]),
            flown(EndReason::StepLimit, false, false, &[100.0, 80.0]),
        ];
        let stops_last = [true, true, false, false];
        let views: Vec<RolloutView> = results
            .iter()
            .zip(stops_last)
            .map(|(r, stop_last)| {
                let k = r.steps as usize;
                RolloutView {
                    result: r,
                    target: [0.0; 3],
                    steps: (0..k)
                        .map(|t| (if t % 2 == 0 { 1.0 } else { 3.0 }, stop_last && t == k - 1))
                        .collect(),
                }
            })
            .collect();
        let row = rollout_diagnostics(&views, 20.0);
        let get = |c: &str| row.iter().find(|(k, _)| *k == c).map(|(_, v)| *v);
        assert_eq!(get("train_osr"), Some(50.0));
        assert_eq!(get("stop_precision"), Some(50.0));
        assert_eq!(get("successes_per_1k_steps"), Some(100.0));
        assert_eq!(get("reward_std"), Some(1.0));
        assert_eq!(get("ends_stop"), Some(50.0));
        assert_eq!(get("ends_collision"), Some(25.0));
        assert_eq!(get("ends_step_limit"), Some(25.0));
        assert_eq!(get("ends_stuck"), Some(0.0));
        assert_eq!(get("ends_out_of_bounds"), Some(0.0));
        // Within 20 m: 10 (STOP) and 15 m; 20-60 m: 50 m; beyond: 100 x 5 (one STOP), 90, 80.
        assert_eq!(get("stop_rate_within_radius"), Some(50.0));
        assert_eq!(get("stop_rate_1_to_3_radii"), Some(0.0));
        assert_eq!(get("stop_rate_beyond_3_radii"), Some(100.0 / 7.0));
        assert!(row.iter().all(|(c, _)| DIAGNOSTIC_COLUMNS.contains(c)));
    }

    #[test]
    fn empty_bands_and_no_oracle_success_are_left_out() {
        let r = flown(EndReason::Stuck, false, false, &[100.0]);
        let views = [RolloutView {
            result: &r,
            target: [0.0; 3],
            steps: vec![(0.5, false)],
        }];
        let row = rollout_diagnostics(&views, 20.0);
        let columns: Vec<&str> = row.iter().map(|(c, _)| *c).collect();
        assert!(!columns.contains(&"stop_precision"), "{columns:?}");
        assert!(!columns.contains(&"stop_rate_within_radius"), "{columns:?}");
        assert!(row.contains(&("stop_rate_beyond_3_radii", 0.0)));
        assert!(row.contains(&("ends_stuck", 100.0)));
        assert!(rollout_diagnostics(&[], 20.0).is_empty());
    }
}
