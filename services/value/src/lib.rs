//! The value service: one queryable on `openvln/value/features` answering the frozen encoder's
//! features (the reference policy's backbone, clock-free inputs) and the value model's V of
//! observations, for rollout workers and the verifier.
//!
//! Requests that arrive within `batch_window_ms` of each other are answered from one forward
//! pass (window 0: each request alone, which is what an in-process run computes, bit for bit; a
//! batched matrix product may round differently in the last bits). A put on
//! `openvln/value/weights/update` loads new value-head weights unless their architecture differs
//! from this service's; a refused update leaves the old weights serving and is named in the
//! status (`detail.weights`).

pub mod cli;

use std::sync::Arc;
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::Result;
use openvln_bus::{Bus, Counters, Pending, Presence, Served, Shutdown};
use openvln_learning::rollout::frozen_batch;
use openvln_learning::threads::on_own_pool;
use openvln_learning::value::ValueModel;
use openvln_learning::wire::{instruction_from_wire, obs_from_wire};
use openvln_nn::features::{InstructionFeatures, ObsFeatures};
use openvln_nn::policy::PolicyModel;
use openvln_schemas::{FeaturesReply, FeaturesRequest, WeightsUpdate, WireEncoding, keys};

pub const SERVICE: &str = "value";

/// The `[value]` settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ValueServiceConfig {
    /// How long a batch waits for more requests after its first, ms (0 to 1000; 0 = no
    /// batching, bit-identical to in-process). Default: 0.
    pub batch_window_ms: f64,
    /// Most requests in one batch (1 to 4096). Default: 64.
    pub max_batch: usize,
    /// Threads of the service's own rayon pool, where its forward passes run (0 = the
    /// process's global pool, shared with anything else the process runs; 0 to 256). The
    /// answers are the same bits either way. Default: 1 (see `openvln_learning::threads`).
    pub threads: usize,
}

impl Default for ValueServiceConfig {
    fn default() -> Self {
        Self {
            batch_window_ms: 0.0,
            max_batch: 64,
            threads: 1,
        }
    }
}

impl ValueServiceConfig {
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
        Ok(())
    }
}

enum Input {
    Features(Box<(FeaturesRequest, Pending)>),
    Weights(Box<WeightsUpdate>),
}

type Decoded = Vec<(ObsFeatures, InstructionFeatures)>;

struct Model {
    encoder: PolicyModel,
    value: ValueModel,
    run: String,
    version: u64,
    counters: Arc<Counters>,
}

impl Model {
    fn decode(req: &FeaturesRequest) -> Result<Decoded, String> {
        if req.observations.is_empty() {
            return Err("a features request of no observations".into());
        }
        let ins = instruction_from_wire(&req.instruction)?;
        req.observations
            .iter()
            .map(|o| Ok((obs_from_wire(o)?, ins.clone())))
            .collect()
    }

    fn reply(&self, features: Vec<Vec<f32>>, values: Vec<f32>) -> FeaturesReply {
        FeaturesReply {
            version: self.version,
            dim: features.first().map_or(0, |f| f.len()) as u32,
            features: features.into_iter().flatten().collect(),
            values,
        }
    }

    fn forward(
        &self,
        items: &[(ObsFeatures, InstructionFeatures)],
    ) -> Result<(Vec<Vec<f32>>, Vec<f32>), String> {
        let refs: Vec<(&ObsFeatures, &InstructionFeatures)> =
            items.iter().map(|(o, i)| (o, i)).collect();
        frozen_batch(&self.encoder, &self.value, &refs).map_err(|e| e.to_string())
    }

    fn answer(&self, batch: Vec<(FeaturesRequest, Pending)>, batched: bool) {
        self.counters.add("batches", 1);
        self.counters.add("requests", batch.len() as u64);
        let mut ready: Vec<(Decoded, Pending)> = Vec::new();
        for (req, pending) in batch {
            match Self::decode(&req) {
                Ok(d) => ready.push((d, pending)),
                Err(e) => {
                    self.counters.add("refused", 1);
                    pending.reply::<FeaturesReply>(Err(e));
                }
            }
        }
        if !batched || ready.len() == 1 {
            for (items, pending) in ready {
                pending.reply(self.forward(&items).map(|(f, v)| self.reply(f, v)));
            }
            return;
        }
        // One forward pass for the whole batch, split back per request.
        let all: Vec<(ObsFeatures, InstructionFeatures)> =
            ready.iter().flat_map(|(d, _)| d.iter().cloned()).collect();
        match self.forward(&all) {
            Ok((mut f, mut v)) => {
                for (items, pending) in ready {
                    let rest_f = f.split_off(items.len());
                    let rest_v = v.split_off(items.len());
                    pending.reply(Ok(self.reply(f, v)));
                    (f, v) = (rest_f, rest_v);
                }
            }
            Err(e) => {
                for (_, pending) in ready {
                    pending.reply::<FeaturesReply>(Err(e.clone()));
                }
            }
        }
    }

