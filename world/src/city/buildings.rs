//! Building lots and building shapes.
//!
//! A building is one instance made of one to four axis-aligned masses: plain slabs, towers on
//! podiums, setback towers, L-shapes (two adjoining wings), round towers, gabled houses and
//! warehouses. Every design reaches exactly the height it was asked for and stays inside its
//! footprint, so the generator's height range and non-overlap guarantees hold by construction.
//! Flat tops are reported as roofs where objects may stand.

use std::f32::consts::FRAC_PI_4;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::colours::{Named, ROOF_TILES, shade};
use super::geometry::Rect;
use crate::scene::{Primitive, Shape};

/// Narrowest side a building may have, metres.
pub const MIN_SIDE_M: f32 = 8.0;

/// What a lot is built for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Program {
    /// City buildings: slabs and towers.
    City,
    /// Low houses with pitched roofs.
    House,
    /// Harbour sheds.
    Warehouse,
}

/// A designed building: its masses (instance ids unset) and its flat roofs.
#[derive(Debug, Clone)]
pub struct Design {
    pub parts: Vec<Primitive>,
    /// Flat tops objects may stand on: footprint and height.
    pub roofs: Vec<(Rect, f32)>,
    pub colour: &'static str,
}

/// Splits a block into lots: one or two rows of lots along the block's long side, each lot
/// facing a street, frontages drawn from `frontage`.
pub fn lots(
    block: Rect,
    frontage: [f32; 2],
    whole_block_share: f32,
    rng: &mut ChaCha8Rng,
) -> Vec<Rect> {
    if rng.random::<f32>() < whole_block_share {
        return vec![block];
    }
    let along_x = block.width() >= block.depth();
    let (len, depth) = if along_x {
        (block.width(), block.depth())
    } else {
        (block.depth(), block.width())
    };
    let rows: Vec<(f32, f32)> = if depth >= 2.0 * (MIN_SIDE_M + 10.0) {
        let cut = depth * rng.random_range(0.4..0.6f32);
        vec![(0.0, cut), (cut, depth)]
    } else {
        vec![(0.0, depth)]
    };
    let mut out = Vec::new();
    // Each lot but the last is at least `frontage[0]` long, so a row holds at most this many; the
    // bound also stops a degenerate frontage (or float rounding on a huge block) from looping.
    let max_lots = (len / frontage[0].max(1.0)).ceil() as usize + 1;
    for (d0, d1) in rows {
        let mut s = 0.0;
        for _ in 0..max_lots {
            if len - s <= 1e-3 {
                break;
            }
            let mut f = rng.random_range(frontage[0]..=frontage[1]);
            if len - s - f < frontage[0] * 0.6 {
                f = len - s;
            }
            let (a0, a1) = (s, (s + f).min(len));
            out.push(if along_x {
                Rect::new(
                    block.min[0] + a0,
                    block.min[1] + d0,
                    block.min[0] + a1,
                    block.min[1] + d1,
                )
            } else {
                Rect::new(
                    block.min[0] + d0,
                    block.min[1] + a0,
                    block.min[0] + d1,
                    block.min[1] + a1,
                )
            });
            s = a1;
        }
    }
    out
}

/// A footprint inside `lot`, each side set back by a draw from `setback`; `None` if too small.
pub fn footprint(lot: Rect, setback: [f32; 2], rng: &mut ChaCha8Rng) -> Option<Rect> {
    let mut m = || rng.random_range(setback[0]..=setback[1]);
    let r = Rect::new(
        lot.min[0] + m(),
        lot.min[1] + m(),
        lot.max[0] - m(),
        lot.max[1] - m(),
    );
    (lot.contains(&r) && r.min_side() >= MIN_SIDE_M).then_some(r)
}

fn mass(r: &Rect, z0: f32, z1: f32, color: [u8; 3]) -> Primitive {
    let c = r.center();
    let half = [r.width() * 0.5, r.depth() * 0.5, (z1 - z0) * 0.5];
    Primitive::upright(
        Shape::Cuboid { half_extents: half },
        [c[0], c[1], z0 + half[2]],
        0.0,
        color,
        0,
    )
}

