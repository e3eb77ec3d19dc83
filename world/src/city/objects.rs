//! Populating a scene with catalogue objects and trees.
//!
//! Three passes: first one try-hard attempt per category (shuffled), so each scene holds as many
//! different categories as its surfaces allow (instructions need variety, and every category
//! should be findable in training maps); then weighted filling up to the object count, choosing a
//! placement by the map's placement weights and a category by its weight; finally trees fill
//! parks and gardens to the map's density. All passes respect the primitive budget.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::builder::SceneBuilder;
use super::catalogue::{Category, Group, catalogue};
use super::placement::{AreaKind, Areas, Budget, Occupancy, try_place, try_place_on};
use super::scene_set::MapParams;
use crate::scene::Placement;

/// Placement order matching [`MapParams::placement_weights`].
const PLACEMENTS: [Placement; 5] = [
    Placement::Roof,
    Placement::Street,
    Placement::Park,
    Placement::Square,
    Placement::Waterfront,
];
/// Attempts per category in the variety pass.
const VARIETY_TRIES: usize = 16;
/// Attempts per requested object in the filling pass.
const FILL_TRIES: usize = 12;

/// Whether any area can take `cat` at `placement`.
fn servable(cat: &Category, placement: Placement, areas: &Areas) -> bool {
    cat.allows(placement)
        && AreaKind::serving(placement, cat.footing).is_some_and(|k| !areas.of(k).is_empty())
}

fn weighted<'a, T>(items: &'a [(T, f32)], rng: &mut ChaCha8Rng) -> Option<&'a T> {
    let total: f32 = items.iter().map(|i| i.1).sum();
    if total <= 0.0 {
        return None;
    }
    let mut x = rng.random::<f32>() * total;
    for (item, w) in items {
        if x < *w {
            return Some(item);
        }
        x -= w;
    }
    items.last().map(|i| &i.0)
}

/// Places catalogue objects; returns how many.
pub fn populate(
    p: &MapParams,
    areas: &Areas,
    occ: &mut Occupancy,
    out: &mut SceneBuilder,
    budget: &Budget,
    rng: &mut ChaCha8Rng,
) -> usize {
    let cats = catalogue();
    let mut placed = 0;

    let mut order: Vec<usize> = (0..cats.len()).collect();
    for i in (1..order.len()).rev() {
        order.swap(i, rng.random_range(0..=i));
    }
    for &ci in &order {
        let cat = &cats[ci];
        let options: Vec<Placement> = PLACEMENTS
            .into_iter()
            .filter(|&pl| servable(cat, pl, areas))
            .collect();
        if options.is_empty() {
            continue;
        }
        for _ in 0..VARIETY_TRIES {
            let pl = options[rng.random_range(0..options.len())];
            if try_place(cat, pl, areas, occ, out, budget, rng) {
                placed += 1;
                break;
            }
        }
    }

    // Filling: per placement, the categories that can use it, by weight.
    let by_placement: Vec<(usize, f32)> = PLACEMENTS
        .iter()
        .enumerate()
        .filter(|(_, pl)| cats.iter().any(|c| servable(c, **pl, areas)))
        .map(|(k, _)| (k, p.placement_weights[k]))
        .collect();
    let pools: Vec<Vec<(usize, f32)>> = PLACEMENTS
        .iter()
        .map(|&pl| {
            cats.iter()
                .enumerate()
                // Trees come in their own pass; here they would crowd parks out.
                .filter(|(_, c)| c.group != Group::Tree && servable(c, pl, areas))
                .map(|(i, c)| (i, c.weight))
                .collect()
        })
        .collect();
    let target = p.object_count as usize;
    // The draw budget bounds the pass however crowded the areas get: a full scene makes every
    // draw fail, and without it an unreachable count would draw for ever.
    let draws = target.saturating_mul(FILL_TRIES);
    let mut tries = 0;
    while placed < target && tries < draws {
        if out.primitive_count() >= budget.max_primitives {
            tracing::debug!(
                "object placement stopped at {placed} of {target} objects: primitive budget full"
            );
            return placed;
        }
        tries += 1;
        let Some(&k) = weighted(&by_placement, rng) else {
            break;
        };
        let Some(&ci) = weighted(&pools[k], rng) else {
            continue;
        };
        if try_place(&cats[ci], PLACEMENTS[k], areas, occ, out, budget, rng) {
            placed += 1;
        }
    }
    if placed < target && tries == draws {
        tracing::debug!(
            "object placement gave up after {tries} draws (budget {FILL_TRIES} per requested object): \
             placed {placed} of {target}"
        );
    }
    placed
}

/// Fills parks (and, where the map has them, gardens) with trees; returns how many. Garden trees
/// are recorded with [`Placement::Park`]: the placement enum has no garden, and a lawn tree
/// stands where a park tree would.
pub fn plant_trees(
    p: &MapParams,
    areas: &Areas,
    occ: &mut Occupancy,
    out: &mut SceneBuilder,
    budget: &Budget,
    rng: &mut ChaCha8Rng,
) -> usize {
    let trees: Vec<(&Category, f32)> = catalogue()
        .iter()
        .filter(|c| c.group == Group::Tree && c.allows(Placement::Park))
        .map(|c| (c, c.weight))
        .collect();
    let plan = [
        (AreaKind::Park, p.park_tree_density_per_ha),
        (AreaKind::Garden, p.garden_tree_density_per_ha),
    ];
    // Thin every area evenly when the primitive budget cannot take all trees, rather than
    // leaving the last parks bare.
    let hectares = |kind| {
        areas
            .of(kind)
            .iter()
            .map(|a| a.rect.area() / 10_000.0)
            .sum::<f32>()
    };
    let wanted: f32 = plan
        .iter()
        .map(|&(kind, density)| hectares(kind) * density)
        .sum();
    let weight: f32 = trees.iter().map(|t| t.1).sum();
    let parts_per_tree = trees
        .iter()
        .map(|(c, w)| c.model(c.palette[0].1).parts.len() as f32 * w)
        .sum::<f32>()
        / weight.max(1e-6);
    let room = budget.max_primitives.saturating_sub(out.primitive_count()) as f32 / parts_per_tree;
    let thin = if wanted > room { room / wanted } else { 1.0 };
    let mut planted = 0;
    for (kind, density) in plan {
        for area in areas.of(kind) {
            let wanted = (area.rect.area() / 10_000.0 * density * thin).floor() as usize;
            for _ in 0..wanted {
                let Some(cat) = weighted(&trees, rng) else {
                    return planted;
                };
                if (0..3).any(|_| try_place_on(cat, Placement::Park, area, occ, out, budget, rng)) {
                    planted += 1;
                }
            }
        }
    }
    planted
}
