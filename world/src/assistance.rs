//! Helper hints after TravelUAV's UAV-Need-Help assistant.
//!
//! The hint itself always comes from the reference path ([`reference_hint`]); the assistance level
//! decides when it is given:
//! - **L1**: every decision step.
//! - **L2**: only at steps where [`help_needed`] finds a reason, which is when any of:
//!   1. *obstacle near*: the minimum depth over the central half (both axes) of the front view is
//!      below `front_obstacle_m` (10 m), or of the left or right view below `side_obstacle_m`
//!      (7 m), or of the down view below `down_obstacle_m` (7 m) — TravelUAV's depth triggers;
//!   2. *drifting*: the UAV is more than `drift_m` (15 m) from the nearest reference-path point;
//!   3. *target in view*: at least `target_min_pixels` (4) pixels of any view show the target's
//!      instance id (our ground-truth stand-in for TravelUAV's GroundingDINO detection).
//!
//!   TravelUAV's `forced_help` rule (which, read literally, forces help on 9 of 10 steps) is not
//!   reproduced: L2 would otherwise be almost L1.
//! - **L3**: never.

use nalgebra::Vector3;
use openvln_schemas::{AssistanceLevel, CameraFrame, CameraView, Hint, UavState, Vec3, wrap_angle};
use serde::{Deserialize, Serialize};

use crate::camera::{MAX_SIDE, Rendered};
use crate::settings::{Interval, SettingError, check, check_int};

/// Thresholds of the assistant (defaults from TravelUAV; defaults and ranges documented per
/// field). The ranges only rule out nonsense (negative or non-finite distances); they cost
/// nothing at run time.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct AssistanceConfig {
    /// How far ahead along the reference path the hint looks, metres. Default 3 (TravelUAV's);
    /// range [0, 100].
    pub lookahead_m: f64,
    /// Heading change that counts as a turn, degrees. Default 20; range [0, 180].
    pub turn_deg: f64,
    /// Vertical offset that counts as ascend / descend, metres. Default 3; range [0, 100].
    pub vertical_m: f64,
    /// Horizontal distance to the path end below which a lower end means "land", metres.
    /// Default 10; range [0, 1000].
    pub land_radius_m: f64,
    /// Altitude above the surface below which climbing is "take off", metres. Default 2; range
    /// [0, 100].
    pub take_off_altitude_m: f64,
    /// L2 trigger: front-view obstacle distance, metres. Default 10; range [0, 10000].
    pub front_obstacle_m: f32,
    /// L2 trigger: left / right view obstacle distance, metres. Default 7; range [0, 10000].
    pub side_obstacle_m: f32,
    /// L2 trigger: down-view obstacle distance, metres. Default 7; range [0, 10000].
    pub down_obstacle_m: f32,
    /// L2 trigger: distance from the reference path, metres. Default 15; range [0, 100000].
    pub drift_m: f64,
    /// L2 trigger: target pixels in any view. Default 4; range 1..=4194304 (a 2048 x 2048 view).
    pub target_min_pixels: usize,
}

impl Default for AssistanceConfig {
    fn default() -> Self {
        Self {
            lookahead_m: 3.0,
            turn_deg: 20.0,
            vertical_m: 3.0,
            land_radius_m: 10.0,
            take_off_altitude_m: 2.0,
            front_obstacle_m: 10.0,
            side_obstacle_m: 7.0,
            down_obstacle_m: 7.0,
            drift_m: 15.0,
            target_min_pixels: 4,
        }
    }
}

impl AssistanceConfig {
    /// Checks every field against its documented range.
    pub fn validate(&self) -> Result<(), SettingError> {
        let metres = |hi| Interval::closed(0.0, hi).unit("m");
        check("assistance.lookahead_m", self.lookahead_m, metres(100.0))?;
        check(
            "assistance.turn_deg",
            self.turn_deg,
            Interval::closed(0.0, 180.0).unit("degrees"),
        )?;
        check("assistance.vertical_m", self.vertical_m, metres(100.0))?;
        check(
            "assistance.land_radius_m",
            self.land_radius_m,
            metres(1000.0),
        )?;
        check(
            "assistance.take_off_altitude_m",
            self.take_off_altitude_m,
            metres(100.0),
        )?;
        check(
            "assistance.front_obstacle_m",
            self.front_obstacle_m,
            metres(10_000.0),
        )?;
        check(
            "assistance.side_obstacle_m",
            self.side_obstacle_m,
            metres(10_000.0),
        )?;
        check(
            "assistance.down_obstacle_m",
            self.down_obstacle_m,
            metres(10_000.0),
        )?;
        check("assistance.drift_m", self.drift_m, metres(100_000.0))?;
        check_int(
            "assistance.target_min_pixels",
            self.target_min_pixels,
            1..=(MAX_SIDE as usize).pow(2),
        )
    }
}

