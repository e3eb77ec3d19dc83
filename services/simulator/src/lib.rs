//! The simulator service: pulls episodes from whichever evaluation or training run is going
//! (leases, see `openvln_coordinator`), flies each with the one episode loop of the world
//! library, publishes live poses, and hands in the result. An evaluation episode asks the policy
//! service for every action (`openvln/policy/act`); a training rollout flies the learning
//! library's rollout pilot with a [`RemoteBrain`]: the policy's distribution at each step from
//! the job's weights, fetched from the trainer once per job (`rollout_policy = "local"`, the
//! default: a step needs no round trip) or from the policy service (`"service"`), sampled here
//! with the episode's RNG; the rewards of all its steps from the verifier in one request once it
//! has ended. A worker flies `episodes_at_once` episodes at a time, each on a lane of its own
//! (its lease loop, its world, its UAV on the live keys, one thread of the worker's rayon pool),
//! so that one lane simulates while another waits for the services; a lane has its last rollout scored and hands in its last
//! result while it flies the next.
//! Everything but the keys lives in the libraries.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use openvln_benchmark::eval::run_episode;
use openvln_benchmark::policy::{Policy, PolicyError};
use openvln_bus::{Bus, BusError, Counters, Presence, Served, Shutdown};
use openvln_learning::LearnError;
use openvln_learning::learned::policy_row;
use openvln_learning::rollout::{Brain, Flight, fly_unscored};
use openvln_learning::samples::action_scale;
use openvln_learning::verifier::{Flown, Scored};
use openvln_learning::wire::{
    instruction_from_wire, obs_to_wire, policy_from_update, reward_request, rewards_from_wire,
    rollout_to_wire, row_from_wire,
};
use openvln_nn::action::ActionScale;
use openvln_nn::distribution::DistRow;
use openvln_nn::features::{InstructionFeatures, ObsFeatures};
use openvln_nn::policy::PolicyModel;
use openvln_schemas::{
    ActReply, Action, Assignment, EpisodeResult, EpisodeStart, LeaseReply, LeaseRequest,
    LiveEpisode, LiveFrames, LivePose, Observation, Pose, SceneGeometry, SceneRequest,
    ScoredWaypoint, Submission, SubmitReply, Vec3, Waypoint, WireEncoding, keys,
};
use openvln_schemas::{
    InstructionInputs, RewardReply, RolloutJob, SampleReply, SampleRequest, WeightsRequest,
    WeightsUpdate,
};
use openvln_world::city::{CityConfig, generate_scene};
use openvln_world::config::SimConfig;
use openvln_world::env::Env;
use serde::Serialize;

pub mod cli;

pub const SERVICE: &str = "simulator";

/// How a worker behaves (the `[worker]` section of its config).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorkerConfig {
    /// Live poses per second on `openvln/poses/{id}` (0 to 100; 0 = none). Default: 10.
    pub pose_hz: f64,
    /// Camera frames (all five views) per second on `openvln/cameras/{id}` (0 to 30; 0 =
    /// none). Default: 2.
    pub frames_hz: f64,
    /// Pause before asking again when there is no work or no coordinator, ms. Default: 200.
    pub idle_ms: u64,
    /// At most this many decision steps per second in evaluations, so people can watch a
    /// flight on the dashboard at a human pace (0 to 1000; 0 = as fast as it can). Default: 0.
    pub pace_hz: f64,
    /// Episodes this worker flies at once, each under its own lease and in its own world (1 to
    /// 64): while one waits for the services, another simulates. Default: 2.
    pub episodes_at_once: u32,
    /// Where a training rollout's policy runs: `local` (the worker fetches each training job's
    /// weights from the trainer once and samples every step itself: no round trip per step) or
    /// `service` (asks the policy service at every step, e.g. one on a machine with an
    /// accelerator). The rollouts are the same bits either way. Default: `local`.
    pub rollout_policy: RolloutPolicy,
}

/// Where a training rollout's policy runs (see [`WorkerConfig::rollout_policy`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RolloutPolicy {
    #[default]
    Local,
    Service,
}

impl WorkerConfig {
    /// The defaults, overridden by the TOML file `path` and then by `OPENVLN_WORKER__*`.
    pub fn load(path: Option<&std::path::Path>) -> Result<Self> {
        let (c, _) = openvln_settings::load_over_defaults(
            &Self::default(),
            path,
            cli::ENV_PREFIX,
            std::env::vars(),
        )?;
        Ok(c)
    }
}

