//! Navigation error (NE): how far from the expert's end point the UAV finished.

use openvln_schemas::Vec3;

use crate::distance;

/// 3-D Euclidean distance, metres, from the final flown position to the *last point of the
/// reference path* — TravelUAV's definition. This is deliberately not the distance to the target
/// object: the expert stops beside the object (it cannot fly into it), so the reference end is
/// the reachable goal.
pub struct NavigationError;

impl NavigationError {
    pub fn compute(final_position: Vec3, reference_end: Vec3) -> f64 {
        distance(final_position, reference_end)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn measured_to_reference_end_not_target() {
        let target = [100.0, 0.0, 0.0];
        let reference = [[0.0, 0.0, 0.0], [90.0, 0.0, 0.0], [90.0, 0.0, 15.0]];
        let final_pos = [90.0, 3.0, 11.0];
        let ne = NavigationError::compute(final_pos, *reference.last().unwrap());
        assert_eq!(ne, 5.0); // 3-4-5 in y and z
        assert_ne!(ne, distance(final_pos, target));
    }

    #[test]
    fn zero_at_the_reference_end() {
        assert_eq!(
            NavigationError::compute([1.0, 2.0, 3.0], [1.0, 2.0, 3.0]),
            0.0
        );
    }
}
