//! What the simulator shows a policy: camera frames, UAV state, instruction and helper hint.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::UavState;

/// The five cameras of the UAV (after TravelUAV): four horizontal views 90 degrees apart and one
/// looking straight down. Cameras are gimbal-stabilised: they follow the UAV's yaw only.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum CameraView {
    Front,
    Left,
    Right,
    Rear,
    Down,
}

impl CameraView {
    pub const ALL: [CameraView; 5] = [
        CameraView::Front,
        CameraView::Left,
        CameraView::Right,
        CameraView::Rear,
        CameraView::Down,
    ];

    pub fn name(self) -> &'static str {
        match self {
            CameraView::Front => "front",
            CameraView::Left => "left",
            CameraView::Right => "right",
            CameraView::Rear => "rear",
            CameraView::Down => "down",
        }
    }
}

/// One rendered camera image, row-major from the top-left pixel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CameraFrame {
    pub view: CameraView,
    pub width: u32,
    pub height: u32,
    /// `width * height * 3` bytes, sRGB (a byte string on the wire).
    #[serde(with = "serde_bytes")]
    #[schemars(with = "Vec<u8>")]
    pub rgb: Vec<u8>,
    /// `width * height` distances along the pixel ray in metres, clipped at the camera range
    /// (100 m by default; sky reads as the range). On the wire: one byte string of little-endian
    /// f32s.
    #[serde(with = "crate::codec::f32_bytes")]
    #[schemars(with = "Vec<u8>")]
    pub depth: Vec<f32>,
}

/// Ground truth of one decision step that only training supervision, the recorder and the
/// dashboard may read; never part of an [`Observation`], so a policy cannot see it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Privileged {
    /// The decision step of the observation it belongs to ([`Observation::step`]).
    pub step: u32,
    /// One frame per camera, in the observation's frame order.
    pub frames: Vec<InstanceFrame>,
}

/// The instance ids one camera sees, pixel for pixel with its [`CameraFrame`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct InstanceFrame {
    pub view: CameraView,
    pub width: u32,
    pub height: u32,
    /// `width * height` instance ids of what each pixel sees (0 = sky), row-major from the
    /// top-left pixel. On the wire: one byte string of little-endian u32s.
    #[serde(with = "crate::codec::u32_bytes")]
    #[schemars(with = "Vec<u8>")]
    pub ids: Vec<u32>,
}

/// A helper hint after TravelUAV's UAV-Need-Help assistant, computed from the reference path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Hint {
    TakeOff,
    Cruise,
    TurnLeft,
    TurnRight,
    Ascend,
    Descend,
    Land,
}

impl Hint {
    pub fn phrase(self) -> &'static str {
        match self {
            Hint::TakeOff => "take off",
            Hint::Cruise => "cruise",
            Hint::TurnLeft => "turn left",
            Hint::TurnRight => "turn right",
            Hint::Ascend => "ascend",
            Hint::Descend => "descend",
            Hint::Land => "land",
        }
    }
}

/// How much help the UAV gets (TravelUAV's assistance levels).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    PartialOrd,
    Ord,
    Hash,
    Default,
    Serialize,
    Deserialize,
    JsonSchema,
)]
pub enum AssistanceLevel {
    /// A hint every step.
    #[default]
    L1,
    /// A hint only when needed (see the simulator's `assistance` module for the exact triggers).
    L2,
    /// No hints.
    L3,
}

impl std::str::FromStr for AssistanceLevel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_uppercase().as_str() {
            "L1" => Ok(Self::L1),
            "L2" => Ok(Self::L2),
            "L3" => Ok(Self::L3),
            _ => Err(format!(
                "unknown assistance level '{s}' (expected L1, L2 or L3)"
            )),
        }
    }
}

/// Everything a policy receives at one decision step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Observation {
    /// Decision steps taken so far in the episode (0 after reset).
    pub step: u32,
    pub state: UavState,
    /// One frame per camera, in [`CameraView::ALL`] order.
    pub frames: Vec<CameraFrame>,
    pub instruction: String,
    pub hint: Option<Hint>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{WireEncoding, decode, encode};

    #[test]
    fn privileged_ids_round_trip_as_one_byte_string() {
        let p = Privileged {
            step: 4,
            frames: vec![InstanceFrame {
                view: CameraView::Down,
                width: 16,
                height: 16,
                ids: (0..256).map(|i| i * 65_537).collect(),
            }],
        };
        let bytes = encode(&p, WireEncoding::Cbor);
        assert!(bytes.len() < 256 * 4 + 100, "{} bytes", bytes.len());
        let back: Privileged = decode(&bytes, "application/cbor", WireEncoding::Cbor).unwrap();
        assert_eq!(back, p);
    }
}
