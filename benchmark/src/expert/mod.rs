//! The expert path planner: collision-free reference paths from a start pose to a viewpoint near
//! the target object, verified by flying them.
//!
//! The pipeline for one episode ([`ExpertPlanner::plan_episode_path`]):
//!
//! 1. **Occupancy grid** ([`OccupancyGrid`], built once per scene and shared): a 3-D voxel bitset
//!    (2 m by default) over the scene up to an altitude ceiling, rasterised from the rapier world's
//!    colliders with exact point-to-shape distances and inflated so that *every point* of a free
//!    voxel keeps at least `clearance_m` from every surface. Free space is split into connected
//!    components once, so an unreachable goal is reported instantly.
//! 2. **Start anchor**: a ground start lies in the inflated ground layer; the UAV takes off
//!    vertically to the lowest free voxel above it (the climb is checked against the exact
//!    geometry), and the search starts there.
//! 3. **Viewpoint** ([`choose_viewpoint`]): a free voxel centre within `viewpoint_max_distance_m` of
//!    the object's centre, with line of sight to it, preferring a moderate distance and a view from
//!    above.
//! 4. **Search** ([`find_path`]): weighted A* on the 26-connected grid with the exact octile
//!    heuristic and an expansion budget, followed by string pulling (greedy line-of-sight
//!    shortcuts), giving an any-angle polyline whose every point keeps `clearance_m`.
//! 5. **Smoothing** ([`smooth_path`]): a minimum-jerk spline through the corners; where the spline
//!    hits an obstacle (swept-ball check against the rapier world) or strays too far from the
//!    polyline, the corner nearest the problem is first tightened with extra via points and then
//!    turned into a stop, down to straight rest-to-rest segments. The result is sampled every
//!    `sample_spacing_m` metres.
//! 6. **Verification** ([`verify_by_flying`]): the trajectory is flown with the simulator's
//!    controller in a private copy of the world; any contact rejects the episode.

mod flight;
mod grid;
mod search;
mod smooth;
mod viewpoint;

#[cfg(test)]
mod tests;

use std::sync::Mutex;
use std::time::Instant;

use nalgebra::Vector3;
use openvln_schemas::Vec3;
use openvln_world::flight::{AirframeConfig, ControllerGains};
use openvln_world::scene::InstanceKind;
use openvln_world::trajectory::{TrajectoryError, TrajectoryLimits};
use openvln_world::world::World;
use serde::{Deserialize, Serialize};

pub use flight::{FlightReport, verify_by_flying};
pub use grid::{Cell, OccupancyGrid};
pub use search::{GridPath, find_path, pull_string};
pub use smooth::{ReferenceTrajectory, segment_is_free, smooth_path};
pub use viewpoint::{choose_viewpoint, viewpoint_candidates};

