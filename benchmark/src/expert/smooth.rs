//! Smoothing the any-angle polyline into a flyable trajectory, and sampling the reference path.
//!
//! The polyline keeps the grid's clearance everywhere, but a minimum-jerk spline through its
//! corners swings wide of them. Long straight stretches get extra via points every
//! `max_spline_segment_m`, which keeps the spline on the line. Every spline is swept against the
//! exact rapier geometry with a ball of the airframe radius plus `check_clearance_m`, and must stay
//! within `max_deviation_m` of the polyline; where it hits something or strays, the corner nearest
//! the problem is
//! first *tightened* (via points `corner_tighten_m` before and after it pull the spline onto the
//! polyline) and, if it still hits, becomes a *stop*: the trajectory splits there into pieces that
//! each start and end at rest. A piece that is a single straight segment between stops follows
//! the polyline exactly, so the refinement always ends.

use nalgebra::Vector3;
use openvln_schemas::Vec3;
use openvln_world::trajectory::{BoundaryState, Trajectory};
use openvln_world::world::{World, glam_vec};
use rapier3d::glamx::Vec3 as GVec3;
use rapier3d::parry::query::ShapeCastOptions;
use rapier3d::prelude::*;

use super::{ExpertConfig, ExpertError};

/// Time step of the fine sampling used to measure arc length, seconds.
const ARC_DT: f64 = 0.02;

/// A sequence of trajectories flown back to back; each piece starts and ends at rest.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceTrajectory {
    pieces: Vec<Trajectory>,
    starts: Vec<f64>,
    duration: f64,
}

impl ReferenceTrajectory {
    /// Chains `pieces` (each should start where the previous one ends). Panics when empty.
    pub fn new(pieces: Vec<Trajectory>) -> Self {
        assert!(!pieces.is_empty(), "a reference trajectory needs at least one piece");
        let mut starts = Vec::with_capacity(pieces.len());
        let mut clock = 0.0;
        for p in &pieces {
            starts.push(clock);
            clock += p.duration();
        }
        Self { pieces, starts, duration: clock }
    }

    pub fn pieces(&self) -> &[Trajectory] {
        &self.pieces
    }

    /// Total flight time, seconds.
    pub fn duration(&self) -> f64 {
        self.duration
    }

    fn piece_at(&self, t: f64) -> (&Trajectory, f64) {
        let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, self.duration) };
        let i = self.starts.partition_point(|&s| s <= t).saturating_sub(1);
        (&self.pieces[i], t - self.starts[i])
    }

    pub fn position(&self, t: f64) -> Vector3<f64> {
        let (p, local) = self.piece_at(t);
        p.position(local)
    }

    pub fn velocity(&self, t: f64) -> Vector3<f64> {
        let (p, local) = self.piece_at(t);
        p.velocity(local)
    }

    pub fn acceleration(&self, t: f64) -> Vector3<f64> {
        let (p, local) = self.piece_at(t);
        p.acceleration(local)
    }

    pub fn start(&self) -> Vector3<f64> {
        self.position(0.0)
    }

    pub fn end(&self) -> Vector3<f64> {
        self.position(self.duration)
    }

    /// Points every `spacing` metres of arc length (measured on a fine time sampling, linearly
    /// interpolated), starting exactly at the start and ending exactly at the end (the last
    /// gap may be shorter than `spacing`).
    pub fn sample_by_distance(&self, spacing: f64) -> Vec<Vec3> {
        let spacing = if spacing.is_finite() && spacing > 0.0 { spacing } else { f64::INFINITY };
        let mut out: Vec<Vec3> = vec![self.start().into()];
        let steps = (self.duration / ARC_DT).ceil().max(1.0) as usize;
        let mut prev = self.start();
        let mut travelled = 0.0;
        let mut next_mark = spacing;
        for k in 1..=steps {
            let p = self.position(self.duration * k as f64 / steps as f64);
            let d = (p - prev).norm();
            while d > 0.0 && travelled + d >= next_mark {
                let f = (next_mark - travelled) / d;
                out.push((prev + (p - prev) * f).into());
                next_mark += spacing;
            }
            travelled += d;
            prev = p;
        }
        let end = self.end();
        let last = Vector3::from(*out.last().expect("the start is in"));
        if out.len() > 1 && (end - last).norm() < 1e-6 {
            *out.last_mut().expect("the start is in") = end.into();
        } else {
            out.push(end.into());
        }
        out
    }
}

