//! Re-checks an instruction against the scene, mention by mention.
//!
//! The checks use the same geometry as the generator (`geometry`, `landmarks::locate`,
//! `describe`'s predicates) but start from what the instruction *claims*, never from how it was
//! generated: anchors are read by the words the text uses for them, and the singling-out test
//! rebuilds the target's description from its mentions and evaluates it on every object near
//! the target. A tampered mention (wrong colour, side, bearing, anchor) therefore fails.

use openvln_schemas::{Pose, Vec3, wrap_angle};
use openvln_world::scene::{Instance, InstanceKind, Placement, Scene};

use super::bearing::{SECTORS, distance_tolerance, horizontal_distance, relative_bearing_deg, sector_of};
use super::describe::{RelSpec, Spec, rivals, size_holds};
use super::geometry::{PathGeom, Rect, SceneIndex, height, xy};
use super::landmarks::locate;
use super::templates::TEMPLATE_COUNT;
use super::types::{Claim, Instruction, Mention, Role, SizeWord};

/// A stated bearing may be off by this much (rounding to whole degrees costs 0.5).
const BEARING_TOLERANCE_DEG: f64 = 2.0;
/// A stated along-path position may be off by this much (it is stored to two decimals).
const FRACTION_TOLERANCE: f64 = 0.1;
/// Slack on stated radii, metres (claims store the radius they were made under).
const RADIUS_SLACK_M: f64 = 1e-6;

/// Checks every mention of `instruction` against the scene, the start pose and the path.
/// Returns every problem found.
pub fn verify(scene: &Scene, start: &Pose, path: &[Vec3], instruction: &Instruction) -> Result<(), Vec<String>> {
    let ix = SceneIndex::new(scene);
    let mut errs = Vec::new();
    let text = instruction.text.to_lowercase();
    if instruction.template_id >= TEMPLATE_COUNT {
        errs.push(format!("template {} does not exist", instruction.template_id));
    }
    let geom = PathGeom::new(path);
    for (k, m) in instruction.mentions.iter().enumerate() {
        let Some(inst) = ix.instance(m.instance_id) else {
            errs.push(format!("mention {k}: no instance {}", m.instance_id));
            continue;
        };
        let who = format!("mention {k} ({} {:?})", m.words, m.role);
        check_name(m, inst, &text, &who, &mut errs);
        check_claim(&ix, start, geom.as_ref(), m, inst, &text, &who, &mut errs);
    }
    check_landmark_order(instruction, &mut errs);
    check_target(&ix, instruction, &mut errs);
    if errs.is_empty() { Ok(()) } else { Err(errs) }
}

/// The instance has the category and colour the words name, and the text uses the words.
fn check_name(m: &Mention, inst: &Instance, text: &str, who: &str, errs: &mut Vec<String>) {
    if inst.category != m.category {
        errs.push(format!("{who}: instance {} is a {}, not a {}", inst.id, inst.category, m.category));
    }
    if let Some(c) = &m.colour {
        if &inst.colour != c {
            errs.push(format!("{who}: instance {} is {}, not {c}", inst.id, inst.colour));
        }
        if !m.words.contains(c.as_str()) {
            errs.push(format!("{who}: words do not name the colour {c}"));
        }
    }
    if !m.words.contains(m.category.as_str()) {
        errs.push(format!("{who}: words do not name the category {}", m.category));
    }
    if !text.contains(&m.words.to_lowercase()) {
        errs.push(format!("{who}: the text never says \"{}\"", m.words));
    }
}

