//! The recorder: every sample put on its key expression goes into an MCAP file
//! ([`openvln_recording::Recorder`]: as it came, plus Foxglove views). The first time a UAV flies
//! in a scene it asks the simulators for the scene's geometry (`openvln/scene/{scene}`); it polls
//! the metrics service's tables, counters and curves (`openvln/metrics/**`) every
//! `metrics_every_ms`; it ends a chunk every `flush_ms`, so a recorder that is killed leaves a file
//! readable up to its last second.
//!
//! The subscriber, the metrics poller and the scene queries hand what they get to one writer
//! thread through an unbounded channel: neither Zenoh's callback nor the writer waits on the
//! disk or the network, and nothing accepted is dropped.

pub mod cli;

use std::path::PathBuf;
use std::sync::mpsc::{RecvTimeoutError, Sender, channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime};

use anyhow::{Context, Result};
use openvln_bus::{Bus, Presence, Served, Shutdown};
use openvln_recording::{Recorder, RecorderStats, Sample};
use openvln_schemas::{SceneGeometry, SceneRequest, WireEncoding, keys};

pub const SERVICE: &str = "recorder";

#[derive(Debug, Clone)]
pub struct RecorderConfig {
    /// What to record (a Zenoh key expression).
    pub keys: String,
    pub out: PathBuf,
    /// A chunk ends at least this often, ms.
    pub flush_ms: u64,
    /// How often the metrics service is asked for its tables, counters and curves, ms (0: never).
    pub metrics_every_ms: u64,
}

/// The defaults of [`RecorderConfig::flush_ms`] and [`RecorderConfig::metrics_every_ms`].
pub const DEFAULT_FLUSH_MS: u64 = 1000;
pub const DEFAULT_METRICS_EVERY_MS: u64 = 1000;

impl RecorderConfig {
    /// Everything on the bus (`openvln/**`) into `out`, with the default flush and poll periods.
    pub fn everything(out: PathBuf) -> Self {
        Self {
            keys: "openvln/**".into(),
            out,
            flush_ms: DEFAULT_FLUSH_MS,
            metrics_every_ms: DEFAULT_METRICS_EVERY_MS,
        }
    }
}

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// What the writer thread writes: a sample, or a scene's geometry that arrived for it.
enum Entry {
    Sample(Sample),
    Scene(u64, SceneGeometry),
}

/// Asks the simulators for a scene's geometry on a thread of its own (the writer never waits on
/// the network); the answer comes back to the writer as an [`Entry::Scene`].
fn ask_scene(bus: &Bus, scene: u32, tx: &Sender<Entry>) {
    let (bus, tx) = (bus.clone(), tx.clone());
    let asked = std::thread::Builder::new()
        .name(format!("scene-{scene}"))
        .spawn(move || {
            match bus.query::<_, SceneGeometry>(
                &keys::scene(scene),
                &SceneRequest {},
                WireEncoding::Json,
                WireEncoding::Json,
            ) {
                Ok(g) => {
                    let _ = tx.send(Entry::Scene(now_ns(), g));
                }
                Err(e) => tracing::warn!("the geometry of scene {scene}: {e}"),
            }
        });
    if let Err(e) = asked {
        tracing::warn!("asking for the geometry of scene {scene}: {e}");
    }
}

/// Asks the metrics service for its tables, counters and curves every `every` until `halt`; the
/// replies go to the writer as samples that are not puts (they are not replayed).
fn poll_metrics(bus: &Bus, every: Duration, halt: &Shutdown, tx: &Sender<Entry>) {
    while !halt.sleep(every) {
        for r in bus
            .query_all(keys::METRICS_ALL, Some(Duration::from_millis(500)))
            .unwrap_or_default()
        {
            if let Ok(payload) = r.payload {
                let _ = tx.send(Entry::Sample(Sample {
                    key: r.key,
                    encoding: r.encoding,
                    payload,
                    time_ns: now_ns(),
                    put: false,
                }));
            }
        }
    }
}

