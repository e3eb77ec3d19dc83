//! The policy service: one queryable on `openvln/policy/act` serving every simulator worker.
//!
//! Requests that arrive within `batch_window_ms` of each other form a batch (window 0: each
//! request alone), answered together: each worker's episode has its own policy instance (policies
//! keep per-episode state), and the instances of a batch act in parallel. Batching never changes
//! an answer, only when it is given. A put on `openvln/policy/weights` with a newer version loads
//! that checkpoint; episodes that start afterwards fly the new weights and every reply names the
//! version that chose it.
//!
//! For RL rollouts a checkpoint policy also answers `openvln/policy/sample` with its distribution
//! and critic at one observation's network inputs (the worker samples with its episode's RNG), for
//! the weights version the rollout names. A trainer's `WeightsUpdate` on
//! `openvln/policy/weights/update` replaces those weights, and those of episodes that start on
//! `act` afterwards (their replies name the trainer's version), unless their architecture or
//! action bounds differ from this service's: then the old weights keep serving and the status
//! says why (`detail.weights`).

pub mod cli;

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::Result;
use openvln_benchmark::policy::{Policy, PolicyFactory};
use openvln_bus::{Bus, Counters, Pending, Presence, Served, Shutdown};
use openvln_learning::learned::policy_row;
use openvln_learning::threads::on_own_pool;
use openvln_learning::wire::{instruction_from_wire, obs_from_wire, row_to_wire};
use openvln_nn::action::ActionScale;
use openvln_nn::policy::PolicyModel;
use openvln_schemas::{
    ActReply, ActRequest, SampleReply, SampleRequest, WeightsAnnouncement, WeightsUpdate,
    WireEncoding, keys,
};
use rayon::prelude::*;

pub const SERVICE: &str = "policy";

/// The `[policy]` settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PolicyServiceConfig {
    /// How long a batch waits for more requests after its first, ms (0 to 1000; 0 = no
    /// batching). Default: 2.
    pub batch_window_ms: f64,
    /// Most requests in one batch (1 to 4096). Default: 64.
    pub max_batch: usize,
    /// Threads of the service's own rayon pool, where its forward passes run (0 = the
    /// process's global pool, shared with anything else the process runs; 0 to 256). The
    /// answers are the same bits either way. Default: 1 (see `openvln_learning::threads`).
    pub threads: usize,
    /// Most workers whose episode state is kept; the least recently served is dropped beyond
    /// it (1 to 1,000,000). Default: 4096.
    pub max_workers: usize,
}

impl Default for PolicyServiceConfig {
    fn default() -> Self {
        Self {
            batch_window_ms: 2.0,
            max_batch: 64,
            threads: 1,
            max_workers: 4096,
        }
    }
}

impl PolicyServiceConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !(0.0..=1000.0).contains(&self.batch_window_ms) {
            return Err(format!(
                "batch_window_ms = {} must be in [0, 1000]",
                self.batch_window_ms
            ));
        }
        if !(1..=4096).contains(&self.max_batch) {
            return Err(format!(
                "max_batch = {} must be in 1..=4096",
                self.max_batch
            ));
        }
        if self.threads > 256 {
            return Err(format!("threads = {} must be in 0..=256", self.threads));
        }
        if !(1..=1_000_000).contains(&self.max_workers) {
            return Err(format!(
                "max_workers = {} must be in 1..=1000000",
                self.max_workers
            ));
        }
        Ok(())
    }
}

/// Loads the factory of a newly published checkpoint.
pub type Reloader = Box<dyn Fn(&Path) -> Result<Box<dyn PolicyFactory>> + Send>;

/// One worker's episode: its policy instance, and the weights it started on.
struct Slot {
    episode: String,
    policy: Box<dyn Policy>,
    version: u64,
    used: u64,
}

/// The network a checkpoint policy samples rollouts from, with the action bounds it flies in.
pub struct Sampler {
    pub model: PolicyModel,
    pub scale: ActionScale,
    /// The (run, version) of the weights, ("", 0) for the checkpoint loaded at start.
    run: String,
    version: u64,
}

impl Sampler {
    pub fn new(model: PolicyModel, scale: ActionScale) -> Self {
        Self {
            model,
            scale,
            run: String::new(),
            version: 0,
        }
    }

    fn answer(&self, req: &SampleRequest) -> Result<SampleReply, String> {
        if req.version != self.version {
            return Ok(SampleReply::Stale {
                version: self.version,
            });
        }
        let obs = obs_from_wire(&req.obs)?;
        let ins = instruction_from_wire(&req.instruction)?;
        let (row, critic) = policy_row(&self.model, &obs, &ins).map_err(|e| e.to_string())?;
        Ok(row_to_wire(self.version, &row, critic))
    }

