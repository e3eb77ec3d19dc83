//! Reading a recording back.

use std::collections::BTreeMap;
use std::path::Path;

use crate::RecordingError;

/// A sample as it was recorded.
#[derive(Debug, Clone, PartialEq)]
pub struct Recorded {
    pub key: String,
    pub encoding: String,
    pub payload: Vec<u8>,
    pub log_time_ns: u64,
}

/// What a recording holds.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// Every recorded put, in file order (the order they arrived).
    pub puts: Vec<Recorded>,
    /// Messages per topic (samples and Foxglove views).
    pub by_topic: BTreeMap<String, u64>,
    /// Why reading stopped before the end of a complete file (a file cut off by a crash ends in
    /// a partial chunk; everything before it is read).
    pub truncated: Option<String>,
}

/// Reads every message of the recording at `path`, up to its last complete chunk.
pub fn read_recording(path: &Path) -> Result<Recording, RecordingError> {
    let bytes = std::fs::read(path).map_err(|source| RecordingError::Io {
        path: path.display().to_string(),
        source,
    })?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| RecordingError::Mcap {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    let mut r = Recording::default();
    for m in stream {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                r.truncated = Some(e.to_string());
                break;
            }
        };
        *r.by_topic.entry(m.channel.topic.clone()).or_default() += 1;
        let meta = &m.channel.metadata;
        if meta.get("kind").map(String::as_str) != Some("put") {
            continue;
        }
        let (Some(key), Some(encoding)) = (meta.get("zenoh_key"), meta.get("zenoh_encoding"))
        else {
            continue;
        };
        r.puts.push(Recorded {
            key: key.clone(),
            encoding: encoding.clone(),
            payload: m.data.into_owned(),
            log_time_ns: m.log_time,
        });
    }
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Recorder, Sample};
    use openvln_schemas::{LivePose, Pose, PrimitiveShape, SceneGeometry, ScenePrimitive};

    fn pose_sample(worker: &str, episode: &str, step: u32, ns: u64) -> Sample {
        let live = LivePose {
            worker: worker.into(),
            episode_id: episode.into(),
            scene: 3,
            step,
            pose: Pose::level([step as f64, 2.0, 30.0], 0.1),
            waypoint: None,
            candidates: Vec::new(),
            hint: None,
            distance_to_target: 10.0,
        };
        Sample {
            key: format!("openvln/poses/{worker}"),
            encoding: "application/json".into(),
            payload: serde_json::to_vec(&live).unwrap(),
            time_ns: ns,
            put: true,
        }
    }

    fn scratch(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("openvln-rec-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn puts_come_back_as_they_were_with_views_beside_them() {
        let dir = scratch("roundtrip");
        let path = dir.join("run.mcap");
        let mut rec = Recorder::create(&path).unwrap();
        let mut sent = Vec::new();
        let mut asked = Vec::new();
        for step in 0..30u32 {
            let s = pose_sample(
                "sim-0",
                if step < 20 { "e1" } else { "e2" },
                step,
                1 + step as u64 * 200_000_000,
            );
            asked.extend(rec.record(&s).unwrap());
            sent.push(s);
        }
        let cbor = Sample {
            key: "openvln/value/weights/update".into(),
            encoding: "application/cbor".into(),
            payload: vec![0xa0, 1, 2, 255],
            time_ns: 7_000_000_000,
            put: true,
        };
        rec.record(&cbor).unwrap();
        sent.push(cbor);
        let reply = Sample {
            put: false,
            key: "openvln/metrics/r/table".into(),
            ..sent[0].clone()
        };
        rec.record(&reply).unwrap();
        assert_eq!(asked, [3], "the scene is asked for once");
        rec.record_scene(
            5,
            &SceneGeometry {
                scene: 3,
                size: [100.0, 100.0],
                primitives: vec![ScenePrimitive {
                    shape: PrimitiveShape::Cone,
                    center: [1.0, 2.0, 3.0],
                    half_extents: [1.0, 1.0, 3.0],
                    roll: 0.0,
                    pitch: 0.0,
                    yaw: 0.0,
                    color: [255, 0, 0],
                    kind: "object".into(),
                }],
            },
        )
        .unwrap();
        let stats = rec.finish().unwrap();
        let back = read_recording(&path).unwrap();
        assert!(back.truncated.is_none(), "{:?}", back.truncated);
        let got: Vec<Sample> = back
            .puts
            .iter()
            .map(|r| Sample {
                key: r.key.clone(),
                encoding: r.encoding.clone(),
                payload: r.payload.clone(),
                time_ns: r.log_time_ns,
                put: true,
            })
            .collect();
        assert_eq!(got, sent, "every put, bit for bit, in order; no reply");
        assert_eq!(back.by_topic, stats.by_topic);
        assert_eq!(back.by_topic["/uav/sim-0/pose"], 30);
        assert_eq!(back.by_topic["/tf"], 30);
        assert_eq!(back.by_topic["/scene"], 1);
        // A path at an episode's first pose, then at most once a second (every 5 poses), and
        // the whole path when the next episode starts.
        assert_eq!(back.by_topic["/uav/sim-0/path"], 4 + 1 + 2);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_file_cut_off_mid_chunk_reads_up_to_its_last_complete_chunk() {
        let dir = scratch("cut");
        let path = dir.join("run.mcap");
        let mut rec = Recorder::create(&path).unwrap();
        for step in 0..10 {
            rec.record(&pose_sample("sim-1", "e", step, 1 + step as u64))
                .unwrap();
        }
        rec.flush().unwrap();
        let first = std::fs::metadata(&path).unwrap().len() as usize;
        for step in 10..20 {
            rec.record(&pose_sample("sim-1", "e", step, 1 + step as u64))
                .unwrap();
        }
        rec.flush().unwrap();
        let second = std::fs::metadata(&path).unwrap().len() as usize;
        rec.finish().unwrap();
        let full = std::fs::read(&path).unwrap();
        // As if the recorder had died while writing the second chunk.
        let cut = dir.join("cut.mcap");
        std::fs::write(&cut, &full[..(first + second) / 2]).unwrap();
        let back = read_recording(&cut).unwrap();
        assert!(back.truncated.is_some());
        assert_eq!(back.puts.len(), 10, "the first chunk's poses");
        let e = read_recording(&dir.join("missing.mcap"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing.mcap"), "{e}");
        std::fs::write(dir.join("junk.mcap"), b"not an mcap file").unwrap();
        let e = read_recording(&dir.join("junk.mcap"));
        assert!(e.is_err() || e.unwrap().truncated.is_some());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
