//! The UAV airframe and its cascaded flight controller.
//!
//! The UAV is a dynamic rapier body (a ball collider, 1.5 kg by default). Each physics step the
//! controller turns a reference (position, velocity, acceleration, yaw) into a collective thrust
//! along the body `z` axis and a body torque:
//! position error -> acceleration command (PD plus the reference's feed-forward) -> thrust vector
//! (tilt- and thrust-limited) -> desired attitude -> torque from a geometric attitude controller
//! (Lee et al., 2010). Drag is a linear force opposing the velocity.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use openvln_schemas::{Pose, UavState};
use rapier3d::glamx::{Quat, Vec3};
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::settings::{Interval, SettingError, check};
use crate::world::{UAV_USER_DATA, World, glam_vec, na_vec};

/// Airframe and physics settings (defaults and ranges documented per field).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct AirframeConfig {
    /// Mass in kg. Default 1.5; range [0.05, 50] (a toy to a heavy-lift drone).
    pub mass_kg: f64,
    /// Collider radius in metres. Default 0.3 (0.6 m across); range [0.05, 5].
    pub radius_m: f64,
    /// Gravitational acceleration, m/s^2. Default 9.81; range [0.1, 50].
    pub gravity: f64,
    /// Linear drag coefficient in N per m/s. Default 0.3; range [0, 100].
    pub drag_coefficient: f64,
    /// Maximum collective thrust as a multiple of the weight. Default 2.5; range (1, 10]: at 1 or
    /// less the UAV cannot climb.
    pub max_thrust_to_weight: f64,
    /// Maximum tilt from vertical in degrees. Default 35; range [1, 80] (the tilt limit divides
    /// by its cosine).
    pub max_tilt_deg: f64,
    /// Physics time step in seconds. Default 1/60; range [1/2000, 1/60]: coarser steps make the
    /// controller unstable, finer ones make a decision step cost thousands of physics steps.
    pub physics_dt: f64,
}

impl Default for AirframeConfig {
    fn default() -> Self {
        Self {
            mass_kg: 1.5,
            radius_m: 0.3,
            gravity: 9.81,
            drag_coefficient: 0.3,
            max_thrust_to_weight: 2.5,
            max_tilt_deg: 35.0,
            physics_dt: 1.0 / 60.0,
        }
    }
}

/// Finest and coarsest physics step, seconds.
pub const PHYSICS_DT_RANGE: Interval = Interval::closed(1.0 / 2000.0, 1.0 / 60.0 + 1e-12)
    .shown("[1/2000, 1/60]")
    .unit("s");

impl AirframeConfig {
    /// Checks every field against its documented range.
    pub fn validate(&self) -> Result<(), SettingError> {
        check(
            "airframe.mass_kg",
            self.mass_kg,
            Interval::closed(0.05, 50.0).unit("kg"),
        )?;
        check(
            "airframe.radius_m",
            self.radius_m,
            Interval::closed(0.05, 5.0).unit("m"),
        )?;
        check(
            "airframe.gravity",
            self.gravity,
            Interval::closed(0.1, 50.0).unit("m/s^2"),
        )?;
        check(
            "airframe.drag_coefficient",
            self.drag_coefficient,
            Interval::closed(0.0, 100.0).unit("N s/m"),
        )?;
        check(
            "airframe.max_thrust_to_weight",
            self.max_thrust_to_weight,
            Interval::above(1.0, 10.0),
        )?;
        check(
            "airframe.max_tilt_deg",
            self.max_tilt_deg,
            Interval::closed(1.0, 80.0).unit("degrees"),
        )?;
        check("airframe.physics_dt", self.physics_dt, PHYSICS_DT_RANGE)
    }
}

/// Controller gains (defaults and ranges documented per field). The upper ends keep each loop
/// stable under the explicit integration of the coarsest physics step (1/60 s): a rate-type gain
/// `k` needs `k dt <= 1` and a stiffness-type gain `k dt^2 <= 1`; finer steps only add margin.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerGains {
    /// Position gain, 1/s^2. Default 6; range (0, 100].
    pub position: f64,
    /// Velocity gain, 1/s. Default 4.5; range (0, 60].
    pub velocity: f64,
    /// Attitude gain, 1/s^2. Default 120; range (0, 3600].
    pub attitude: f64,
    /// Angular-rate gain, 1/s. Default 18; range (0, 60].
    pub rate: f64,
}

impl Default for ControllerGains {
    fn default() -> Self {
        Self {
            position: 6.0,
            velocity: 4.5,
            attitude: 120.0,
            rate: 18.0,
        }
    }
}