impl Default for WorkerConfig {
    fn default() -> Self {
        Self {
            pose_hz: 10.0,
            frames_hz: 2.0,
            idle_ms: 200,
            pace_hz: 0.0,
            episodes_at_once: 2,
            rollout_policy: RolloutPolicy::Local,
        }
    }
}

/// The action request as the worker sends it: borrowed, so a step's camera frames are encoded
/// without a copy. Field for field the same CBOR as `openvln_schemas::ActRequest`.
#[derive(Serialize)]
struct ActRequestRef<'a> {
    worker: &'a str,
    episode_id: &'a str,
    #[serde(skip_serializing_if = "Option::is_none")]
    start: Option<&'a EpisodeStart>,
    observation: &'a Observation,
}

/// A policy that lives behind `openvln/policy/act`. A transport failure (no policy service,
/// undecodable reply) is remembered so that the worker hands the episode back instead of
/// submitting a result the policy did not produce.
struct RemotePolicy<'a> {
    bus: &'a Bus,
    worker: &'a str,
    start: Option<EpisodeStart>,
    sent_start: bool,
    transport: Option<String>,
    lost: &'a AtomicBool,
    log_prob: Option<f64>,
    live: LiveView,
    /// Decisions per second at most (`worker.pace_hz`).
    pace: Rate,
}

impl Policy for RemotePolicy<'_> {
    fn reset(&mut self, start: &EpisodeStart) {
        self.start = Some(start.clone());
        self.sent_start = false;
        self.transport = None;
    }

    fn act(&mut self, observation: &Observation) -> Result<Action, PolicyError> {
        let start = self
            .start
            .as_ref()
            .ok_or_else(|| PolicyError::new("act before reset"))?;
        if self.lost.load(Ordering::SeqCst) {
            self.transport = Some("the lease was lost".into());
            return Err(PolicyError::new("the lease was lost"));
        }
        self.pace.wait();
        let request = ActRequestRef {
            worker: self.worker,
            episode_id: &start.episode_id,
            start: (!self.sent_start).then_some(start),
            observation,
        };
        match self.bus.query::<_, ActReply>(
            keys::POLICY_ACT,
            &request,
            WireEncoding::Cbor,
            WireEncoding::Cbor,
        ) {
            Ok(reply) => {
                self.sent_start = true;
                self.log_prob = reply.log_prob;
                let waypoint = reply
                    .action
                    .filter(|a| !a.stop)
                    .map(|a| a.target_from(&observation.state.pose));
                self.live
                    .maybe_put(self.bus, start, observation, waypoint, &reply.candidates);
                match (reply.action, reply.error) {
                    (Some(a), None) => Ok(a),
                    (_, Some(e)) => Err(PolicyError(e)),
                    (None, None) => Err(PolicyError::new(
                        "the policy replied with neither an action nor an error",
                    )),
                }
            }
            // A refused request (the policy service restarted and lost this episode's state, or
            // cannot decode us) is not the policy's decision: the episode is handed back, like
            // when no policy service answers. The policy's own failures come as `error` above.
            Err(e) => {
                self.transport = Some(e.to_string());
                Err(PolicyError(e.to_string()))
            }
        }
    }

    fn log_prob(&self) -> Option<f64> {
        self.log_prob
    }
}

/// How long a rollout waits for the policy service to hold the weights version it flies.
const STALE_WAIT: Duration = Duration::from_secs(60);

/// A rollout's questions, asked of the verifier service and of the policy service or (`local`)
/// the job's policy in this process.
/// It owns what it asks with, so that the rollout's scoring can go on in another thread while
/// the lane flies its next episode.
pub struct RemoteBrain {
    bus: Bus,
    version: u64,
    local: Option<Arc<PolicyModel>>,
    instruction: InstructionInputs,
    lost: Arc<AtomicBool>,
    /// What dashboards see of the rollout.
    live: LiveView,
    assignment: Assignment,
}

impl RemoteBrain {
    /// One query of a rollout (refused once the lease is lost: the episode goes elsewhere).
    fn ask<Req: Serialize, Rep: serde::de::DeserializeOwned>(
        &self,
        key: &str,
        req: &Req,
    ) -> Result<Rep, String> {
        if self.lost.load(Ordering::SeqCst) {
            return Err("the lease was lost".into());
        }
        self.bus
            .query(key, req, WireEncoding::Cbor, WireEncoding::Cbor)
            .map_err(|e| e.to_string())
    }
}

