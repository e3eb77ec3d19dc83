//! The street grid and what each block is used for.
//!
//! Streets run along both axes with a street on every scene edge, so every block (and so every
//! building) lies strictly inside the scene. Block sizes vary around the map's nominal size, which
//! is what makes two maps with the same style read differently from the air.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::config::MIN_BLOCK_M;
use super::geometry::Rect;
use super::scene_set::MapParams;
use crate::scene::Style;

/// The direction a street runs in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    X,
    Y,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Street {
    /// Kerb-to-kerb extent including sidewalks.
    pub rect: Rect,
    pub axis: Axis,
    /// Asphalt pieces; an x street is cut at crossings so no two road pieces overlap.
    pub carriageways: Vec<Rect>,
    /// Sidewalk strips, one per side per block they run along.
    pub sidewalks: Vec<Rect>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BlockUse {
    Buildings,
    Park,
    Square,
    /// A water basin ringed by a quay.
    Basin,
    /// Harbour warehouses.
    Port,
    /// A paved harbour container yard.
    Yard,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Block {
    pub rect: Rect,
    pub usage: BlockUse,
}

/// Harbour sea front: open water along `y = 0`, a quay along the shore and piers into the water.
#[derive(Debug, Clone, PartialEq)]
pub struct Shore {
    /// In-scene open water, `[0, size_x] x [0, shore_y]`.
    pub sea: Rect,
    /// The paved strip between the water and the first street.
    pub quay: Rect,
    pub piers: Vec<Rect>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    pub streets: Vec<Street>,
    pub blocks: Vec<Block>,
    pub shore: Option<Shore>,
}

/// Width of the harbour quay strip, metres.
const QUAY_M: f32 = 30.0;

/// Lays out the grid for a map.
pub fn plan(p: &MapParams, size: [f32; 2], rng: &mut ChaCha8Rng) -> Layout {
    // A map may widen its streets; never so far that a block no longer fits.
    let w = p.street_width_m.min((size[0].min(size[1]) - MIN_BLOCK_M) * 0.5);
    let sw = p.sidewalk_width_m.min(w * 0.25);
    let shore = if p.style == Style::Harbour { plan_shore(p, size, w, rng) } else { None };
    let y0 = shore.as_ref().map_or(0.0, |s| s.quay.max[1]);

    let cols = spans(0.0, size[0], p.block_size_m, w, p.block_jitter, rng);
    let rows = spans(y0, size[1] - y0, p.block_size_m, w, p.block_jitter, rng);

    let mut streets = Vec::new();
    // Streets along y sit in the gaps between columns; the first starts at x = 0.
    let gaps_x: Vec<f32> = std::iter::once(0.0).chain(cols.iter().map(|c| c.1)).collect();
    for &gx in &gaps_x {
        let rect = Rect::new(gx, y0, gx + w, size[1]);
        let mut sidewalks = Vec::new();
        for r in &rows {
            sidewalks.push(Rect::new(gx, r.0, gx + sw, r.1));
            sidewalks.push(Rect::new(gx + w - sw, r.0, gx + w, r.1));
        }
        let carriageways = vec![Rect::new(gx + sw, y0, gx + w - sw, size[1])];
        streets.push(Street { rect, axis: Axis::Y, carriageways, sidewalks });
    }
    let gaps_y: Vec<f32> = std::iter::once(y0).chain(rows.iter().map(|r| r.1)).collect();
    for &gy in &gaps_y {
        let rect = Rect::new(0.0, gy, size[0], gy + w);
        let mut sidewalks = Vec::new();
        let mut carriageways = Vec::new();
        for c in &cols {
            // Each piece runs from one crossing y street's asphalt to the next.
            carriageways.push(Rect::new(c.0 - sw, gy + sw, c.1 + sw, gy + w - sw));
            sidewalks.push(Rect::new(c.0, gy, c.1, gy + sw));
            sidewalks.push(Rect::new(c.0, gy + w - sw, c.1, gy + w));
        }
        streets.push(Street { rect, axis: Axis::X, carriageways, sidewalks });
    }

    let mut blocks = Vec::new();
    for (ri, r) in rows.iter().enumerate() {
        for (ci, c) in cols.iter().enumerate() {
            let usage = if shore.is_some() && ri == 0 {
                if ci % 3 == 1 { BlockUse::Yard } else { BlockUse::Port }
            } else {
                BlockUse::Buildings
            };
            blocks.push(Block { rect: Rect::new(c.0, r.0, c.1, r.1), usage });
        }
    }
    assign_uses(p, &mut blocks, rng);
    Layout { streets, blocks, shore }
}

/// Block intervals along one axis: `n` blocks separated by streets of width `w`, with a street
/// at both ends, block lengths jittered around `block` and scaled to fill `len` exactly.
fn spans(origin: f32, len: f32, block: f32, w: f32, jitter: f32, rng: &mut ChaCha8Rng) -> Vec<(f32, f32)> {
    let mut n = ((len - w) / (block + w)).round().max(1.0) as usize;
    while n > 1 && (len - (n as f32 + 1.0) * w) / (n as f32) < MIN_BLOCK_M {
        n -= 1;
    }
    let avail = (len - (n as f32 + 1.0) * w).max(1.0);
    let weights: Vec<f32> = (0..n).map(|_| 1.0 + jitter * (2.0 * rng.random::<f32>() - 1.0)).collect();
    let total: f32 = weights.iter().sum();
    let mut x = origin + w;
    weights
        .iter()
        .map(|wt| {
            let span = (x, x + avail * wt / total);
            // The next block starts exactly where the street after this one ends.
            x = span.1 + w;
            span
        })
        .collect()
}

fn plan_shore(p: &MapParams, size: [f32; 2], w: f32, rng: &mut ChaCha8Rng) -> Option<Shore> {
    // Leave room inland for at least one block row plus its two streets.
    let inland = MIN_BLOCK_M + 2.0 * w + QUAY_M;
    let shore_y = (p.sea_fraction * size[1]).min(size[1] - inland);
    if shore_y < 40.0 {
        return None;
    }
    let sea = Rect::new(0.0, 0.0, size[0], shore_y);
    let quay = Rect::new(0.0, shore_y, size[0], shore_y + QUAY_M);
    let count = ((size[0] / 170.0).floor() as usize).max(1);
    let pitch = size[0] / count as f32;
    let piers = (0..count)
        .map(|k| {
            let width = rng.random_range(34.0..52.0f32).min(pitch * 0.5);
            let cx = pitch * (k as f32 + 0.5) + rng.random_range(-0.15..0.15f32) * pitch;
            let length = shore_y * rng.random_range(0.5..0.8f32);
            Rect::new(cx - width * 0.5, shore_y - length, cx + width * 0.5, shore_y)
        })
        .collect();
    Some(Shore { sea, quay, piers })
}

/// Turns some building blocks into basins, parks and squares, always keeping one for buildings.
fn assign_uses(p: &MapParams, blocks: &mut [Block], rng: &mut ChaCha8Rng) {
    let mut free: Vec<usize> = (0..blocks.len()).filter(|&i| blocks[i].usage == BlockUse::Buildings).collect();
    for i in (1..free.len()).rev() {
        free.swap(i, rng.random_range(0..=i));
    }
    let n = free.len() as f32;
    let wanted = |f: f32| if f > 0.0 { ((f * n).round() as usize).max(1) } else { 0 };
    let plan = [
        (BlockUse::Basin, p.basins as usize),
        (BlockUse::Park, wanted(p.park_fraction)),
        (BlockUse::Square, wanted(p.square_fraction)),
    ];
    let mut budget = free.len().saturating_sub(1);
    let mut next = free.into_iter();
    for (usage, count) in plan {
        for _ in 0..count.min(budget) {
            if let Some(i) = next.next() {
                blocks[i].usage = usage;
                budget -= 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::city::config::CityConfig;
    use crate::city::scene_set::map_params;
    use rand::SeedableRng;

    #[test]
    fn blocks_and_streets_tile_the_scene_without_overlap() {
        let cfg = CityConfig::default();
        for id in [0, 7, 20, 21] {
            let p = map_params(id, &cfg).unwrap();
            let l = plan(&p, cfg.size_m, &mut ChaCha8Rng::seed_from_u64(id as u64));
            let scene = Rect::new(0.0, 0.0, cfg.size_m[0], cfg.size_m[1]);
            for (i, b) in l.blocks.iter().enumerate() {
                assert!(scene.contains(&b.rect) && b.rect.min_side() >= MIN_BLOCK_M - 1e-3);
                for other in &l.blocks[i + 1..] {
                    assert!(!b.rect.overlaps(&other.rect));
                }
                for s in &l.streets {
                    assert!(!s.rect.overlaps(&b.rect), "street crosses a block");
                }
            }
            let pieces: Vec<Rect> = l.streets.iter().flat_map(|s| s.carriageways.clone()).collect();
            for (i, a) in pieces.iter().enumerate() {
                for b in &pieces[i + 1..] {
                    assert!(!a.overlaps(b), "road pieces overlap");
                }
            }
            assert!(l.blocks.iter().any(|b| b.usage == BlockUse::Buildings));
            assert!(l.blocks.iter().any(|b| b.usage == BlockUse::Park));
            assert_eq!(l.shore.is_some(), id == 20);
        }
    }
}
