//! SPL: success weighted by (normalised inverse) path length.

/// TravelUAV's SPL: `success * max(L / max(L, P), 0)` with `L` the reference path length minus
/// the success radius and `P` the flown path length.
///
/// The radius is subtracted because a success only has to reach the radius, not the reference
/// end, so the shortest successful flight is roughly `L` long.
///
/// Degenerate case: when the reference is no longer than the radius (`L <= 0`) TravelUAV's
/// formula gives 0 (or NaN for `L = P = 0`); we define SPL = 1 for a success instead, because
/// there is then no positive shortest length to compare against and any successful flight is as
/// efficient as the task allows. A failure always scores 0. The result is always in `[0, 1]`.
pub struct Spl;

impl Spl {
    pub fn compute(
        success: bool,
        reference_length_m: f64,
        path_length_m: f64,
        radius_m: f64,
    ) -> f64 {
        if !success {
            return 0.0;
        }
        let shortest = reference_length_m - radius_m;
        if shortest <= 0.0 {
            return 1.0;
        }
        (shortest / shortest.max(path_length_m)).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SUCCESS_RADIUS_M;
    use proptest::prelude::*;

    #[test]
    fn flying_twice_the_shortest_halves_spl() {
        // L = 100 - 20 = 80, P = 160.
        assert_eq!(Spl::compute(true, 100.0, 160.0, SUCCESS_RADIUS_M), 0.5);
    }

    #[test]
    fn shorter_than_shortest_is_capped_at_one() {
        assert_eq!(Spl::compute(true, 100.0, 80.0, SUCCESS_RADIUS_M), 1.0);
        assert_eq!(Spl::compute(true, 100.0, 50.0, SUCCESS_RADIUS_M), 1.0);
    }

    #[test]
    fn failure_scores_zero() {
        assert_eq!(Spl::compute(false, 100.0, 80.0, SUCCESS_RADIUS_M), 0.0);
    }

    #[test]
    fn reference_within_radius_scores_one_on_success() {
        assert_eq!(Spl::compute(true, 15.0, 300.0, SUCCESS_RADIUS_M), 1.0);
        assert_eq!(Spl::compute(true, 20.0, 0.0, SUCCESS_RADIUS_M), 1.0);
        assert_eq!(Spl::compute(false, 15.0, 300.0, SUCCESS_RADIUS_M), 0.0);
    }

    proptest! {
        #[test]
        fn in_unit_interval(
            success: bool,
            reference in 0.0f64..5000.0,
            path in 0.0f64..5000.0,
            radius in 0.0f64..100.0,
        ) {
            let spl = Spl::compute(success, reference, path, radius);
            prop_assert!((0.0..=1.0).contains(&spl), "{spl}");
        }
    }
}
