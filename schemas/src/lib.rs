//! The openvln wire contract: plain serde data types that every service shares.
//!
//! # World frame
//! One frame everywhere: **ENU**, metres. `x` points east, `y` north, `z` up; the ground plane of a
//! scene is `z = 0` and a scene spans `x, y` in `[0, size]`. Angles are radians. Orientation is
//! roll (about body `x`), pitch (about body `y`), yaw (about world `z`, counter-clockwise from
//! east), composed as `R = Rz(yaw) * Ry(pitch) * Rx(roll)` (nalgebra's `from_euler_angles`).
//!
//! # Body frame
//! FLU: `x` forward, `y` left, `z` up. Actions are expressed in the *heading* frame (the body frame
//! with roll and pitch removed), so a waypoint does not tilt with the airframe.
//!
//! Every type derives `schemars::JsonSchema`; [`json_schemas`] lists them and the checked-in files
//! under `schemas/json/` are kept fresh by a test.

pub mod codec;
mod episode;
pub mod jsonl;
pub mod lines;
mod name;
mod observation;
mod pose;
mod report;
mod schema_export;
mod training;
mod wire;
pub mod keys;

pub use episode::*;
pub use name::{MAX_NAME_LEN, check_name};
pub use observation::*;
pub use pose::*;
pub use report::error_chain;
pub use schema_export::json_schemas;
pub use training::*;
pub use wire::*;
pub use codec::{DecodeError, WireEncoding};
