//! The long-horizon planner: turns the next waypoint (plus optional later ones) into a smooth,
//! dynamically feasible, collision-free trajectory.
//!
//! A minimum-jerk spline ([`Trajectory`]) is checked against the world by sweeping the UAV's ball
//! (inflated by a clearance) along it with rapier shape casts. When the direct spline is blocked
//! the planner tries, in order: climbing over the obstacle, shortening the hop to stop before it,
//! and side-stepping it. It reports [`PlanOutcome::Blocked`] when nothing works.

use nalgebra::Vector3;
use openvln_schemas::PlanOutcome;
use rapier3d::glamx::Vec3;
use rapier3d::parry::query::ShapeCastOptions;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::settings::{Interval, SettingError, check, check_list};
use crate::trajectory::{BoundaryState, Trajectory, TrajectoryError, TrajectoryLimits};
use crate::world::{World, glam_vec};

/// Planner settings (defaults and ranges documented per field).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerConfig {
    /// Speed and acceleration limits. Default 10 m/s and 6 m/s^2; ranges `max_speed` [1, 30] m/s
    /// and `max_accel` [0.5, 20] m/s^2 (the lower ends bound how long one hop takes). A partial
    /// table keeps these defaults for the field it leaves out.
    #[serde(deserialize_with = "partial_limits")]
    pub limits: TrajectoryLimits,
    /// Extra distance kept from obstacles on top of the UAV's radius. Default 0.5 m; range [0, 5].
    pub clearance_m: f64,
    /// Climb heights tried when the direct path is blocked. Default 3 and 6 m; at most
    /// [`MAX_CANDIDATES`] entries, each in (0, 50] m.
    pub climb_m: Vec<f64>,
    /// Fractions of the hop tried when shortening. Default 0.6 and 0.3; at most
    /// [`MAX_CANDIDATES`] entries, each in (0, 1).
    pub shorten: Vec<f64>,
    /// Sideways offsets tried, each to both sides. Default 3 and 6 m; at most [`MAX_CANDIDATES`]
    /// entries, each in (0, 50] m.
    pub side_step_m: Vec<f64>,
    /// Longest straight piece between swept-shape checks. Default 1 m; range [0.05, 10] (a sweep
    /// is capped at [`MAX_SWEEP_PIECES`] pieces whatever the step).
    pub check_step_m: f64,
    /// Check trajectories against the world and re-plan (default true). With false the commanded
    /// waypoint is flown blindly, for ablations and collision tests.
    pub avoid_obstacles: bool,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            limits: TrajectoryLimits {
                max_speed: 10.0,
                max_accel: 6.0,
            },
            clearance_m: 0.5,
            climb_m: vec![3.0, 6.0],
            shorten: vec![0.6, 0.3],
            side_step_m: vec![3.0, 6.0],
            check_step_m: 1.0,
            avoid_obstacles: true,
        }
    }
}

/// Most entries in each re-plan candidate list: each one costs a swept check per decision step.
pub const MAX_CANDIDATES: usize = 8;
/// Most pieces one swept-shape check is split into.
pub const MAX_SWEEP_PIECES: usize = 2000;

impl PlannerConfig {
    /// Checks every field against its documented range.
    pub fn validate(&self) -> Result<(), SettingError> {
        check(
            "planner.limits.max_speed",
            self.limits.max_speed,
            Interval::closed(1.0, 30.0).unit("m/s"),
        )?;
        check(
            "planner.limits.max_accel",
            self.limits.max_accel,
            Interval::closed(0.5, 20.0).unit("m/s^2"),
        )?;
        check(
            "planner.clearance_m",
            self.clearance_m,
            Interval::closed(0.0, 5.0).unit("m"),
        )?;
        check_list(
            "planner.climb_m",
            &self.climb_m,
            MAX_CANDIDATES,
            Interval::above(0.0, 50.0).unit("m"),
        )?;
        check_list(
            "planner.shorten",
            &self.shorten,
            MAX_CANDIDATES,
            Interval::open(0.0, 1.0),
        )?;
        check_list(
            "planner.side_step_m",
            &self.side_step_m,
            MAX_CANDIDATES,
            Interval::above(0.0, 50.0).unit("m"),
        )?;
        check(
            "planner.check_step_m",
            self.check_step_m,
            Interval::closed(0.05, 10.0).unit("m"),
        )
    }

    /// How many candidate trajectories one [`plan`] call may try.
    pub fn candidate_budget(&self) -> usize {
        1 + self.climb_m.len() + self.shorten.len() + 2 * self.side_step_m.len()
    }
}

/// `[planner.limits]` with either field left out takes that field from [`PlannerConfig`]'s
/// default, not from [`TrajectoryLimits`]'s (which differs): a default never replaces a given
/// value, and the planner's documented default is what a missing field means.
fn partial_limits<'de, D: serde::Deserializer<'de>>(d: D) -> Result<TrajectoryLimits, D::Error> {
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Partial {
        max_speed: Option<f64>,
        max_accel: Option<f64>,
    }
    let p = Partial::deserialize(d)?;
    let default = PlannerConfig::default().limits;
    Ok(TrajectoryLimits {
        max_speed: p.max_speed.unwrap_or(default.max_speed),
        max_accel: p.max_accel.unwrap_or(default.max_accel),
    })
}