/// Why L2 decided to help.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HelpReason {
    ObstacleNear,
    Drifting,
    TargetInView,
}

fn nearest_index(path: &[Vec3], p: &Vector3<f64>) -> usize {
    path.iter()
        .enumerate()
        .map(|(i, q)| (i, (Vector3::from(*q) - p).norm_squared()))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map_or(0, |(i, _)| i)
}

/// Distance from `p` to the nearest point of the reference path.
pub fn distance_to_path(path: &[Vec3], p: &Vector3<f64>) -> f64 {
    path.get(nearest_index(path, p))
        .map_or(f64::INFINITY, |q| (Vector3::from(*q) - p).norm())
}

/// The hint the reference path gives at `state`. `altitude` is the height above the surface below.
pub fn reference_hint(
    cfg: &AssistanceConfig,
    state: &UavState,
    altitude: f64,
    path: &[Vec3],
) -> Hint {
    let p = state.pose.position_vector();
    let Some(end) = path.last().map(|e| Vector3::from(*e)) else {
        return Hint::Cruise;
    };
    let i = nearest_index(path, &p);
    let ahead = path[i..]
        .iter()
        .map(|q| Vector3::from(*q))
        .find(|q| (q - p).norm() > cfg.lookahead_m)
        .unwrap_or(end);
    let v = ahead - p;
    let horizontal = v.xy().norm();
    if altitude < cfg.take_off_altitude_m && v.z > 0.5 {
        return Hint::TakeOff;
    }
    if (end - p).xy().norm() < cfg.land_radius_m && end.z < p.z - cfg.vertical_m {
        return Hint::Land;
    }
    if v.z.abs() > cfg.vertical_m.min(horizontal) {
        return if v.z > 0.0 {
            Hint::Ascend
        } else {
            Hint::Descend
        };
    }
    if horizontal > 1.0 {
        let turn = wrap_angle(v.y.atan2(v.x) - state.pose.yaw);
        if turn.abs() > cfg.turn_deg.to_radians() {
            return if turn > 0.0 {
                Hint::TurnLeft
            } else {
                Hint::TurnRight
            };
        }
    }
    Hint::Cruise
}

fn central_min_depth(frame: &CameraFrame) -> f32 {
    let (w, h) = (frame.width as usize, frame.height as usize);
    (h / 4..h - h / 4)
        .flat_map(|y| (w / 4..w - w / 4).map(move |x| y * w + x))
        .map(|k| frame.depth[k])
        .fold(f32::INFINITY, f32::min)
}

/// L2's triggers, checked in the order documented at the top of this module.
pub fn help_needed(
    cfg: &AssistanceConfig,
    view: &Rendered,
    state: &UavState,
    path: &[Vec3],
    target_instance: u32,
) -> Option<HelpReason> {
    let near = view.frames.iter().any(|f| {
        let limit = match f.view {
            CameraView::Front => cfg.front_obstacle_m,
            CameraView::Left | CameraView::Right => cfg.side_obstacle_m,
            CameraView::Down => cfg.down_obstacle_m,
            CameraView::Rear => return false,
        };
        central_min_depth(f) < limit
    });
    if near {
        return Some(HelpReason::ObstacleNear);
    }
    if distance_to_path(path, &state.pose.position_vector()) > cfg.drift_m {
        return Some(HelpReason::Drifting);
    }
    let seen = view
        .instances
        .iter()
        .any(|f| f.ids.iter().filter(|&&i| i == target_instance).count() >= cfg.target_min_pixels);
    seen.then_some(HelpReason::TargetInView)
}

/// The hint an assistance level gives at this step.
pub fn hint_for_level(
    level: AssistanceLevel,
    cfg: &AssistanceConfig,
    view: &Rendered,
    state: &UavState,
    altitude: f64,
    path: &[Vec3],
    target_instance: u32,
) -> Option<Hint> {
    let give = match level {
        AssistanceLevel::L1 => true,
        AssistanceLevel::L2 => help_needed(cfg, view, state, path, target_instance).is_some(),
        AssistanceLevel::L3 => false,
    };
    give.then(|| reference_hint(cfg, state, altitude, path))
}

#[cfg(test)]
mod tests {
    use super::*;
    use openvln_schemas::{InstanceFrame, Pose};

    fn at(p: Vec3, yaw: f64) -> UavState {
        UavState {
            pose: Pose::level(p, yaw),
            ..Default::default()
        }
    }