impl ControllerGains {
    /// Checks every gain against its documented range.
    pub fn validate(&self) -> Result<(), SettingError> {
        check(
            "controller.position",
            self.position,
            Interval::above(0.0, 100.0).unit("1/s^2"),
        )?;
        check(
            "controller.velocity",
            self.velocity,
            Interval::above(0.0, 60.0).unit("1/s"),
        )?;
        check(
            "controller.attitude",
            self.attitude,
            Interval::above(0.0, 3600.0).unit("1/s^2"),
        )?;
        check(
            "controller.rate",
            self.rate,
            Interval::above(0.0, 60.0).unit("1/s"),
        )
    }
}

/// What the controller should track at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    pub position: Vector3<f64>,
    pub velocity: Vector3<f64>,
    pub acceleration: Vector3<f64>,
    pub yaw: f64,
}

impl Reference {
    pub fn hold(position: Vector3<f64>, yaw: f64) -> Self {
        Self {
            position,
            velocity: Vector3::zeros(),
            acceleration: Vector3::zeros(),
            yaw,
        }
    }
}

/// Kinematic state the controller reads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kinematics {
    pub position: Vector3<f64>,
    pub velocity: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
    /// World frame.
    pub angular_velocity: Vector3<f64>,
}

/// Force and torque to apply for one step, world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wrench {
    pub force: Vector3<f64>,
    pub torque: Vector3<f64>,
}

/// The cascaded position / attitude controller.
#[derive(Debug, Clone)]
pub struct Controller {
    pub airframe: AirframeConfig,
    pub gains: ControllerGains,
    inertia: f64,
}

impl Controller {
    pub fn new(airframe: AirframeConfig, gains: ControllerGains) -> Self {
        // A solid ball's moment of inertia.
        let inertia = 0.4 * airframe.mass_kg * airframe.radius_m * airframe.radius_m;
        Self {
            airframe,
            gains,
            inertia,
        }
    }

    /// One control update.
    pub fn wrench(&self, reference: &Reference, state: &Kinematics) -> Wrench {
        let a = &self.airframe;
        let g = &self.gains;
        let up = Vector3::z();
        let acc_cmd = reference.acceleration
            + (reference.position - state.position) * g.position
            + (reference.velocity - state.velocity) * g.velocity;
        let mut thrust =
            (acc_cmd + up * a.gravity) * a.mass_kg + state.velocity * a.drag_coefficient;
        // Never push down, and keep the tilt within limits by shrinking the horizontal part.
        thrust.z = thrust.z.max(0.1 * a.mass_kg * a.gravity);
        let max_horizontal = thrust.z * a.max_tilt_deg.to_radians().tan();
        let horizontal = Vector3::new(thrust.x, thrust.y, 0.0);
        if horizontal.norm() > max_horizontal {
            let h = horizontal * (max_horizontal / horizontal.norm());
            thrust = Vector3::new(h.x, h.y, thrust.z);
        }
        let max_thrust = a.max_thrust_to_weight * a.mass_kg * a.gravity;
        if thrust.norm() > max_thrust {
            thrust *= max_thrust / thrust.norm();
        }
        let z_des = thrust.normalize();
        let heading = Vector3::new(reference.yaw.cos(), reference.yaw.sin(), 0.0);
        let y_des = z_des.cross(&heading).normalize();
        let x_des = y_des.cross(&z_des);
        let r_des = Matrix3::from_columns(&[x_des, y_des, z_des]);
        let r = state.attitude.to_rotation_matrix().into_inner();
        let body_z = r.column(2).into_owned();
        // Geometric attitude error, body frame.
        let e = r_des.transpose() * r - r.transpose() * r_des;
        let e_r = Vector3::new(e[(2, 1)], e[(0, 2)], e[(1, 0)]) * 0.5;
        let omega_body = r.transpose() * state.angular_velocity;
        let torque_body = -(e_r * g.attitude + omega_body * g.rate) * self.inertia;
        Wrench {
            force: body_z * thrust.dot(&body_z).max(0.0),
            torque: r * torque_body,
        }
    }
}

/// The UAV's rapier body.
#[derive(Debug, Clone, Copy)]
pub struct Airframe {
    pub body: RigidBodyHandle,
    pub collider: ColliderHandle,
}

