//! Smooth trajectories for the long-horizon planner: piecewise quintic (minimum-jerk) splines.
//!
//! Minimising the integral of squared jerk through fixed waypoints yields, per axis, a quintic
//! polynomial on every segment that is C4-continuous at the interior knots. With `n` segments that
//! is exactly `6n` unknowns per axis, fixed by:
//!
//! * 3 start conditions (position, velocity, acceleration),
//! * 3 end conditions (position, velocity, acceleration),
//! * per interior knot: 2 position conditions (segment `i` ends and segment `i + 1` starts at the
//!   waypoint) and 4 continuity conditions (velocity, acceleration, jerk, snap).
//!
//! The matrix depends only on the segment durations, so it is assembled and factorised once
//! (pivoted LU, faer) and solved for the three axes as three right-hand-side columns. Each segment
//! uses its own local time `t ∈ [0, T_i]` rather than global time, and the solve works on
//! normalised-time coefficients with equilibrated rows, so the system stays well conditioned even
//! for flights of many minutes.

use std::f64::consts::{PI, TAU};

use faer::Mat;
use faer::linalg::solvers::Solve;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Shortest duration of one segment, seconds. Keeps very short (or zero-length) hops from
/// producing near-singular systems and violent accelerations.
pub const MIN_SEGMENT_DURATION: f64 = 0.5;
/// Peak speed of a rest-to-rest minimum-jerk move of length `d` in time `T` is `1.875 d / T`.
const PEAK_SPEED_FACTOR: f64 = 1.875;
/// Peak acceleration of the same move is `10 / sqrt(3) · d / T² ≈ 5.7735 d / T²`.
const PEAK_ACCEL_FACTOR: f64 = 5.773_502_691_896_258;
/// Samples per segment (plus the segment end) used to estimate peak speed and acceleration.
const SAMPLES_PER_SEGMENT: usize = 32;
/// How often [`Trajectory::plan`] stretches the durations before giving up.
const MAX_RETIMES: usize = 12;
/// Every retime stretches time by at least this much, so non-scaling boundary terms still converge.
const MIN_STRETCH: f64 = 1.1;

/// Kinematic limits a planned trajectory must respect (magnitudes of the 3-D vectors).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryLimits {
    /// Metres per second.
    pub max_speed: f64,
    /// Metres per second squared.
    pub max_accel: f64,
}

impl Default for TrajectoryLimits {
    /// 8 m/s and 4 m/s²: a brisk but comfortable cruise for a small camera drone.
    fn default() -> Self {
        Self {
            max_speed: 8.0,
            max_accel: 4.0,
        }
    }
}

/// Position, velocity and acceleration at one end of a trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BoundaryState {
    pub position: Vector3<f64>,
    pub velocity: Vector3<f64>,
    pub acceleration: Vector3<f64>,
}

impl BoundaryState {
    /// Hovering at `position`: zero velocity and acceleration.
    pub fn at_rest(position: Vector3<f64>) -> Self {
        Self {
            position,
            velocity: Vector3::zeros(),
            acceleration: Vector3::zeros(),
        }
    }

    fn is_finite(&self) -> bool {
        finite(&self.position) && finite(&self.velocity) && finite(&self.acceleration)
    }
}

#[derive(Debug, Clone, PartialEq, Error)]
pub enum TrajectoryError {
    #[error("non-finite position, velocity, acceleration or waypoint")]
    NonFiniteInput,
    #[error("expected {expected} finite, positive segment durations")]
    InvalidDurations { expected: usize },
    #[error("trajectory limits must be finite and positive")]
    InvalidLimits,
    #[error("the spline system is singular")]
    SingularSystem,
    #[error("limits unreachable: best plan peaks at {max_speed} m/s and {max_accel} m/s²")]
    LimitsUnreachable { max_speed: f64, max_accel: f64 },
}

/// One quintic piece: `p(t) = Σ coeffs[k] t^k` for local time `t ∈ [0, duration]`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Segment {
    duration: f64,
    coeffs: [Vector3<f64>; 6],
}

impl Segment {
    fn derivative(&self, order: usize, t: f64) -> Vector3<f64> {
        let row = basis(order, t);
        self.coeffs.iter().zip(row).map(|(c, b)| c * b).sum()
    }
}