    /// Loads `w` unless it is of another architecture or other action bounds.
    fn update(&mut self, w: &WeightsUpdate) -> Result<(), String> {
        let ours = serde_json::to_value(self.model.config).expect("configs serialise");
        if w.architecture != ours {
            return Err(format!(
                "architecture {} differs from this service's {ours}",
                w.architecture
            ));
        }
        let scale = serde_json::to_value(self.scale).expect("scales serialise");
        if w.action_scale.as_ref() != Some(&scale) {
            return Err(format!(
                "action bounds {} differ from this service's {scale}",
                w.action_scale
                    .as_ref()
                    .map_or("(none)".to_string(), |s| s.to_string())
            ));
        }
        openvln_nn::checkpoint::load_weights_bytes(
            &w.safetensors,
            &self.model.varmap,
            &format!("policy weights {} of run {}", w.version, w.run),
        )
        .map_err(|e| e.to_string())?;
        self.run = w.run.clone();
        self.version = w.version;
        Ok(())
    }
}

struct Batcher {
    factory: Box<dyn PolicyFactory>,
    sampler: Option<Sampler>,
    reload: Option<Reloader>,
    version: u64,
    slots: HashMap<String, Slot>,
    tick: u64,
    config: PolicyServiceConfig,
    counters: Arc<Counters>,
}

impl Batcher {
    fn answer(&mut self, batch: Vec<(ActRequest, Pending)>) {
        self.counters.add("batches", 1);
        self.counters.add("requests", batch.len() as u64);
        self.tick += 1;
        // Take each request's slot out (a new one on an episode's first request), act on all of
        // them in parallel, and put them back.
        let mut work: Vec<(ActRequest, Pending, Result<Slot, String>)> =
            Vec::with_capacity(batch.len());
        for (req, pending) in batch {
            let slot = match (&req.start, self.slots.remove(&req.worker)) {
                (Some(start), _) => {
                    let mut policy = self.factory.make();
                    policy.reset(start);
                    Ok(Slot {
                        episode: req.episode_id.clone(),
                        policy,
                        version: self.version,
                        used: self.tick,
                    })
                }
                (None, Some(slot)) if slot.episode == req.episode_id => Ok(slot),
                (None, other) => {
                    if let Some(slot) = other {
                        self.slots.insert(req.worker.clone(), slot);
                    }
                    Err(format!(
                        "no state for episode {} of worker {} (its first request was not seen: the policy service restarted, or the worker skipped the start)",
                        req.episode_id, req.worker
                    ))
                }
            };
            work.push((req, pending, slot));
        }
        // Two requests of one worker in a batch (only a misbehaving client sends them) would
        // race on one slot: answer the batch in order then.
        let distinct = {
            let mut w: Vec<&str> = work.iter().map(|(r, _, _)| r.worker.as_str()).collect();
            w.sort_unstable();
            w.windows(2).all(|p| p[0] != p[1])
        };
        let act = |(req, pending, slot): (ActRequest, Pending, Result<Slot, String>)| {
            let (reply, slot) = match slot {
                Ok(mut slot) => {
                    let reply = match slot.policy.act(&req.observation) {
                        Ok(a) => ActReply {
                            action: Some(a),
                            log_prob: slot.policy.log_prob(),
                            version: slot.version,
                            error: None,
                            candidates: slot.policy.candidates(),
                        },
                        Err(e) => ActReply {
                            action: None,
                            log_prob: None,
                            version: slot.version,
                            error: Some(e.0),
                            candidates: Vec::new(),
                        },
                    };
                    (Ok(reply), Some(slot))
                }
                Err(e) => (Err(e), None),
            };
            pending.reply(reply);
            (req.worker, slot)
        };
        let back: Vec<(String, Option<Slot>)> = if distinct {
            work.into_par_iter().map(act).collect()
        } else {
            work.into_iter().map(act).collect()
        };
        for (worker, slot) in back {
            if let Some(slot) = slot {
                self.slots.insert(worker, slot);
            }
        }
        if self.slots.len() > self.config.max_workers {
            let mut by_age: Vec<(u64, String)> = self
                .slots
                .iter()
                .map(|(w, s)| (s.used, w.clone()))
                .collect();
            by_age.sort();
            for (_, w) in by_age
                .into_iter()
                .take(self.slots.len() - self.config.max_workers)
            {
                self.slots.remove(&w);
            }
        }
    }

