//! Turns a map's parameters into a [`Scene`]: ground, roads, water, parks and squares, buildings,
//! then objects and trees.
//!
//! Ground surfaces are thin cuboids stacked a few centimetres apart (ground top at 0, roads at
//! 0.02, squares 0.04, parks 0.05, quays 0.06, piers 0.1) so that no two coplanar faces of
//! different instances ever overlap: a ray always hits one well-defined surface.
//! Everything draws from one seeded ChaCha8 stream in a fixed order, so a seed fixes the scene
//! bit for bit.

use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::builder::SceneBuilder;
use super::buildings::{self, Program};
use super::colours::{self, Named};
use super::config::CityConfig;
use super::geometry::{Aabb, Rect};
use super::layout::{self, BlockUse, Layout, Shore};
use super::objects;
use super::placement::{AreaKind, Areas, Budget, Occupancy};
use super::scene_set::MapParams;
use crate::scene::{GROUND_INSTANCE, InstanceKind, Primitive, Scene, Shape, Style};

const ROAD_TOP: f32 = 0.02;
const WATER_TOP: f32 = 0.03;
const SQUARE_TOP: f32 = 0.04;
const PARK_TOP: f32 = 0.05;
const QUAY_TOP: f32 = 0.06;
const PIER_TOP: f32 = 0.1;
/// Width of the quay ring around a basin, metres.
const BASIN_QUAY_M: f32 = 14.0;
/// Roof objects keep this far from the roof edge, metres.
const PARAPET_M: f32 = 0.8;

/// A thin slab covering `r` from `z0` up to `top`.
fn slab(r: &Rect, z0: f32, top: f32, color: [u8; 3]) -> Primitive {
    let c = r.center();
    let h = (top - z0) * 0.5;
    Primitive::upright(
        Shape::Cuboid { half_extents: [r.width() * 0.5, r.depth() * 0.5, h] },
        [c[0], c[1], z0 + h],
        0.0,
        color,
        0,
    )
}

/// Generates the scene for `id` from already validated parameters.
pub fn generate(id: u32, seed: u64, p: &MapParams, cfg: &CityConfig) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let size = cfg.size_m;
    let layout = layout::plan(p, size, &mut rng);
    let mut out = SceneBuilder::new();
    let mut areas = Areas::default();
    let mut occ = Occupancy::new(size, cfg.ground_margin_m.max(10.0));

    let margin = cfg.ground_margin_m;
    let ground = Rect::new(-margin, -margin, size[0] + margin, size[1] + margin);
    let gid = out.add(
        InstanceKind::Ground,
        "ground",
        colours::GROUND.0,
        None,
        vec![slab(&ground, -1.0, 0.0, colours::GROUND.1)],
    );
    debug_assert_eq!(gid, GROUND_INSTANCE);

    roads(&layout, &mut out, &mut areas);
    if let Some(shore) = &layout.shore {
        sea_front(shore, margin, size, &mut out, &mut areas, &mut occ);
    }
    surfaces(&layout, &mut out, &mut areas, &mut occ);
    build(p, &layout, size, &mut out, &mut areas, &mut occ, &mut rng);

    let budget = Budget { max_primitives: cfg.max_primitives as usize };
    objects::populate(p, &areas, &mut occ, &mut out, &budget, &mut rng);
    objects::plant_trees(p, &areas, &mut occ, &mut out, &budget, &mut rng);
    out.finish(id, seed, p.style, size)
}

/// One road instance per street; sidewalks and lanes become areas.
fn roads(layout: &Layout, out: &mut SceneBuilder, areas: &mut Areas) {
    for s in &layout.streets {
        let parts = s.carriageways.iter().map(|r| slab(r, 0.0, ROAD_TOP, colours::ASPHALT.1)).collect();
        out.add(InstanceKind::Road, "road", colours::ASPHALT.0, None, parts);
        for r in &s.carriageways {
            areas.add(AreaKind::Lane, *r, ROAD_TOP, Some(s.axis));
        }
        for r in &s.sidewalks {
            areas.add(AreaKind::Sidewalk, *r, 0.0, Some(s.axis));
        }
    }
}

/// The harbour's open water (running out to the ground's edge), its quay and piers.
fn sea_front(
    shore: &Shore,
    margin: f32,
    size: [f32; 2],
    out: &mut SceneBuilder,
    areas: &mut Areas,
    occ: &mut Occupancy,
) {
    let water = Rect::new(-margin, -margin, size[0] + margin, shore.sea.max[1]);
    out.add(
        InstanceKind::Water,
        "harbour",
        colours::WATER.0,
        None,
        vec![slab(&water, 0.0, WATER_TOP, colours::WATER.1)],
    );
    areas.add(AreaKind::Water, shore.sea.shrink(3.0), WATER_TOP, None);
    out.add(
        InstanceKind::Square,
        "quay",
        colours::QUAY.0,
        None,
        vec![slab(&shore.quay, 0.0, QUAY_TOP, colours::QUAY.1)],
    );
    areas.add(AreaKind::Quay, shore.quay.shrink(1.0), QUAY_TOP, None);
    for pier in &shore.piers {
        let prim = slab(pier, 0.0, PIER_TOP, colours::QUAY.1);
        occ.add(Aabb::of_primitive(&prim));
        out.add(InstanceKind::Square, "pier", colours::QUAY.0, None, vec![prim]);
        areas.add(AreaKind::Quay, pier.shrink(1.5), PIER_TOP, None);
    }
}