/// A piecewise quintic, C4-continuous minimum-jerk spline in 3-D.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    segments: Vec<Segment>,
    /// Global start time of each segment.
    starts: Vec<f64>,
    duration: f64,
}

impl Trajectory {
    /// Plans a trajectory through `via` that respects `limits`.
    ///
    /// Each segment first gets the duration at which a rest-to-rest minimum-jerk move of its length
    /// would just touch the speed or acceleration limit (at least [`MIN_SEGMENT_DURATION`]).
    /// Interior waypoints and non-zero boundary velocities can still push the peaks over the
    /// limits, so the spline is sampled and all durations are stretched by the violation ratio
    /// (speed scales with `1/k`, acceleration with `1/k²`) until it fits.
    ///
    /// Fails with [`TrajectoryError::LimitsUnreachable`] when a boundary velocity or acceleration
    /// already exceeds the limits, or when stretching stops helping, which happens mainly with a
    /// large boundary acceleration: its contribution to speed grows with the segment duration.
    pub fn plan(
        start: &BoundaryState,
        via: &[Vector3<f64>],
        end: &BoundaryState,
        limits: &TrajectoryLimits,
    ) -> Result<Self, TrajectoryError> {
        let (vmax, amax) = (limits.max_speed, limits.max_accel);
        if !(vmax.is_finite() && amax.is_finite() && vmax > 0.0 && amax > 0.0) {
            return Err(TrajectoryError::InvalidLimits);
        }
        if !(start.is_finite() && end.is_finite() && via.iter().all(finite)) {
            return Err(TrajectoryError::NonFiniteInput);
        }
        // Boundary derivatives do not shrink with time scaling: if they already break the limits,
        // no duration helps.
        for state in [start, end] {
            if state.velocity.norm() > vmax || state.acceleration.norm() > amax {
                return Err(TrajectoryError::LimitsUnreachable {
                    max_speed: state.velocity.norm(),
                    max_accel: state.acceleration.norm(),
                });
            }
        }

        let points: Vec<_> = std::iter::once(start.position)
            .chain(via.iter().copied())
            .chain(std::iter::once(end.position))
            .collect();
        let mut durations: Vec<f64> = points
            .windows(2)
            .map(|w| {
                let d = (w[1] - w[0]).norm();
                (PEAK_SPEED_FACTOR * d / vmax)
                    .max((PEAK_ACCEL_FACTOR * d / amax).sqrt())
                    .max(MIN_SEGMENT_DURATION)
            })
            .collect();

        // Boundary velocity and acceleration do not shrink when time is stretched, and their effect
        // is amplified when the boundary segment is short next to its neighbour (the drone has to
        // turn around quickly, then carries that speed into the long segment). Segments touching a
        // moving boundary are therefore stretched more than the rest.
        let moving = |s: &BoundaryState| {
            s.velocity != Vector3::zeros() || s.acceleration != Vector3::zeros()
        };
        let (first, last) = (moving(start), moving(end));
        let mut peaks = (0.0, 0.0);
        let mut previous = f64::INFINITY;
        for _ in 0..MAX_RETIMES {
            let trajectory = Self::with_durations(start, via, end, &durations)?;
            peaks = (trajectory.max_speed(), trajectory.max_accel());
            let ratio = (peaks.0 / vmax).max((peaks.1 / amax).sqrt());
            if ratio <= 1.0 {
                return Ok(trajectory);
            }
            // Speed due to a boundary acceleration grows with time: stop once stretching stops helping.
            if ratio >= previous {
                break;
            }
            previous = ratio;
            // A 1 % margin absorbs sampling error; the floor handles non-scaling boundary terms.
            let stretch = (ratio * 1.01).max(MIN_STRETCH);
            let n = durations.len();
            for (i, t) in durations.iter_mut().enumerate() {
                let boundary = (i == 0 && first) || (i == n - 1 && last);
                *t *= if boundary {
                    stretch * stretch.sqrt()
                } else {
                    stretch
                };
            }
        }
        Err(TrajectoryError::LimitsUnreachable {
            max_speed: peaks.0,
            max_accel: peaks.1,
        })
    }