/// A collision-checked trajectory and how it was found.
#[derive(Debug, Clone)]
pub struct Plan {
    pub trajectory: Trajectory,
    /// Where the trajectory ends (the commanded waypoint unless re-planned).
    pub goal: Vector3<f64>,
    pub outcome: PlanOutcome,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PlanError {
    #[error(
        "no collision-free trajectory to the waypoint: re-planning gave up after {tried} candidates \
         (budget: the direct path plus planner.climb_m, planner.shorten and both sides of planner.side_step_m)"
    )]
    Blocked { tried: usize },
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
}

/// What the planner must not hit, and what it may ignore (the UAV itself and its take-off pad).
pub struct Obstacles<'a> {
    pub world: &'a World,
    pub uav: Option<RigidBodyHandle>,
    pub pad: Option<ColliderHandle>,
    /// UAV collider radius, metres.
    pub radius: f64,
}

impl Obstacles<'_> {
    fn query(&self) -> QueryPipeline<'_> {
        let mut filter = QueryFilter::default();
        if let Some(b) = self.uav {
            filter = filter.exclude_rigid_body(b);
        }
        if let Some(c) = self.pad {
            filter = filter.exclude_collider(c);
        }
        self.world.physics.query_pipeline_with_filter(filter)
    }

    /// Sweeps a ball of `radius + clearance` along the trajectory; true when nothing is in the way.
    /// Starting in contact while moving away (e.g. taking off) is not a hit.
    pub fn trajectory_is_free(&self, traj: &Trajectory, clearance: f64, step: f64) -> bool {
        let ball = Ball::new((self.radius + clearance) as f32);
        let query = self.query();
        let length_estimate = traj.max_speed() * traj.duration();
        // Float-to-int casts saturate (NaN gives 0), so the clamp always yields a bounded count.
        let n = ((length_estimate / step).ceil() as usize)
            .clamp(4 * traj.segment_count(), MAX_SWEEP_PIECES);
        let options = ShapeCastOptions {
            max_time_of_impact: 1.0,
            target_distance: 0.0,
            stop_at_penetration: false,
            compute_impact_geometry_on_penetration: false,
        };
        let mut prev = traj.position(0.0);
        for k in 1..=n {
            let next = traj.position(traj.duration() * k as f64 / n as f64);
            let motion = glam_vec(&(next - prev));
            let pose = Pose::from_translation(glam_vec(&prev));
            if motion != Vec3::ZERO && query.cast_shape(&pose, motion, &ball, options).is_some() {
                return false;
            }
            prev = next;
        }
        true
    }

    /// Whether a UAV-sized ball (with clearance) at `p` overlaps anything.
    pub fn point_is_free(&self, p: &Vector3<f64>, clearance: f64) -> bool {
        let ball = Ball::new((self.radius + clearance) as f32);
        self.query()
            .intersect_shape(Pose::from_translation(glam_vec(p)), &ball)
            .next()
            .is_none()
    }
}