    fn reload(&mut self, w: &WeightsUpdate, presence: &Presence) {
        if w.run == self.run && w.version == self.version {
            return;
        }
        let ours = serde_json::to_value(self.value.config).expect("configs serialise");
        let loaded = if w.architecture != ours {
            Err(format!(
                "architecture {} differs from this service's {}",
                w.architecture, ours
            ))
        } else {
            openvln_nn::checkpoint::load_weights_bytes(
                &w.safetensors,
                &self.value.varmap,
                &format!("value weights {} of run {}", w.version, w.run),
            )
            .map_err(|e| e.to_string())
        };
        match loaded {
            Ok(()) => {
                self.run = w.run.clone();
                self.version = w.version;
                self.counters.add("reloads", 1);
                presence.set_detail("weights_version", w.version.to_string());
                presence.set_detail("weights", format!("version {} of run {}", w.version, w.run));
                tracing::info!("value weights version {} of run {}", w.version, w.run);
            }
            Err(why) => {
                self.counters.add("weights_rejected", 1);
                presence.set_detail(
                    "weights",
                    format!(
                        "refused version {} of run {}: {why}; still serving version {}",
                        w.version, w.run, self.version
                    ),
                );
                tracing::error!("value weights version {} refused: {why}", w.version);
            }
        }
    }
}

/// A running value service; dropping it withdraws it.
pub struct ValueService {
    _features: Served,
    _weights: Served,
    stop: Shutdown,
    thread: Option<JoinHandle<()>>,
    pub counters: Arc<Counters>,
}

impl ValueService {
    /// Serves `value` on the features of the frozen `encoder`.
    pub fn start(
        bus: &Bus,
        id: &str,
        encoder: PolicyModel,
        value: ValueModel,
        config: ValueServiceConfig,
    ) -> Result<Self> {
        config.validate().map_err(anyhow::Error::msg)?;
        openvln_schemas::check_name("value service id", id).map_err(anyhow::Error::msg)?;
        let presence = Presence::start(bus, SERVICE, id, env!("CARGO_PKG_VERSION"))?;
        presence.set_detail("weights_version", "0");
        presence.set_detail("encoder", value.encoder_dir.display().to_string());
        presence.set_detail("batch_window_ms", config.batch_window_ms.to_string());
        let counters = presence.counters.clone();
        let (tx, rx) = channel::<Input>();
        let features = {
            let tx = tx.clone();
            bus.serve_deferred(
                keys::VALUE_FEATURES,
                WireEncoding::Cbor,
                WireEncoding::Cbor,
                move |req: FeaturesRequest, pending| {
                    let _ = tx.send(Input::Features(Box::new((req, pending))));
                },
            )?
        };
        let weights = bus.subscribe(
            keys::VALUE_WEIGHTS_UPDATE,
            WireEncoding::Cbor,
            move |_key, w: WeightsUpdate| {
                let _ = tx.send(Input::Weights(Box::new(w)));
            },
        )?;
        let model = Model {
            encoder,
            value,
            run: String::new(),
            version: 0,
            counters: counters.clone(),
        };
        let stop = Shutdown::new();
        let thread = {
            let stop = stop.clone();
            std::thread::Builder::new()
                .name("value-batcher".into())
                .spawn(move || {
                    on_own_pool(config.threads, "value", || {
                        run(model, rx, presence, config, &stop)
                    })
                })?
        };
        Ok(Self {
            _features: features,
            _weights: weights,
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

impl Drop for ValueService {
    fn drop(&mut self) {
        self.halt();
    }
}

fn run(
    mut m: Model,
    rx: Receiver<Input>,
    presence: Presence,
    config: ValueServiceConfig,
    stop: &Shutdown,
) {
    let window = Duration::from_secs_f64(config.batch_window_ms / 1000.0);
    let mut held: Option<Input> = None;
    while !stop.requested() {
        let first = match held
            .take()
            .map(Ok)
            .unwrap_or_else(|| rx.recv_timeout(Duration::from_millis(50)))
        {
            Ok(i) => i,
            Err(RecvTimeoutError::Timeout) => continue,
            Err(RecvTimeoutError::Disconnected) => break,
        };
        let first = match first {
            Input::Weights(w) => {
                m.reload(&w, &presence);
                continue;
            }
            Input::Features(b) => *b,
        };
        let mut batch = vec![first];
        let deadline = Instant::now() + window;
        while !window.is_zero() && batch.len() < config.max_batch {
            match rx.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
                Ok(Input::Features(b)) => batch.push(*b),
                // Weights wait until this batch is answered, so a batch is one version.
                Ok(w @ Input::Weights(_)) => {
                    held = Some(w);
                    break;
                }
                Err(_) => break,
            }
        }
        m.answer(batch, !window.is_zero());
    }
    while let Ok(Input::Features(b)) = rx.try_recv() {
        b.1.reply::<FeaturesReply>(Err("the value service is shutting down".into()));
    }
    drop(presence);
}