/// Swept-ball collision checks against the world's fixed geometry.
///
/// Shape casts that *start* in contact are unreliable (parry may miss the hit, or misjudge the
/// motion as separating), so every sample point is also tested for overlap, and the casts between
/// overlap-free samples are then trustworthy. Colliders the ball already touches at the start of
/// the sweep (the ground, for a take-off) are exempt from the overlap tests only; the casts still
/// see them, so moving further into them is a hit.
struct Sweep<'w> {
    world: &'w World,
    ball: Ball,
    touching: Vec<ColliderHandle>,
}

impl<'w> Sweep<'w> {
    fn new(world: &'w World, start: &Vector3<f64>, radius: f64) -> Self {
        let ball = Ball::new(radius as f32);
        let touching = world
            .physics
            .query_pipeline()
            .intersect_shape(Pose::from_translation(glam_vec(start)), &ball)
            .map(|(h, _)| h)
            .collect();
        Self { world, ball, touching }
    }

    /// Whether moving the ball straight from `p` to `q` (overlap-free at `p`) touches anything.
    fn blocked(&self, p: &Vector3<f64>, q: &Vector3<f64>) -> bool {
        let exempt = |h: ColliderHandle, _: &Collider| !self.touching.contains(&h);
        let query = self.world.physics.query_pipeline_with_filter(QueryFilter::default().predicate(&exempt));
        if query.intersect_shape(Pose::from_translation(glam_vec(q)), &self.ball).next().is_some() {
            return true;
        }
        let motion = glam_vec(&(q - p));
        let options = ShapeCastOptions {
            max_time_of_impact: 1.0,
            target_distance: 0.0,
            stop_at_penetration: false,
            compute_impact_geometry_on_penetration: true,
        };
        motion != GVec3::ZERO
            && self
                .world
                .physics
                .query_pipeline()
                .cast_shape(&Pose::from_translation(glam_vec(p)), motion, &self.ball, options)
                .is_some()
    }
}

/// Whether a ball of `radius` moved straight from `a` to `b` touches nothing in `world` (starting
/// in contact while moving away, as when taking off, is not a hit).
pub fn segment_is_free(world: &World, a: &Vector3<f64>, b: &Vector3<f64>, radius: f64) -> bool {
    let sweep = Sweep::new(world, a, radius);
    let n = (b - a).norm().ceil().max(1.0) as usize;
    let at = |k: usize| a + (b - a) * (k as f64 / n as f64);
    (0..n).all(|k| !sweep.blocked(&at(k), &at(k + 1)))
}

/// Distance from `p` to the polyline through `points`.
pub(crate) fn distance_to_polyline(p: &Vector3<f64>, points: &[Vector3<f64>]) -> f64 {
    points
        .windows(2)
        .map(|w| {
            let (a, d) = (w[0], w[1] - w[0]);
            let t = if d.norm_squared() > 0.0 { ((p - a).dot(&d) / d.norm_squared()).clamp(0.0, 1.0) } else { 0.0 };
            (p - (a + d * t)).norm()
        })
        .fold(f64::INFINITY, f64::min)
}

/// Samples `traj` in pieces of at most about `step` metres; the first sample where the swept ball
/// hits something or the trajectory strays more than `max_deviation` from `polyline`.
fn first_problem(
    world: &World,
    traj: &Trajectory,
    radius: f64,
    step: f64,
    polyline: &[Vector3<f64>],
    max_deviation: f64,
) -> Option<Vector3<f64>> {
    let sweep = Sweep::new(world, &traj.position(0.0), radius);
    let length_estimate = traj.max_speed() * traj.duration();
    let n = ((length_estimate / step).ceil() as usize).clamp(4 * traj.segment_count(), 20_000);
    let mut prev = traj.position(0.0);
    for k in 1..=n {
        let next = traj.position(traj.duration() * k as f64 / n as f64);
        if distance_to_polyline(&next, polyline) > max_deviation {
            return Some(next);
        }
        if sweep.blocked(&prev, &next) {
            return Some(prev);
        }
        prev = next;
    }
    None
}