    /// Solves the minimum-jerk spline for given segment durations (`via.len() + 1` of them).
    pub fn with_durations(
        start: &BoundaryState,
        via: &[Vector3<f64>],
        end: &BoundaryState,
        durations: &[f64],
    ) -> Result<Self, TrajectoryError> {
        if !(start.is_finite() && end.is_finite() && via.iter().all(finite)) {
            return Err(TrajectoryError::NonFiniteInput);
        }
        let n = via.len() + 1;
        if durations.len() != n || !durations.iter().all(|t| t.is_finite() && *t > 0.0) {
            return Err(TrajectoryError::InvalidDurations { expected: n });
        }

        // Unknowns are the normalised-time coefficients `ĉ_k = c_k T^k` of `Σ ĉ_k (t/T)^k`, so every
        // column is O(1) whatever the durations; `c_k` in local time is recovered after the solve.
        let m = 6 * n;
        let mut a = Mat::<f64>::zeros(m, m);
        let mut b = Mat::<f64>::zeros(m, 3);
        let mut row = 0;
        // Writes `Σ sign · d^order/dt^order p_segment(s · T_segment) = rhs` (`s` is 0 or 1) as one
        // row, scaled so its largest entry is 1: partial pivoting is not scale invariant.
        let mut constrain = |terms: &[(usize, usize, f64, f64)], rhs: Vector3<f64>| {
            let entries: Vec<_> = terms
                .iter()
                .flat_map(|&(seg, order, s, sign)| {
                    let scale = sign / durations[seg].powi(order as i32);
                    basis(order, s)
                        .into_iter()
                        .enumerate()
                        .map(move |(k, v)| (6 * seg + k, v * scale))
                })
                .collect();
            let norm = entries.iter().fold(0.0_f64, |acc, (_, v)| acc.max(v.abs()));
            for (col, v) in entries {
                a[(row, col)] += v / norm;
            }
            for axis in 0..3 {
                b[(row, axis)] = rhs[axis] / norm;
            }
            row += 1;
        };

        let boundary = |s: &BoundaryState| [s.position, s.velocity, s.acceleration];
        for (order, rhs) in boundary(start).into_iter().enumerate() {
            constrain(&[(0, order, 0.0, 1.0)], rhs);
        }
        for (i, &w) in via.iter().enumerate() {
            constrain(&[(i, 0, 1.0, 1.0)], w);
            constrain(&[(i + 1, 0, 0.0, 1.0)], w);
            for order in 1..=4 {
                constrain(
                    &[(i, order, 1.0, 1.0), (i + 1, order, 0.0, -1.0)],
                    Vector3::zeros(),
                );
            }
        }
        for (order, rhs) in boundary(end).into_iter().enumerate() {
            constrain(&[(n - 1, order, 1.0, 1.0)], rhs);
        }

        let lu = a.partial_piv_lu();
        let u = lu.U();
        let (lo, hi) = (0..m)
            .map(|i| u[(i, i)].abs())
            .fold((f64::INFINITY, 0.0_f64), |(lo, hi), p| {
                (lo.min(p), hi.max(p))
            });
        if lo <= 1e-12 * hi {
            return Err(TrajectoryError::SingularSystem);
        }
        let x = lu.solve(&b);

        let mut segments = Vec::with_capacity(n);
        let mut starts = Vec::with_capacity(n);
        let mut clock = 0.0;
        for (i, &duration) in durations.iter().enumerate() {
            let coeffs = std::array::from_fn(|k| {
                let r = 6 * i + k;
                Vector3::new(x[(r, 0)], x[(r, 1)], x[(r, 2)]) / duration.powi(k as i32)
            });
            if !coeffs.iter().all(finite) {
                return Err(TrajectoryError::SingularSystem);
            }
            segments.push(Segment { duration, coeffs });
            starts.push(clock);
            clock += duration;
        }
        Ok(Self {
            segments,
            starts,
            duration: clock,
        })
    }

    /// Total flight time, seconds.
    pub fn duration(&self) -> f64 {
        self.duration
    }

    pub fn segment_count(&self) -> usize {
        self.segments.len()
    }

