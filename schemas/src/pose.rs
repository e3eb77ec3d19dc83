//! Poses, UAV state, waypoints and actions.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A point or vector in the world frame (ENU, metres).
pub type Vec3 = [f64; 3];

/// A 6-DoF pose: position in metres (world frame), roll / pitch / yaw in radians.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct Pose {
    pub position: Vec3,
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
}

impl Pose {
    /// A level pose at `position` facing `yaw`.
    pub fn level(position: Vec3, yaw: f64) -> Self {
        Self { position, roll: 0.0, pitch: 0.0, yaw }
    }

    pub fn position_vector(&self) -> Vector3<f64> {
        Vector3::from(self.position)
    }

    /// Orientation as a unit quaternion (`Rz(yaw) * Ry(pitch) * Rx(roll)`).
    pub fn quaternion(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_euler_angles(self.roll, self.pitch, self.yaw)
    }

    /// Builds a pose from a position and a quaternion; Euler angles follow nalgebra's convention.
    pub fn from_quaternion(position: Vec3, q: &UnitQuaternion<f64>) -> Self {
        let (roll, pitch, yaw) = q.euler_angles();
        Self { position, roll, pitch, yaw }
    }

    /// Body-to-world transform.
    pub fn isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::from(self.position_vector()), self.quaternion())
    }

    pub fn from_isometry(iso: &Isometry3<f64>) -> Self {
        Self::from_quaternion(iso.translation.vector.into(), &iso.rotation)
    }

    /// The heading frame: this pose's position with only its yaw.
    pub fn heading_isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(self.position_vector()),
            UnitQuaternion::from_euler_angles(0.0, 0.0, self.yaw),
        )
    }

    /// All six components are finite.
    pub fn is_finite(&self) -> bool {
        self.position.iter().all(|v| v.is_finite())
            && self.roll.is_finite()
            && self.pitch.is_finite()
            && self.yaw.is_finite()
    }
}

/// Full kinematic state of the UAV, as the simulator reports it after each step.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct UavState {
    pub pose: Pose,
    /// World frame, m/s.
    pub linear_velocity: Vec3,
    /// World frame, rad/s.
    pub angular_velocity: Vec3,
    /// True once the UAV has touched anything but its take-off pad.
    pub collided: bool,
}

/// A point the UAV should reach, with the heading it should hold there.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct Waypoint {
    pub position: Vec3,
    pub yaw: f64,
}

/// One decision of a policy: the next waypoint in the heading frame (FLU, metres), a yaw change
/// (radians, counter-clockwise positive) and a STOP flag. With `stop` set the UAV holds its
/// position and the episode ends; the motion fields are ignored.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct Action {
    pub forward: f64,
    pub left: f64,
    pub up: f64,
    pub yaw_change: f64,
    pub stop: bool,
}

impl Action {
    pub const STOP: Action = Action { forward: 0.0, left: 0.0, up: 0.0, yaw_change: 0.0, stop: true };

    pub fn fly(forward: f64, left: f64, up: f64, yaw_change: f64) -> Self {
        Self { forward, left, up, yaw_change, stop: false }
    }

    /// The waypoint this action commands from `pose`: offset rotated by the pose's heading.
    pub fn target_from(&self, pose: &Pose) -> Waypoint {
        let p = pose.heading_isometry() * nalgebra::Point3::new(self.forward, self.left, self.up);
        Waypoint { position: p.coords.into(), yaw: wrap_angle(pose.yaw + self.yaw_change) }
    }
}

/// Wraps an angle to `(-pi, pi]`.
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut r = a.rem_euclid(two_pi);
    if r > std::f64::consts::PI {
        r -= two_pi;
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    #[test]
    fn yaw_quarter_turn_maps_forward_to_north() {
        let pose = Pose::level([10.0, 20.0, 5.0], FRAC_PI_2);
        let wp = Action::fly(3.0, 0.0, 1.0, 0.0).target_from(&pose);
        assert!((wp.position[0] - 10.0).abs() < 1e-12);
        assert!((wp.position[1] - 23.0).abs() < 1e-12);
        assert!((wp.position[2] - 6.0).abs() < 1e-12);
    }

    #[test]
    fn left_is_positive_y_in_body_frame() {
        let wp = Action::fly(0.0, 2.0, 0.0, 0.0).target_from(&Pose::level([0.0; 3], 0.0));
        assert!((wp.position[1] - 2.0).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn quaternion_round_trip(roll in -1.5f64..1.5, pitch in -1.5f64..1.5, yaw in -PI..PI,
                                 x in -1e3f64..1e3, y in -1e3f64..1e3, z in 0f64..300.0) {
            let pose = Pose { position: [x, y, z], roll, pitch, yaw };
            let back = Pose::from_quaternion(pose.position, &pose.quaternion());
            prop_assert!((back.roll - roll).abs() < 1e-9);
            prop_assert!((back.pitch - pitch).abs() < 1e-9);
            prop_assert!(wrap_angle(back.yaw - yaw).abs() < 1e-9);
            let iso = Pose::from_isometry(&pose.isometry());
            prop_assert!((iso.yaw - back.yaw).abs() < 1e-12);
        }

        #[test]
        fn wrap_angle_is_in_range_and_equivalent(a in -100.0f64..100.0) {
            let w = wrap_angle(a);
            prop_assert!(w > -PI - 1e-12 && w <= PI + 1e-12);
            prop_assert!((w.sin() - a.sin()).abs() < 1e-9 && (w.cos() - a.cos()).abs() < 1e-9);
        }

        #[test]
        fn action_target_preserves_distance(f in -10.0f64..10.0, l in -10.0f64..10.0, u in -5.0f64..5.0, yaw in -PI..PI) {
            let pose = Pose::level([1.0, 2.0, 3.0], yaw);
            let wp = Action::fly(f, l, u, 0.0).target_from(&pose);
            let d = (Vector3::from(wp.position) - pose.position_vector()).norm();
            prop_assert!((d - (f * f + l * l + u * u).sqrt()).abs() < 1e-9);
        }
    }
}