/// Turns `corners` (start first, goal last) into a collision-checked trajectory that starts and
/// ends at rest and also rests at the corners listed in `stops`.
pub fn smooth_path(
    world: &World,
    corners: &[Vector3<f64>],
    stops: &[usize],
    radius: f64,
    cfg: &ExpertConfig,
) -> Result<ReferenceTrajectory, ExpertError> {
    if corners.len() < 2 {
        let p = corners.first().copied().unwrap_or_else(Vector3::zeros);
        let t = Trajectory::with_durations(&BoundaryState::at_rest(p), &[], &BoundaryState::at_rest(p), &[0.5])?;
        return Ok(ReferenceTrajectory::new(vec![t]));
    }
    let n = corners.len();
    let mut is_stop = vec![false; n];
    is_stop[0] = true;
    is_stop[n - 1] = true;
    for &s in stops {
        if s < n {
            is_stop[s] = true;
        }
    }
    let mut smoother = Smoother { world, corners, radius: radius + cfg.check_clearance_m, cfg, tight: vec![false; n], is_stop };
    let bounds: Vec<usize> = (0..n).filter(|&i| smoother.is_stop[i]).collect();
    let mut pieces = Vec::new();
    for w in bounds.windows(2) {
        smoother.piece(w[0], w[1], &mut pieces)?;
    }
    Ok(ReferenceTrajectory::new(pieces))
}

struct Smoother<'a> {
    world: &'a World,
    corners: &'a [Vector3<f64>],
    radius: f64,
    cfg: &'a ExpertConfig,
    tight: Vec<bool>,
    is_stop: Vec<bool>,
}

impl Smoother<'_> {
    /// Via points of the piece `a..=b`: the corners (tightened ones with their extra points), and
    /// evenly spaced points on straight stretches longer than `max_spline_segment_m`, which keep
    /// the spline on the line next to much shorter segments.
    fn vias(&self, a: usize, b: usize) -> Vec<Vector3<f64>> {
        let c = self.corners;
        let mut knots = vec![c[a]];
        for i in a + 1..b {
            if self.tight[i] {
                let (inward, outward) = (c[i] - c[i - 1], c[i + 1] - c[i]);
                let d_in = self.cfg.corner_tighten_m.min(0.3 * inward.norm());
                let d_out = self.cfg.corner_tighten_m.min(0.3 * outward.norm());
                if d_in > 1e-6 {
                    knots.push(c[i] - inward.normalize() * d_in);
                }
                knots.push(c[i]);
                if d_out > 1e-6 {
                    knots.push(c[i] + outward.normalize() * d_out);
                }
            } else {
                knots.push(c[i]);
            }
        }
        knots.push(c[b]);
        let mut vias = Vec::new();
        for (k, w) in knots.windows(2).enumerate() {
            let pieces = ((w[1] - w[0]).norm() / self.cfg.max_spline_segment_m).ceil().max(1.0) as usize;
            vias.extend((1..pieces).map(|j| w[0] + (w[1] - w[0]) * (j as f64 / pieces as f64)));
            if k + 2 < knots.len() {
                vias.push(w[1]);
            }
        }
        vias
    }

    /// Plans corners `a..=b` as pieces resting at both ends, refining until collision-free.
    fn piece(&mut self, a: usize, b: usize, out: &mut Vec<Trajectory>) -> Result<(), ExpertError> {
        let c = self.corners;
        loop {
            let vias = self.vias(a, b);
            let traj = Trajectory::plan(&BoundaryState::at_rest(c[a]), &vias, &BoundaryState::at_rest(c[b]), &self.cfg.limits)?;
            let polyline = &c[a..=b];
            let problem = first_problem(self.world, &traj, self.radius, self.cfg.check_step_m, polyline, self.cfg.max_deviation_m);
            let Some(hit) = problem else {
                out.push(traj);
                return Ok(());
            };
            if b == a + 1 {
                return Err(ExpertError::SmoothingFailed { position: hit.into() });
            }
            let k = (a + 1..b)
                .min_by(|&i, &j| (c[i] - hit).norm().total_cmp(&(c[j] - hit).norm()))
                .expect("a piece with interior corners");
            if !self.tight[k] {
                self.tight[k] = true;
            } else {
                self.is_stop[k] = true;
                self.piece(a, k, out)?;
                return self.piece(k, b, out);
            }
        }
    }
}