impl Airframe {
    /// Inserts the UAV at `pose` with zero velocity.
    pub fn spawn(world: &mut World, config: &AirframeConfig, pose: &Pose) -> Self {
        let q = pose.quaternion();
        let body = RigidBodyBuilder::dynamic()
            .pose(Pose3::from_parts(
                glam_vec(&pose.position_vector()),
                glam_quat(&q),
            ))
            .can_sleep(false)
            .build();
        let collider = ColliderBuilder::ball(config.radius_m as f32)
            .mass(config.mass_kg as f32)
            .friction(0.5)
            .user_data(UAV_USER_DATA)
            .active_events(ActiveEvents::COLLISION_EVENTS)
            .build();
        let body = world.physics.bodies.insert(body);
        let collider =
            world
                .physics
                .colliders
                .insert_with_parent(collider, body, &mut world.physics.bodies);
        world.physics.gravity = Vec3::new(0.0, 0.0, -(config.gravity as f32));
        world.physics.integration_parameters.dt = config.physics_dt as f32;
        Self { body, collider }
    }

    pub fn remove(&self, world: &mut World) {
        world.physics.remove_body(self.body);
    }

    pub fn kinematics(&self, world: &World) -> Kinematics {
        let rb = &world.physics.bodies[self.body];
        let r = rb.rotation();
        Kinematics {
            position: na_vec(rb.translation()),
            velocity: na_vec(rb.linvel()),
            attitude: UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                r.w as f64, r.x as f64, r.y as f64, r.z as f64,
            )),
            angular_velocity: na_vec(rb.angvel()),
        }
    }

    pub fn state(&self, world: &World, collided: bool) -> UavState {
        let k = self.kinematics(world);
        UavState {
            pose: Pose::from_quaternion(k.position.into(), &k.attitude),
            linear_velocity: k.velocity.into(),
            angular_velocity: k.angular_velocity.into(),
            collided,
        }
    }

    /// Sets the force and torque applied during the next physics step.
    pub fn apply(&self, world: &mut World, wrench: &Wrench) {
        let rb = &mut world.physics.bodies[self.body];
        rb.reset_forces(true);
        rb.reset_torques(true);
        rb.add_force(glam_vec(&wrench.force), true);
        rb.add_torque(glam_vec(&wrench.torque), true);
    }
}

pub fn glam_quat(q: &UnitQuaternion<f64>) -> Quat {
    Quat::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32)
}

/// Yaw of an attitude (heading of the body x axis).
pub fn yaw_of(q: &UnitQuaternion<f64>) -> f64 {
    let x = Rotation3::from(*q) * Vector3::x();
    x.y.atan2(x.x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::tests::box_scene;

    fn fly_to(target: Vector3<f64>, yaw: f64, seconds: f64) -> (Kinematics, f64) {
        let mut world = World::new(box_scene(&[]));
        let cfg = AirframeConfig::default();
        let uav = Airframe::spawn(&mut world, &cfg, &Pose::level([100.0, 100.0, 10.0], 0.0));
        let ctl = Controller::new(cfg.clone(), ControllerGains::default());
        let mut max_err: f64 = 0.0;
        let steps = (seconds / cfg.physics_dt) as usize;
        for _ in 0..steps {
            let k = uav.kinematics(&world);
            let w = ctl.wrench(&Reference::hold(target, yaw), &k);
            uav.apply(&mut world, &w);
            world.physics.step();
            max_err = max_err.max((k.position - target).norm());
        }
        (uav.kinematics(&world), max_err)
    }

    #[test]
    fn hovers_in_place() {
        let target = Vector3::new(100.0, 100.0, 10.0);
        let (k, max_err) = fly_to(target, 0.0, 5.0);
        assert!(
            (k.position - target).norm() < 0.05,
            "drifted to {:?}",
            k.position
        );
        assert!(max_err < 0.2, "hover error {max_err}");
    }

    #[test]
    fn reaches_a_waypoint_within_tolerance() {
        let target = Vector3::new(106.0, 97.0, 13.0);
        let (k, _) = fly_to(target, 1.0, 8.0);
        assert!(
            (k.position - target).norm() < 0.2,
            "ended at {:?}",
            k.position
        );
        assert!(k.velocity.norm() < 0.2, "still moving {:?}", k.velocity);
        assert!(
            (yaw_of(&k.attitude) - 1.0).abs() < 0.05,
            "yaw {}",
            yaw_of(&k.attitude)
        );
    }

    #[test]
    fn thrust_respects_tilt_and_magnitude_limits() {
        let cfg = AirframeConfig::default();
        let ctl = Controller::new(cfg.clone(), ControllerGains::default());
        let state = Kinematics {
            position: Vector3::zeros(),
            velocity: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
            angular_velocity: Vector3::zeros(),
        };
        let far = Reference::hold(Vector3::new(1000.0, 0.0, 1000.0), 0.0);
        let w = ctl.wrench(&far, &state);
        assert!(w.force.norm() <= cfg.max_thrust_to_weight * cfg.mass_kg * cfg.gravity + 1e-9);
        assert!(w.torque.y > 0.0, "should pitch towards +x: {:?}", w.torque);
    }
}
