//! Episode metrics with TravelUAV's definitions, habitat-lab style: one metric, one type, one
//! module, each with hand-computed and property tests beside it.
//!
//! | metric | module | definition |
//! |---|---|---|
//! | path length | [`path_length`] | sum of the flown (or reference) segment lengths |
//! | SR | [`success`] | STOP chosen and final position within the success radius of the target |
//! | OSR | [`oracle_success`] | some flown position within the success radius of the target |
//! | NE | [`navigation_error`] | final position to the *end of the reference path* |
//! | SPL | [`spl`] | success weighted by (reference length - radius) / flown length |
//! | difficulty | [`difficulty`] | Easy when the reference path is shorter than 250 m |
//!
//! [`measure_episode`] validates the inputs once and composes the metrics into an
//! [`EpisodeMetrics`]; [`SummaryTable`] aggregates many of them into TravelUAV's Full / Easy /
//! Hard table.

pub mod difficulty;
pub mod navigation_error;
pub mod oracle_success;
pub mod path_length;
pub mod spl;
pub mod success;
pub mod summary;

pub use difficulty::DifficultySplit;
pub use navigation_error::NavigationError;
pub use openvln_schemas::{Difficulty, EpisodeMetrics, Vec3};
pub use oracle_success::OracleSuccess;
pub use path_length::{PathLength, distance};
pub use spl::Spl;
pub use success::Success;
pub use summary::{Summary, SummaryTable};

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// TravelUAV's success radius: an episode succeeds when the UAV stops within 20 m of the target
/// object's centre.
pub const SUCCESS_RADIUS_M: f64 = 20.0;

/// TravelUAV's Easy/Hard boundary: episodes whose reference path is shorter than 250 m are Easy.
pub const EASY_MAX_LENGTH_M: f64 = 250.0;

/// Thresholds the metrics depend on; [`Default`] gives TravelUAV's values so results stay
/// comparable with the paper, while ablations can change them explicitly. Unknown fields are
/// rejected, so a misspelt threshold cannot silently leave the default in force.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct MeasureConfig {
    /// Distance to the target object's centre within which a stop counts as success, metres.
    /// Default 20 (TravelUAV's); range [0, 1000].
    pub success_radius_m: f64,
    /// Reference path lengths strictly below this are [`Difficulty::Easy`], metres. Default 250
    /// (TravelUAV's); range [0, 100000].
    pub easy_max_length_m: f64,
}

/// Largest success radius, metres: a kilometre already covers a whole TravelUAV map.
pub const MAX_SUCCESS_RADIUS_M: f64 = 1_000.0;
/// Largest Easy/Hard boundary, metres.
pub const MAX_EASY_LENGTH_M: f64 = 100_000.0;

impl MeasureConfig {
    /// Checks both thresholds against their documented ranges (which NaN and infinities fail).
    pub fn validate(&self) -> Result<(), MeasureError> {
        let checks = [
            (
                "success_radius_m",
                self.success_radius_m,
                MAX_SUCCESS_RADIUS_M,
            ),
            (
                "easy_max_length_m",
                self.easy_max_length_m,
                MAX_EASY_LENGTH_M,
            ),
        ];
        for (field, value, max) in checks {
            if !(0.0..=max).contains(&value) {
                return Err(MeasureError::InvalidConfig {
                    field,
                    reason: format!("= {value} is outside its range [0, {max}] m"),
                });
            }
        }
        Ok(())
    }
}

impl Default for MeasureConfig {
    fn default() -> Self {
        Self {
            success_radius_m: SUCCESS_RADIUS_M,
            easy_max_length_m: EASY_MAX_LENGTH_M,
        }
    }
}

/// Why an episode's metrics could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeasureError {
    #[error("the trajectory is empty: it needs at least the start position")]
    EmptyTrajectory,
    #[error("the reference path is empty: it needs at least its end point")]
    EmptyReferencePath,
    /// `what` names the offending input, e.g. `trajectory[3]`, `reference_path[0]` or `target`.
    #[error("{what} has a non-finite coordinate: {value:?}")]
    NonFinite { what: String, value: Vec3 },
    #[error("the flown path length {0} m is not a finite length >= 0")]
    InvalidPathLength(f64),
    /// `field` names the offending [`MeasureConfig`] field.
    #[error("invalid measure config: {field} {reason}")]
    InvalidConfig { field: &'static str, reason: String },
}