/// Expert planner settings (defaults documented per field).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExpertConfig {
    /// Edge of one voxel of the occupancy grid, metres (default 2).
    pub resolution_m: f64,
    /// Distance every point of a free voxel keeps from every surface, measured from the UAV's
    /// centre, metres (default 1.5: the 0.3 m airframe radius plus a 1.2 m margin).
    pub clearance_m: f64,
    /// Top of the grid and of the search volume, metres above the ground plane (default 120).
    pub ceiling_m: f64,
    /// Optional cruise floor, metres above the ground plane: voxels whose centre is lower are only
    /// used within `terminal_radius_m` (horizontally) of the start and the goal (default none: the
    /// search may fly as low as the clearance allows).
    pub min_cruise_altitude_m: Option<f64>,
    /// Horizontal radius around the start and the goal inside which the cruise floor does not
    /// apply, metres (default 20).
    pub terminal_radius_m: f64,
    /// Weight on the A* heuristic; 1 is optimal A*, larger is faster and less optimal
    /// (default 1.5, at most 50 % longer than the grid optimum before string pulling).
    pub heuristic_weight: f64,
    /// Node expansions after which the search gives up with [`ExpertError::BudgetExceeded`]
    /// (default 300 000).
    pub max_expansions: usize,
    /// Highest vertical climb from the start to the first free voxel, metres (default 40).
    pub max_takeoff_climb_m: f64,
    /// When climbing does not reach free space, how far sideways the start may move (straight,
    /// checked against the exact geometry) to reach a free voxel, metres (default 6).
    pub escape_radius_m: f64,
    /// Clearance on top of the airframe radius with which the smoothed trajectory is swept against
    /// the exact geometry, metres (default 0.5, the simulator planner's).
    pub check_clearance_m: f64,
    /// Longest straight piece between swept-ball checks, metres (default 1).
    pub check_step_m: f64,
    /// How far before and after a corner the extra via points of a tightened corner go, metres
    /// (default 3; at most 30 % of either adjacent segment).
    pub corner_tighten_m: f64,
    /// Longest spline segment: straight stretches of the polyline get evenly spaced via points at
    /// most this far apart, metres (default 30).
    pub max_spline_segment_m: f64,
    /// Largest distance the smoothed trajectory may stray from the polyline before its nearest
    /// corner is tightened or made a stop, metres (default 2).
    pub max_deviation_m: f64,
    /// Speed and acceleration limits of the smoothed trajectory (default 8 m/s, 4 m/s^2).
    pub limits: TrajectoryLimits,
    /// Spacing of the points of the output reference path, metres (default 2).
    pub sample_spacing_m: f64,
    /// Largest distance from the viewpoint to the target object's centre, metres (default 12:
    /// well inside the 20 m success radius).
    pub viewpoint_max_distance_m: f64,
    /// Preferred gap between the viewpoint and the object's bounding box, metres (default 6).
    pub viewpoint_preferred_gap_m: f64,
    /// Preferred elevation band of the view onto the object's centre, degrees (default 20 to 60).
    pub viewpoint_elevation_deg: [f64; 2],
    /// Time the flight check holds the final position after the trajectory ends, seconds
    /// (default 1, the simulator's settle time).
    pub settle_time_s: f64,
    /// A start this close above the surface (below the UAV's centre, metres) takes off from a pad,
    /// as in the simulator (default 1.5).
    pub ground_start_m: f64,
    /// Largest tracking error the flight check accepts, metres (default 2).
    pub max_tracking_error_m: f64,
}

impl Default for ExpertConfig {
    fn default() -> Self {
        Self {
            resolution_m: 2.0,
            clearance_m: 1.5,
            ceiling_m: 120.0,
            min_cruise_altitude_m: None,
            terminal_radius_m: 20.0,
            heuristic_weight: 1.5,
            max_expansions: 300_000,
            max_takeoff_climb_m: 40.0,
            escape_radius_m: 6.0,
            check_clearance_m: 0.5,
            check_step_m: 1.0,
            corner_tighten_m: 3.0,
            max_spline_segment_m: 30.0,
            max_deviation_m: 2.0,
            limits: TrajectoryLimits { max_speed: 8.0, max_accel: 4.0 },
            sample_spacing_m: 2.0,
            viewpoint_max_distance_m: 12.0,
            viewpoint_preferred_gap_m: 6.0,
            viewpoint_elevation_deg: [20.0, 60.0],
            settle_time_s: 1.0,
            ground_start_m: 1.5,
            max_tracking_error_m: 2.0,
        }
    }
}

