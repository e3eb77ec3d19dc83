//! A scripted pilot that follows a reference path: the simplest policy, used by the main demo
//! and the speed benchmark (and the benchmark's Oracle).

use std::marker::PhantomData;
use std::ops::ControlFlow;

use nalgebra::{Rotation3, Vector3};
use openvln_schemas::{
    Action, AssistanceLevel, EpisodeResult, EpisodeSpec, Observation, UavState, Vec3, wrap_angle,
};

use crate::config::EpisodeConfig;
use crate::env::{Env, SimError, StepOutcome};
use crate::episode_loop::{Decision, Pilot, fly};

/// Flies `spec` to its end with [`follow_reference`]. `on_observation` sees the observation after
/// reset and after every step (with whether the episode is done), e.g. to save frames.
pub fn fly_scripted<E: From<SimError>>(
    env: &mut Env,
    spec: EpisodeSpec,
    level: AssistanceLevel,
    on_observation: impl FnMut(&Observation, bool) -> Result<(), E>,
) -> Result<EpisodeResult, E> {
    let mut pilot = Scripted {
        path: spec.reference_path.clone(),
        on_observation,
        error: PhantomData,
    };
    fly(env, spec, level, &mut pilot)
}

/// The [`follow_reference`] pilot behind [`fly_scripted`].
struct Scripted<F, E> {
    path: Vec<Vec3>,
    on_observation: F,
    error: PhantomData<fn() -> E>,
}

impl<F, E> Pilot for Scripted<F, E>
where
    F: FnMut(&Observation, bool) -> Result<(), E>,
    E: From<SimError>,
{
    type Error = E;

    fn start(&mut self, _env: &Env, observation: &Observation) -> Result<(), E> {
        (self.on_observation)(observation, false)
    }

    fn act(&mut self, env: &Env, observation: &Observation) -> Result<Decision, E> {
        let bounds = &env.config().episode;
        Ok(Decision::Act(follow_reference(
            &observation.state,
            &self.path,
            bounds,
        )))
    }

    fn stepped(&mut self, _env: &Env, outcome: &StepOutcome) -> Result<ControlFlow<()>, E> {
        (self.on_observation)(&outcome.observation, outcome.done)?;
        Ok(ControlFlow::Continue(()))
    }
}

/// Distance to the path end at which the pilot stops, metres.
pub const STOP_RADIUS_M: f64 = 2.0;

/// The next action towards the farthest reference point reachable within the action bounds.
pub fn follow_reference(state: &UavState, path: &[Vec3], bounds: &EpisodeConfig) -> Action {
    let p = state.pose.position_vector();
    let Some(end) = path.last().map(|e| Vector3::from(*e)) else {
        return Action::STOP;
    };
    if (end - p).norm() < STOP_RADIUS_M {
        return Action::STOP;
    }
    let nearest = path
        .iter()
        .enumerate()
        .min_by(|a, b| {
            (Vector3::from(*a.1) - p)
                .norm_squared()
                .total_cmp(&(Vector3::from(*b.1) - p).norm_squared())
        })
        .map_or(0, |(i, _)| i);
    let (h_max, v_max) = (bounds.max_horizontal_m * 0.95, bounds.max_vertical_m * 0.95);
    let reachable = |q: &Vector3<f64>| (q - p).xy().norm() <= h_max && (q.z - p.z).abs() <= v_max;
    let mut goal = None;
    let mut prev: Option<Vector3<f64>> = None;
    for q in path[nearest..].iter().map(|q| Vector3::from(*q)) {
        if !reachable(&q) {
            // The reachable set is convex, so bisect the segment for its farthest reachable point.
            if let Some(a) = prev {
                let (mut lo, mut hi) = (0.0, 1.0);
                for _ in 0..20 {
                    let mid = 0.5 * (lo + hi);
                    if reachable(&(a + (q - a) * mid)) {
                        lo = mid
                    } else {
                        hi = mid
                    }
                }
                goal = Some(a + (q - a) * lo);
            }
            break;
        }
        goal = Some(q);
        prev = Some(q);
    }
    // Off the path by more than one hop: head straight for the nearest point, within bounds.
    let goal = goal.unwrap_or_else(|| {
        let d = Vector3::from(path[nearest]) - p;
        let scale = (h_max / d.xy().norm().max(1e-9))
            .min(v_max / d.z.abs().max(1e-9))
            .min(1.0);
        p + d * scale
    });
    let offset = Rotation3::from_axis_angle(&Vector3::z_axis(), -state.pose.yaw) * (goal - p);
    let yaw_change = if offset.xy().norm() > 2.0 {
        wrap_angle(offset.y.atan2(offset.x))
    } else {
        0.0
    };
    Action::fly(offset.x, offset.y, offset.z, yaw_change)
}