/// Computes every [`EpisodeMetrics`] field for one episode.
///
/// `trajectory` is the flown positions (start included, as recorded after reset and after every
/// decision step), `stopped` whether the policy ended the episode with STOP, `target` the target
/// object's centre and `reference_path` the expert path (start first, end last).
///
/// Inputs are checked here rather than in each metric so the metrics can stay total functions:
/// empty paths and non-finite coordinates (which would silently turn into NaN metrics and poison
/// every mean in a [`SummaryTable`]) are rejected with an error naming the problem.
pub fn measure_episode(
    cfg: &MeasureConfig,
    trajectory: &[Vec3],
    stopped: bool,
    target: Vec3,
    reference_path: &[Vec3],
) -> Result<EpisodeMetrics, MeasureError> {
    measure_episode_flown(cfg, trajectory, None, stopped, target, reference_path)
}

/// As [`measure_episode`], with the flown path's length (and so SPL) taken from `flown_m` when
/// given instead of the trajectory's polyline: TravelUAV's SPL takes the dense flight log.
pub fn measure_episode_flown(
    cfg: &MeasureConfig,
    trajectory: &[Vec3],
    flown_m: Option<f64>,
    stopped: bool,
    target: Vec3,
    reference_path: &[Vec3],
) -> Result<EpisodeMetrics, MeasureError> {
    cfg.validate()?;
    if let Some(l) = flown_m.filter(|l| !(l.is_finite() && *l >= 0.0)) {
        return Err(MeasureError::InvalidPathLength(l));
    }
    let (Some(&final_pos), Some(&reference_end)) = (trajectory.last(), reference_path.last())
    else {
        return Err(if trajectory.is_empty() {
            MeasureError::EmptyTrajectory
        } else {
            MeasureError::EmptyReferencePath
        });
    };
    check_finite("trajectory", trajectory)?;
    check_finite("reference_path", reference_path)?;
    if !is_finite(target) {
        return Err(MeasureError::NonFinite {
            what: "target".into(),
            value: target,
        });
    }

    let radius = cfg.success_radius_m;
    let path_length_m = flown_m.unwrap_or_else(|| PathLength::compute(trajectory));
    let reference_length_m = PathLength::compute(reference_path);
    let success = Success::compute(stopped, final_pos, target, radius);
    Ok(EpisodeMetrics {
        success,
        oracle_success: OracleSuccess::compute(trajectory, target, radius),
        navigation_error_m: NavigationError::compute(final_pos, reference_end),
        spl: Spl::compute(success, reference_length_m, path_length_m, radius),
        path_length_m,
        reference_length_m,
        difficulty: DifficultySplit::compute(reference_length_m, cfg.easy_max_length_m),
    })
}

fn is_finite(p: Vec3) -> bool {
    p.iter().all(|c| c.is_finite())
}