/// Plans from `start` to `goal` (then through `later`, ending at rest at the last point).
pub fn plan(
    obstacles: &Obstacles<'_>,
    start: &BoundaryState,
    goal: Vector3<f64>,
    later: &[Vector3<f64>],
    cfg: &PlannerConfig,
) -> Result<Plan, PlanError> {
    let p0 = start.position;
    let attempt =
        |via: &[Vector3<f64>], end: Vector3<f64>| -> Result<Option<Trajectory>, PlanError> {
            let traj = Trajectory::plan(start, via, &BoundaryState::at_rest(end), &cfg.limits)?;
            if !cfg.avoid_obstacles {
                return Ok(Some(traj));
            }
            Ok(obstacles
                .trajectory_is_free(&traj, cfg.clearance_m, cfg.check_step_m)
                .then_some(traj))
        };
    let mut direct: Vec<Vector3<f64>> = vec![goal];
    direct.extend_from_slice(later);
    let last = *direct.last().expect("goal is present");
    if let Some(t) = attempt(&direct[..direct.len() - 1], last)? {
        return Ok(Plan {
            trajectory: t,
            goal,
            outcome: PlanOutcome::Direct,
        });
    }
    let replanned = |trajectory, goal| {
        Ok(Plan {
            trajectory,
            goal,
            outcome: PlanOutcome::Replanned,
        })
    };
    let up = Vector3::z();
    for &h in &cfg.climb_m {
        // Rise first, then fly over at the higher altitude.
        let (rise, high_goal) = (p0 + up * h, goal + up * h);
        if obstacles.point_is_free(&high_goal, cfg.clearance_m)
            && let Some(t) = attempt(&[rise], high_goal)?
        {
            return replanned(t, high_goal);
        }
    }
    for &f in &cfg.shorten {
        let short = p0 + (goal - p0) * f;
        if let Some(t) = attempt(&[], short)? {
            return replanned(t, short);
        }
    }
    let hop = goal - p0;
    let side = Vector3::new(-hop.y, hop.x, 0.0)
        .try_normalize(1e-9)
        .unwrap_or_else(Vector3::y);
    for &s in &cfg.side_step_m {
        for sign in [1.0, -1.0] {
            let offset = side * (s * sign);
            let stepped = goal + offset;
            if let Some(t) = attempt(&[p0 + offset], stepped)? {
                return replanned(t, stepped);
            }
        }
    }
    Err(PlanError::Blocked {
        tried: cfg.candidate_budget(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::tests::box_scene;

    fn obstacles(world: &World) -> Obstacles<'_> {
        Obstacles {
            world,
            uav: None,
            pad: None,
            radius: 0.3,
        }
    }

    #[test]
    fn open_air_is_flown_directly() {
        let world = World::new(box_scene(&[]));
        let start = BoundaryState::at_rest(Vector3::new(100.0, 100.0, 20.0));
        let p = plan(
            &obstacles(&world),
            &start,
            Vector3::new(108.0, 100.0, 22.0),
            &[],
            &PlannerConfig::default(),
        )
        .unwrap();
        assert_eq!(p.outcome, PlanOutcome::Direct);
        assert!((p.trajectory.position(p.trajectory.duration()) - p.goal).norm() < 1e-6);
    }

    #[test]
    fn planner_climbs_over_a_low_wall() {
        // A wall 4 m high across the path (top at z = 4), flying at 2 m.
        let world = World::new(box_scene(&[([105.0, 100.0, 2.0], [0.5, 20.0, 2.0])]));
        let start = BoundaryState::at_rest(Vector3::new(100.0, 100.0, 2.0));
        let goal = Vector3::new(110.0, 100.0, 2.0);
        let o = obstacles(&world);
        let p = plan(&o, &start, goal, &[], &PlannerConfig::default()).unwrap();
        assert_eq!(p.outcome, PlanOutcome::Replanned);
        assert!(p.goal.z > 4.0, "should have climbed: {:?}", p.goal);
        assert!(o.trajectory_is_free(&p.trajectory, 0.5, 0.5));
    }

    #[test]
    fn planner_avoids_a_tall_wall_by_stopping_short() {
        // A 100 m wall: climbing 6 m is not enough, so the hop is shortened.
        let world = World::new(box_scene(&[([106.0, 100.0, 50.0], [0.5, 40.0, 50.0])]));
        let start = BoundaryState::at_rest(Vector3::new(100.0, 100.0, 20.0));
        let goal = Vector3::new(110.0, 100.0, 20.0);
        let o = obstacles(&world);
        let p = plan(&o, &start, goal, &[], &PlannerConfig::default()).unwrap();
        assert_eq!(p.outcome, PlanOutcome::Replanned);
        assert!(
            p.goal.x < 105.5 - 0.8,
            "must stay clear of the wall: {:?}",
            p.goal
        );
        // Every sampled point keeps the UAV clear of the wall face at x = 105.5.
        for q in p.trajectory.sample(0.05) {
            assert!(q.x < 105.5 - 0.3, "{q:?}");
        }
    }

    #[test]
    fn planner_side_steps_a_pillar() {
        // A tall thin pillar right at the goal: cannot climb, shortened hops still end inside
        // the inflated pillar's reach only at 0.6; the planner must find some free plan.
        let world = World::new(box_scene(&[([110.0, 100.0, 60.0], [1.0, 1.0, 60.0])]));
        let start = BoundaryState::at_rest(Vector3::new(100.0, 100.0, 20.0));
        let o = obstacles(&world);
        let p = plan(
            &o,
            &start,
            Vector3::new(110.0, 100.0, 20.0),
            &[],
            &PlannerConfig::default(),
        )
        .unwrap();
        assert_eq!(p.outcome, PlanOutcome::Replanned);
        assert!(o.trajectory_is_free(&p.trajectory, 0.5, 0.5));
    }

    #[test]
    fn boxed_in_uav_is_blocked() {
        // Walls on every side, close enough that no candidate fits.
        let c = [100.0, 100.0, 20.0];
        let walls = [
            ([c[0] + 2.0, c[1], c[2]], [0.2, 3.0, 40.0]),
            ([c[0] - 2.0, c[1], c[2]], [0.2, 3.0, 40.0]),
            ([c[0], c[1] + 2.0, c[2]], [3.0, 0.2, 40.0]),
            ([c[0], c[1] - 2.0, c[2]], [3.0, 0.2, 40.0]),
            ([c[0], c[1], c[2] + 2.5], [3.0, 3.0, 0.2]),
        ];
        let world = World::new(box_scene(&walls));
        let start = BoundaryState::at_rest(Vector3::from(c.map(|v| v as f64)));
        let r = plan(
            &obstacles(&world),
            &start,
            Vector3::new(110.0, 100.0, 20.0),
            &[],
            &PlannerConfig::default(),
        );
        assert_eq!(r.unwrap_err(), PlanError::Blocked { tried: 9 });
    }
}