#[allow(clippy::too_many_arguments)]
fn check_claim(
    ix: &SceneIndex,
    start: &Pose,
    geom: Option<&PathGeom>,
    m: &Mention,
    inst: &Instance,
    text: &str,
    who: &str,
    errs: &mut Vec<String>,
) {
    let target_only = |errs: &mut Vec<String>| {
        if m.role != Role::Target {
            errs.push(format!("{who}: only the target carries this claim"));
        }
    };
    match &m.claim {
        Claim::Named | Claim::Size { .. } | Claim::SinglesOut { .. } => {}
        Claim::Bearing { sector, degrees, distance_m } => {
            target_only(errs);
            let actual = relative_bearing_deg(start, xy(inst));
            let off = wrap_angle((*degrees as f64 - actual).to_radians()).to_degrees().abs();
            if off > BEARING_TOLERANCE_DEG || !(-179..=180).contains(degrees) {
                errs.push(format!("{who}: bearing {degrees} degrees, actually {actual:.1}"));
            }
            if !SECTORS.contains(&sector.as_str()) || sector != sector_of(*degrees as f64) {
                errs.push(format!("{who}: sector {sector} does not hold {degrees} degrees"));
            }
            if !text.contains(sector.as_str()) || !text.contains(&format!("{} degree", degrees.unsigned_abs())) {
                errs.push(format!("{who}: the text does not state sector {sector} and {degrees} degrees"));
            }
            if let Some(d) = distance_m {
                let actual = horizontal_distance(start, xy(inst));
                if (*d as f64 - actual).abs() > distance_tolerance(actual) {
                    errs.push(format!("{who}: distance {d} m, actually {actual:.0} m"));
                }
                if !text.contains(&format!("{d} m")) {
                    errs.push(format!("{who}: the text does not state {d} m"));
                }
            }
        }
        Claim::PassedOnSide { side, along_path_fraction, within_m } => {
            let Some(g) = geom else {
                errs.push(format!("{who}: the path passes nothing (no horizontal extent)"));
                return;
            };
            let l = locate(g, inst);
            if l.dist > within_m + RADIUS_SLACK_M {
                errs.push(format!("{who}: {:.1} m from the path, beyond {within_m} m", l.dist));
            }
            if l.side != *side {
                errs.push(format!("{who}: passed {:?}, not {side:?}", l.side));
            }
            if (l.fraction - along_path_fraction).abs() > FRACTION_TOLERANCE {
                errs.push(format!("{who}: passed at {:.2} of the path, not {along_path_fraction}", l.fraction));
            }
        }
        Claim::OnRoofOf { building_id } => {
            target_only(errs);
            if ix.building_under(inst).map(|b| b.id) != Some(*building_id) {
                errs.push(format!("{who}: not on the roof of building {building_id}"));
            }
        }
        Claim::NextTo { other_id, within_m } => {
            target_only(errs);
            match ix.instance(*other_id) {
                Some(o) if o.id != inst.id && o.kind == InstanceKind::Object => {
                    let gap = Rect::of(o).gap(&Rect::of(inst));
                    if gap > within_m + RADIUS_SLACK_M {
                        errs.push(format!("{who}: {gap:.1} m from {other_id}, not within {within_m} m"));
                    }
                }
                _ => errs.push(format!("{who}: {other_id} is not another object")),
            }
        }
        Claim::InArea { area_id } => {
            target_only(errs);
            if inst.placement == Some(Placement::Roof) || !ix.area_contains(*area_id, xy(inst)) {
                errs.push(format!("{who}: not standing in area {area_id}"));
            }
        }
        Claim::Tall { min_height_m } => {
            if height(inst) < *min_height_m {
                errs.push(format!("{who}: {:.1} m tall, not {min_height_m} m", height(inst)));
            }
        }
    }
}

/// Landmarks are named in path order.
fn check_landmark_order(instruction: &Instruction, errs: &mut Vec<String>) {
    let fractions: Vec<f64> = instruction
        .mentions
        .iter()
        .filter_map(|m| match m.claim {
            Claim::PassedOnSide { along_path_fraction, .. } if m.role == Role::Landmark => Some(along_path_fraction),
            _ => None,
        })
        .collect();
    if fractions.windows(2).any(|w| w[1] < w[0]) {
        errs.push(format!("landmarks are not in path order: {fractions:?}"));
    }
}