impl Brain for RemoteBrain {
    fn policy(
        &mut self,
        obs: &ObsFeatures,
        ins: &InstructionFeatures,
    ) -> Result<(DistRow, f32), LearnError> {
        if let Some(model) = &self.local {
            return policy_row(model, obs, ins);
        }
        let req = SampleRequest {
            version: self.version,
            obs: obs_to_wire(obs),
            instruction: self.instruction.clone(),
        };
        let since = Instant::now();
        loop {
            let reply: SampleReply = self
                .ask(keys::POLICY_SAMPLE, &req)
                .map_err(LearnError::Data)?;
            match row_from_wire(&reply).map_err(LearnError::Data)? {
                Some((_, row, critic)) => return Ok((row, critic)),
                // The trainer's new weights are on their way to the policy service.
                None if since.elapsed() < STALE_WAIT => {
                    std::thread::sleep(Duration::from_millis(20))
                }
                None => {
                    return Err(LearnError::Data(format!(
                        "the policy service did not load weights version {} within {} s ({reply:?})",
                        self.version,
                        STALE_WAIT.as_secs()
                    )));
                }
            }
        }
    }

    fn rewards(&mut self, flown: &Flown) -> Result<Vec<Scored>, LearnError> {
        let reply: RewardReply = self
            .ask(keys::VERIFIER_REWARD, &reward_request(flown))
            .map_err(LearnError::Data)?;
        rewards_from_wire(&reply, flown.steps.len()).map_err(LearnError::Data)
    }

    fn moved(&mut self, reached: [f64; 3]) {
        self.live.rollout_step(&self.bus, &self.assignment, reached);
    }
}

/// At most one round per `every` (None: no rounds for `due`, no limit for `wait`).
struct Rate {
    every: Option<Duration>,
    last: Option<Instant>,
}

impl Rate {
    fn of_hz(hz: f64) -> Self {
        Self {
            every: (hz > 0.0).then(|| Duration::from_secs_f64(1.0 / hz)),
            last: None,
        }
    }

    fn due(&mut self) -> bool {
        let Some(every) = self.every else {
            return false;
        };
        if self.last.is_some_and(|t| t.elapsed() < every) {
            return false;
        }
        self.last = Some(Instant::now());
        true
    }

    /// Sleeps until a round is due (at once without a limit).
    fn wait(&mut self) {
        let Some(every) = self.every else { return };
        if let Some(left) = self.last.and_then(|t| every.checked_sub(t.elapsed())) {
            std::thread::sleep(left);
        }
        self.last = Some(Instant::now());
    }
}

/// What a worker shows dashboards and recorders while it flies: the episode, its pose, what
/// the policy commanded, and its cameras.
struct LiveView {
    poses: Rate,
    frames: Rate,
    /// The target object's centre of the episode in flight.
    target: Vec3,
    /// A rollout's last step: its number, position and heading.
    last: Option<(u32, Vec3, f64)>,
    /// The UAV's name on the live keys: the worker's id, `{id}-{k}` for its lane k > 0.
    uav: String,
    /// The episode announced last, for `openvln/episodes/{uav}` queries (late joiners).
    current: Arc<Mutex<Option<LiveEpisode>>>,
}

impl LiveView {
    fn of(config: &WorkerConfig, uav: &LiveUav) -> Self {
        Self {
            poses: Rate::of_hz(config.pose_hz),
            frames: Rate::of_hz(config.frames_hz),
            target: [0.0; 3],
            last: None,
            uav: uav.name.clone(),
            current: uav.current.clone(),
        }
    }