    /// Up 20 m, east 100 m, north 100 m, then down 15 m.
    fn path() -> Vec<Vec3> {
        let mut v = Vec::new();
        for z in 0..=20 {
            v.push([0.0, 0.0, z as f64]);
        }
        for x in 1..=100 {
            v.push([x as f64, 0.0, 20.0]);
        }
        for y in 1..=100 {
            v.push([100.0, y as f64, 20.0]);
        }
        for z in 1..=15 {
            v.push([100.0, 100.0, 20.0 - z as f64]);
        }
        v
    }

    #[test]
    fn hints_follow_the_reference_path() {
        let c = AssistanceConfig::default();
        let p = path();
        assert_eq!(
            reference_hint(&c, &at([0.0, 0.0, 0.5], 0.0), 0.5, &p),
            Hint::TakeOff
        );
        assert_eq!(
            reference_hint(&c, &at([0.0, 0.0, 8.0], 0.0), 8.0, &p),
            Hint::Ascend
        );
        assert_eq!(
            reference_hint(&c, &at([50.0, 0.0, 20.0], 0.0), 20.0, &p),
            Hint::Cruise
        );
        // Facing east at the corner where the path turns north: left.
        assert_eq!(
            reference_hint(&c, &at([99.0, 0.0, 20.0], 0.0), 20.0, &p),
            Hint::TurnLeft
        );
        // Facing north while the path goes east: right.
        assert_eq!(
            reference_hint(&c, &at([50.0, 0.0, 20.0], 1.57), 20.0, &p),
            Hint::TurnRight
        );
        assert_eq!(
            reference_hint(&c, &at([100.0, 99.0, 20.0], 1.57), 20.0, &p),
            Hint::Land
        );
    }

    fn frame(view: CameraView, depth: f32, target_pixels: usize) -> (CameraFrame, InstanceFrame) {
        let mut ids = vec![0; 64];
        ids[..target_pixels].fill(42);
        let frame = CameraFrame {
            view,
            width: 8,
            height: 8,
            rgb: vec![0; 192],
            depth: vec![depth; 64],
        };
        let instances = InstanceFrame {
            view,
            width: 8,
            height: 8,
            ids,
        };
        (frame, instances)
    }

    fn rendered(views: &[(CameraFrame, InstanceFrame)]) -> Rendered {
        let (frames, instances) = views.iter().cloned().unzip();
        Rendered { frames, instances }
    }

    #[test]
    fn l2_helps_only_when_needed() {
        let c = AssistanceConfig::default();
        let p = path();
        let on_path = at([50.0, 0.0, 20.0], 0.0);
        let clear: Vec<_> = CameraView::ALL.iter().map(|&v| frame(v, 50.0, 0)).collect();
        assert_eq!(help_needed(&c, &rendered(&clear), &on_path, &p, 42), None);
        assert_eq!(
            hint_for_level(
                AssistanceLevel::L2,
                &c,
                &rendered(&clear),
                &on_path,
                20.0,
                &p,
                42
            ),
            None
        );
        assert_eq!(
            hint_for_level(
                AssistanceLevel::L1,
                &c,
                &rendered(&clear),
                &on_path,
                20.0,
                &p,
                42
            ),
            Some(Hint::Cruise)
        );

        let mut wall = clear.clone();
        wall[0] = frame(CameraView::Front, 9.0, 0);
        assert_eq!(
            help_needed(&c, &rendered(&wall), &on_path, &p, 42),
            Some(HelpReason::ObstacleNear)
        );
        let mut rear = clear.clone();
        rear[3] = frame(CameraView::Rear, 1.0, 0);
        assert_eq!(
            help_needed(&c, &rendered(&rear), &on_path, &p, 42),
            None,
            "rear view never triggers"
        );

        let off_path = at([50.0, 30.0, 20.0], 0.0);
        assert_eq!(
            help_needed(&c, &rendered(&clear), &off_path, &p, 42),
            Some(HelpReason::Drifting)
        );

        let mut seen = clear.clone();
        seen[1] = frame(CameraView::Left, 50.0, 4);
        assert_eq!(
            help_needed(&c, &rendered(&seen), &on_path, &p, 42),
            Some(HelpReason::TargetInView)
        );
        seen[1] = frame(CameraView::Left, 50.0, 3);
        assert_eq!(help_needed(&c, &rendered(&seen), &on_path, &p, 42), None);
    }

    #[test]
    fn l3_never_helps() {
        let c = AssistanceConfig::default();
        let frames: Vec<_> = CameraView::ALL.iter().map(|&v| frame(v, 1.0, 64)).collect();
        assert_eq!(
            hint_for_level(
                AssistanceLevel::L3,
                &c,
                &rendered(&frames),
                &at([0.0; 3], 0.0),
                0.0,
                &path(),
                42
            ),
            None
        );
    }
}