fn check_finite(name: &str, points: &[Vec3]) -> Result<(), MeasureError> {
    match points.iter().position(|&p| !is_finite(p)) {
        Some(i) => Err(MeasureError::NonFinite {
            what: format!("{name}[{i}]"),
            value: points[i],
        }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const TARGET: Vec3 = [100.0, 0.0, 10.0];

    #[test]
    fn composes_a_successful_episode() {
        // Reference 100 m along x; flown up 10 m then 90 m along x (P = 100), stopping 10 m from
        // the target.
        let traj = [[0.0, 0.0, 0.0], [0.0, 0.0, 10.0], [90.0, 0.0, 10.0]];
        let reference = [[0.0, 0.0, 0.0], [100.0, 0.0, 0.0]];
        let m =
            measure_episode(&MeasureConfig::default(), &traj, true, TARGET, &reference).unwrap();
        assert!(m.success && m.oracle_success);
        assert_eq!(m.path_length_m, 100.0);
        assert_eq!(m.reference_length_m, 100.0);
        // NE to the reference end (100,0,0), not the target (100,0,10).
        assert!((m.navigation_error_m - (100.0f64 + 100.0).sqrt()).abs() < 1e-12);
        assert!((m.spl - 0.8).abs() < 1e-12); // L = 80, P = 100
        assert_eq!(m.difficulty, Difficulty::Easy);
    }

    #[test]
    fn a_given_flown_length_is_the_path_length_of_spl() {
        let traj = [[0.0, 0.0, 0.0], [0.0, 0.0, 10.0], [90.0, 0.0, 10.0]];
        let reference = [[0.0, 0.0, 0.0], [100.0, 0.0, 0.0]];
        let cfg = MeasureConfig::default();
        let m = measure_episode_flown(&cfg, &traj, Some(160.0), true, TARGET, &reference).unwrap();
        assert_eq!(m.path_length_m, 160.0);
        assert!((m.spl - 0.5).abs() < 1e-12); // L = 80, P = 160
        let err = measure_episode_flown(&cfg, &traj, Some(f64::NAN), true, TARGET, &reference);
        assert!(
            matches!(err, Err(MeasureError::InvalidPathLength(_))),
            "{err:?}"
        );
    }

    #[test]
    fn not_stopping_fails_but_can_oracle_succeed() {
        let traj = [[0.0, 0.0, 0.0], [95.0, 0.0, 10.0], [95.0, 300.0, 10.0]];
        let reference = [[0.0, 0.0, 0.0], [100.0, 0.0, 0.0]];
        let m =
            measure_episode(&MeasureConfig::default(), &traj, false, TARGET, &reference).unwrap();
        assert!(!m.success && m.oracle_success);
        assert_eq!(m.spl, 0.0);
    }

    #[test]
    fn config_radius_is_used() {
        let cfg = MeasureConfig {
            success_radius_m: 5.0,
            ..Default::default()
        };
        let traj = [[90.0, 0.0, 10.0]];
        let m = measure_episode(&cfg, &traj, true, TARGET, &[[0.0; 3], [100.0, 0.0, 0.0]]).unwrap();
        assert!(!m.success && !m.oracle_success);
    }

    #[test]
    fn rejects_bad_inputs_with_named_problem() {
        let cfg = MeasureConfig::default();
        let ok = [[0.0; 3]];
        assert_eq!(
            measure_episode(&cfg, &[], true, TARGET, &ok),
            Err(MeasureError::EmptyTrajectory)
        );
        assert_eq!(
            measure_episode(&cfg, &ok, true, TARGET, &[]),
            Err(MeasureError::EmptyReferencePath)
        );
        let bad = [[0.0; 3], [f64::NAN, 0.0, 0.0]];
        let err = measure_episode(&cfg, &bad, true, TARGET, &ok).unwrap_err();
        assert!(err.to_string().contains("trajectory[1]"), "{err}");
        let err =
            measure_episode(&cfg, &ok, true, TARGET, &[[0.0, f64::INFINITY, 0.0]]).unwrap_err();
        assert!(err.to_string().contains("reference_path[0]"), "{err}");
        let err = measure_episode(&cfg, &ok, true, [0.0, 0.0, f64::NAN], &ok).unwrap_err();
        assert!(err.to_string().contains("target"), "{err}");
        let neg = MeasureConfig {
            success_radius_m: -1.0,
            ..cfg
        };
        assert!(matches!(
            measure_episode(&neg, &ok, true, TARGET, &ok),
            Err(MeasureError::InvalidConfig {
                field: "success_radius_m",
                ..
            })
        ));
    }

    #[test]
    fn config_ranges_are_checked_and_unknown_fields_rejected() {
        MeasureConfig::default().validate().unwrap();
        let edges = MeasureConfig {
            success_radius_m: 0.0,
            easy_max_length_m: MAX_EASY_LENGTH_M,
        };
        edges.validate().unwrap();
        for (radius, length, field) in [
            (-1.0, 250.0, "success_radius_m"),
            (f64::NAN, 250.0, "success_radius_m"),
            (1e9, 250.0, "success_radius_m"),
            (20.0, f64::INFINITY, "easy_max_length_m"),
            (20.0, -1.0, "easy_max_length_m"),
        ] {
            let cfg = MeasureConfig {
                success_radius_m: radius,
                easy_max_length_m: length,
            };
            let err = cfg.validate().unwrap_err();
            assert!(
                matches!(&err, MeasureError::InvalidConfig { field: f, .. } if *f == field),
                "{err}"
            );
            assert!(err.to_string().contains("range"), "{err}");
        }
        let typo = serde_json::from_str::<MeasureConfig>(r#"{"sucess_radius_m": 5.0}"#);
        assert!(typo.unwrap_err().to_string().contains("sucess_radius_m"));
    }

    #[test]
    fn default_config_is_traveluav() {
        let cfg: MeasureConfig = serde_json::from_str("{}").unwrap();
        assert_eq!(
            cfg,
            MeasureConfig {
                success_radius_m: 20.0,
                easy_max_length_m: 250.0
            }
        );
    }

    fn point() -> impl Strategy<Value = Vec3> {
        prop::array::uniform3(-500.0f64..500.0)
    }

    proptest! {
        #[test]
        fn success_implies_oracle_success(
            traj in prop::collection::vec(point(), 1..20),
            reference in prop::collection::vec(point(), 1..20),
            target in point(),
            stopped: bool,
            radius in 0.0f64..400.0,
        ) {
            let cfg = MeasureConfig { success_radius_m: radius, ..Default::default() };
            let m = measure_episode(&cfg, &traj, stopped, target, &reference).unwrap();
            prop_assert!(!m.success || m.oracle_success);
            prop_assert!((0.0..=1.0).contains(&m.spl));
            prop_assert!(m.navigation_error_m >= 0.0 && m.navigation_error_m.is_finite());
        }
    }
}