    fn put_pose(&self, bus: &Bus, mut pose: LivePose) {
        let p = pose.pose.position;
        pose.distance_to_target = (0..3)
            .map(|i| (p[i] - self.target[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        if let Err(e) = bus.put_latest(&keys::pose(&pose.worker), &pose, WireEncoding::Json) {
            tracing::debug!("live pose: {e}");
        }
    }

    /// Where a rollout's step took the UAV (rollouts carry positions only: the
    /// heading shown is the direction of travel).
    fn rollout_step(&mut self, bus: &Bus, a: &Assignment, position: Vec3) {
        let (step, yaw) = match self.last {
            Some((step, last, yaw)) => {
                let (dx, dy) = (position[0] - last[0], position[1] - last[1]);
                let moved = dx.hypot(dy) > 1e-3;
                (step + 1, if moved { dy.atan2(dx) } else { yaw })
            }
            None => (0, 0.0),
        };
        self.last = Some((step, position, yaw));
        if self.poses.due() {
            self.put_pose(
                bus,
                LivePose {
                    worker: self.uav.clone(),
                    episode_id: a.episode.id.clone(),
                    scene: a.episode.scene,
                    step,
                    pose: Pose::level(position, yaw),
                    waypoint: None,
                    candidates: Vec::new(),
                    hint: None,
                    distance_to_target: 0.0,
                },
            );
        }
    }

    /// Announces an episode (`result` none) or its end; reliable, unlike the throttled views.
    fn put_episode(&mut self, bus: &Bus, a: &Assignment, result: Option<&EpisodeResult>) {
        self.target = a.episode.target.position;
        self.last = None;
        let episode = LiveEpisode {
            worker: self.uav.clone(),
            episode_id: a.episode.id.clone(),
            scene: a.episode.scene,
            split: a.episode.split,
            level: a.level,
            instruction: a.episode.instruction.clone(),
            target_category: a.episode.target.category.clone(),
            target: a.episode.target.position,
            reference_path: a.episode.reference_path.clone(),
            end: result.map(|r| r.end_reason),
            steps: result.map_or(0, |r| r.steps),
            success: result.is_some_and(|r| r.metrics.success),
        };
        if let Err(e) = bus.put(&keys::episode(&self.uav), &episode, WireEncoding::Json) {
            tracing::debug!("live episode: {e}");
        }
        *self.current.lock().expect("live episode lock") = Some(episode);
    }

    fn maybe_put(
        &mut self,
        bus: &Bus,
        episode: &EpisodeStart,
        obs: &Observation,
        waypoint: Option<Waypoint>,
        candidates: &[ScoredWaypoint],
    ) {
        if self.poses.due() {
            let pose = LivePose {
                worker: self.uav.clone(),
                episode_id: episode.episode_id.clone(),
                scene: episode.scene,
                step: obs.step,
                pose: obs.state.pose,
                waypoint,
                candidates: candidates.to_vec(),
                hint: obs.hint,
                distance_to_target: 0.0,
            };
            self.put_pose(bus, pose);
        }
        if self.frames.due() {
            let frames = LiveFrames {
                worker: self.uav.clone(),
                episode_id: episode.episode_id.clone(),
                scene: episode.scene,
                step: obs.step,
                frames: obs.frames.clone(),
            };
            if let Err(e) = bus.put_latest(&keys::cameras(&self.uav), &frames, WireEncoding::Cbor) {
                tracing::debug!("live frames: {e}");
            }
        }
    }
}

/// One simulator worker: serves evaluations until shutdown.
pub struct Worker {
    bus: Bus,
    id: String,
    config: WorkerConfig,
    presence: Presence,
    /// The city config scene-geometry queries are answered with (the last assignment's).
    city: Arc<Mutex<CityConfig>>,
    _scenes: Served,
    /// One UAV on the live keys per episode flown at once.
    uavs: Vec<LiveUav>,
    /// The policy of the last training job flown with `rollout_policy = "local"`, by job.
    policy: Mutex<Option<(String, Arc<PolicyModel>)>>,
    /// Leases its lanes hold now, shown as the status detail `leases_held` (a fault test kills a
    /// worker only while it holds one).
    held: LeaseCount,
}

/// A lane's UAV on the live keys, and the episode it flies (or flew last), answered on
/// `openvln/episodes/{name}`.
struct LiveUav {
    name: String,
    current: Arc<Mutex<Option<LiveEpisode>>>,
    _episodes: Served,
}

impl LiveUav {
    fn serve(bus: &Bus, name: String) -> Result<Self> {
        let current = Arc::new(Mutex::new(None));
        // Any JSON request (`{}`): a dashboard that joins mid-episode asks what is flying.
        let episodes = bus.serve(
            &keys::episode(&name),
            WireEncoding::Json,
            WireEncoding::Json,
            {
                let current = current.clone();
                move |_: serde::de::IgnoredAny| {
                    current
                        .lock()
                        .expect("live episode lock")
                        .clone()
                        .ok_or_else(|| "no episode flown yet".to_string())
                }
            },
        )?;
        Ok(Self {
            name,
            current,
            _episodes: episodes,
        })
    }
}

/// Answers `openvln/scene/{scene}` from the city config of the worker's last assignment (the
/// default before any), generating the scene afresh (the last one answered is kept).
fn serve_scenes(bus: &Bus, city: Arc<Mutex<CityConfig>>) -> Result<Served> {
    let last: Mutex<Option<(u32, CityConfig, SceneGeometry)>> = Mutex::new(None);
    Ok(bus.serve_deferred(
        keys::SCENES_ALL,
        WireEncoding::Json,
        WireEncoding::Json,
        move |_: SceneRequest, pending| {
            let answer = (|| {
                let id: u32 = pending
                    .key()
                    .rsplit('/')
                    .next()
                    .and_then(|k| k.parse().ok())
                    .ok_or_else(|| format!("{}: not a scene id", pending.key()))?;
                let city = city.lock().expect("city config lock").clone();
                let mut last = last.lock().expect("scene cache lock");
                if let Some((i, c, g)) = last.as_ref()
                    && *i == id
                    && *c == city
                {
                    return Ok(g.clone());
                }
                let g = generate_scene(id, &city)
                    .map_err(|e| format!("scene {id}: {e}"))?
                    .geometry();
                *last = Some((id, city, g.clone()));
                Ok(g)
            })();
            pending.reply(answer);
        },
    )?)
}

impl Worker {
    pub fn start(bus: Bus, id: &str, config: WorkerConfig) -> Result<Self> {
        openvln_schemas::check_name("worker id", id).map_err(anyhow::Error::msg)?;
        if !(0.0..=100.0).contains(&config.pose_hz) {
            anyhow::bail!("worker.pose_hz = {} must be in [0, 100]", config.pose_hz);
        }
        if !(0.0..=30.0).contains(&config.frames_hz) {
            anyhow::bail!("worker.frames_hz = {} must be in [0, 30]", config.frames_hz);
        }
        if !(0.0..=1000.0).contains(&config.pace_hz) {
            anyhow::bail!("worker.pace_hz = {} must be in [0, 1000]", config.pace_hz);
        }
        if !(1..=64).contains(&config.episodes_at_once) {
            anyhow::bail!(
                "worker.episodes_at_once = {} must be in 1..=64",
                config.episodes_at_once
            );
        }
        let presence = Presence::start(&bus, SERVICE, id, env!("CARGO_PKG_VERSION"))?;
        let held = LeaseCount {
            n: Arc::new(AtomicUsize::new(0)),
            detail: presence.detail.clone(),
        };
        let city = Arc::new(Mutex::new(SimConfig::default().city));
        let scenes = serve_scenes(&bus, city.clone())?;
        let uavs = (0..config.episodes_at_once)
            .map(|k| match k {
                0 => LiveUav::serve(&bus, id.to_string()),
                k => LiveUav::serve(&bus, format!("{id}-{k}")),
            })
            .collect::<Result<_>>()?;
        Ok(Self {
            bus,
            id: id.to_string(),
            config,
            presence,
            city,
            _scenes: scenes,
            uavs,
            policy: Mutex::new(None),
            held,
        })
    }

    pub fn counters(&self) -> Arc<Counters> {
        self.presence.counters.clone()
    }

    /// The policy a training job's rollouts fly, fetched from its trainer once per job (the
    /// lanes share it; a lane asking while another fetches waits for that fetch).
    fn job_policy(
        &self,
        a: &Assignment,
        job: &RolloutJob,
        scale: &ActionScale,
    ) -> Result<Arc<PolicyModel>, String> {
        let mut cached = self.policy.lock().expect("policy cache lock");
        if let Some((run, model)) = cached.as_ref()
            && *run == a.run
        {
            return Ok(model.clone());
        }
        let update: WeightsUpdate = self
            .bus
            .query(
                &keys::train_weights(&a.run),
                &WeightsRequest {
                    version: job.version,
                },
                WireEncoding::Json,
                WireEncoding::Cbor,
            )
            .map_err(|e| format!("the weights of job {}: {e}", a.run))?;
        if update.version != job.version {
            return Err(format!(
                "job {} flies weights version {}, its trainer sent {}",
                a.run, job.version, update.version
            ));
        }
        let model = Arc::new(policy_from_update(&update, scale)?);
        self.presence.counters.add("weights_fetched", 1);
        *cached = Some((a.run.clone(), model.clone()));
        Ok(model)
    }

    /// Asks for work and flies it until `shutdown`, `episodes_at_once` episodes at a time; an
    /// episode in flight is finished (or, if the policy cannot be reached, handed back) first.
    pub fn run(&self, shutdown: &Shutdown) -> Result<()> {
        let worker = self;
        // The lanes run on the threads of a rayon pool, as the in-process collector's episodes
        // run on the global pool's: a step's camera bands and matrix products then run on the
        // lane's own thread (and on any the other lanes leave free). From a thread outside any
        // pool they were queued on the global pool and the lane slept until they were done,
        // several times a step (measured: one process's cores 11-14% idle, 3-4% now).
        let threads = worker
            .uavs
            .len()
            .max(std::thread::available_parallelism().map_or(1, |n| n.get()));
        let id = worker.id.clone();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(move |i| format!("{id}-lane-{i}"))
            .build()
            .context("the simulator lanes' thread pool")?;
        // One lane per pool thread (a broadcast runs on each thread once, so no lane can end
        // up run inside another's wait); the threads beyond the lanes only take work from them.
        let ended =
            pool.broadcast(|ctx| {
                let uav = worker.uavs.get(ctx.index())?;
                let lane = Lane {
                    worker,
                    uav,
                    env: None,
                    handing_in: None,
                };
                let run = std::panic::AssertUnwindSafe(|| lane.run(shutdown));
                Some(std::panic::catch_unwind(run).unwrap_or_else(|_| {
                    Err(anyhow::anyhow!("simulator lane {} panicked", uav.name))
                }))
            });
        for result in ended.into_iter().flatten() {
            result?;
        }
        tracing::info!("simulator {} stops", worker.id);
        Ok(())
    }
}

/// The leases a worker's lanes hold, shown as its status detail `leases_held`.
#[derive(Clone)]
struct LeaseCount {
    n: Arc<AtomicUsize>,
    detail: Arc<Mutex<std::collections::BTreeMap<String, String>>>,
}

impl LeaseCount {
    /// Counts a lease as held until the guard drops.
    fn hold(&self) -> Held {
        self.change(true);
        Held(self.clone())
    }

    fn change(&self, held: bool) {
        // Under the detail's lock, so that the last count written is the last one counted.
        let mut detail = self.detail.lock().expect("detail lock");
        let n = if held {
            self.n.fetch_add(1, Ordering::SeqCst) + 1
        } else {
            self.n.fetch_sub(1, Ordering::SeqCst) - 1
        };
        detail.insert("leases_held".into(), n.to_string());
    }
}

/// A lease a lane holds, from its grant until the lane has flown it and its result is handed
/// in (or handed back).
struct Held(LeaseCount);

impl Drop for Held {
    fn drop(&mut self) {
        self.0.change(false);
    }
}

/// One of a worker's episodes in flight: its own lease loop and world, the worker's session.
struct Lane<'w> {
    worker: &'w Worker,
    uav: &'w LiveUav,
    /// The world of the last assignment's config (rebuilt when a run brings another config).
    env: Option<(String, Env)>,
    /// The last episode's hand-in, if it is still on its way.
    handing_in: Option<std::thread::JoinHandle<()>>,
}

impl Lane<'_> {
    fn run(mut self, shutdown: &Shutdown) -> Result<()> {
        let idle = Duration::from_millis(self.worker.config.idle_ms);
        while !shutdown.requested() {
            let ask = LeaseRequest {
                worker: self.worker.id.clone(),
                renew: None,
            };
            match self.worker.bus.query::<_, LeaseReply>(
                keys::LEASE_ANY,
                &ask,
                WireEncoding::Json,
                WireEncoding::Json,
            ) {
                Ok(LeaseReply::Granted(a)) => {
                    let held = self.worker.held.hold();
                    if let Err(e) = self.fly(*a, held) {
                        tracing::error!("{}", openvln_schemas::error_chain(e.as_ref()));
                        self.worker.presence.counters.add("failed", 1);
                    }
                }
                Ok(LeaseReply::Wait { retry_ms }) => {
                    shutdown.sleep(Duration::from_millis(retry_ms.clamp(10, 5000)));
                }
                Ok(other) => {
                    tracing::debug!("no work: {other:?}");
                    shutdown.sleep(idle);
                }
                Err(BusError::NoReply { .. }) => {
                    shutdown.sleep(idle);
                }
                Err(e) => {
                    tracing::warn!("asking for work: {e}");
                    shutdown.sleep(idle);
                }
            }
        }
        self.finish_handing_in();
        Ok(())
    }

    fn env_for(&mut self, sim_config: &str) -> Result<&mut Env> {
        if self.env.as_ref().is_none_or(|(text, _)| text != sim_config) {
            let config = SimConfig::from_toml_str(sim_config)
                .context("the assignment's simulator config")?;
            *self.worker.city.lock().expect("city config lock") = config.city.clone();
            self.env = Some((sim_config.to_string(), Env::new(config)?));
        }
        Ok(&mut self.env.as_mut().expect("just set").1)
    }

    fn fly(&mut self, a: Assignment, held: Held) -> Result<()> {
        let lost = Arc::new(AtomicBool::new(false));
        let renewal = Renewal::start(&self.worker.bus, &a, &self.worker.id, lost.clone());
        let (bus, id) = (self.worker.bus.clone(), self.worker.id.clone());
        let (uav, worker) = (self.uav, self.worker);
        let live = LiveView::of(&self.worker.config, uav);
        let pace = Rate::of_hz(self.worker.config.pace_hz);
        let rollout = a.rollout.clone();
        // None: handed back (the services could not be reached or the lease was lost).
        let outcome = (|| -> Result<Option<Outcome>> {
            let env = self.env_for(&a.sim_config)?;
            if let Some(job) = rollout {
                let local = match worker.config.rollout_policy {
                    RolloutPolicy::Service => None,
                    RolloutPolicy::Local => {
                        let scale = action_scale(&env.config().episode);
                        match worker.job_policy(&a, &job, &scale) {
                            Ok(model) => Some(model),
                            Err(why) => {
                                tracing::warn!("rollout of {} handed back: {why}", a.episode.id);
                                return Ok(None);
                            }
                        }
                    }
                };
                return fly_rollout(env, &bus, &a, &job, local, &lost, live);
            }
            let mut policy = RemotePolicy {
                bus: &bus,
                // The policy service keeps one episode's state per name it is asked by.
                worker: &uav.name,
                start: None,
                sent_start: false,
                transport: None,
                lost: &lost,
                log_prob: None,
                live,
                pace,
            };
            policy.live.put_episode(&bus, &a, None);
            let result = run_episode(env, &mut policy, &a.episode, a.level, a.seed)?;
            policy.live.put_episode(&bus, &a, Some(&result));
            if let Some(why) = policy.transport {
                tracing::warn!("episode {} handed back: {why}", a.episode.id);
                return Ok(None);
            }
            let steps = result.steps as u64;
            let submission = Submission {
                worker: id.clone(),
                lease: a.lease,
                result,
            };
            Ok(Some(Outcome::Ready(Encoded {
                payload: openvln_schemas::codec::encode(&submission, WireEncoding::Json),
                encoding: WireEncoding::Json,
                steps,
            })))
        })();
        let counters = self.worker.presence.counters.clone();
        let outcome = match outcome {
            Ok(None) => {
                renewal.stop();
                counters.add("handed_back", 1);
                return Ok(());
            }
            Err(e) => {
                renewal.stop();
                return Err(e);
            }
            Ok(Some(o)) => o,
        };
        // Scored (a rollout) and handed in while the lane flies its next episode, under the
        // lease until the result is ready (one hand-in at a time per lane).
        self.finish_handing_in();
        self.handing_in = Some(std::thread::spawn(move || {
            let ready = match outcome {
                Outcome::Ready(e) => Some(e),
                Outcome::Flown(flown) => score_rollout(flown.0, flown.1, &id, a.lease),
            };
            renewal.stop();
            match ready {
                Some(e) => hand_in(&bus, &counters, &a, e),
                None => counters.add("handed_back", 1),
            }
            drop(held);
        }));
        Ok(())
    }

    fn finish_handing_in(&mut self) {
        if let Some(h) = self.handing_in.take()
            && h.join().is_err()
        {
            tracing::error!("a hand-in thread panicked");
        }
    }
}

/// Hands in the result of `a`. The coordinator may be briefly unreachable: try a few times, then
/// let the lease expire (the episode is flown again elsewhere; nothing is counted twice).
fn hand_in(bus: &Bus, counters: &Counters, a: &Assignment, result: Encoded) {
    let Encoded {
        payload,
        encoding,
        steps,
    } = result;
    let submit = a.submit_key();
    for attempt in 0..5 {
        match bus.query_encoded::<SubmitReply>(
            &submit,
            payload.clone(),
            encoding,
            WireEncoding::Json,
        ) {
            Ok(reply) => {
                let counter = match reply {
                    SubmitReply::Accepted => "episodes",
                    SubmitReply::Duplicate => "duplicates",
                    SubmitReply::Unknown => "unknown",
                };
                counters.add(counter, 1);
                if reply == SubmitReply::Accepted {
                    counters.add("steps", steps);
                }
                return;
            }
            Err(e) => {
                tracing::warn!("handing in {} (attempt {}): {e}", a.episode.id, attempt + 1);
                std::thread::sleep(Duration::from_millis(100 << attempt));
            }
        }
    }
    counters.add("handed_back", 1);
}

/// What a lane's episode left to hand in.
enum Outcome {
    Ready(Encoded),
    /// A training rollout still to be scored.
    Flown(Box<(Flight, RemoteBrain)>),
}

/// An encoded `Submission` or `RolloutSubmission` and its decision steps.
struct Encoded {
    payload: Vec<u8>,
    encoding: WireEncoding,
    steps: u64,
}

/// Flies a training rollout, sampled from `local` if given, else from the policy service (None:
/// handed back).
fn fly_rollout(
    env: &mut Env,
    bus: &Bus,
    a: &Assignment,
    job: &RolloutJob,
    local: Option<Arc<PolicyModel>>,
    lost: &Arc<AtomicBool>,
    live: LiveView,
) -> Result<Option<Outcome>> {
    let instruction = Arc::new(
        instruction_from_wire(&job.instruction)
            .map_err(|e| anyhow::anyhow!("the assignment's instruction: {e}"))?,
    );
    let mut brain = RemoteBrain {
        bus: bus.clone(),
        version: job.version,
        local,
        instruction: job.instruction.clone(),
        lost: lost.clone(),
        live,
        assignment: a.clone(),
    };
    brain.live.put_episode(bus, a, None);
    let scale = action_scale(&env.config().episode);
    match fly_unscored(
        env,
        &mut brain,
        scale,
        &a.episode,
        instruction,
        a.level,
        job.max_steps as usize,
        a.seed,
    ) {
        Ok(flight) => {
            brain.live.put_episode(bus, a, Some(&flight.result));
            Ok(Some(Outcome::Flown(Box::new((flight, brain)))))
        }
        Err(e) => {
            tracing::warn!("rollout of {} handed back: {e}", a.episode.id);
            Ok(None)
        }
    }
}

/// Asks for a flown rollout's rewards; its `RolloutSubmission` (None: handed back).
fn score_rollout(
    flight: Flight,
    mut brain: RemoteBrain,
    worker: &str,
    lease: u64,
) -> Option<Encoded> {
    let episode = brain.assignment.episode.id.clone();
    match flight.score(&mut brain) {
        Ok(rollout) => {
            let sub = rollout_to_wire(worker, lease, brain.version, &rollout);
            Some(Encoded {
                payload: openvln_schemas::codec::encode(&sub, WireEncoding::Cbor),
                encoding: WireEncoding::Cbor,
                steps: rollout.steps.len() as u64,
            })
        }
        Err(e) => {
            tracing::warn!("rollout of {episode} handed back: {e}");
            None
        }
    }
}

/// Renewals of a lease, until `stop`.
struct Renewal {
    finished: Arc<AtomicBool>,
    thread: std::thread::JoinHandle<()>,
}

impl Renewal {
    /// Renews `a`'s lease every third of its period; `lost` is set if the coordinator says it
    /// was lost.
    fn start(bus: &Bus, a: &Assignment, worker: &str, lost: Arc<AtomicBool>) -> Self {
        let finished = Arc::new(AtomicBool::new(false));
        let (bus, done) = (bus.clone(), finished.clone());
        let (key, worker, lease) = (a.lease_key(), worker.to_string(), a.lease);
        let every = Duration::from_millis((a.lease_ms / 3).max(10));
        let thread = std::thread::spawn(move || {
            renew_until(&bus, &key, &worker, lease, every, &done, &lost)
        });
        Self { finished, thread }
    }

