//! The target's bearing from the start, as TravelUAV's instructions give it.
//!
//! Angles follow the pose convention of `openvln-schemas`: yaw counter-clockwise from east, so a
//! positive relative bearing is to the drone's left. TravelUAV states the same leak ("the target
//! is at a yaw angle of N degrees"); we keep it because it is what makes the task learnable from
//! a single instruction, and we state the side in words so the sign convention cannot confuse.

use openvln_schemas::{Pose, wrap_angle};

use super::geometry::{P2, dist2d};

/// The eight sector words, counter-clockwise from straight ahead; sector `k` is centred on
/// `45 * k` degrees to the left.
pub const SECTORS: [&str; 8] =
    ["front", "front-left", "left", "back-left", "back", "back-right", "right", "front-right"];

/// Bearing of `target` seen from `start`, degrees in `(-180, 180]`, positive to the left.
pub fn relative_bearing_deg(start: &Pose, target: P2) -> f64 {
    let (dx, dy) = (target[0] - start.position[0], target[1] - start.position[1]);
    let deg = wrap_angle(dy.atan2(dx) - start.yaw).to_degrees();
    if deg <= -180.0 { deg + 360.0 } else { deg }
}

/// Horizontal distance from the start to `target`, metres.
pub fn horizontal_distance(start: &Pose, target: P2) -> f64 {
    dist2d([start.position[0], start.position[1]], target)
}

/// The sector word of a relative bearing (45-degree sectors centred on the eight directions).
pub fn sector_of(degrees: f64) -> &'static str {
    let k = (degrees / 45.0).round() as i64;
    SECTORS[k.rem_euclid(8) as usize]
}

/// Rounds a bearing to whole degrees in `(-180, 180]`.
pub fn round_degrees(degrees: f64) -> i32 {
    let d = degrees.round() as i32;
    if d <= -180 { d + 360 } else { d }
}

/// Distances as a person would say them: to 10 m up to 200 m, to 50 m beyond (at least 10 m).
pub fn round_distance(d: f64) -> u32 {
    let step = if d < 200.0 { 10.0 } else { 50.0 };
    ((d / step).round() * step).max(10.0) as u32
}

/// How far a stated distance may be from the true one: 15 %, at least 10 m (rounding to 50 m
/// beyond 200 m costs at most 12.5 %).
pub fn distance_tolerance(actual: f64) -> f64 {
    (0.15 * actual).max(10.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn left_is_positive_and_sectors_follow() {
        let start = Pose::level([0.0, 0.0, 0.0], 0.0);
        assert!((relative_bearing_deg(&start, [10.0, 10.0]) - 45.0).abs() < 1e-9);
        assert!((relative_bearing_deg(&start, [10.0, -10.0]) + 45.0).abs() < 1e-9);
        assert_eq!(relative_bearing_deg(&start, [-10.0, 0.0]), 180.0);
        assert_eq!(sector_of(45.0), "front-left");
        assert_eq!(sector_of(-45.0), "front-right");
        assert_eq!(sector_of(-90.0), "right");
        assert_eq!(sector_of(180.0), "back");
        assert_eq!(sector_of(-150.0), "back-right");
        assert_eq!(sector_of(10.0), "front");
        // Facing north, a target to the east is on the right.
        let north = Pose::level([0.0, 0.0, 0.0], std::f64::consts::FRAC_PI_2);
        assert!((relative_bearing_deg(&north, [10.0, 0.0]) + 90.0).abs() < 1e-9);
        assert_eq!(round_degrees(-180.2), 180);
        assert_eq!(round_distance(147.0), 150);
        assert_eq!(round_distance(262.0), 250);
        assert_eq!(round_distance(3.0), 10);
    }
}
