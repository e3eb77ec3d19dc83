//! Oracle success (OSR): the UAV was near the target at some point, whether or not it stopped.

use openvln_schemas::Vec3;

use crate::distance;

/// Whether any flown position (every recorded position, the start included) came within (`<=`)
/// the success radius of the target object's centre.
///
/// TravelUAV checks the *commanded* waypoints; we check the *flown* positions, as VLN-CE does,
/// because a waypoint the planner re-planned or could not reach was never visited. Since the
/// final position is one of the flown positions, [`crate::Success`] implies oracle success.
///
/// Only recorded positions are checked, not the segments between them: a UAV that crosses the
/// radius between two decision steps without a recorded position inside it does not count.
pub struct OracleSuccess;

impl OracleSuccess {
    pub fn compute(trajectory: &[Vec3], target: Vec3, radius_m: f64) -> bool {
        trajectory.iter().any(|&p| distance(p, target) <= radius_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{SUCCESS_RADIUS_M, Success};
    use proptest::prelude::*;

    const TARGET: Vec3 = [100.0, 0.0, 0.0];

    #[test]
    fn passing_near_then_flying_away_counts() {
        let traj = [[0.0, 0.0, 0.0], [85.0, 0.0, 0.0], [300.0, 0.0, 0.0]];
        assert!(OracleSuccess::compute(&traj, TARGET, SUCCESS_RADIUS_M));
        assert!(!Success::compute(true, traj[2], TARGET, SUCCESS_RADIUS_M));
    }

    #[test]
    fn never_near_does_not_count() {
        let traj = [[0.0, 0.0, 0.0], [79.9, 0.0, 0.0], [100.0, 20.1, 0.0]];
        assert!(!OracleSuccess::compute(&traj, TARGET, SUCCESS_RADIUS_M));
    }

    #[test]
    fn the_start_counts() {
        assert!(OracleSuccess::compute(
            &[[110.0, 0.0, 0.0], [500.0, 0.0, 0.0]],
            TARGET,
            20.0
        ));
    }

    #[test]
    fn empty_trajectory_is_not_oracle_success() {
        assert!(!OracleSuccess::compute(&[], TARGET, SUCCESS_RADIUS_M));
    }

    proptest! {
        #[test]
        fn success_implies_oracle_success(
            traj in prop::collection::vec(prop::array::uniform3(-200.0f64..200.0), 1..20),
            target in prop::array::uniform3(-200.0f64..200.0),
            stopped: bool,
            radius in 0.0f64..200.0,
        ) {
            let success = Success::compute(stopped, *traj.last().unwrap(), target, radius);
            prop_assert!(!success || OracleSuccess::compute(&traj, target, radius));
        }
    }
}
