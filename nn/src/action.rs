//! Actions as network outputs: a waypoint `u = (forward, left, up, yaw_change)` in the heading
//! frame, each divided by its bound so a unit Gaussian covers the action space, plus STOP.

use openvln_schemas::Action;
use serde::{Deserialize, Serialize};

/// Waypoint dimensions: forward, left, up, yaw change.
pub const ACTION_DIM: usize = 4;

/// The action bounds that scale `u` to metres and radians (the simulator's episode limits).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ActionScale {
    pub horizontal_m: f64,
    pub vertical_m: f64,
    pub yaw_rad: f64,
}

impl Default for ActionScale {
    /// The simulator's defaults: 10 m horizontal, 5 m vertical, 180 degrees of yaw.
    fn default() -> Self {
        Self { horizontal_m: 10.0, vertical_m: 5.0, yaw_rad: std::f64::consts::PI }
    }
}

impl ActionScale {
    fn factors(&self) -> [f64; ACTION_DIM] {
        [self.horizontal_m, self.horizontal_m, self.vertical_m, self.yaw_rad]
    }

    /// Normalised waypoint of a (non-STOP) action.
    pub fn normalise(&self, a: &Action) -> [f32; ACTION_DIM] {
        let f = self.factors();
        [a.forward, a.left, a.up, a.yaw_change].iter().zip(f).map(|(v, s)| (v / s) as f32).collect::<Vec<_>>().try_into().expect("4")
    }

    /// The action of a normalised waypoint (not clamped: the harness clamps to the bounds).
    pub fn action(&self, u: &[f32], stop: bool) -> Action {
        if stop {
            return Action::STOP;
        }
        let f = self.factors();
        Action::fly(u[0] as f64 * f[0], u[1] as f64 * f[1], u[2] as f64 * f[2], u[3] as f64 * f[3])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn normalise_round_trips(f in -10.0f64..10.0, l in -10.0f64..10.0, up in -5.0f64..5.0, y in -3.0f64..3.0) {
            let s = ActionScale::default();
            let a = Action::fly(f, l, up, y);
            let b = s.action(&s.normalise(&a), false);
            for (x, z) in [(a.forward, b.forward), (a.left, b.left), (a.up, b.up), (a.yaw_change, b.yaw_change)] {
                prop_assert!((x - z).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn stop_is_stop() {
        assert!(ActionScale::default().action(&[1.0, 0.0, 0.0, 0.0], true).stop);
    }
}