    fn stop(self) {
        self.finished.store(true, Ordering::SeqCst);
        // Unparked so that it does not wait out a sleep.
        self.thread.thread().unpark();
        let _ = self.thread.join();
    }
}

fn renew_until(
    bus: &Bus,
    key: &str,
    worker: &str,
    lease: u64,
    every: Duration,
    finished: &AtomicBool,
    lost: &AtomicBool,
) {
    let renew = LeaseRequest {
        worker: worker.into(),
        renew: Some(lease),
    };
    let mut last = Instant::now();
    while !finished.load(Ordering::SeqCst) {
        // Unparked when the episode ends, so the lane does not wait out a sleep.
        std::thread::park_timeout(every.saturating_sub(last.elapsed()));
        if finished.load(Ordering::SeqCst) {
            return;
        }
        if last.elapsed() < every {
            continue;
        }
        last = Instant::now();
        match bus.query::<_, LeaseReply>(key, &renew, WireEncoding::Json, WireEncoding::Json) {
            Ok(LeaseReply::Renewed { .. }) => {}
            Ok(LeaseReply::Lost | LeaseReply::Done) => {
                lost.store(true, Ordering::SeqCst);
                return;
            }
            Ok(other) => tracing::debug!("renewal: {other:?}"),
            Err(e) => tracing::debug!("renewal: {e}"),
        }
    }
}

/// Shared by the binary and `openvln serve simulator`.
pub fn serve(bus: Bus, id: &str, config: WorkerConfig, shutdown: &Shutdown) -> Result<()> {
    Worker::start(bus, id, config)?.run(shutdown)
}
