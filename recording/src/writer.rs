//! Writing a recording.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use mcap::records::MessageHeader;
use openvln_schemas::{
    AcceptedResult, CurvePoint, LiveEpisode, LiveFrames, LivePose, Pose, SceneGeometry,
    WeightsAnnouncement,
};
use serde_json::Value;

use crate::RecordingError;
use crate::foxglove;

/// One sample off the bus.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    pub key: String,
    /// Its Zenoh encoding (`application/json`, `application/cbor`, ...).
    pub encoding: String,
    pub payload: Vec<u8>,
    /// When it arrived, nanoseconds since the Unix epoch.
    pub time_ns: u64,
    /// A put (replayed) or a query's reply (metrics the recorder polls; not replayed).
    pub put: bool,
}

/// What a recorder has written so far.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct RecorderStats {
    /// Samples recorded as they came.
    pub samples: u64,
    /// Their payload bytes.
    pub sample_bytes: u64,
    /// MCAP messages written (samples plus Foxglove views).
    pub messages: u64,
    /// Messages per topic.
    pub by_topic: BTreeMap<String, u64>,
    /// Poses and camera frames whose payload did not decode (recorded as they came, without
    /// views).
    pub undecodable: u64,
}

/// The episode path a worker is flying.
struct Flight {
    episode: String,
    poses: Vec<Pose>,
    /// When its path was last written.
    written: Option<u64>,
    /// Poses came since.
    unwritten: bool,
}

/// Paths are written at most this often per worker (a path grows with its episode).
const PATH_EVERY_NS: u64 = 1_000_000_000;

/// Writes one recording; see the crate docs for what goes where.
pub struct Recorder {
    path: String,
    out: mcap::Writer<BufWriter<File>>,
    channels: HashMap<String, u16>,
    sequence: u32,
    flights: HashMap<String, Flight>,
    scenes_asked: std::collections::BTreeSet<u32>,
    stats: RecorderStats,
}

/// The contract type of what is put on `key`: (schema name, JSON Schema with every subschema
/// inlined).
fn contract_schema(key: &str) -> Option<(&'static str, Value)> {
    fn inline<T: schemars::JsonSchema>() -> Value {
        schemars::generate::SchemaSettings::draft07()
            .with(|s| s.inline_subschemas = true)
            .into_generator()
            .into_root_schema_for::<T>()
            .to_value()
    }
    let segments: Vec<&str> = key.split('/').collect();
    Some(match segments.as_slice() {
        ["openvln", "poses", _] => ("openvln.LivePose", inline::<LivePose>()),
        ["openvln", "episodes", _] => ("openvln.LiveEpisode", inline::<LiveEpisode>()),
        ["openvln", "results", _, _] => ("openvln.AcceptedResult", inline::<AcceptedResult>()),
        ["openvln", "train", _, "curves"] => ("openvln.CurvePoint", inline::<CurvePoint>()),
        ["openvln", "metrics", "curves", _] => ("openvln.CurvePoints", inline::<Vec<CurvePoint>>()),
        ["openvln", "policy", "weights"] => (
            "openvln.WeightsAnnouncement",
            inline::<WeightsAnnouncement>(),
        ),
        _ => return None,
    })
}