/// Parks, squares, basins and yards.
fn surfaces(layout: &Layout, out: &mut SceneBuilder, areas: &mut Areas, occ: &mut Occupancy) {
    for b in &layout.blocks {
        let r = b.rect;
        match b.usage {
            BlockUse::Park => {
                out.add(
                    InstanceKind::Park,
                    "park",
                    colours::GRASS.0,
                    None,
                    vec![slab(&r, 0.0, PARK_TOP, colours::GRASS.1)],
                );
                areas.add(AreaKind::Park, r.shrink(1.5), PARK_TOP, None);
            }
            BlockUse::Square => {
                out.add(
                    InstanceKind::Square,
                    "square",
                    colours::PAVING.0,
                    None,
                    vec![slab(&r, 0.0, SQUARE_TOP, colours::PAVING.1)],
                );
                areas.add(AreaKind::Square, r.shrink(1.0), SQUARE_TOP, None);
            }
            BlockUse::Yard => {
                let prim = slab(&r, 0.0, SQUARE_TOP, colours::QUAY.1);
                out.add(InstanceKind::Square, "container yard", colours::QUAY.0, None, vec![prim]);
                areas.add(AreaKind::Quay, r.shrink(1.0), SQUARE_TOP, None);
            }
            BlockUse::Basin => basin(r, out, areas, occ),
            BlockUse::Buildings | BlockUse::Port => {}
        }
    }
}

/// A block-sized water basin inside a ring of quays (four strips that do not overlap the water).
fn basin(r: Rect, out: &mut SceneBuilder, areas: &mut Areas, occ: &mut Occupancy) {
    let q = BASIN_QUAY_M.min(r.min_side() * 0.25);
    let water = r.shrink(q);
    let strips = [
        Rect::new(r.min[0], r.min[1], r.max[0], water.min[1]),
        Rect::new(r.min[0], water.max[1], r.max[0], r.max[1]),
        Rect::new(r.min[0], water.min[1], water.min[0], water.max[1]),
        Rect::new(water.max[0], water.min[1], r.max[0], water.max[1]),
    ];
    let parts = strips.iter().map(|s| slab(s, 0.0, QUAY_TOP, colours::QUAY.1)).collect();
    out.add(InstanceKind::Square, "quay", colours::QUAY.0, None, parts);
    out.add(InstanceKind::Water, "basin", colours::WATER.0, None, vec![slab(&water, 0.0, WATER_TOP, colours::WATER.1)]);
    // Boats keep off the quay walls: the water's edge is a solid for clearance purposes.
    for s in &strips {
        occ.add(Aabb { min: [s.min[0], s.min[1], 0.0], max: [s.max[0], s.max[1], QUAY_TOP] });
    }
    for s in &strips {
        areas.add(AreaKind::Quay, s.shrink(0.5), QUAY_TOP, None);
    }
    areas.add(AreaKind::Water, water.shrink(1.0), WATER_TOP, None);
}

/// Buildings on every building and port block.
fn build(
    p: &MapParams,
    layout: &Layout,
    size: [f32; 2],
    out: &mut SceneBuilder,
    areas: &mut Areas,
    occ: &mut Occupancy,
    rng: &mut ChaCha8Rng,
) {
    let [lo, hi] = p.height_m;
    let centre = [p.centre[0] * size[0], p.centre[1] * size[1]];
    let radius = p.centre_radius * size[0].max(size[1]);
    for b in &layout.blocks {
        let (program, frontage, heights) = match (b.usage, p.style) {
            (BlockUse::Port, _) => (Program::Warehouse, [40.0, 80.0], [lo, hi.min(lo.max(20.0))]),
            (BlockUse::Buildings, Style::ParkTown) => (Program::House, p.lot_frontage_m, [lo, hi]),
            (BlockUse::Buildings, _) => (Program::City, p.lot_frontage_m, [lo, hi]),
            _ => continue,
        };
        if p.garden_tree_density_per_ha > 0.0 {
            // Residential blocks get a lawn (under the houses, which still start at z = 0).
            let lawn = slab(&b.rect, 0.0, PARK_TOP, colours::LAWN.1);
            out.add(InstanceKind::Park, "garden", colours::LAWN.0, None, vec![lawn]);
            areas.add(AreaKind::Garden, b.rect, PARK_TOP, None);
        }
        let whole = if program == Program::City { p.whole_block_share } else { 0.0 };
        for lot in buildings::lots(b.rect, frontage, whole, rng) {
            let Some(fp) = buildings::footprint(lot, p.setback_m, rng) else { continue };
            let c = fp.center();
            let d2 = ((c[0] - centre[0]).powi(2) + (c[1] - centre[1]).powi(2)) / (radius * radius);
            let central = (-d2).exp();
            let t = rng.random::<f32>().powf(p.height_skew) * (0.3 + 0.7 * central);
            // Slender towers look wrong: cap height at six times the narrow side above the minimum.
            let h = (heights[0] + (heights[1] - heights[0]) * t)
                .min(heights[0] + 6.0 * fp.min_side())
                .clamp(heights[0], heights[1]);
            let facade = pick_facade(p, program, h, rng);
            let d = buildings::design(program, fp, h, facade, p.composite_share, p.gable_share, rng);
            for part in &d.parts {
                occ.add(Aabb::of_primitive(part));
            }
            for (roof, z) in &d.roofs {
                areas.add(AreaKind::Roof, roof.shrink(PARAPET_M), *z, None);
            }
            out.add(InstanceKind::Building, "building", d.colour, None, d.parts);
        }
    }
}

fn pick_facade(p: &MapParams, program: Program, h: f32, rng: &mut ChaCha8Rng) -> Named {
    let from: &[Named] = match program {
        Program::Warehouse => colours::WAREHOUSE_FACADES,
        _ if h > 60.0 && !p.glass.is_empty() && rng.random::<f32>() < 0.6 => &p.glass,
        _ => &p.facades,
    };
    from[rng.random_range(0..from.len())]
}