fn drum(center: [f32; 2], radius: f32, z0: f32, z1: f32, color: [u8; 3]) -> Primitive {
    let hh = (z1 - z0) * 0.5;
    Primitive::upright(
        Shape::Cylinder {
            radius,
            half_height: hh,
        },
        [center[0], center[1], z0 + hh],
        0.0,
        color,
        0,
    )
}

/// Designs a building of total height `h` on footprint `fp`.
pub fn design(
    program: Program,
    fp: Rect,
    h: f32,
    facade: Named,
    composite_share: f32,
    gable_share: f32,
    rng: &mut ChaCha8Rng,
) -> Design {
    let c = facade.1;
    let mut d = Design {
        parts: Vec::new(),
        roofs: Vec::new(),
        colour: facade.0,
    };
    let fp = if program == Program::House {
        house_plot(fp, h, rng)
    } else {
        fp
    };
    match program {
        Program::House if rng.random::<f32>() < gable_share && gabled(&mut d, fp, h, c, rng) => {}
        Program::Warehouse => warehouse(&mut d, fp, h, c, rng),
        Program::City
            if h < 22.0 && rng.random::<f32>() < gable_share && gabled(&mut d, fp, h, c, rng) => {}
        Program::City if rng.random::<f32>() < composite_share => composite(&mut d, fp, h, c, rng),
        _ => slab(&mut d, fp, h, c, rng),
    }
    d
}

/// A plain box, sometimes with a plant room on top (counted in the height).
fn slab(d: &mut Design, fp: Rect, h: f32, c: [u8; 3], rng: &mut ChaCha8Rng) {
    if h >= 25.0 && fp.min_side() >= 14.0 && rng.random::<f32>() < 0.4 {
        let ph = rng.random_range(3.0..5.0f32);
        let top = h - ph;
        d.parts.push(mass(&fp, 0.0, top, c));
        d.roofs.push((fp, top));
        let k = rng.random_range(0.25..0.35f32);
        let room = fp.shrink_xy(fp.width() * k, fp.depth() * k);
        d.parts.push(mass(&room, top, h, shade(c, 0.85)));
        d.roofs.push((room, h));
    } else {
        d.parts.push(mass(&fp, 0.0, h, c));
        d.roofs.push((fp, h));
    }
}

fn composite(d: &mut Design, fp: Rect, h: f32, c: [u8; 3], rng: &mut ChaCha8Rng) {
    let side = fp.min_side();
    let square = fp.width().max(fp.depth()) / side < 1.5;
    let mut options: Vec<u8> = Vec::new();
    if h >= 30.0 && side >= 20.0 {
        options.push(0); // podium
    }
    if h >= 35.0 && side >= 18.0 {
        options.push(1); // setback
    }
    if side >= 2.0 * MIN_SIDE_M + 4.0 {
        options.push(2); // L-shape
    }
    if h >= 25.0 && square && side >= 14.0 {
        options.push(3); // round tower
    }
    if options.is_empty() {
        return slab(d, fp, h, c, rng);
    }
    match options[rng.random_range(0..options.len())] {
        0 => podium(d, fp, h, c, rng),
        1 => setback(d, fp, h, c, rng),
        2 => l_shape(d, fp, h, c, rng),
        _ => round(d, fp, h, c, rng),
    }
}

fn podium(d: &mut Design, fp: Rect, h: f32, c: [u8; 3], rng: &mut ChaCha8Rng) {
    let hp = (h * rng.random_range(0.15..0.3f32)).clamp(6.0, 16.0);
    d.parts.push(mass(&fp, 0.0, hp, shade(c, 0.9)));
    d.roofs.push((fp, hp));
    let (kx, ky) = (
        rng.random_range(0.15..0.3f32),
        rng.random_range(0.15..0.3f32),
    );
    let tower = fp.shrink_xy(fp.width() * kx, fp.depth() * ky);
    if tower.width().max(tower.depth()) / tower.min_side() < 1.3 && rng.random::<f32>() < 0.35 {
        let r = tower.min_side() * 0.5;
        d.parts.push(drum(tower.center(), r, hp, h, c));
        d.roofs.push((
            Rect::new(0.0, 0.0, r * 1.4, r * 1.4).centred_on(tower.center()),
            h,
        ));
    } else {
        d.parts.push(mass(&tower, hp, h, c));
        d.roofs.push((tower, h));
    }
}