/// A running recorder; [`RecorderService::stop`] writes the file's summary.
pub struct RecorderService {
    stop: Shutdown,
    writer: JoinHandle<Result<RecorderStats>>,
    poller: Option<JoinHandle<()>>,
    _subscriber: Served,
    _presence: Presence,
}

impl RecorderService {
    pub fn start(bus: &Bus, id: &str, config: RecorderConfig) -> Result<Self> {
        openvln_schemas::check_name("recorder id", id).map_err(anyhow::Error::msg)?;
        let mut recorder = Recorder::create(&config.out)?;
        let (tx, rx) = channel::<Entry>();
        let subscriber = bus.subscribe_raw(&config.keys, {
            let tx = tx.clone();
            move |key, encoding, payload| {
                let _ = tx.send(Entry::Sample(Sample {
                    key: key.to_string(),
                    encoding: encoding.to_string(),
                    payload: payload.to_vec(),
                    time_ns: now_ns(),
                    put: true,
                }));
            }
        })?;
        let presence = Presence::start(bus, SERVICE, id, env!("CARGO_PKG_VERSION"))?;
        presence.set_detail("out", config.out.display().to_string());
        let stop = Shutdown::new();
        let poller = (config.metrics_every_ms > 0)
            .then(|| {
                let every = Duration::from_millis(config.metrics_every_ms);
                let (bus, halt, tx) = (bus.clone(), stop.clone(), tx.clone());
                std::thread::Builder::new()
                    .name(format!("{id}-metrics"))
                    .spawn(move || poll_metrics(&bus, every, &halt, &tx))
            })
            .transpose()?;
        let (bus, halt, counters) = (bus.clone(), stop.clone(), presence.counters.clone());
        let writer = std::thread::Builder::new()
            .name(format!("{id}-writer"))
            .spawn(move || -> Result<RecorderStats> {
                let flush_every = Duration::from_millis(config.flush_ms.max(1));
                let mut flushed = Instant::now();
                let record = |recorder: &mut Recorder, entry: Entry| -> Result<()> {
                    let before = recorder.stats().messages;
                    match entry {
                        Entry::Sample(s) => {
                            counters.add("samples", 1);
                            counters.add("sample_bytes", s.payload.len() as u64);
                            if let Some(scene) = recorder.record(&s)? {
                                ask_scene(&bus, scene, &tx);
                            }
                        }
                        Entry::Scene(ns, g) => recorder.record_scene(ns, &g)?,
                    }
                    counters.add("messages", recorder.stats().messages - before);
                    Ok(())
                };
                loop {
                    match rx.recv_timeout(Duration::from_millis(50)) {
                        Ok(e) => record(&mut recorder, e)?,
                        Err(RecvTimeoutError::Timeout) => {}
                        Err(RecvTimeoutError::Disconnected) => break,
                    }
                    if halt.requested() {
                        // What was accepted before the stop is written too.
                        while let Ok(e) = rx.try_recv() {
                            record(&mut recorder, e)?;
                        }
                        break;
                    }
                    if flushed.elapsed() >= flush_every {
                        flushed = Instant::now();
                        recorder.flush()?;
                    }
                }
                recorder.finish().context("finishing the recording")
            })?;
        Ok(Self {
            stop,
            writer,
            poller,
            _subscriber: subscriber,
            _presence: presence,
        })
    }

    /// Stops recording, writes what was accepted and the file's summary.
    pub fn stop(self) -> Result<RecorderStats> {
        self.stop.request();
        if let Some(p) = self.poller {
            let _ = p.join();
        }
        let stats = self
            .writer
            .join()
            .map_err(|_| anyhow::anyhow!("the recorder's writer panicked"))??;
        drop(self._subscriber);
        Ok(stats)
    }
}

/// Records until `shutdown`.
pub fn run(
    bus: &Bus,
    id: &str,
    config: RecorderConfig,
    shutdown: &Shutdown,
) -> Result<RecorderStats> {
    let out = config.out.clone();
    let service = RecorderService::start(bus, id, config)?;
    tracing::info!("recorder {id} writing {}", out.display());
    while !shutdown.sleep(Duration::from_millis(200)) {}
    service.stop()
}