impl Recorder {
    /// Creates (or replaces) the file at `path`, and its directory if need be.
    pub fn create(path: &Path) -> Result<Self, RecordingError> {
        let name = path.display().to_string();
        let io = |source| RecordingError::Io {
            path: name.clone(),
            source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(&io)?;
        }
        let file = File::create(path).map_err(&io)?;
        let out = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(1 << 20))
            .profile("openvln")
            .create(BufWriter::new(file))
            .map_err(|e| RecordingError::Mcap {
                path: name.clone(),
                message: e.to_string(),
            })?;
        Ok(Self {
            path: name,
            out,
            channels: HashMap::new(),
            sequence: 0,
            flights: HashMap::new(),
            scenes_asked: Default::default(),
            stats: RecorderStats::default(),
        })
    }

    pub fn stats(&self) -> &RecorderStats {
        &self.stats
    }

    fn mcap_error(&self, e: mcap::McapError) -> RecordingError {
        RecordingError::Mcap {
            path: self.path.clone(),
            message: e.to_string(),
        }
    }

    /// The channel of `topic`, added on first use with the schema `schema` gives.
    fn channel(
        &mut self,
        topic: &str,
        encoding: &str,
        schema: impl FnOnce() -> Option<(&'static str, Value)>,
        metadata: BTreeMap<String, String>,
    ) -> Result<u16, RecordingError> {
        if let Some(id) = self.channels.get(topic) {
            return Ok(*id);
        }
        let schema_id = match schema() {
            Some((name, s)) => self
                .out
                .add_schema(
                    name,
                    "jsonschema",
                    &serde_json::to_vec(&s).expect("serialises"),
                )
                .map_err(|e| self.mcap_error(e))?,
            None => 0,
        };
        let id = self
            .out
            .add_channel(schema_id, topic, encoding, &metadata)
            .map_err(|e| self.mcap_error(e))?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    fn write(
        &mut self,
        channel: u16,
        topic: &str,
        ns: u64,
        data: &[u8],
    ) -> Result<(), RecordingError> {
        self.sequence = self.sequence.wrapping_add(1);
        let header = MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time: ns,
            publish_time: ns,
        };
        self.out
            .write_to_known_channel(&header, data)
            .map_err(|e| self.mcap_error(e))?;
        self.stats.messages += 1;
        *self.stats.by_topic.entry(topic.to_string()).or_default() += 1;
        Ok(())
    }

    fn write_view(
        &mut self,
        topic: &str,
        schema: &'static str,
        ns: u64,
        msg: &Value,
    ) -> Result<(), RecordingError> {
        let id = self.channel(
            topic,
            "json",
            || foxglove::schema(schema).map(|s| (schema, s)),
            BTreeMap::new(),
        )?;
        self.write(id, topic, ns, &serde_json::to_vec(msg).expect("serialises"))
    }

    /// Writes `sample` as it came, and the Foxglove views of a live pose. Returns the scene a
    /// pose flies in when this recording has not asked for it before: the caller fetches its
    /// geometry and hands it to [`Recorder::record_scene`].
    pub fn record(&mut self, sample: &Sample) -> Result<Option<u32>, RecordingError> {
        let encoding = match sample.encoding.split(';').next().unwrap_or("") {
            "application/json" => "json",
            "application/cbor" => "cbor",
            _ => "",
        };
        let metadata = BTreeMap::from([
            ("zenoh_key".to_string(), sample.key.clone()),
            ("zenoh_encoding".to_string(), sample.encoding.clone()),
            (
                "kind".to_string(),
                if sample.put { "put" } else { "reply" }.to_string(),
            ),
        ]);
        let key = sample.key.clone();
        let id = self.channel(
            &key,
            encoding,
            || {
                if encoding == "json" {
                    contract_schema(&key)
                } else {
                    None
                }
            },
            metadata,
        )?;
        self.write(id, &key, sample.time_ns, &sample.payload)?;
        self.stats.samples += 1;
        self.stats.sample_bytes += sample.payload.len() as u64;
        if sample.put && key.starts_with("openvln/cameras/") {
            match openvln_schemas::codec::decode::<LiveFrames>(
                &sample.payload,
                &sample.encoding,
                openvln_schemas::WireEncoding::Cbor,
            ) {
                Ok(live) => self.camera_views(sample.time_ns, &live)?,
                Err(_) => self.stats.undecodable += 1,
            }
            return Ok(None);
        }
        if sample.put && key.starts_with("openvln/episodes/") {
            match serde_json::from_slice::<LiveEpisode>(&sample.payload) {
                // The reference path, once per episode (at its start).
                Ok(e) if e.end.is_none() => {
                    let poses: Vec<Pose> = e
                        .reference_path
                        .iter()
                        .map(|p| Pose::level(*p, 0.0))
                        .collect();
                    let msg = foxglove::poses_in_frame(sample.time_ns, &poses);
                    let topic = format!("/uav/{}/reference", e.worker);
                    self.write_view(&topic, foxglove::POSES_IN_FRAME, sample.time_ns, &msg)?;
                }
                Ok(_) => {}
                Err(_) => self.stats.undecodable += 1,
            }
            return Ok(None);
        }
        if !sample.put || !key.starts_with("openvln/poses/") {
            return Ok(None);
        }
        let Ok(live) = serde_json::from_slice::<LivePose>(&sample.payload) else {
            self.stats.undecodable += 1;
            return Ok(None);
        };
        self.pose_views(sample.time_ns, &live)?;
        Ok(self.scenes_asked.insert(live.scene).then_some(live.scene))
    }

    fn pose_views(&mut self, ns: u64, live: &LivePose) -> Result<(), RecordingError> {
        let w = &live.worker;
        self.write_view(
            &format!("/uav/{w}/pose"),
            foxglove::POSE_IN_FRAME,
            ns,
            &foxglove::pose_in_frame(ns, &live.pose),
        )?;
        self.write_view(
            "/tf",
            foxglove::FRAME_TRANSFORM,
            ns,
            &foxglove::frame_transform(ns, w, &live.pose),
        )?;
        let topic = format!("/uav/{w}/path");
        let fresh = || Flight {
            episode: live.episode_id.clone(),
            poses: Vec::new(),
            written: None,
            unwritten: false,
        };
        let flight = self.flights.entry(w.clone()).or_insert_with(fresh);
        if flight.episode != live.episode_id {
            // The finished episode's whole path, then the new one's.
            let last = std::mem::replace(flight, fresh());
            if last.unwritten {
                let msg = foxglove::poses_in_frame(ns, &last.poses);
                self.write_view(&topic, foxglove::POSES_IN_FRAME, ns, &msg)?;
            }
        }
        let flight = self.flights.get_mut(w).expect("just inserted");
        flight.poses.push(live.pose);
        flight.unwritten = true;
        if flight
            .written
            .is_some_and(|t| ns.saturating_sub(t) < PATH_EVERY_NS)
        {
            return Ok(());
        }
        flight.written = Some(ns);
        flight.unwritten = false;
        let msg = foxglove::poses_in_frame(ns, &flight.poses);
        self.write_view(&topic, foxglove::POSES_IN_FRAME, ns, &msg)
    }

    fn camera_views(&mut self, ns: u64, live: &LiveFrames) -> Result<(), RecordingError> {
        for f in &live.frames {
            let frame = format!("{}/{}", live.worker, f.view.name());
            let [rgb, depth] = foxglove::raw_images(ns, &frame, f);
            let topic = format!("/uav/{frame}/");
            self.write_view(&(topic.clone() + "rgb"), foxglove::RAW_IMAGE, ns, &rgb)?;
            self.write_view(&(topic + "depth"), foxglove::RAW_IMAGE, ns, &depth)?;
        }
        Ok(())
    }

    /// Writes a scene's geometry as a Foxglove scene update on `/scene`.
    pub fn record_scene(&mut self, ns: u64, g: &SceneGeometry) -> Result<(), RecordingError> {
        self.write_view(
            "/scene",
            foxglove::SCENE_UPDATE,
            ns,
            &foxglove::scene_update(ns, g),
        )
    }

    /// Ends the current chunk and writes it out: what was recorded so far survives a crash.
    pub fn flush(&mut self) -> Result<(), RecordingError> {
        self.out.flush().map_err(|e| self.mcap_error(e))
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<RecorderStats, RecordingError> {
        self.out.finish().map_err(|e| self.mcap_error(e))?;
        Ok(self.stats)
    }
}
