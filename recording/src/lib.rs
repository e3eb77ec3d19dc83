//! Recordings of the bus as MCAP files (zstd chunks) that Foxglove opens, and reading them back.
//!
//! Every sample is written as it came: one channel per key (topic = the key), message encoding
//! `json` or `cbor` as its Zenoh encoding says, the key's contract type as a `jsonschema` schema
//! where it has one (inlined: Foxglove reads no `$ref`), and the key and Zenoh encoding in the
//! channel's metadata, so [`read_recording`] gives back the exact bytes for replay. Live poses
//! are also written as Foxglove's `foxglove.PoseInFrame` (`/uav/{worker}/pose`),
//! `foxglove.FrameTransform` (`/tf`, world to worker) and `foxglove.PosesInFrame` (the
//! episode's path so far, `/uav/{worker}/path`, at most once a second per worker), and each
//! scene the UAVs fly in as a `foxglove.SceneUpdate` of cubes, cylinders and spheres
//! (`/scene`), so a file shows the flight in 3-D.
//!
//! A chunk ends every `flush` (the recorder calls it once a second): a file cut off by a crash
//! stays readable up to its last complete chunk.

pub mod foxglove;
mod reader;
mod writer;

pub use reader::{Recorded, Recording, read_recording};
pub use writer::{Recorder, RecorderStats, Sample};

#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Mcap { path: String, message: String },
}