    fn reload(&mut self, w: WeightsAnnouncement, presence: &Presence) {
        if w.version <= self.version {
            tracing::info!(
                "weights version {} ignored: already at {}",
                w.version,
                self.version
            );
            return;
        }
        let Some(reload) = &self.reload else {
            tracing::warn!(
                "weights version {} ignored: a built-in policy has no weights",
                w.version
            );
            self.counters.add("reloads_ignored", 1);
            return;
        };
        match reload(Path::new(&w.checkpoint)) {
            Ok(f) => {
                self.factory = f;
                self.version = w.version;
                self.counters.add("reloads", 1);
                presence.set_detail("weights_version", w.version.to_string());
                presence.set_detail("checkpoint", w.checkpoint.clone());
                tracing::info!("policy weights version {} from {}", w.version, w.checkpoint);
            }
            Err(e) => {
                self.counters.add("reload_failures", 1);
                tracing::error!(
                    "weights version {} from {}: {}",
                    w.version,
                    w.checkpoint,
                    openvln_schemas::error_chain(e.as_ref())
                );
            }
        }
    }
}

impl Batcher {
    fn sample(&self, req: SampleRequest, pending: Pending) {
        self.counters.add("samples", 1);
        let answer = match &self.sampler {
            Some(s) => s.answer(&req),
            None => Err("this policy service serves a built-in policy: rollouts need a checkpoint policy (--policy checkpoint:DIR)".into()),
        };
        pending.reply(answer);
    }

    fn update(&mut self, w: WeightsUpdate, presence: &Presence) {
        let Some(sampler) = &mut self.sampler else {
            self.counters.add("weights_rejected", 1);
            presence.set_detail(
                "weights",
                format!(
                    "refused version {} of run {}: a built-in policy has no weights",
                    w.version, w.run
                ),
            );
            return;
        };
        if sampler.run == w.run && sampler.version == w.version {
            return;
        }
        match sampler.update(&w) {
            Ok(()) => {
                self.counters.add("updates", 1);
                presence.set_detail("weights", format!("version {} of run {}", w.version, w.run));
                tracing::info!("policy weights version {} of run {}", w.version, w.run);
                // Episodes that start from now on (`act`, evaluation) fly them too.
                let what = format!("policy weights {} of run {}", w.version, w.run);
                match self.factory.with_weights(&w.safetensors, &what) {
                    Some(Ok(f)) => {
                        self.factory = f;
                        self.version = w.version;
                        presence.set_detail("weights_version", w.version.to_string());
                    }
                    Some(Err(e)) => {
                        self.counters.add("reload_failures", 1);
                        tracing::error!("{what} for act: {e}");
                    }
                    None => {}
                }
            }
            Err(why) => {
                self.counters.add("weights_rejected", 1);
                presence.set_detail(
                    "weights",
                    format!(
                        "refused version {} of run {}: {why}; still serving version {} of run {:?}",
                        w.version, w.run, sampler.version, sampler.run
                    ),
                );
                tracing::error!("policy weights version {} refused: {why}", w.version);
            }
        }
    }
}

enum Input {
    Act(Box<(ActRequest, Pending)>),
    Sample(Box<(SampleRequest, Pending)>),
    Weights(WeightsAnnouncement),
    Update(Box<WeightsUpdate>),
}

/// A running policy service; dropping it (or [`PolicyService::stop`]) withdraws it.
pub struct PolicyService {
    _act: Served,
    _weights: Served,
    _sample: Served,
    _update: Served,
    stop: Shutdown,
    thread: Option<JoinHandle<()>>,
    pub counters: Arc<Counters>,
}

impl PolicyService {
    /// Serves `factory`'s policy (named `name` in the status) on `bus`.
    pub fn start(
        bus: &Bus,
        id: &str,
        name: &str,
        factory: Box<dyn PolicyFactory>,
        reload: Option<Reloader>,
        config: PolicyServiceConfig,
    ) -> Result<Self> {
        Self::start_sampling(bus, id, name, factory, reload, config, None)
    }

