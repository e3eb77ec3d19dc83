//! Landmarks passed on the way: objects, tall buildings, parks, squares and water near the path.
//!
//! A landmark is located by its footprint's nearest approach to the path's horizontal
//! projection: below the drone if the path crosses the footprint, otherwise left or right of the
//! local direction of travel there. Only landmarks whose name ("blue bus", "tall beige building",
//! "park") is unique near the path are used, so a listener can tell which one is meant, and none
//! right at the start or the end, which would not be "on the way".

use std::collections::BTreeMap;

use openvln_world::city::{Group, category};
use openvln_world::scene::{Instance, InstanceKind};

use super::InstructionConfig;
use super::geometry::{P2, PathGeom, Rect, SceneIndex, dist2d, height, xy};
use super::lexicon::{Lex, noun};
use super::types::{Claim, Mention, Role, Side};

/// Area categories worth naming as landmarks (quays, piers and gardens are everywhere).
pub(crate) const LANDMARK_AREAS: [&str; 5] = ["park", "square", "basin", "harbour", "container yard"];
/// Footprints the path misses by less than this are neither clearly below nor clearly beside.
const AMBIGUOUS_M: f64 = 1.5;

/// Where an instance lies relative to a path.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Located {
    pub side: Side,
    /// Arc length fraction of the nearest approach.
    pub fraction: f64,
    /// Horizontal distance between the path and the footprint.
    pub dist: f64,
}

pub(crate) fn locate(path: &PathGeom, inst: &Instance) -> Located {
    let c = path.rect_closest(&Rect::of(inst));
    let side = if c.dist <= 0.0 {
        Side::Below
    } else if c.lateral > 0.0 {
        Side::Left
    } else {
        Side::Right
    };
    Located { side, fraction: c.s / path.total, dist: c.dist }
}

/// A chosen landmark, with its phrase parts and mentions.
#[derive(Debug, Clone)]
pub(crate) struct Landmark {
    pub words: String,
    pub side: Side,
    pub mentions: Vec<Mention>,
}

fn is_tree(i: &Instance) -> bool {
    category(&i.category).is_some_and(|c| c.group == Group::Tree)
}

/// The name a landmark goes by, and whether it claims "tall".
fn name(i: &Instance) -> (String, bool) {
    match i.kind {
        InstanceKind::Building => (format!("tall {} building", i.colour), true),
        InstanceKind::Object => (noun(&i.category, Some(&i.colour)), false),
        _ => (i.category.clone(), false),
    }
}

/// Picks up to `cfg.max_landmarks` landmarks along `path`, in path order.
pub(crate) fn select(
    ix: &SceneIndex,
    path: &PathGeom,
    target: &Instance,
    exclude: &[u32],
    cfg: &InstructionConfig,
    lex: &mut Lex,
) -> Vec<Landmark> {
    let r = cfg.landmark_radius_m;
    let tall = |b: &&Instance| height(b) >= cfg.tall_building_m;
    let area = |a: &&Instance| LANDMARK_AREAS.contains(&a.category.as_str());
    let near: Vec<(&Instance, Located)> = ix
        .objects
        .iter()
        .copied()
        .chain(ix.buildings.iter().copied().filter(tall))
        .chain(ix.areas().filter(area))
        .map(|i| (i, locate(path, i)))
        .filter(|(_, l)| l.dist <= r)
        .collect();
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    for (i, _) in &near {
        *counts.entry(name(i).0).or_default() += 1;
    }
    let t: P2 = xy(target);
    let mut cands: Vec<(f64, &Instance, Located)> = near
        .into_iter()
        .filter(|(i, l)| {
            i.id != target.id
                && !exclude.contains(&i.id)
                && (cfg.landmark_trees || !is_tree(i))
                && !cfg.unnamed_categories.contains(&i.category)
                && counts[&name(i).0] == 1
                && (cfg.landmark_window[0]..=cfg.landmark_window[1]).contains(&l.fraction)
                && dist2d(Rect::of(i).nearest(t), t) >= cfg.landmark_target_clearance_m
                && !(l.dist > 0.0 && l.dist < AMBIGUOUS_M)
        })
        .map(|(i, l)| {
            let salience = match i.kind {
                InstanceKind::Object => i.size.iter().fold(0.0f32, |a, &b| a.max(b)) as f64,
                InstanceKind::Building => height(i) / 3.0,
                _ => 10.0,
            };
            (salience * (0.5 + lex.jitter()), i, l)
        })
        .collect();
    if cands.is_empty() || cfg.max_landmarks == 0 {
        return Vec::new();
    }
    cands.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.id.cmp(&b.1.id)));
    let wanted = 1 + lex.index(cfg.max_landmarks.min(cands.len()));
    let mut chosen: Vec<(&Instance, Located)> = Vec::new();
    for (_, i, l) in cands {
        if chosen.len() == wanted {
            break;
        }
        if chosen.iter().all(|(_, c)| (c.fraction - l.fraction).abs() >= cfg.landmark_min_spacing) {
            chosen.push((i, l));
        }
    }
    chosen.sort_by(|a, b| a.1.fraction.total_cmp(&b.1.fraction));
    chosen
        .into_iter()
        .map(|(i, l)| {
            let (words, tall) = name(i);
            let colour = matches!(i.kind, InstanceKind::Object | InstanceKind::Building).then(|| i.colour.clone());
            let mention = |claim| Mention {
                instance_id: i.id,
                role: Role::Landmark,
                words: words.clone(),
                category: i.category.clone(),
                colour: colour.clone(),
                claim,
            };
            let fraction = (l.fraction * 100.0).round() / 100.0;
            let mut mentions = vec![mention(Claim::PassedOnSide { side: l.side, along_path_fraction: fraction, within_m: r })];
            if tall {
                mentions.push(mention(Claim::Tall { min_height_m: cfg.tall_building_m }));
            }
            Landmark { words: words.clone(), side: l.side, mentions }
        })
        .collect()
}