fn setback(d: &mut Design, fp: Rect, h: f32, c: [u8; 3], rng: &mut ChaCha8Rng) {
    let tiers = if h >= 60.0 && fp.min_side() >= 30.0 {
        3
    } else {
        2
    };
    let inset = fp.min_side() * rng.random_range(0.1..0.16f32);
    let cuts: Vec<f32> = if tiers == 3 {
        vec![
            h * rng.random_range(0.3..0.45f32),
            h * rng.random_range(0.6..0.8f32),
            h,
        ]
    } else {
        vec![h * rng.random_range(0.45..0.7f32), h]
    };
    let mut z0 = 0.0;
    for (k, &z1) in cuts.iter().enumerate() {
        let r = fp.shrink(inset * k as f32);
        d.parts
            .push(mass(&r, z0, z1, shade(c, 1.0 - 0.05 * k as f32)));
        d.roofs.push((r, z1));
        z0 = z1;
    }
}

/// Two wings meeting along an edge: one spans the footprint's width, the other part of it.
fn l_shape(d: &mut Design, fp: Rect, h: f32, c: [u8; 3], rng: &mut ChaCha8Rng) {
    let a = rng.random_range(0.4..0.6f32);
    let b = rng.random_range(0.35..0.6f32);
    let (flip_x, flip_y) = (rng.random::<bool>(), rng.random::<bool>());
    let cut_y = if flip_y {
        fp.max[1] - a * fp.depth()
    } else {
        fp.min[1] + a * fp.depth()
    };
    let wing_a = if flip_y {
        Rect::new(fp.min[0], cut_y, fp.max[0], fp.max[1])
    } else {
        Rect::new(fp.min[0], fp.min[1], fp.max[0], cut_y)
    };
    let (by0, by1) = if flip_y {
        (fp.min[1], cut_y)
    } else {
        (cut_y, fp.max[1])
    };
    let wing_b = if flip_x {
        Rect::new(fp.max[0] - b * fp.width(), by0, fp.max[0], by1)
    } else {
        Rect::new(fp.min[0], by0, fp.min[0] + b * fp.width(), by1)
    };
    let h_low = (h * rng.random_range(0.4..1.0f32)).max(h.min(10.0));
    let (ha, hb) = if rng.random::<bool>() {
        (h, h_low)
    } else {
        (h_low, h)
    };
    for (wing, hw) in [(wing_a, ha), (wing_b, hb)] {
        d.parts.push(mass(&wing, 0.0, hw, c));
        d.roofs.push((wing, hw));
    }
}

fn round(d: &mut Design, fp: Rect, h: f32, c: [u8; 3], rng: &mut ChaCha8Rng) {
    let r = fp.min_side() * 0.5 * rng.random_range(0.85..1.0f32);
    d.parts.push(drum(fp.center(), r, 0.0, h, c));
    d.roofs.push((
        Rect::new(0.0, 0.0, r * 1.4, r * 1.4).centred_on(fp.center()),
        h,
    ));
}

/// A house-sized footprint inside `fp`: about as deep as the house is tall (so a 45-degree roof
/// fits on walls at least half as tall), a bit longer than deep, placed anywhere in the lot and
/// leaving the rest as garden.
fn house_plot(fp: Rect, h: f32, rng: &mut ChaCha8Rng) -> Rect {
    let span = h.clamp(MIN_SIDE_M, 14.0).min(fp.min_side());
    let long = (span * rng.random_range(1.1..1.6f32)).min(fp.width().max(fp.depth()));
    let (w, d) = if fp.width() >= fp.depth() {
        (long, span)
    } else {
        (span, long)
    };
    let x = fp.min[0] + rng.random::<f32>() * (fp.width() - w).max(0.0);
    let y = fp.min[1] + rng.random::<f32>() * (fp.depth() - d).max(0.0);
    Rect::new(x, y, x + w, y + d)
}

