//! The data an instruction carries besides its text.
//!
//! Every statement the text makes about the scene is recorded as a [`Mention`] with a checkable
//! [`Claim`], so that [`verify`](super::verify) can re-derive it from the scene geometry. The
//! claims carry the parameters they were made under (radii, margins), which keeps an instruction
//! self-describing: checking it needs the scene, the start pose and the path, not the config.

use serde::{Deserialize, Serialize};

/// A generated instruction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Instruction {
    /// The English text handed to the policy.
    pub text: String,
    /// Which sentence frame produced it, `0..TEMPLATE_COUNT`.
    pub template_id: usize,
    /// Every object the text names, with what it claims about it (several mentions may share one
    /// instance: one per claim).
    pub mentions: Vec<Mention>,
}

impl Instruction {
    /// The target's instance id (from the target mentions), if the instruction has one.
    pub fn target_id(&self) -> Option<u32> {
        self.mentions.iter().find(|m| m.role == Role::Target).map(|m| m.instance_id)
    }
}

/// Why an instance is named.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// The object the drone must reach.
    Target,
    /// Something passed on the way.
    Landmark,
    /// Something the target description refers to ("on the roof of the grey building").
    Anchor,
}

/// One named instance and one statement about it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Mention {
    pub instance_id: u32,
    pub role: Role,
    /// The noun phrase the text uses, without article ("small red car next to the blue bus").
    pub words: String,
    /// The category the words name (the instance's `category`: "car", "building", "park").
    pub category: String,
    /// The colour the words name, if any (the instance's `colour`).
    pub colour: Option<String>,
    pub claim: Claim,
}

/// Side of the path a landmark is passed on, relative to the local direction of travel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    Left,
    Right,
    /// The path passes over it.
    Below,
}

/// A relative size word. It is a superlative in disguise: "the small red car" means the smallest
/// of the red cars matching the rest of the description near the target, by a margin.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SizeWord {
    /// Largest bounding-box volume.
    Large,
    /// Smallest bounding-box volume.
    Small,
    /// Greatest height.
    Tall,
}

/// A checkable statement about the mentioned instance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "type")]
pub enum Claim {
    /// Only that an instance of this category (and colour) exists: anchors and plain names.
    Named,
    /// The target's bearing from the start, relative to the start heading. `degrees` is signed,
    /// positive to the left (counter-clockwise, like yaw), in `(-180, 180]`; `sector` is one of
    /// [`SECTORS`](super::SECTORS) and is the sector of `degrees`. `distance_m` is the rounded
    /// horizontal distance, when the text states one.
    Bearing { sector: String, degrees: i32, distance_m: Option<u32> },
    /// A landmark within `within_m` (horizontally) of the path, on `side`, nearest to the path at
    /// `along_path_fraction` of the path's horizontal length.
    PassedOnSide { side: Side, along_path_fraction: f64, within_m: f64 },
    /// The target stands on the roof of this building.
    OnRoofOf { building_id: u32 },
    /// The target's footprint is within `within_m` of this object's footprint.
    NextTo { other_id: u32, within_m: f64 },
    /// The target stands in this park / on this square / in this water.
    InArea { area_id: u32 },
    /// The target is the `word` one among `among` objects (itself included) that match the rest
    /// of its description within the distinguishing radius, by `margin` (a ratio, above 1).
    Size { word: SizeWord, among: usize, margin: f64 },
    /// The instance is at least `min_height_m` tall (buildings called "tall").
    Tall { min_height_m: f64 },
    /// The target's description (category, colour and its other target claims together) fits
    /// no other object within `radius_m` of it.
    SinglesOut { radius_m: f64 },
}