impl ExpertConfig {
    /// Checks every field, naming the first offending one.
    pub fn validate(&self) -> Result<(), ExpertError> {
        let bad = |field: &'static str, reason: String| Err(ExpertError::InvalidConfig { field, reason });
        let positive = [
            ("resolution_m", self.resolution_m),
            ("clearance_m", self.clearance_m),
            ("ceiling_m", self.ceiling_m),
            ("heuristic_weight", self.heuristic_weight),
            ("check_step_m", self.check_step_m),
            ("max_spline_segment_m", self.max_spline_segment_m),
            ("max_deviation_m", self.max_deviation_m),
            ("sample_spacing_m", self.sample_spacing_m),
            ("viewpoint_max_distance_m", self.viewpoint_max_distance_m),
            ("max_tracking_error_m", self.max_tracking_error_m),
            ("limits.max_speed", self.limits.max_speed),
            ("limits.max_accel", self.limits.max_accel),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, format!("must be positive and finite, got {v}"));
            }
        }
        let non_negative = [
            ("terminal_radius_m", self.terminal_radius_m),
            ("max_takeoff_climb_m", self.max_takeoff_climb_m),
            ("escape_radius_m", self.escape_radius_m),
            ("check_clearance_m", self.check_clearance_m),
            ("corner_tighten_m", self.corner_tighten_m),
            ("viewpoint_preferred_gap_m", self.viewpoint_preferred_gap_m),
            ("settle_time_s", self.settle_time_s),
            ("ground_start_m", self.ground_start_m),
        ];
        for (field, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, format!("must be non-negative and finite, got {v}"));
            }
        }
        if self.heuristic_weight < 1.0 {
            return bad("heuristic_weight", format!("must be at least 1, got {}", self.heuristic_weight));
        }
        if self.max_expansions == 0 {
            return bad("max_expansions", "must be positive".into());
        }
        if let Some(a) = self.min_cruise_altitude_m
            && !(a.is_finite() && a >= 0.0)
        {
            return bad("min_cruise_altitude_m", format!("must be non-negative and finite, got {a}"));
        }
        let [lo, hi] = self.viewpoint_elevation_deg;
        if !(lo.is_finite() && hi.is_finite() && (-90.0..=90.0).contains(&lo) && lo <= hi && hi <= 90.0) {
            return bad("viewpoint_elevation_deg", format!("must be an ordered pair within [-90, 90], got {:?}", [lo, hi]));
        }
        Ok(())
    }
}

/// Why no expert path was produced. [`ExpertError::reason`] gives a short stable code for tallies.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExpertError {
    #[error("invalid expert config: {field}: {reason}")]
    InvalidConfig { field: &'static str, reason: String },
    #[error("the grid would have {cells} voxels ({dims:?}); at most 2^32 with at most 65535 along x")]
    GridTooLarge { dims: [usize; 3], cells: u128 },
    #[error("scene {scene} has no object with instance id {id}")]
    UnknownTarget { scene: u32, id: u32 },
    #[error("start {start:?} is not finite or lies outside the grid")]
    StartOutOfBounds { start: Vec3 },
    #[error("start {start:?}: no free voxel reachable straight up or nearby (the take-off is blocked)")]
    StartBlocked { start: Vec3 },
    #[error("goal {goal:?} is not in free space")]
    GoalBlocked { goal: Vec3 },
    #[error("no free viewpoint with line of sight within {max_distance_m} m of object {id}")]
    NoViewpoint { id: u32, max_distance_m: f64 },
    #[error("no path: {reason}")]
    NoPath { reason: String },
    #[error("search gave up after {expansions} node expansions")]
    BudgetExceeded { expansions: usize },
    #[error("smoothing failed: even the straight segment through {position:?} is blocked")]
    SmoothingFailed { position: Vec3 },
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
    #[error("the flight check collided with instance {instance} at t = {time_s:.2} s, {position:?}")]
    Collision { instance: u32, time_s: f64, position: Vec3 },
    #[error("the flight check strayed {error_m:.2} m from the reference at t = {time_s:.2} s")]
    TrackingError { error_m: f64, time_s: f64 },
}

impl ExpertError {
    /// A short stable code for counting rejections ("no_path", "collision", ...).
    pub fn reason(&self) -> &'static str {
        match self {
            ExpertError::InvalidConfig { .. } => "invalid_config",
            ExpertError::GridTooLarge { .. } => "grid_too_large",
            ExpertError::UnknownTarget { .. } => "unknown_target",
            ExpertError::StartOutOfBounds { .. } => "start_out_of_bounds",
            ExpertError::StartBlocked { .. } => "start_blocked",
            ExpertError::GoalBlocked { .. } => "goal_blocked",
            ExpertError::NoViewpoint { .. } => "no_viewpoint",
            ExpertError::NoPath { .. } => "no_path",
            ExpertError::BudgetExceeded { .. } => "budget_exceeded",
            ExpertError::SmoothingFailed { .. } => "smoothing_failed",
            ExpertError::Trajectory(_) => "trajectory",
            ExpertError::Collision { .. } => "collision",
            ExpertError::TrackingError { .. } => "tracking_error",
        }
    }
}