    /// As [`PolicyService::start`], also answering `openvln/policy/sample` from `sampler`.
    pub fn start_sampling(
        bus: &Bus,
        id: &str,
        name: &str,
        factory: Box<dyn PolicyFactory>,
        reload: Option<Reloader>,
        config: PolicyServiceConfig,
        sampler: Option<Sampler>,
    ) -> Result<Self> {
        config.validate().map_err(anyhow::Error::msg)?;
        openvln_schemas::check_name("policy service id", id).map_err(anyhow::Error::msg)?;
        let presence = Presence::start(bus, SERVICE, id, env!("CARGO_PKG_VERSION"))?;
        presence.set_detail("policy", name);
        presence.set_detail("weights_version", "0");
        presence.set_detail("batch_window_ms", config.batch_window_ms.to_string());
        let counters = presence.counters.clone();
        let (tx, rx) = channel::<Input>();
        let act = {
            let tx = tx.clone();
            bus.serve_deferred(
                keys::POLICY_ACT,
                WireEncoding::Cbor,
                WireEncoding::Cbor,
                move |req: ActRequest, pending| {
                    let _ = tx.send(Input::Act(Box::new((req, pending))));
                },
            )?
        };
        let sample = {
            let tx = tx.clone();
            bus.serve_deferred(
                keys::POLICY_SAMPLE,
                WireEncoding::Cbor,
                WireEncoding::Cbor,
                move |req: SampleRequest, pending| {
                    let _ = tx.send(Input::Sample(Box::new((req, pending))));
                },
            )?
        };
        let update = {
            let tx = tx.clone();
            bus.subscribe(
                keys::POLICY_WEIGHTS_UPDATE,
                WireEncoding::Cbor,
                move |_key, w: WeightsUpdate| {
                    let _ = tx.send(Input::Update(Box::new(w)));
                },
            )?
        };
        let weights = bus.subscribe(
            keys::POLICY_WEIGHTS,
            WireEncoding::Json,
            move |_key, w: WeightsAnnouncement| {
                let _ = tx.send(Input::Weights(w));
            },
        )?;
        let stop = Shutdown::new();
        if sampler.is_some() {
            presence.set_detail("weights", "version 0 (the checkpoint loaded at start)");
        }
        let batcher = Batcher {
            factory,
            sampler,
            reload,
            version: 0,
            slots: HashMap::new(),
            tick: 0,
            config,
            counters: counters.clone(),
        };
        let thread = {
            let stop = stop.clone();
            std::thread::Builder::new()
                .name("policy-batcher".into())
                .spawn(move || {
                    let threads = batcher.config.threads;
                    on_own_pool(threads, "policy", || {
                        run_batcher(batcher, rx, presence, &stop)
                    })
                })?
        };
        Ok(Self {
            _act: act,
            _weights: weights,
            _sample: sample,
            _update: update,
            stop,
            thread: Some(thread),
            counters,
        })
    }

    pub fn stop(mut self) {
        self.halt();
    }

    fn halt(&mut self) {
        self.stop.request();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for PolicyService {
    fn drop(&mut self) {
        self.halt();
    }
}

fn run_batcher(mut b: Batcher, rx: Receiver<Input>, presence: Presence, stop: &Shutdown) {
    let window = Duration::from_secs_f64(b.config.batch_window_ms / 1000.0);
    let mut pending: Option<Input> = None;
    while !stop.requested() {
        let first = match pending
            .take()
            .map(Ok)
            .unwrap_or_else(|| rx.recv_timeout(Duration::from_millis(50)))
        {
            Ok(i) => i,
            Err(RecvTimeoutError::Timeout) => continue,
            Err(RecvTimeoutError::Disconnected) => break,
        };
        let (req, reply) = match first {
            Input::Weights(w) => {
                b.reload(w, &presence);
                continue;
            }
            Input::Update(w) => {
                b.update(*w, &presence);
                continue;
            }
            Input::Sample(s) => {
                let (req, pending) = *s;
                b.sample(req, pending);
                continue;
            }
            Input::Act(b) => *b,
        };
        let mut batch = vec![(req, reply)];
        let deadline = Instant::now() + window;
        while !window.is_zero() && batch.len() < b.config.max_batch {
            let left = deadline.saturating_duration_since(Instant::now());
            let next = rx.recv_timeout(left).map_err(|_| ());
            match next {
                Ok(Input::Act(b)) => batch.push(*b),
                // Weights (and rollout samples, answered one by one) wait until this batch is
                // answered, so a batch is one version.
                Ok(other) => {
                    pending = Some(other);
                    break;
                }
                Err(()) => break,
            }
        }
        b.answer(batch);
    }
    // Requests still queued get an answer rather than a timeout.
    while let Ok(input) = rx.try_recv() {
        match input {
            Input::Act(b) => {
                b.1.reply::<ActReply>(Err("the policy service is shutting down".into()))
            }
            Input::Sample(b) => {
                b.1.reply::<SampleReply>(Err("the policy service is shutting down".into()))
            }
            _ => {}
        }
    }
    drop(presence);
}