    /// Global time at which segment `i` ends (the time its waypoint is reached).
    pub fn segment_end_time(&self, i: usize) -> Option<f64> {
        self.segments.get(i).map(|s| self.starts[i] + s.duration)
    }

    pub fn position(&self, t: f64) -> Vector3<f64> {
        self.derivative(0, t)
    }

    pub fn velocity(&self, t: f64) -> Vector3<f64> {
        self.derivative(1, t)
    }

    pub fn acceleration(&self, t: f64) -> Vector3<f64> {
        self.derivative(2, t)
    }

    pub fn jerk(&self, t: f64) -> Vector3<f64> {
        self.derivative(3, t)
    }

    /// Positions at `0, dt, 2 dt, …`, always ending exactly at the final position. A non-positive
    /// or non-finite `dt` yields just the start and end positions.
    pub fn sample(&self, dt: f64) -> Vec<Vector3<f64>> {
        if !(dt.is_finite() && dt > 0.0) {
            return vec![self.position(0.0), self.position(self.duration)];
        }
        // The small tolerance keeps float noise from adding a near-duplicate last sample.
        let steps = ((self.duration / dt) - 1e-9).ceil().max(0.0) as usize;
        (0..steps)
            .map(|k| self.position(k as f64 * dt))
            .chain(std::iter::once(self.position(self.duration)))
            .collect()
    }

    /// Peak speed, estimated from [`SAMPLES_PER_SEGMENT`] samples per segment.
    pub fn max_speed(&self) -> f64 {
        self.sampled_peak(1)
    }

    /// Peak acceleration magnitude, estimated like [`Trajectory::max_speed`].
    pub fn max_accel(&self) -> f64 {
        self.sampled_peak(2)
    }

    fn sampled_peak(&self, order: usize) -> f64 {
        self.segments
            .iter()
            .flat_map(|s| {
                (0..=SAMPLES_PER_SEGMENT).map(move |j| {
                    let t = s.duration * j as f64 / SAMPLES_PER_SEGMENT as f64;
                    s.derivative(order, t).norm()
                })
            })
            .fold(0.0, f64::max)
    }

    /// Evaluates the `order`-th derivative at global time `t`, clamped to `[0, duration]`.
    fn derivative(&self, order: usize, t: f64) -> Vector3<f64> {
        let t = if t.is_nan() {
            0.0
        } else {
            t.clamp(0.0, self.duration)
        };
        let i = self.starts.partition_point(|&s| s <= t).saturating_sub(1);
        let segment = &self.segments[i];
        segment.derivative(order, (t - self.starts[i]).clamp(0.0, segment.duration))
    }
}

/// Coefficients of `d^order/dt^order Σ c_k t^k` with respect to `c_0..c_5`.
fn basis(order: usize, t: f64) -> [f64; 6] {
    std::array::from_fn(|k| {
        if k < order {
            0.0
        } else {
            let falling: f64 = ((k - order + 1)..=k).map(|j| j as f64).product();
            falling * t.powi((k - order) as i32)
        }
    })
}

