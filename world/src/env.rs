//! VLN episodes: `reset(episode spec) -> observation`, `step(action) -> outcome`.
//!
//! One decision step flies one policy waypoint: the action is validated, turned into a waypoint in
//! the world frame, planned by the long-horizon planner, and tracked by the flight controller at
//! the physics rate until the UAV settles. An episode ends on STOP, collision (contact with
//! anything but the take-off pad), leaving the flight volume, being stuck (less than
//! `stuck_min_progress_m` of motion over `stuck_window_steps` decision steps) or the step limit.
//! Bad input is rejected with an error and leaves the environment as it was.

use std::sync::mpsc::{Receiver, channel};

use nalgebra::Vector3;
use openvln_measures::{MeasureError, measure_episode_flown};
use openvln_schemas::{
    Action, AssistanceLevel, EndReason, EpisodeResult, EpisodeSpec, Hint, Observation, PlanOutcome,
    Privileged, Protocol, StepInfo, TravelUavRecord, UavState, Vec3,
};
use rapier3d::prelude::*;

use crate::assistance::hint_for_level;
use crate::camera::{Camera, CameraError};
use crate::city::{CityError, generate_scene};
use crate::config::SimConfig;
use crate::flight::{Airframe, Controller, Reference};
use crate::planner::{Obstacles, PlanError, plan};
use crate::scene::{InstanceKind, Scene};
use crate::settings::SettingError;
use crate::trajectory::{BoundaryState, yaw_at};
use crate::world::World;

#[derive(Debug, Clone, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Camera(#[from] CameraError),
    #[error(transparent)]
    Scene(#[from] CityError),
    #[error("episode {episode}: scene {scene} has no object with instance id {id}")]
    UnknownObject {
        episode: String,
        scene: u32,
        id: u32,
    },
    #[error("episode {episode} is invalid: {reason}")]
    InvalidEpisode { episode: String, reason: String },
    #[error("invalid action: {0}")]
    InvalidAction(String),
    #[error("no episode is running: call reset first")]
    NoEpisode,
    #[error("episode {0} has ended ({1:?}); call reset to start another")]
    EpisodeOver(String, EndReason),
    #[error(transparent)]
    Measure(#[from] MeasureError),
    #[error("invalid simulator config: {0}")]
    Config(#[from] SettingError),
    /// A bounded search or retry loop ran out of its budget.
    #[error("{what} gave up after {tries} tries (budget: {budget})")]
    GaveUp {
        what: String,
        tries: u64,
        budget: String,
    },
    #[error(
        "decision step would need {needed:.0} physics steps ({flight_s:.1} s of trajectory plus {settle_s} s to \
         settle at airframe.physics_dt = {dt} s), over the budget of {MAX_PHYSICS_STEPS_PER_DECISION} per decision step"
    )]
    PhysicsBudget {
        needed: f64,
        flight_s: f64,
        settle_s: f64,
        dt: f64,
    },
}

/// What one decision step returns.
#[derive(Debug, Clone)]
pub struct StepOutcome {
    pub observation: Observation,
    pub state: UavState,
    pub collided: bool,
    pub done: bool,
    pub end_reason: Option<EndReason>,
    pub info: StepInfo,
}

struct Episode {
    spec: EpisodeSpec,
    level: AssistanceLevel,
    step: u32,
    trajectory: Vec<Vec3>,
    hints: Vec<Option<Hint>>,
    end: Option<EndReason>,
    collided_with: Option<u32>,
    /// Why the policy failed, when the episode ended with [`EndReason::PolicyError`].
    error: Option<String>,
    /// The ground truth of the latest observation.
    privileged: Option<Privileged>,
    /// Distance to the target at each trajectory point, metres.
    distances: Vec<f64>,
    /// Metres flown over every physics step.
    dense_length_m: f64,
    /// [`Protocol::Traveluav`]: the step of the first STOP beyond the success radius.
    early_stop: Option<u32>,
}

/// [`Protocol::Traveluav`]: an episode ends once the distance to the target has not fallen for
/// this many decision steps (TravelUAV's `target_distance_increasing_for_10frames`).
const TRAVELUAV_NO_PROGRESS_STEPS: usize = 10;

/// Most physics steps one decision step may take. Two million is over nine hours of flight at the
/// default 1/60 s step and 1000 s at the finest; the action, planner and airframe ranges keep
/// every real hop (minutes of trajectory at the slowest speed, plus at most 60 s of settling)
/// well inside it, so only a degenerate trajectory reaches it, and then the step fails instead of
/// running for ever.
pub const MAX_PHYSICS_STEPS_PER_DECISION: u64 = 2_000_000;

