//! The flight check: the smoothed trajectory is flown with the simulator's airframe and controller
//! at the physics rate, exactly as an episode flies, and any contact rejects it.

use std::sync::mpsc::channel;

use nalgebra::Vector3;
use openvln_schemas::Pose;
use openvln_world::flight::{Airframe, AirframeConfig, Controller, ControllerGains, Reference};
use openvln_world::world::World;
use rapier3d::prelude::*;

use super::smooth::ReferenceTrajectory;
use super::{ExpertConfig, ExpertError};

/// What flying a reference trajectory showed.
#[derive(Debug, Clone, PartialEq)]
pub struct FlightReport {
    /// Simulated flight time including the settle time, seconds.
    pub duration_s: f64,
    pub physics_steps: usize,
    /// Largest distance between the UAV and the reference position, metres.
    pub max_tracking_error_m: f64,
    pub mean_tracking_error_m: f64,
    /// Distance from the UAV to the trajectory's end when the check ends, metres.
    pub final_error_m: f64,
    /// Distance actually flown, metres.
    pub flown_m: f64,
    /// Whether the UAV started from a take-off pad (ground starts, as in the simulator).
    pub used_pad: bool,
}

/// Flies `trajectory` in `world` (spawning the UAV at its start, on a take-off pad when the start
/// is within `ground_start_m` of the surface, as the simulator does) and holds the end for
/// `settle_time_s`. The UAV and pad are removed again afterwards, so a world can be reused.
///
/// Fails with [`ExpertError::Collision`] on the first contact with anything but the pad, and with
/// [`ExpertError::TrackingError`] when the UAV strays more than `max_tracking_error_m` from the
/// reference.
pub fn verify_by_flying(
    world: &mut World,
    trajectory: &ReferenceTrajectory,
    airframe: &AirframeConfig,
    gains: &ControllerGains,
    cfg: &ExpertConfig,
) -> Result<FlightReport, ExpertError> {
    let radius = airframe.radius_m;
    let mut start = trajectory.start();
    let below = world.clearance_below(&start, 1e3, None);
    let used_pad = below - radius < cfg.ground_start_m;
    let pad = if used_pad {
        let surface = start.z - below;
        let handle = world.place_pad(Vector3::new(start.x, start.y, surface + 0.2));
        start.z = start.z.max(surface + 0.2 + radius + 0.01);
        Some(handle)
    } else {
        None
    };
    // Puts the pad into the broad phase before the UAV exists (as the simulator does).
    world.physics.detect_collisions(&(), &());
    let heading = trajectory.end() - trajectory.start();
    let yaw = if heading.xy().norm() > 1e-6 { heading.y.atan2(heading.x) } else { 0.0 };
    let uav = Airframe::spawn(world, airframe, &Pose::level(start.into(), yaw));
    let result = fly(world, &uav, pad, trajectory, airframe, gains, cfg, yaw, used_pad);
    uav.remove(world);
    world.remove_pad();
    result
}

#[allow(clippy::too_many_arguments)]
fn fly(
    world: &mut World,
    uav: &Airframe,
    pad: Option<ColliderHandle>,
    trajectory: &ReferenceTrajectory,
    airframe: &AirframeConfig,
    gains: &ControllerGains,
    cfg: &ExpertConfig,
    yaw: f64,
    used_pad: bool,
) -> Result<FlightReport, ExpertError> {
    let (collision_tx, events) = channel();
    let (force_tx, _forces) = channel();
    let (tear_tx, _tears) = channel();
    let collector = ChannelEventCollector::new(collision_tx, force_tx, tear_tx);
    let controller = Controller::new(airframe.clone(), gains.clone());
    let dt = airframe.physics_dt;
    let steps = ((trajectory.duration() + cfg.settle_time_s) / dt).ceil() as usize;
    let (mut max_err, mut sum_err, mut flown) = (0.0f64, 0.0, 0.0);
    let mut last = uav.kinematics(world).position;
    for k in 1..=steps {
        let t = k as f64 * dt;
        let reference = Reference {
            position: trajectory.position(t),
            velocity: trajectory.velocity(t),
            acceleration: trajectory.acceleration(t),
            yaw,
        };
        let kin = uav.kinematics(world);
        uav.apply(world, &controller.wrench(&reference, &kin));
        world.physics.step_with_events(&(), &collector);
        let now = uav.kinematics(world).position;
        flown += (now - last).norm();
        last = now;
        while let Ok(event) = events.try_recv() {
            if let CollisionEvent::Started(a, b, _) = event {
                let other = if a == uav.collider {
                    b
                } else if b == uav.collider {
                    a
                } else {
                    continue;
                };
                if Some(other) != pad {
                    return Err(ExpertError::Collision {
                        instance: world.instance_of(other).unwrap_or(u32::MAX),
                        time_s: t,
                        position: now.into(),
                    });
                }
            }
        }
        let err = (now - reference.position).norm();
        if err > cfg.max_tracking_error_m {
            return Err(ExpertError::TrackingError { error_m: err, time_s: t });
        }
        max_err = max_err.max(err);
        sum_err += err;
    }
    Ok(FlightReport {
        duration_s: steps as f64 * dt,
        physics_steps: steps,
        max_tracking_error_m: max_err,
        mean_tracking_error_m: sum_err / steps.max(1) as f64,
        final_error_m: (last - trajectory.end()).norm(),
        flown_m: flown,
        used_pad,
    })
}
