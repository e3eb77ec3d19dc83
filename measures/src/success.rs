//! Success (SR): the policy stopped close enough to the target object.

use openvln_schemas::Vec3;

use crate::distance;

/// TravelUAV's success: the policy chose STOP *and* its final position is within (`<=`) the
/// success radius of the target object's centre (3-D Euclidean, so hovering 20 m straight above
/// the object still counts at the default radius).
///
/// Stopping is required because recognising arrival is part of the task: flying past the target
/// until the step limit is not a success (it is an [`crate::OracleSuccess`]).
pub struct Success;

impl Success {
    pub fn compute(stopped: bool, final_position: Vec3, target: Vec3, radius_m: f64) -> bool {
        stopped && distance(final_position, target) <= radius_m
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SUCCESS_RADIUS_M;

    const TARGET: Vec3 = [50.0, 50.0, 5.0];

    #[test]
    fn just_inside_and_just_outside_the_radius() {
        let inside = [50.0 + 19.9, 50.0, 5.0];
        let outside = [50.0 + 20.1, 50.0, 5.0];
        assert!(Success::compute(true, inside, TARGET, SUCCESS_RADIUS_M));
        assert!(!Success::compute(true, outside, TARGET, SUCCESS_RADIUS_M));
    }

    #[test]
    fn radius_is_inclusive_and_three_dimensional() {
        assert!(Success::compute(
            true,
            [50.0, 50.0, 25.0],
            TARGET,
            SUCCESS_RADIUS_M
        ));
        // 12-16-20 triangle in x and z: exactly 20 m away.
        assert!(Success::compute(
            true,
            [62.0, 50.0, 21.0],
            TARGET,
            SUCCESS_RADIUS_M
        ));
        assert!(!Success::compute(
            true,
            [50.0, 50.0, 25.1],
            TARGET,
            SUCCESS_RADIUS_M
        ));
    }

    #[test]
    fn requires_stop() {
        assert!(!Success::compute(false, TARGET, TARGET, SUCCESS_RADIUS_M));
    }
}