/// Physics steps to fly a trajectory of `flight_s` seconds and then settle for up to `settle_s`
/// seconds: (flight steps, total steps), or [`SimError::PhysicsBudget`] when the total is over
/// the budget (or not a number).
fn physics_steps(flight_s: f64, settle_s: f64, dt: f64) -> Result<(u32, u32), SimError> {
    let flight = (flight_s / dt).ceil();
    let needed = flight + (settle_s / dt).ceil();
    if !(needed >= 0.0 && needed <= MAX_PHYSICS_STEPS_PER_DECISION as f64) {
        return Err(SimError::PhysicsBudget {
            needed,
            flight_s,
            settle_s,
            dt,
        });
    }
    // Both are at most the budget, which fits a u32.
    Ok((flight as u32, needed as u32))
}

/// Whether the protocol refuses a STOP chosen where the UAV is now (TravelUAV's: one beyond the
/// success radius, or any after such a one, while the UAV has never been within the radius). Records the
/// first STOP beyond the radius.
fn stop_refused(config: &SimConfig, episode: &mut Episode) -> bool {
    if config.episode.protocol != Protocol::Traveluav {
        return false;
    }
    let radius = config.measures.success_radius_m;
    // The distance at `before`, the trajectory's latest point.
    let d = *episode.distances.last().expect("reset records the start");
    if d <= radius && episode.early_stop.is_none() {
        return false;
    }
    episode.early_stop.get_or_insert(episode.step + 1);
    !episode.distances.iter().any(|&d| d <= radius)
}

/// One simulated UAV in one scene at a time (scenes are generated on demand from their id).
pub struct Env {
    config: SimConfig,
    camera: Camera,
    controller: Controller,
    world: Option<World>,
    uav: Option<Airframe>,
    episode: Option<Episode>,
    events: Receiver<CollisionEvent>,
    collector: ChannelEventCollector,
}

impl Env {
    /// Checks `config` ([`SimConfig::validate`]) so that a config built in code is held to the
    /// same ranges as a loaded one.
    pub fn new(config: SimConfig) -> Result<Self, SimError> {
        config.validate()?;
        let camera = Camera::new(config.camera.clone())?;
        let controller = Controller::new(config.airframe.clone(), config.controller.clone());
        let (collision_tx, events) = channel();
        let (force_tx, _) = channel();
        let (tear_tx, _) = channel();
        let collector = ChannelEventCollector::new(collision_tx, force_tx, tear_tx);
        Ok(Self {
            config,
            camera,
            controller,
            world: None,
            uav: None,
            episode: None,
            events,
            collector,
        })
    }

