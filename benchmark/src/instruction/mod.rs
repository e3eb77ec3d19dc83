//! Natural-language instructions, generated from an episode's scene, start pose and reference
//! path, and checkable against them.
//!
//! An instruction tells the drone three things, as TravelUAV's do and then some:
//! * the target's bearing at the start, relative to the start heading: a sector word
//!   ("front-left"), whole degrees (stated as "N degrees to your left/right"; in the data,
//!   positive = left = counter-clockwise, like yaw) and often the distance ("about 150 metres");
//! * landmarks passed on the way, in path order, each with its side ("the blue bus on your
//!   left", "the park below you");
//! * a description of the target that singles it out among the objects within a radius of it:
//!   category and colour, and where those are not enough a size word or a relation to an anchor
//!   ("the small red car next to the blue bus", "the white radio mast on the roof of the tall
//!   charcoal building", "the yellow bench in the park").
//!
//! Each statement is recorded as a [`Mention`] with a [`Claim`]; [`verify`] re-derives every
//! claim from the scene, so tests (and dataset builders) can prove that an instruction says only
//! what is true. Text comes from [`TEMPLATE_COUNT`] sentence frames with seeded word choice;
//! the same inputs and seed always give the same instruction.
//!
//! Modules: `bearing` (angles, sectors, distance words), `landmarks` (what is passed where),
//! `describe` (distinguishing descriptions), `templates` and `lexicon` (wording), `verify`,
//! `geometry` (shared plane geometry), `types` (the public data).

mod bearing;
mod describe;
mod geometry;
mod landmarks;
mod lexicon;
mod templates;
mod types;
mod verify;

#[cfg(test)]
mod tests;

use openvln_schemas::{Pose, Vec3};
use openvln_world::scene::{InstanceKind, Scene};
use serde::{Deserialize, Serialize};

pub use bearing::{
    SECTORS, horizontal_distance, relative_bearing_deg, round_degrees, round_distance, sector_of,
};
pub use templates::TEMPLATE_COUNT;
pub use types::{Claim, Instruction, Mention, Role, Side, SizeWord};
pub use verify::verify;

use geometry::{PathGeom, SceneIndex, xy};
use lexicon::Lex;

/// How instructions are generated. Every field has a default (`#[serde(default)]`), so a config
/// file only lists what it changes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct InstructionConfig {
    /// Landmarks must come this close (horizontally, footprint to path) to the reference path,
    /// metres: farther ones are not "passed".
    pub landmark_radius_m: f64,
    /// At most this many landmarks per instruction (one to this many are named when available).
    pub max_landmarks: usize,
    /// Landmarks' nearest approach must lie within this fraction range of the path's horizontal
    /// length: things at the very start or end are not "on the way".
    pub landmark_window: [f64; 2],
    /// Landmarks are at least this far apart along the path (fraction), so they read as a
    /// sequence rather than a cluster.
    pub landmark_min_spacing: f64,
    /// Landmarks keep this far from the target (metres), lest one be taken for the other.
    pub landmark_target_clearance_m: f64,
    /// Trees may be landmarks (off by default: they are many and alike).
    pub landmark_trees: bool,
    /// Categories never named as landmarks or anchors (default none). The dataset puts the
    /// held-out categories here for every split but Test-Unseen-Object, so their names never
    /// appear in training instructions.
    pub unnamed_categories: Vec<String>,
    /// The target description must fit no other object within this radius of the target, metres.
    pub distinguishing_radius_m: f64,
    /// "Next to" means footprints at most this far apart, metres.
    pub next_to_m: f64,
    /// Size words need the target to beat every compared object by this ratio (volume for
    /// large/small, height for tall); above 1 so differences are visible.
    pub size_margin: f64,
    /// Buildings this tall or taller are "tall", metres (and only they serve as landmarks).
    pub tall_building_m: f64,
    /// Chance of adding a relation ("in the park") to a description that is unique already,
    /// for richer language.
    pub extra_relation_probability: f64,
}

impl Default for InstructionConfig {
    fn default() -> Self {
        Self {
            landmark_radius_m: 25.0,
            max_landmarks: 2,
            landmark_window: [0.05, 0.9],
            landmark_min_spacing: 0.15,
            landmark_target_clearance_m: 15.0,
            landmark_trees: false,
            unnamed_categories: Vec::new(),
            distinguishing_radius_m: 60.0,
            next_to_m: 6.0,
            size_margin: 1.25,
            tall_building_m: 40.0,
            extra_relation_probability: 0.35,
        }
    }
}

