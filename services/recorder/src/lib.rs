//! The recorder: every sample put on its key expression goes into an MCAP file
//! ([`openvln_recording::Recorder`]: as it came, plus Foxglove views). The first time a UAV flies
//! in a scene it asks the simulators for the scene's geometry (`openvln/scene/{scene}`); it polls
//! the metrics service's tables, counters and curves (`openvln/metrics/**`) every
//! `metrics_every_ms`; it ends a chunk every `flush_ms`, so a recorder that is killed leaves a file
//! readable up to its last second.
//!
//! The subscriber hands samples to a writer thread through an unbounded channel: Zenoh's
//! callback never waits on the disk, and nothing accepted is dropped.

pub mod cli;

use std::path::PathBuf;
use std::sync::mpsc::{RecvTimeoutError, channel};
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

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// A running recorder; [`RecorderService::stop`] writes the file's summary.
pub struct RecorderService {
    stop: Shutdown,
    writer: JoinHandle<Result<RecorderStats>>,
    _subscriber: Served,
    _presence: Presence,
}

impl RecorderService {
    pub fn start(bus: &Bus, id: &str, config: RecorderConfig) -> Result<Self> {
        openvln_schemas::check_name("recorder id", id).map_err(anyhow::Error::msg)?;
        let mut recorder = Recorder::create(&config.out)?;
        let (tx, rx) = channel::<Sample>();
        let subscriber = bus.subscribe_raw(&config.keys, move |key, encoding, payload| {
            let _ = tx.send(Sample {
                key: key.to_string(),
                encoding: encoding.to_string(),
                payload: payload.to_vec(),
                time_ns: now_ns(),
                put: true,
            });
        })?;
        let presence = Presence::start(bus, SERVICE, id, env!("CARGO_PKG_VERSION"))?;
        presence.set_detail("out", config.out.display().to_string());
        let stop = Shutdown::new();
        let (bus, halt, counters) = (bus.clone(), stop.clone(), presence.counters.clone());
        let writer = std::thread::Builder::new()
            .name(format!("{id}-writer"))
            .spawn(move || -> Result<RecorderStats> {
                let flush_every = Duration::from_millis(config.flush_ms.max(1));
                let metrics_every = Duration::from_millis(config.metrics_every_ms);
                let (mut flushed, mut polled) = (Instant::now(), Instant::now());
                let record = |recorder: &mut Recorder, s: Sample| -> Result<()> {
                    let before = recorder.stats().messages;
                    counters.add("samples", 1);
                    counters.add("sample_bytes", s.payload.len() as u64);
                    if let Some(scene) = recorder.record(&s)? {
                        match bus.query::<_, SceneGeometry>(
                            &keys::scene(scene),
                            &SceneRequest {},
                            WireEncoding::Json,
                            WireEncoding::Json,
                        ) {
                            Ok(g) => recorder.record_scene(now_ns(), &g)?,
                            Err(e) => tracing::warn!("the geometry of scene {scene}: {e}"),
                        }
                    }
                    counters.add("messages", recorder.stats().messages - before);
                    Ok(())
                };
                loop {
                    match rx.recv_timeout(Duration::from_millis(50)) {
                        Ok(s) => record(&mut recorder, s)?,
                        Err(RecvTimeoutError::Timeout) => {}
                        Err(RecvTimeoutError::Disconnected) => break,
                    }
                    if halt.requested() {
                        // What was accepted before the stop is written too.
                        while let Ok(s) = rx.try_recv() {
                            record(&mut recorder, s)?;
                        }
                        break;
                    }
                    if config.metrics_every_ms > 0 && polled.elapsed() >= metrics_every {
                        polled = Instant::now();
                        for r in bus
                            .query_all("openvln/metrics/**", Some(Duration::from_millis(500)))
                            .unwrap_or_default()
                        {
                            if let Ok(payload) = r.payload {
                                let s = Sample {
                                    key: r.key,
                                    encoding: r.encoding,
                                    payload,
                                    time_ns: now_ns(),
                                    put: false,
                                };
                                record(&mut recorder, s)?;
                            }
                        }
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
            _subscriber: subscriber,
            _presence: presence,
        })
    }

    /// Stops recording, writes what was accepted and the file's summary.
    pub fn stop(self) -> Result<RecorderStats> {
        self.stop.request();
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