    /// Uses an already generated scene (instead of generating it from its id at reset).
    pub fn with_scene(config: SimConfig, scene: Scene) -> Result<Self, SimError> {
        let mut env = Self::new(config)?;
        env.world = Some(World::new(scene));
        Ok(env)
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    pub fn world(&self) -> Option<&World> {
        self.world.as_ref()
    }

    /// The physics world of scene `id`: kept from the last episode, or with
    /// `episode.fresh_world` built afresh from the (kept) scene, so that nothing the `Env` flew
    /// before can change what this episode sees (see the setting's docs).
    fn load_scene(&mut self, id: u32) -> Result<(), SimError> {
        let same = self.world.as_ref().is_some_and(|w| w.scene().id == id);
        if same && !self.config.episode.fresh_world {
            return Ok(());
        }
        self.uav = None;
        let scene = match self.world.take() {
            Some(w) if same => w.into_scene(),
            _ => generate_scene(id, &self.config.city)?,
        };
        self.world = Some(World::new(scene));
        Ok(())
    }

    /// Starts an episode and returns the first observation.
    pub fn reset(
        &mut self,
        spec: EpisodeSpec,
        level: AssistanceLevel,
    ) -> Result<Observation, SimError> {
        let invalid = |reason: String| SimError::InvalidEpisode {
            episode: spec.id.clone(),
            reason,
        };
        if !spec.start.is_finite() {
            return Err(invalid(format!(
                "start pose {:?} is not finite",
                spec.start
            )));
        }
        if spec.reference_path.is_empty() {
            return Err(invalid("reference path is empty".into()));
        }
        if let Some(k) = spec
            .reference_path
            .iter()
            .position(|p| !p.iter().all(|v| v.is_finite()))
        {
            return Err(invalid(format!("reference path point {k} is not finite")));
        }
        self.load_scene(spec.scene)?;
        let world = self.world.as_mut().expect("scene loaded");
        let scene = world.scene();
        match scene.instance(spec.target.instance_id) {
            Some(i) if i.kind == InstanceKind::Object => {}
            _ => {
                return Err(SimError::UnknownObject {
                    episode: spec.id.clone(),
                    scene: scene.id,
                    id: spec.target.instance_id,
                });
            }
        }
        let mut start = spec.start.position_vector();
        let margin = self.config.episode.bounds_margin_m;
        if !world.in_bounds(&start, margin)
            || start.z < 0.0
            || start.z > self.config.episode.max_altitude_m
        {
            return Err(invalid(format!(
                "start position {:?} is outside the flight volume",
                spec.start.position
            )));
        }
        if let Some(old) = self.uav.take() {
            old.remove(world);
        }
        world.remove_pad();
        let radius = self.config.airframe.radius_m;
        let below = world.clearance_below(&start, 1e3, None);
        let mut pad = None;
        if below - radius < self.config.episode.ground_start_m {
            let surface = start.z - below;
            pad = Some(world.place_pad(Vector3::new(start.x, start.y, surface + 0.2)));
            start.z = surface + 0.2 + radius + 0.01;
        }
        // Puts the pad into the query BVH; done before the UAV exists so no touching pair forms
        // outside a physics step.
        world.physics.detect_collisions(&(), &());
        let obstacles = Obstacles {
            world,
            uav: None,
            pad,
            radius,
        };
        if !obstacles.point_is_free(&start, 0.0) {
            world.remove_pad();
            return Err(invalid(format!(
                "start position {:?} is inside an obstacle",
                spec.start.position
            )));
        }
        let pose = openvln_schemas::Pose::level(start.into(), spec.start.yaw);
        let uav = Airframe::spawn(world, &self.config.airframe, &pose);
        while self.events.try_recv().is_ok() {}
        self.uav = Some(uav);
        let distance = (start - Vector3::from(spec.target.position)).norm();
        self.episode = Some(Episode {
            spec,
            level,
            step: 0,
            trajectory: vec![start.into()],
            hints: Vec::new(),
            end: None,
            collided_with: None,
            error: None,
            privileged: None,
            distances: vec![distance],
            dense_length_m: 0.0,
            early_stop: None,
        });
        let state = uav.state(self.world.as_ref().expect("scene loaded"), false);
        Ok(self.observe(&state))
    }

    fn validate(&self, action: &Action) -> Result<(), SimError> {
        let e = &self.config.episode;
        let fields = [
            ("forward", action.forward),
            ("left", action.left),
            ("up", action.up),
            ("yaw_change", action.yaw_change),
        ];
        if let Some((name, v)) = fields.iter().find(|(_, v)| !v.is_finite()) {
            return Err(SimError::InvalidAction(format!(
                "{name} is {v}, not a finite number"
            )));
        }
        let horizontal = action.forward.hypot(action.left);
        if horizontal > e.max_horizontal_m + 1e-9 {
            return Err(SimError::InvalidAction(format!(
                "horizontal offset {horizontal:.3} m exceeds the {} m limit",
                e.max_horizontal_m
            )));
        }
        if action.up.abs() > e.max_vertical_m + 1e-9 {
            return Err(SimError::InvalidAction(format!(
                "vertical offset {} m exceeds the {} m limit",
                action.up, e.max_vertical_m
            )));
        }
        if action.yaw_change.abs() > e.max_yaw_change_deg.to_radians() + 1e-9 {
            return Err(SimError::InvalidAction(format!(
                "yaw change {:.1} degrees exceeds the {} degree limit",
                action.yaw_change.to_degrees(),
                e.max_yaw_change_deg
            )));
        }
        Ok(())
    }

    /// Flies one decision step.
    pub fn step(&mut self, action: Action) -> Result<StepOutcome, SimError> {
        let episode = self.episode.as_ref().ok_or(SimError::NoEpisode)?;
        if let Some(end) = episode.end {
            return Err(SimError::EpisodeOver(episode.spec.id.clone(), end));
        }
        self.validate(&action)?;
        let uav = self.uav.expect("an episode has a UAV");
        let world = self.world.as_mut().expect("an episode has a world");
        let before = uav.state(world, false);
        let mut info = StepInfo {
            distance_to_target_m: 0.0,
            flown_m: 0.0,
            physics_steps: 0,
            plan: PlanOutcome::None,
            collided_with: None,
        };
        let mut end = None;
        // TravelUAV flies the waypoint of a STOP it does not accept.
        let episode = self.episode.as_mut().expect("checked above");
        if action.stop && !stop_refused(&self.config, episode) {
            end = Some(EndReason::Stop);
        } else {
            let waypoint = action.target_from(&before.pose);
            let obstacles = Obstacles {
                world,
                uav: Some(uav.body),
                pad: world.pad(),
                radius: self.config.airframe.radius_m,
            };
            let p0 = before.pose.position_vector();
            let moving = BoundaryState {
                position: p0,
                velocity: Vector3::from(before.linear_velocity),
                acceleration: Vector3::zeros(),
            };
            let goal = Vector3::from(waypoint.position);
            let planned = match plan(&obstacles, &moving, goal, &[], &self.config.planner) {
                Err(PlanError::Trajectory(_)) => plan(
                    &obstacles,
                    &BoundaryState::at_rest(p0),
                    goal,
                    &[],
                    &self.config.planner,
                ),
                other => other,
            };
            let (trajectory, outcome) = match planned {
                Ok(p) => (Some(p.trajectory), p.outcome),
                Err(_) => (None, PlanOutcome::Blocked),
            };
            info.plan = outcome;
            if let Some(traj) = trajectory {
                let dt = self.config.airframe.physics_dt;
                // Checked before flying, so a step over budget leaves the world untouched.
                let (flight, total) =
                    physics_steps(traj.duration(), self.config.episode.settle_time_s, dt)?;
                let goal = traj.position(traj.duration());
                let mut last = p0;
                for k in 1..=total {
                    let t = k as f64 * dt;
                    let reference = Reference {
                        position: traj.position(t),
                        velocity: traj.velocity(t),
                        acceleration: traj.acceleration(t),
                        yaw: yaw_at(before.pose.yaw, waypoint.yaw, t, traj.duration()),
                    };
                    let kin = uav.kinematics(world);
                    uav.apply(world, &self.controller.wrench(&reference, &kin));
                    world.physics.step_with_events(&(), &self.collector);
                    info.physics_steps += 1;
                    let now = uav.kinematics(world);
                    info.flown_m += (now.position - last).norm();
                    last = now.position;
                    if let Some(hit) = first_collision(&self.events, world, &uav) {
                        info.collided_with = Some(hit);
                        end = Some(EndReason::Collision);
                        break;
                    }
                    if k > flight
                        && (now.position - goal).norm() < self.config.episode.settle_tolerance_m
                        && now.velocity.norm() < 0.3
                    {
                        break;
                    }
                }
            }
        }
        let world = self.world.as_ref().expect("an episode has a world");
        let episode = self.episode.as_mut().expect("checked above");
        let state = uav.state(world, end == Some(EndReason::Collision));
        let p = state.pose.position_vector();
        episode.step += 1;
        episode.trajectory.push(p.into());
        info.distance_to_target_m = (p - Vector3::from(episode.spec.target.position)).norm();
        let e = &self.config.episode;
        if end.is_none()
            && (!world.in_bounds(&p, e.bounds_margin_m) || p.z > e.max_altitude_m || p.z < -1.0)
        {
            end = Some(EndReason::OutOfBounds);
        }
        let window = e.stuck_window_steps as usize;
        if end.is_none() && window > 0 && episode.trajectory.len() > window {
            let then = Vector3::from(episode.trajectory[episode.trajectory.len() - 1 - window]);
            if (p - then).norm() < e.stuck_min_progress_m {
                end = Some(EndReason::Stuck);
            }
        }
        episode.distances.push(info.distance_to_target_m);
        episode.dense_length_m += info.flown_m;
        if end.is_none() && e.protocol == Protocol::Traveluav {
            let d = &episode.distances;
            if episode.early_stop.is_some()
                && info.distance_to_target_m <= self.config.measures.success_radius_m
            {
                // The refused STOP takes effect once the target is within reach (not a success).
                end = Some(EndReason::Stop);
            } else if d.len() > TRAVELUAV_NO_PROGRESS_STEPS
                && d[d.len() - 1 - TRAVELUAV_NO_PROGRESS_STEPS..]
                    .windows(2)
                    .all(|w| w[1] >= w[0])
            {
                end = Some(EndReason::Stuck);
            }
        }
        if end.is_none() && episode.step >= e.max_steps {
            end = Some(EndReason::StepLimit);
        }
        episode.end = end;
        episode.collided_with = info.collided_with;
        let observation = self.observe(&state);
        Ok(StepOutcome {
            collided: state.collided,
            done: end.is_some(),
            end_reason: end,
            state,
            observation,
            info,
        })
    }

    fn observe(&mut self, state: &UavState) -> Observation {
        let world = self.world.as_ref().expect("an episode has a world");
        let uav = self.uav.expect("an episode has a UAV");
        let view = self.camera.render(world, &state.pose, Some(uav.body));
        let episode = self.episode.as_mut().expect("an episode is running");
        let altitude = world.clearance_below(&state.pose.position_vector(), 1e3, Some(uav.body))
            - self.config.airframe.radius_m;
        let hint = hint_for_level(
            episode.level,
            &self.config.assistance,
            &view,
            state,
            altitude,
            &episode.spec.reference_path,
            episode.spec.target.instance_id,
        );
        episode.hints.push(hint);
        episode.privileged = Some(Privileged {
            step: episode.step,
            frames: view.instances,
        });
        Observation {
            step: episode.step,
            state: *state,
            frames: view.frames,
            instruction: episode.spec.instruction.clone(),
            hint,
        }
    }

    /// The running or finished episode's result with its metrics.
    pub fn result(&self) -> Result<EpisodeResult, SimError> {
        let ep = self.episode.as_ref().ok_or(SimError::NoEpisode)?;
        let end = ep.end.unwrap_or(EndReason::StepLimit);
        let traveluav =
            (self.config.episode.protocol == Protocol::Traveluav).then_some(TravelUavRecord {
                early_stop_step: ep.early_stop,
                dense_path_length_m: ep.dense_length_m,
            });
        let metrics = measure_episode_flown(
            &self.config.measures,
            &ep.trajectory,
            traveluav.map(|t| t.dense_path_length_m),
            end == EndReason::Stop && ep.early_stop.is_none(),
            ep.spec.target.position,
            &ep.spec.reference_path,
        )?;
        Ok(EpisodeResult {
            episode_id: ep.spec.id.clone(),
            scene: ep.spec.scene,
            split: ep.spec.split,
            level: ep.level,
            steps: ep.step,
            end_reason: end,
            metrics,
            trajectory: ep.trajectory.clone(),
            hints: ep.hints.clone(),
            error: ep.error.clone(),
            traveluav,
        })
    }

    /// Ends the running episode because its policy could not act: the result carries
    /// [`EndReason::PolicyError`] and `error`, so a failure never scores as a voluntary stop.
    pub fn end_with_policy_error(&mut self, error: String) -> Result<EpisodeResult, SimError> {
        let episode = self.episode.as_mut().ok_or(SimError::NoEpisode)?;
        if let Some(end) = episode.end {
            return Err(SimError::EpisodeOver(episode.spec.id.clone(), end));
        }
        episode.end = Some(EndReason::PolicyError);
        episode.error = Some(error);
        self.result()
    }

    /// The ground truth of the latest observation (from `reset` or the last `step`): what only
    /// training supervision, the recorder and the dashboard may read, never a policy.
    pub fn privileged(&self) -> Option<&Privileged> {
        self.episode.as_ref().and_then(|e| e.privileged.as_ref())
    }

    /// Whether the current episode has ended, and why.
    pub fn end_reason(&self) -> Option<EndReason> {
        self.episode.as_ref().and_then(|e| e.end)
    }
}

/// The first contact of the UAV with anything but its pad among the pending events, as an
/// instance id.
fn first_collision(
    events: &Receiver<CollisionEvent>,
    world: &World,
    uav: &Airframe,
) -> Option<u32> {
    let mut hit = None;
    while let Ok(event) = events.try_recv() {
        if let CollisionEvent::Started(a, b, _) = event {
            let other = if a == uav.collider {
                b
            } else if b == uav.collider {
                a
            } else {
                continue;
            };
            if Some(other) != world.pad() && hit.is_none() {
                hit = Some(world.instance_of(other).unwrap_or(u32::MAX));
            }
        }
    }
    hit
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::world::tests::box_scene;
    use openvln_schemas::{Pose, TargetObject};

    const TARGET: u32 = 100;

    /// Open ground, a wall at x = 130, and a target object at (100, 160).
    fn scene() -> Scene {
        let mut s = box_scene(&[([130.0, 100.0, 30.0], [1.0, 30.0, 30.0])]);
        s.add(
            InstanceKind::Object,
            TARGET,
            "container",
            "red",
            [100.0, 160.0, 2.0],
            [2.0; 3],
            [220, 30, 30],
        );
        s
    }

    pub(crate) fn spec(start: [f64; 3], yaw: f64) -> EpisodeSpec {
        EpisodeSpec {
            id: "test".into(),
            scene: 0,
            split: None,
            start: Pose::level(start, yaw),
            instruction: "fly to the red container".into(),
            target: TargetObject {
                instance_id: TARGET,
                category: "container".into(),
                position: [100.0, 160.0, 2.0],
            },
            reference_path: crate::route::densify(
                &[
                    Vector3::new(start[0], start[1], start[2]),
                    Vector3::new(100.0, 100.0, 10.0),
                    Vector3::new(100.0, 150.0, 10.0),
                ],
                2.0,
            ),
        }
    }

    pub(crate) fn env(config: SimConfig) -> Env {
        Env::with_scene(config, scene()).unwrap()
    }

    #[test]
    fn takes_off_from_the_pad_without_a_collision() {
        let mut e = env(SimConfig::default());
        let obs = e
            .reset(spec([100.0, 100.0, 0.5], 0.0), AssistanceLevel::L1)
            .unwrap();
        assert_eq!(obs.hint, Some(Hint::TakeOff));
        assert_eq!(obs.frames.len(), 5);
        let truth = e.privileged().unwrap();
        assert_eq!((truth.step, truth.frames.len()), (0, 5));
        assert!(
            truth
                .frames
                .iter()
                .zip(&obs.frames)
                .all(|(t, f)| t.view == f.view && t.ids.len() == f.depth.len())
        );
        let out = e.step(Action::fly(0.0, 0.0, 5.0, 0.0)).unwrap();
        assert_eq!(e.privileged().unwrap().step, 1);
        assert!(!out.collided && !out.done, "{:?}", out.end_reason);
        assert!(
            (out.state.pose.position[2] - 5.7).abs() < 0.4,
            "{:?}",
            out.state.pose.position
        );
        assert!(out.info.physics_steps > 30);
    }

    #[test]
    fn flying_into_a_wall_ends_the_episode_as_a_collision() {
        let mut config = SimConfig::default();
        config.planner.avoid_obstacles = false;
        let mut e = env(config);
        e.reset(spec([125.0, 100.0, 10.0], 0.0), AssistanceLevel::L3)
            .unwrap();
        let out = e.step(Action::fly(8.0, 0.0, 0.0, 0.0)).unwrap();
        assert!(out.collided && out.done);
        assert_eq!(out.end_reason, Some(EndReason::Collision));
        assert_eq!(out.info.collided_with, Some(2), "the wall's instance");
        assert!(matches!(
            e.step(Action::fly(1.0, 0.0, 0.0, 0.0)),
            Err(SimError::EpisodeOver(..))
        ));
        assert_eq!(e.result().unwrap().end_reason, EndReason::Collision);
    }

    #[test]
    fn planner_keeps_the_uav_off_the_wall() {
        let mut e = env(SimConfig::default());
        e.reset(spec([125.0, 100.0, 10.0], 0.0), AssistanceLevel::L3)
            .unwrap();
        let out = e.step(Action::fly(8.0, 0.0, 0.0, 0.0)).unwrap();
        assert!(!out.collided, "{:?}", out.info);
        assert_eq!(out.info.plan, PlanOutcome::Replanned);
    }

    #[test]
    fn bad_actions_are_rejected_and_the_world_stays_usable() {
        let mut e = env(SimConfig::default());
        e.reset(spec([100.0, 100.0, 10.0], 0.0), AssistanceLevel::L1)
            .unwrap();
        for bad in [
            Action::fly(f64::NAN, 0.0, 0.0, 0.0),
            Action::fly(9.0, 9.0, 0.0, 0.0),
            Action::fly(0.0, 0.0, 6.0, 0.0),
            Action::fly(0.0, 0.0, 0.0, 4.0),
        ] {
            let err = e.step(bad).unwrap_err();
            assert!(matches!(err, SimError::InvalidAction(_)), "{err}");
        }
        let msg = e
            .step(Action::fly(f64::NAN, 0.0, 0.0, 0.0))
            .unwrap_err()
            .to_string();
        assert!(msg.contains("forward is NaN"), "{msg}");
        let out = e.step(Action::fly(5.0, 0.0, 0.0, 0.0)).unwrap();
        assert_eq!(
            out.observation.step, 1,
            "rejected actions do not count as steps"
        );
        assert!((out.state.pose.position[0] - 105.0).abs() < 0.4);
    }

    #[test]
    fn bad_episodes_are_rejected_with_the_reason() {
        let mut e = env(SimConfig::default());
        let mut s = spec([100.0, 100.0, 10.0], 0.0);
        s.target.instance_id = 999;
        assert!(matches!(
            e.reset(s, AssistanceLevel::L1),
            Err(SimError::UnknownObject { id: 999, .. })
        ));
        let inside = spec([130.0, 100.0, 10.0], 0.0);
        assert!(
            e.reset(inside, AssistanceLevel::L1)
                .unwrap_err()
                .to_string()
                .contains("inside an obstacle")
        );
        let mut s = spec([100.0, 100.0, 10.0], 0.0);
        s.reference_path.clear();
        assert!(
            e.reset(s, AssistanceLevel::L1)
                .unwrap_err()
                .to_string()
                .contains("reference path is empty")
        );
        let mut s = spec([100.0, 100.0, 10.0], 0.0);
        s.scene = 99;
        let msg = e.reset(s, AssistanceLevel::L1).unwrap_err().to_string();
        assert!(msg.contains("99"), "{msg}");
        assert!(matches!(
            Env::new(SimConfig::default()).unwrap().step(Action::STOP),
            Err(SimError::NoEpisode)
        ));
    }

    fn traveluav() -> SimConfig {
        let mut c = SimConfig::default();
        c.episode.protocol = Protocol::Traveluav;
        c
    }

    #[test]
    fn travel_uav_refuses_a_far_stop_until_the_target_is_within_reach() {
        // 60 m from the target, never within the 20 m radius: ours ends at the STOP ...
        let mut e = env(SimConfig::default());
        e.reset(spec([100.0, 100.0, 10.0], 0.0), AssistanceLevel::L1)
            .unwrap();
        assert_eq!(
            e.step(Action::STOP).unwrap().end_reason,
            Some(EndReason::Stop)
        );
        assert_eq!(e.result().unwrap().traveluav, None);
        // ... TravelUAV's flies on, and ends once within 20 m, without success.
        let mut e = env(traveluav());
        e.reset(spec([100.0, 100.0, 10.0], 0.0), AssistanceLevel::L1)
            .unwrap();
        let out = e.step(Action::STOP).unwrap();
        assert!(!out.done, "{:?}", out.end_reason);
        let mut ends = Vec::new();
        for _ in 0..6 {
            let out = e.step(Action::fly(0.0, 10.0, 0.0, 0.0)).unwrap();
            ends.push(out.end_reason);
            if out.done {
                break;
            }
        }
        assert_eq!(ends, [None, None, None, None, Some(EndReason::Stop)]);
        let r = e.result().unwrap();
        assert!(!r.metrics.success && r.metrics.oracle_success);
        let t = r.traveluav.unwrap();
        assert_eq!(t.early_stop_step, Some(1));
        assert_eq!(r.metrics.path_length_m, t.dense_path_length_m);
        // The dense log passes through every decision-step position.
        let polyline = openvln_measures::PathLength::compute(&r.trajectory);
        assert!(t.dense_path_length_m >= polyline - 1e-9 && polyline > 35.0);
    }

    #[test]
    fn travel_uav_stops_a_flight_that_gets_no_closer_for_ten_steps() {
        let fly_away = |config: SimConfig| {
            let mut e = env(config);
            e.reset(spec([100.0, 100.0, 10.0], 0.0), AssistanceLevel::L3)
                .unwrap();
            (1..=12)
                .map(|_| e.step(Action::fly(0.0, -4.0, 0.0, 0.0)).unwrap())
                .position(|o| o.done)
                .map(|k| (k + 1, e.result().unwrap().end_reason))
        };
        assert_eq!(fly_away(traveluav()), Some((10, EndReason::Stuck)));
        assert_eq!(fly_away(SimConfig::default()), None);
    }

    #[test]
    fn travel_uav_scores_a_near_stop_as_ours_with_the_dense_path() {
        let mut e = env(traveluav());
        let mut s = spec([100.0, 130.0, 10.0], 0.0);
        // 25 m long: SPL's shortest length is 5 m, so the flown length shows.
        s.reference_path = vec![[100.0, 130.0, 10.0], [100.0, 155.0, 10.0]];
        e.reset(s, AssistanceLevel::L1).unwrap();
        e.step(Action::fly(0.0, 10.0, 0.0, 0.0)).unwrap();
        e.step(Action::fly(0.0, 10.0, 0.0, 0.0)).unwrap();
        assert_eq!(
            e.step(Action::STOP).unwrap().end_reason,
            Some(EndReason::Stop)
        );
        let r = e.result().unwrap();
        let t = r.traveluav.unwrap();
        assert!(r.metrics.success && t.early_stop_step.is_none());
        let expected = openvln_measures::Spl::compute(
            true,
            r.metrics.reference_length_m,
            t.dense_path_length_m,
            e.config().measures.success_radius_m,
        );
        assert_eq!(r.metrics.spl, expected);
        assert!(
            t.dense_path_length_m > 19.0 && expected < 0.3,
            "{t:?} {expected}"
        );
    }

    #[test]
    fn stopping_near_the_target_succeeds() {
        let mut e = env(SimConfig::default());
        e.reset(spec([100.0, 150.0, 10.0], 0.0), AssistanceLevel::L1)
            .unwrap();
        let out = e.step(Action::STOP).unwrap();
        assert_eq!(out.end_reason, Some(EndReason::Stop));
        let r = e.result().unwrap();
        assert!(r.metrics.success && r.metrics.oracle_success);
        assert!(r.metrics.navigation_error_m < 0.5);
    }

    #[test]
    fn hovering_in_place_is_stuck_and_leaving_the_map_ends_the_episode() {
        let mut e = env(SimConfig::default());
        e.reset(spec([100.0, 100.0, 10.0], 0.0), AssistanceLevel::L3)
            .unwrap();
        let mut last = None;
        for _ in 0..20 {
            let out = e.step(Action::fly(0.0, 0.0, 0.0, 0.3)).unwrap();
            if out.done {
                last = out.end_reason;
                break;
            }
        }
        assert_eq!(last, Some(EndReason::Stuck));

        let mut config = SimConfig::default();
        config.episode.bounds_margin_m = 5.0;
        let mut e = env(config);
        e.reset(
            spec([4.0, 100.0, 10.0], std::f64::consts::PI),
            AssistanceLevel::L3,
        )
        .unwrap();
        let out = e.step(Action::fly(10.0, 0.0, 0.0, 0.0)).unwrap();
        assert_eq!(out.end_reason, Some(EndReason::OutOfBounds));
    }

    #[test]
    fn the_step_limit_ends_the_episode() {
        let mut config = SimConfig::default();
        config.episode.max_steps = 3;
        let mut e = env(config);
        e.reset(spec([100.0, 100.0, 10.0], 0.0), AssistanceLevel::L2)
            .unwrap();
        let ends: Vec<_> = (0..3)
            .map(|_| e.step(Action::fly(5.0, 0.0, 0.0, 0.0)).unwrap().end_reason)
            .collect();
        assert_eq!(ends, vec![None, None, Some(EndReason::StepLimit)]);
    }

    #[test]
    fn a_decision_step_has_a_physics_step_budget() {
        assert_eq!(physics_steps(1.0, 0.5, 0.25).unwrap(), (4, 6));
        for (flight, settle) in [(1e9, 1.0), (f64::NAN, 1.0), (1.0, f64::INFINITY)] {
            let e = physics_steps(flight, settle, 1.0 / 60.0)
                .unwrap_err()
                .to_string();
            assert!(e.contains("budget of 2000000"), "{e}");
        }
        // The longest hop the ranges allow stays far inside the budget: the largest action plus
        // the largest climb, at the slowest speed and finest step, with the longest settle.
        let slow = crate::trajectory::TrajectoryLimits {
            max_speed: 1.0,
            max_accel: 0.5,
        };
        let start = BoundaryState::at_rest(Vector3::zeros());
        let (rise, end) = (
            Vector3::new(0.0, 0.0, 50.0),
            Vector3::new(50.0, 50.0, 100.0),
        );
        let traj = crate::trajectory::Trajectory::plan(
            &start,
            &[rise],
            &BoundaryState::at_rest(end),
            &slow,
        )
        .unwrap();
        let (_, total) = physics_steps(traj.duration(), 60.0, 1.0 / 2000.0).unwrap();
        assert!(
            u64::from(total) < MAX_PHYSICS_STEPS_PER_DECISION / 2,
            "{total} steps"
        );
    }

    #[test]
    fn env_new_holds_code_built_configs_to_the_ranges() {
        let mut config = SimConfig::default();
        config.airframe.physics_dt = 1e-7;
        let e = Env::new(config).err().expect("out of range").to_string();
        assert!(e.contains("airframe.physics_dt"), "{e}");
    }

    #[test]
    fn scripted_episodes_are_deterministic_and_reach_the_target() {
        let run = || {
            let mut e = env(SimConfig::default());
            let s = spec([100.0, 100.0, 0.5], 0.0);
            crate::scripted::fly_scripted(&mut e, s, AssistanceLevel::L1, |_, _| {
                Ok::<_, SimError>(())
            })
            .unwrap()
        };
        let (a, b) = (run(), run());
        assert_eq!(a, b, "same episode, same result, bit for bit");
        assert_eq!(a.end_reason, EndReason::Stop);
        assert!(a.metrics.success, "{:?}", a.metrics);
        assert!(a.hints.iter().all(Option::is_some), "L1 hints every step");
    }
}
