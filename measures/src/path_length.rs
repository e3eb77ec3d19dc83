//! Path length: how far the UAV (or the expert) flew.

use openvln_schemas::Vec3;

/// 3-D Euclidean distance between two points, metres.
pub fn distance(a: Vec3, b: Vec3) -> f64 {
    let [dx, dy, dz] = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    (dx * dx + dy * dy + dz * dz).sqrt()
}

/// Length of a polyline: the sum of Euclidean distances between consecutive positions.
///
/// Used for both the flown trajectory (SPL's `P`) and the reference path (SPL's `L`, and the
/// Easy/Hard split), so the two are measured the same way.
pub struct PathLength;

impl PathLength {
    /// Metres along `path`; 0 for an empty or single-point path.
    pub fn compute(path: &[Vec3]) -> f64 {
        path.windows(2).map(|w| distance(w[0], w[1])).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn three_four_five_triangle() {
        // Legs of 3 m and 4 m, then the 5 m hypotenuse back to the start.
        let path = [
            [0.0, 0.0, 0.0],
            [3.0, 0.0, 0.0],
            [3.0, 4.0, 0.0],
            [0.0, 0.0, 0.0],
        ];
        assert_eq!(PathLength::compute(&path), 12.0);
        assert_eq!(PathLength::compute(&path[..3]), 7.0);
    }

    #[test]
    fn vertical_segments_count() {
        assert_eq!(
            PathLength::compute(&[[1.0, 1.0, 0.0], [1.0, 1.0, 30.0]]),
            30.0
        );
    }

    #[test]
    fn degenerate_paths_are_zero() {
        assert_eq!(PathLength::compute(&[]), 0.0);
        assert_eq!(PathLength::compute(&[[5.0, 6.0, 7.0]]), 0.0);
    }

    fn point() -> impl Strategy<Value = Vec3> {
        prop::array::uniform3(-1000.0f64..1000.0)
    }

    proptest! {
        #[test]
        fn at_least_the_straight_line(path in prop::collection::vec(point(), 1..30)) {
            let straight = distance(path[0], *path.last().unwrap());
            prop_assert!(PathLength::compute(&path) >= straight * (1.0 - 1e-12));
        }

        #[test]
        fn invariant_under_translation(
            path in prop::collection::vec(point(), 0..30),
            offset in point(),
        ) {
            let moved: Vec<Vec3> = path
                .iter()
                .map(|p| [p[0] + offset[0], p[1] + offset[1], p[2] + offset[2]])
                .collect();
            let (a, b) = (PathLength::compute(&path), PathLength::compute(&moved));
            prop_assert!((a - b).abs() <= 1e-9 * (1.0 + a), "{a} vs {b}");
        }
    }
}