/// A planned (not yet flown) reference path.
#[derive(Debug, Clone)]
pub struct PlannedPath {
    /// Reference points every `sample_spacing_m` along the smoothed trajectory; the first is the
    /// start, the last the viewpoint.
    pub path: Vec<Vec3>,
    /// Length of `path` as a polyline, metres.
    pub length_m: f64,
    pub viewpoint: Vec3,
    /// Corners of the any-angle polyline: start, take-off point (for ground starts), corners,
    /// viewpoint.
    pub corners: Vec<Vec3>,
    /// The smoothed, collision-checked trajectory the path samples.
    pub trajectory: ReferenceTrajectory,
    /// A* node expansions.
    pub expansions: usize,
    /// Wall time of the planning (grid search, smoothing, sampling), seconds.
    pub planning_s: f64,
}

/// A verified expert path: the plan and the report of flying it. Derefs to the plan.
#[derive(Debug, Clone)]
pub struct ExpertPath {
    pub plan: PlannedPath,
    pub flight: FlightReport,
}

impl std::ops::Deref for ExpertPath {
    type Target = PlannedPath;
    fn deref(&self) -> &PlannedPath {
        &self.plan
    }
}

/// Plans expert paths in one scene. Holds the shared world and grid by reference, and a small pool
/// of private worlds for the flight checks, so one planner serves many threads (it is `Sync`).
pub struct ExpertPlanner<'a> {
    world: &'a World,
    grid: &'a OccupancyGrid,
    cfg: ExpertConfig,
    airframe: AirframeConfig,
    gains: ControllerGains,
    flight_worlds: Mutex<Vec<World>>,
}

impl<'a> ExpertPlanner<'a> {
    /// A planner over `world` with the default airframe and controller (see
    /// [`ExpertPlanner::with_flight`]). `grid` should be built from the same world, which should
    /// hold no UAV or take-off pad (the exact checks see every collider).
    pub fn new(world: &'a World, grid: &'a OccupancyGrid, cfg: ExpertConfig) -> Self {
        Self {
            world,
            grid,
            cfg,
            airframe: AirframeConfig::default(),
            gains: ControllerGains::default(),
            flight_worlds: Mutex::new(Vec::new()),
        }
    }

    /// Uses these airframe settings and controller gains for the flight check (and the airframe's
    /// radius for the trajectory sweep).
    pub fn with_flight(mut self, airframe: AirframeConfig, gains: ControllerGains) -> Self {
        self.airframe = airframe;
        self.gains = gains;
        self
    }

    pub fn config(&self) -> &ExpertConfig {
        &self.cfg
    }

    pub fn grid(&self) -> &OccupancyGrid {
        self.grid
    }

    pub fn world(&self) -> &World {
        self.world
    }

    /// Plans, smooths and flies the expert path from `start` to a viewpoint of object `target`.
    pub fn plan_episode_path(&self, start: Vec3, target: u32) -> Result<ExpertPath, ExpertError> {
        let plan = self.plan_reference(start, target)?;
        let flight = self.verify(&plan.trajectory)?;
        Ok(ExpertPath { plan, flight })
    }