fn finite(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// The rest-to-rest minimum-jerk profile `10 s³ − 15 s⁴ + 6 s⁵`, `s` clamped to `[0, 1]`: rises
/// from 0 to 1 with zero velocity and acceleration at both ends.
pub fn min_jerk_blend(s: f64) -> f64 {
    let s = if s.is_nan() { 0.0 } else { s.clamp(0.0, 1.0) };
    s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
}

/// Yaw at time `t` when turning from `start_yaw` to `end_yaw` over `duration` seconds along the
/// shortest angular path with a minimum-jerk profile; radians, wrapped to `[-π, π)`.
pub fn yaw_at(start_yaw: f64, end_yaw: f64, t: f64, duration: f64) -> f64 {
    let s = if duration > 0.0 { t / duration } else { 1.0 };
    wrap_angle(start_yaw + wrap_angle(end_yaw - start_yaw) * min_jerk_blend(s))
}

fn wrap_angle(a: f64) -> f64 {
    (a + PI).rem_euclid(TAU) - PI
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    /// Peak speed and acceleration on a much finer grid than the planner's own check.
    fn fine_peaks(traj: &Trajectory) -> (f64, f64) {
        let n = 4_000;
        (0..=n)
            .map(|k| traj.duration() * k as f64 / n as f64)
            .fold((0.0, 0.0), |(s, a), t| {
                (
                    f64::max(s, traj.velocity(t).norm()),
                    f64::max(a, traj.acceleration(t).norm()),
                )
            })
    }

    fn assert_within_limits(traj: &Trajectory, limits: &TrajectoryLimits) {
        let (speed, accel) = fine_peaks(traj);
        assert!(speed <= limits.max_speed * 1.01, "speed {speed}");
        assert!(accel <= limits.max_accel * 1.01, "accel {accel}");
    }

    #[test]
    fn rest_to_rest_single_segment_hits_both_ends() {
        let (p0, p1) = (v(1.0, 2.0, 3.0), v(11.0, -3.0, 6.0));
        let traj = Trajectory::with_durations(
            &BoundaryState::at_rest(p0),
            &[],
            &BoundaryState::at_rest(p1),
            &[4.0],
        )
        .unwrap();
        assert_eq!(traj.segment_count(), 1);
        assert_eq!(traj.duration(), 4.0);
        assert!((traj.position(0.0) - p0).norm() < 1e-12);
        assert!((traj.position(4.0) - p1).norm() < 1e-9);
        for t in [0.0, 4.0] {
            assert!(traj.velocity(t).norm() < 1e-9);
            assert!(traj.acceleration(t).norm() < 1e-9);
        }
        // Clamped outside the time range.
        assert_eq!(traj.position(-1.0), traj.position(0.0));
        assert_eq!(traj.position(9.0), traj.position(4.0));
    }

    #[test]
    fn single_segment_equals_closed_form_min_jerk() {
        let (p0, p1, duration) = (v(-4.0, 0.5, 2.0), v(6.0, 8.0, -1.0), 3.5);
        let traj = Trajectory::with_durations(
            &BoundaryState::at_rest(p0),
            &[],
            &BoundaryState::at_rest(p1),
            &[duration],
        )
        .unwrap();
        for k in 0..=100 {
            let t = duration * k as f64 / 100.0;
            let expected = p0 + (p1 - p0) * min_jerk_blend(t / duration);
            assert!((traj.position(t) - expected).norm() < 1e-9, "t = {t}");
        }
        // Peak speed is at mid-flight and matches the factor used for timing.
        let peak = traj.velocity(duration / 2.0).norm();
        assert!((peak - PEAK_SPEED_FACTOR * (p1 - p0).norm() / duration).abs() < 1e-9);
    }

    #[test]
    fn three_segment_spline_passes_waypoints_and_is_smooth() {
        let start = BoundaryState {
            position: v(0.0, 0.0, 2.0),
            velocity: v(1.0, 0.0, 0.0),
            acceleration: v(0.0, 0.5, 0.0),
        };
        let via = [v(5.0, 3.0, 4.0), v(9.0, -2.0, 5.0)];
        let end = BoundaryState::at_rest(v(15.0, 0.0, 3.0));
        let traj = Trajectory::with_durations(&start, &via, &end, &[2.0, 3.0, 2.5]).unwrap();
        assert_eq!(traj.segment_count(), 3);
        assert!((traj.duration() - 7.5).abs() < 1e-12);
        assert!((traj.velocity(0.0) - start.velocity).norm() < 1e-9);
        assert!((traj.acceleration(0.0) - start.acceleration).norm() < 1e-9);
        assert!((traj.position(7.5) - end.position).norm() < 1e-9);

        let eps = 1e-7;
        for (i, w) in via.iter().enumerate() {
            let knot = traj.segment_end_time(i).unwrap();
            assert!((traj.position(knot) - w).norm() < 1e-9);
            let left = &traj.segments[i];
            assert!((left.derivative(0, left.duration) - w).norm() < 1e-9);
            for order in 1..=3 {
                let (l, r) = (
                    traj.derivative(order, knot - eps),
                    traj.derivative(order, knot + eps),
                );
                assert!(
                    (l - r).norm() < 1e-4,
                    "order {order} jumps at knot {i}: {l} vs {r}"
                );
            }
            // Snap too, exactly from the polynomials on either side.
            let right = &traj.segments[i + 1];
            assert!((left.derivative(4, left.duration) - right.derivative(4, 0.0)).norm() < 1e-7);
        }
        assert_eq!(traj.segment_end_time(2), Some(traj.duration()));
        assert_eq!(traj.segment_end_time(3), None);
    }

    #[test]
    fn plan_respects_limits_for_short_and_long_hops() {
        let limits = TrajectoryLimits::default();
        for distance in [10.0, 100.0] {
            let end = v(distance * 0.6, distance * 0.8, 0.0);
            let traj = Trajectory::plan(
                &BoundaryState::at_rest(Vector3::zeros()),
                &[],
                &BoundaryState::at_rest(end),
                &limits,
            )
            .unwrap();
            assert!((traj.position(traj.duration()) - end).norm() < 1e-9);
            assert_within_limits(&traj, &limits);
        }
    }

    #[test]
    fn plan_respects_limits_with_moving_start_and_waypoints() {
        let limits = TrajectoryLimits::default();
        let start = BoundaryState {
            position: v(0.0, 0.0, 10.0),
            velocity: v(-5.0, 4.0, 0.0),
            acceleration: v(0.0, 0.0, 1.0),
        };
        let end = BoundaryState::at_rest(v(30.0, 0.0, 12.0));
        let traj = Trajectory::plan(&start, &[], &end, &limits).unwrap();
        assert!((traj.velocity(0.0) - start.velocity).norm() < 1e-9);
        assert_within_limits(&traj, &limits);

        let via = [
            v(10.0, 10.0, 10.0),
            v(10.5, 10.0, 10.0),
            v(40.0, -20.0, 30.0),
        ];
        let traj = Trajectory::plan(&start, &via, &end, &limits).unwrap();
        assert_within_limits(&traj, &limits);
    }

    #[test]
    fn impossible_boundary_speed_is_unreachable() {
        let start = BoundaryState {
            velocity: v(20.0, 0.0, 0.0),
            ..BoundaryState::at_rest(Vector3::zeros())
        };
        let end = BoundaryState::at_rest(v(10.0, 0.0, 0.0));
        let err = Trajectory::plan(&start, &[], &end, &TrajectoryLimits::default()).unwrap_err();
        assert!(matches!(err, TrajectoryError::LimitsUnreachable { .. }));
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        let ok = BoundaryState::at_rest(Vector3::zeros());
        let end = BoundaryState::at_rest(v(5.0, 0.0, 0.0));
        let limits = TrajectoryLimits::default();
        let nan = BoundaryState::at_rest(v(f64::NAN, 0.0, 0.0));
        let inf_vel = BoundaryState {
            velocity: v(0.0, f64::INFINITY, 0.0),
            ..ok
        };
        let plan = |s: &BoundaryState, via: &[Vector3<f64>], e: &BoundaryState| {
            Trajectory::plan(s, via, e, &limits)
        };
        assert_eq!(plan(&nan, &[], &end), Err(TrajectoryError::NonFiniteInput));
        assert_eq!(
            plan(&ok, &[], &inf_vel),
            Err(TrajectoryError::NonFiniteInput)
        );
        assert_eq!(
            plan(&ok, &[v(1.0, f64::NAN, 0.0)], &end),
            Err(TrajectoryError::NonFiniteInput)
        );
        for bad in [
            TrajectoryLimits {
                max_speed: f64::NAN,
                max_accel: 4.0,
            },
            TrajectoryLimits {
                max_speed: 8.0,
                max_accel: 0.0,
            },
            TrajectoryLimits {
                max_speed: -1.0,
                max_accel: 4.0,
            },
        ] {
            assert_eq!(
                Trajectory::plan(&ok, &[], &end, &bad),
                Err(TrajectoryError::InvalidLimits)
            );
        }
        for durations in [
            &[][..],
            &[1.0, 2.0],
            &[0.0],
            &[-1.0],
            &[f64::NAN],
            &[f64::INFINITY],
        ] {
            assert_eq!(
                Trajectory::with_durations(&ok, &[], &end, durations),
                Err(TrajectoryError::InvalidDurations { expected: 1 })
            );
        }
        assert_eq!(
            Trajectory::with_durations(&nan, &[], &end, &[1.0]),
            Err(TrajectoryError::NonFiniteInput)
        );
        // NaN time evaluates somewhere sensible instead of panicking.
        let traj = plan(&ok, &[], &end).unwrap();
        assert!(finite(&traj.position(f64::NAN)));
    }

    #[test]
    fn sample_includes_both_ends() {
        let (p0, p1) = (v(0.0, 0.0, 0.0), v(10.0, 0.0, 0.0));
        let traj = Trajectory::with_durations(
            &BoundaryState::at_rest(p0),
            &[],
            &BoundaryState::at_rest(p1),
            &[1.05],
        )
        .unwrap();
        let samples = traj.sample(0.1);
        assert_eq!(samples.len(), 12);
        assert_eq!(samples[0], p0);
        assert!((samples[11] - p1).norm() < 1e-9);
        assert!((samples[10] - traj.position(1.0)).norm() < 1e-12);
        // An exact multiple does not duplicate the end.
        let traj = Trajectory::with_durations(
            &BoundaryState::at_rest(p0),
            &[],
            &BoundaryState::at_rest(p1),
            &[1.0],
        )
        .unwrap();
        assert_eq!(traj.sample(0.1).len(), 11);
        assert_eq!(traj.sample(0.0).len(), 2);
    }

    #[test]
    fn yaw_blends_along_the_shortest_path() {
        assert_eq!(min_jerk_blend(-1.0), 0.0);
        assert_eq!(min_jerk_blend(0.0), 0.0);
        assert!((min_jerk_blend(0.5) - 0.5).abs() < 1e-15);
        assert!((min_jerk_blend(1.0) - 1.0).abs() < 1e-15);
        assert_eq!(min_jerk_blend(2.0), min_jerk_blend(1.0));

        assert!((yaw_at(0.0, 1.0, 0.0, 2.0)).abs() < 1e-15);
        assert!((yaw_at(0.0, 1.0, 1.0, 2.0) - 0.5).abs() < 1e-12);
        assert!((yaw_at(0.0, 1.0, 5.0, 2.0) - 1.0).abs() < 1e-12);
        // 3.0 -> -3.0 crosses ±π rather than sweeping 6 rad through zero.
        let mid = yaw_at(3.0, -3.0, 1.0, 2.0);
        assert!(wrap_angle(mid - PI).abs() < 1e-9, "mid {mid}");
        for k in 0..=10 {
            let y = yaw_at(3.0, -3.0, k as f64 * 0.2, 2.0);
            assert!(y.abs() > 2.9, "yaw {y} swept through zero");
        }
        assert!(wrap_angle(yaw_at(3.0, -3.0, 2.0, 2.0) + 3.0).abs() < 1e-12);
        assert!((yaw_at(0.3, 1.2, 0.0, 0.0) - 1.2).abs() < 1e-12);
    }

    fn point(r: f64) -> impl Strategy<Value = Vector3<f64>> {
        (-r..r, -r..r, -r..r).prop_map(|(x, y, z)| v(x, y, z))
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]
        #[test]
        fn planned_trajectories_hit_endpoints_within_limits(
            start in point(50.0),
            end in point(50.0),
            velocity in point(3.0),
            via in prop::collection::vec(point(50.0), 0..4),
        ) {
            let limits = TrajectoryLimits::default();
            let start = BoundaryState { velocity, ..BoundaryState::at_rest(start) };
            let end = BoundaryState::at_rest(end);
            let traj = Trajectory::plan(&start, &via, &end, &limits).unwrap();
            prop_assert!((traj.position(0.0) - start.position).norm() < 1e-6);
            prop_assert!((traj.position(traj.duration()) - end.position).norm() < 1e-6);
            prop_assert!((traj.velocity(0.0) - start.velocity).norm() < 1e-6);
            prop_assert!(traj.velocity(traj.duration()).norm() < 1e-6);
            for (i, w) in via.iter().enumerate() {
                let knot = traj.segment_end_time(i).unwrap();
                prop_assert!((traj.position(knot) - w).norm() < 1e-6);
            }
            let (speed, accel) = fine_peaks(&traj);
            prop_assert!(speed <= limits.max_speed * 1.01, "speed {}", speed);
            prop_assert!(accel <= limits.max_accel * 1.01, "accel {}", accel);
        }
    }
}