/// The anchor an instruction names `id` by, as a relation predicate's parameters.
fn anchor(instruction: &Instruction, id: u32) -> Option<&Mention> {
    instruction.mentions.iter().find(|m| m.role == Role::Anchor && m.instance_id == id)
}

/// One target, with a bearing, whose description (rebuilt from its mentions) fits it and no
/// other object within the claimed radius.
fn check_target(ix: &SceneIndex, instruction: &Instruction, errs: &mut Vec<String>) {
    let tm: Vec<&Mention> = instruction.mentions.iter().filter(|m| m.role == Role::Target).collect();
    let Some(first) = tm.first() else {
        errs.push("no target mention".into());
        return;
    };
    if tm.iter().any(|m| m.instance_id != first.instance_id || m.category != first.category || m.colour != first.colour)
    {
        errs.push("target mentions disagree on the target".into());
        return;
    }
    let Some(target) = ix.instance(first.instance_id).filter(|t| t.kind == InstanceKind::Object) else {
        errs.push(format!("target {} is not an object", first.instance_id));
        return;
    };
    if !tm.iter().any(|m| matches!(m.claim, Claim::Bearing { .. })) {
        errs.push("the target has no bearing".into());
    }
    let mut relations = Vec::new();
    let mut size: Option<(SizeWord, usize, f64)> = None;
    let mut radii = Vec::new();
    for m in &tm {
        let named = |id: u32, errs: &mut Vec<String>| {
            let a = anchor(instruction, id);
            if a.is_none() {
                errs.push(format!("anchor {id} of the target is not named"));
            }
            a
        };
        match &m.claim {
            Claim::OnRoofOf { building_id } => {
                if let Some(a) = named(*building_id, errs) {
                    let tall_min = instruction.mentions.iter().find_map(|t| match t.claim {
                        Claim::Tall { min_height_m } if t.role == Role::Anchor && t.instance_id == *building_id => {
                            Some(min_height_m)
                        }
                        _ => None,
                    });
                    match &a.colour {
                        Some(colour) => relations.push(RelSpec::OnRoof { colour: colour.clone(), tall_min }),
                        None => errs.push(format!("building {building_id} is named without its colour")),
                    }
                }
            }
            Claim::NextTo { other_id, within_m } => {
                if let Some(a) = named(*other_id, errs) {
                    match &a.colour {
                        Some(colour) => relations.push(RelSpec::NextTo {
                            category: a.category.clone(),
                            colour: colour.clone(),
                            within_m: *within_m,
                        }),
                        None => errs.push(format!("anchor {other_id} is named without its colour")),
                    }
                }
            }
            Claim::InArea { area_id } => {
                if let Some(a) = named(*area_id, errs) {
                    relations.push(RelSpec::InArea { category: a.category.clone() });
                }
            }
            Claim::Size { word, among, margin } => size = Some((*word, *among, *margin)),
            Claim::SinglesOut { radius_m } => radii.push(*radius_m),
            _ => {}
        }
    }
    if relations.len() > 1 {
        errs.push("the target description has more than one relation".into());
        return;
    }
    if radii.is_empty() {
        errs.push("the target description does not claim to single it out".into());
    }
    let spec = Spec { category: first.category.clone(), colour: first.colour.clone(), relation: relations.pop() };
    if !spec.matches(ix, target) {
        errs.push(format!("the target does not fit its own description \"{}\"", first.words));
    }
    for radius in radii {
        let rv = rivals(ix, target, &spec, radius);
        if let Some((word, among, margin)) = size {
            if among != rv.len() + 1 || !size_holds(word, target, &rv, margin) {
                errs.push(format!("the target is not the {word:?} one of the {} that fit", rv.len() + 1));
            }
        } else if !rv.is_empty() {
            let ids: Vec<u32> = rv.iter().map(|o| o.id).collect();
            errs.push(format!("\"{}\" also fits {ids:?} within {radius} m", first.words));
        }
    }
}