    /// Everything but the flight check.
    pub fn plan_reference(&self, start: Vec3, target: u32) -> Result<PlannedPath, ExpertError> {
        let clock = Instant::now();
        self.cfg.validate()?;
        let scene = self.world.scene();
        let instance = scene
            .instance(target)
            .filter(|i| i.kind == InstanceKind::Object)
            .ok_or(ExpertError::UnknownTarget { scene: scene.id, id: target })?;
        let s = Vector3::from(start);
        if !s.iter().all(|v| v.is_finite()) || self.grid.cell_of(&s).is_none() {
            return Err(ExpertError::StartOutOfBounds { start });
        }
        let radius = self.airframe.radius_m;
        let anchor = self.anchor(&s, radius)?;
        let anchor_cell = self.grid.cell_of(&anchor).expect("anchors are in free voxels");
        let candidates = viewpoint_candidates(self.world, self.grid, instance, &self.cfg);
        if candidates.is_empty() {
            return Err(ExpertError::NoViewpoint { id: target, max_distance_m: self.cfg.viewpoint_max_distance_m });
        }
        let goal = candidates
            .iter()
            .map(|c| Vector3::from(*c))
            .find(|c| self.grid.cell_of(c).is_some_and(|g| self.grid.connected(anchor_cell, g)))
            .ok_or_else(|| ExpertError::NoPath {
                reason: format!(
                    "none of the {} viewpoints of object {target} is connected to the start's free space",
                    candidates.len()
                ),
            })?;
        let found = find_path(self.grid, &anchor, &goal, &self.cfg)?;
        let mut corners = Vec::with_capacity(found.corners.len() + 1);
        let mut stops = Vec::new();
        if anchor != s {
            corners.push(s);
            stops.push(1);
        }
        corners.extend(found.corners.iter().map(|c| Vector3::from(*c)));
        let trajectory = smooth_path(self.world, &corners, &stops, radius, &self.cfg)?;
        let mut path = trajectory.sample_by_distance(self.cfg.sample_spacing_m);
        // Exactly the given start and the chosen viewpoint, free of spline round-off.
        path[0] = start;
        *path.last_mut().expect("at least two points") = goal.into();
        let length_m = path.windows(2).map(|w| (Vector3::from(w[1]) - Vector3::from(w[0])).norm()).sum();
        Ok(PlannedPath {
            path,
            length_m,
            viewpoint: goal.into(),
            corners: corners.iter().map(|c| (*c).into()).collect(),
            trajectory,
            expansions: found.expansions,
            planning_s: clock.elapsed().as_secs_f64(),
        })
    }

    /// Flies `trajectory` in a private world from the pool (built from the scene on first use).
    pub fn verify(&self, trajectory: &ReferenceTrajectory) -> Result<FlightReport, ExpertError> {
        let pooled = self.flight_worlds.lock().unwrap_or_else(|e| e.into_inner()).pop();
        let mut world = pooled.unwrap_or_else(|| World::new(self.world.scene().clone()));
        let report = verify_by_flying(&mut world, trajectory, &self.airframe, &self.gains, &self.cfg);
        self.flight_worlds.lock().unwrap_or_else(|e| e.into_inner()).push(world);
        report
    }

    /// Where the search starts: `start` itself when its voxel is free; otherwise the lowest free
    /// voxel straight above it (a vertical take-off), or failing that the nearest free voxel within
    /// `escape_radius_m`, reached by a straight move checked against the exact geometry.
    fn anchor(&self, start: &Vector3<f64>, radius: f64) -> Result<Vector3<f64>, ExpertError> {
        let grid = self.grid;
        let cell = grid.cell_of(start).ok_or(ExpertError::StartOutOfBounds { start: (*start).into() })?;
        if !grid.is_occupied(cell) {
            return Ok(*start);
        }
        let clear = |to: &Vector3<f64>| segment_is_free(self.world, start, to, radius + self.cfg.check_clearance_m);
        let [_, _, nz] = grid.dims();
        for z in cell[2] + 1..nz {
            let c = [cell[0], cell[1], z];
            let top = Vector3::new(start.x, start.y, grid.center(c).z);
            if top.z - start.z > self.cfg.max_takeoff_climb_m {
                break;
            }
            if !grid.is_occupied(c) {
                if clear(&top) {
                    return Ok(top);
                }
                break;
            }
        }
        let reach = (self.cfg.escape_radius_m / grid.resolution()).ceil() as i64;
        let mut near: Vec<(f64, Vector3<f64>)> = Vec::new();
        for dz in -reach..=reach {
            for dy in -reach..=reach {
                for dx in -reach..=reach {
                    let c = [cell[0] as i64 + dx, cell[1] as i64 + dy, cell[2] as i64 + dz];
                    let Some(c) = grid.checked_cell(c) else { continue };
                    if grid.is_occupied(c) {
                        continue;
                    }
                    let p = grid.center(c);
                    let d = (p - start).norm();
                    if d <= self.cfg.escape_radius_m {
                        near.push((d, p));
                    }
                }
            }
        }
        near.sort_by(|a, b| a.0.total_cmp(&b.0));
        near.into_iter()
            .map(|(_, p)| p)
            .find(|p| clear(p))
            .ok_or(ExpertError::StartBlocked { start: (*start).into() })
    }
}