impl InstructionConfig {
    pub fn validate(&self) -> Result<(), InstructionError> {
        let bad = |field, reason: &str| Err(InstructionError::InvalidConfig { field, reason: reason.to_string() });
        let positive = [
            ("landmark_radius_m", self.landmark_radius_m),
            ("distinguishing_radius_m", self.distinguishing_radius_m),
            ("next_to_m", self.next_to_m),
            ("tall_building_m", self.tall_building_m),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, "must be positive");
            }
        }
        let [lo, hi] = self.landmark_window;
        if !(0.0..=1.0).contains(&lo) || !(lo..=1.0).contains(&hi) {
            return bad("landmark_window", "must be 0 <= lo <= hi <= 1");
        }
        if !(self.size_margin.is_finite() && self.size_margin > 1.0) {
            return bad("size_margin", "must be above 1");
        }
        if !(0.0..=1.0).contains(&self.extra_relation_probability) {
            return bad("extra_relation_probability", "must be in [0, 1]");
        }
        if !(self.landmark_min_spacing >= 0.0 && self.landmark_target_clearance_m >= 0.0) {
            return bad("landmark_min_spacing", "spacings must be non-negative");
        }
        Ok(())
    }
}

/// Why no instruction could be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InstructionError {
    #[error("no instance {target_id} in the scene")]
    UnknownTarget { target_id: u32 },
    #[error("instance {target_id} is a {kind:?}, not an object")]
    NotAnObject { target_id: u32, kind: InstanceKind },
    #[error("the reference path is empty")]
    EmptyPath,
    #[error("the start pose is not finite")]
    InvalidStart,
    #[error("target {target_id} is right below the start: it has no bearing")]
    TargetAtStart { target_id: u32 },
    #[error("no description singles out target {target_id} among {rivals} look-alikes nearby")]
    NotDistinguishable { target_id: u32, rivals: usize },
    #[error("template {template_id} does not exist (there are {TEMPLATE_COUNT})")]
    UnknownTemplate { template_id: usize },
    #[error("invalid instruction config: {field}: {reason}")]
    InvalidConfig { field: &'static str, reason: String },
}

/// Generates the instruction for an episode: start `start`, reference path `reference_path`
/// (world frame), target instance `target_id`. The template and all word choices come from
/// `seed`; the same arguments always give the same instruction.
pub fn generate_instruction(
    scene: &Scene,
    start: &Pose,
    reference_path: &[Vec3],
    target_id: u32,
    cfg: &InstructionConfig,
    seed: u64,
) -> Result<Instruction, InstructionError> {
    let mut lex = Lex::new(seed);
    let template_id = lex.index(TEMPLATE_COUNT);
    build(scene, start, reference_path, target_id, cfg, template_id, &mut lex)
}

/// As [`generate_instruction`], with the sentence frame fixed (for tests and for balancing
/// template use across a dataset).
pub fn generate_instruction_with_template(
    scene: &Scene,
    start: &Pose,
    reference_path: &[Vec3],
    target_id: u32,
    cfg: &InstructionConfig,
    seed: u64,
    template_id: usize,
) -> Result<Instruction, InstructionError> {
    if template_id >= TEMPLATE_COUNT {
        return Err(InstructionError::UnknownTemplate { template_id });
    }
    let mut lex = Lex::new(seed);
    lex.index(TEMPLATE_COUNT); // keep the rest of the stream as generate_instruction's
    build(scene, start, reference_path, target_id, cfg, template_id, &mut lex)
}

fn build(
    scene: &Scene,
    start: &Pose,
    path: &[Vec3],
    target_id: u32,
    cfg: &InstructionConfig,
    template_id: usize,
    lex: &mut Lex,
) -> Result<Instruction, InstructionError> {
    cfg.validate()?;
    if !start.is_finite() {
        return Err(InstructionError::InvalidStart);
    }
    if path.is_empty() {
        return Err(InstructionError::EmptyPath);
    }
    let target = scene.instance(target_id).ok_or(InstructionError::UnknownTarget { target_id })?;
    if target.kind != InstanceKind::Object {
        return Err(InstructionError::NotAnObject { target_id, kind: target.kind });
    }
    let distance = bearing::horizontal_distance(start, xy(target));
    if distance < 1.0 {
        return Err(InstructionError::TargetAtStart { target_id });
    }
    let ix = SceneIndex::new(scene);
    let described = describe::describe(&ix, target, cfg, lex)?;
    let landmarks = match PathGeom::new(path) {
        Some(g) => landmarks::select(&ix, &g, target, &described.anchor_ids(), cfg, lex),
        None => Vec::new(),
    };

    let degrees = round_degrees(relative_bearing_deg(start, xy(target)));
    let sector = sector_of(degrees as f64);
    let distance_m = round_distance(distance);
    let sides: Vec<(String, Side)> = landmarks.iter().map(|l| (l.words.clone(), l.side)).collect();
    let parts = templates::Parts { target: &described.words, degrees, sector, distance_m, landmarks: &sides };
    let (text, says_distance) = templates::render(template_id, &parts, lex);

    let mut mentions = vec![Mention {
        instance_id: target.id,
        role: Role::Target,
        words: described.words.clone(),
        category: target.category.clone(),
        colour: Some(target.colour.clone()),
        claim: Claim::Bearing {
            sector: sector.to_string(),
            degrees,
            distance_m: says_distance.then_some(distance_m),
        },
    }];
    mentions.extend(described.mentions);
    mentions.extend(landmarks.into_iter().flat_map(|l| l.mentions));
    Ok(Instruction { text, template_id, mentions })
}