/// Walls plus a 45-degree gable roof: a square prism turned about the ridge axis, whose upper
/// half closes both gable ends. Fails (returns false) if the walls would end up too short.
fn gabled(d: &mut Design, fp: Rect, h: f32, c: [u8; 3], rng: &mut ChaCha8Rng) -> bool {
    let ridge_along_x = fp.width() >= fp.depth();
    let span = fp.min_side();
    let walls = h - span * 0.5;
    // The prism's lower half hides inside the walls, so they must be at least that tall.
    if walls < 4.0f32.max(span * 0.5) {
        return false;
    }
    d.parts.push(mass(&fp, 0.0, walls, c));
    let side = span / 2f32.sqrt();
    let len = fp.width().max(fp.depth());
    let (half, rot) = if ridge_along_x {
        ([len * 0.5, side * 0.5, side * 0.5], (FRAC_PI_4, 0.0))
    } else {
        ([side * 0.5, len * 0.5, side * 0.5], (0.0, FRAC_PI_4))
    };
    let ctr = fp.center();
    let tile = ROOF_TILES[rng.random_range(0..ROOF_TILES.len())];
    d.parts.push(Primitive {
        shape: Shape::Cuboid { half_extents: half },
        center: [ctr[0], ctr[1], walls],
        roll: rot.0,
        pitch: rot.1,
        yaw: 0.0,
        color: tile,
        instance: 0,
    });
    true
}

/// A low shed, sometimes with a raised roof monitor along its ridge.
fn warehouse(d: &mut Design, fp: Rect, h: f32, c: [u8; 3], rng: &mut ChaCha8Rng) {
    if h >= 12.0 && fp.min_side() >= 16.0 && rng.random::<f32>() < 0.5 {
        let walls = h - 2.5;
        d.parts.push(mass(&fp, 0.0, walls, c));
        d.roofs.push((fp, walls));
        let monitor = if fp.width() >= fp.depth() {
            fp.shrink_xy(fp.width() * 0.1, fp.depth() * 0.35)
        } else {
            fp.shrink_xy(fp.width() * 0.35, fp.depth() * 0.1)
        };
        d.parts.push(mass(&monitor, walls, h, shade(c, 0.8)));
    } else {
        d.parts.push(mass(&fp, 0.0, h, c));
        d.roofs.push((fp, h));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::city::colours::FACADES;
    use crate::city::geometry::Aabb;
    use rand::SeedableRng;

    #[test]
    fn designs_reach_their_height_inside_their_footprint() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for k in 0..400 {
            let w = rng.random_range(10.0..70.0f32);
            let dpt = rng.random_range(10.0..70.0f32);
            let fp = Rect::new(100.0, 200.0, 100.0 + w, 200.0 + dpt);
            let h = rng.random_range(10.0..150.0f32);
            let program = [Program::City, Program::House, Program::Warehouse][k % 3];
            let d = design(program, fp, h, FACADES[0], 0.7, 0.5, &mut rng);
            let b = Aabb::of_primitives(&d.parts);
            assert!(
                (b.max[2] - h).abs() < 1e-3,
                "{program:?}: top {} vs {h}",
                b.max[2]
            );
            assert!(b.min[2].abs() < 1e-4);
            assert!(
                fp.shrink(-1e-3).contains(&b.footprint()),
                "{program:?} leaves its footprint"
            );
            for (roof, z) in &d.roofs {
                assert!(fp.shrink(-1e-3).contains(roof) && *z <= h + 1e-3);
            }
        }
    }

    #[test]
    fn lots_tile_their_block() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let block = Rect::new(24.0, 24.0, 154.0, 110.0);
        let lots = lots(block, [20.0, 40.0], 0.0, &mut rng);
        let area: f32 = lots.iter().map(Rect::area).sum();
        assert!((area - block.area()).abs() < 1.0);
        for (i, a) in lots.iter().enumerate() {
            assert!(block.shrink(-1e-3).contains(a));
            for b in &lots[i + 1..] {
                assert!(!a.overlaps(b));
            }
        }
    }
}
