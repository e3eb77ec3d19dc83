//! Where objects can go and whether a spot is free.
//!
//! The generator records every solid thing it builds (building masses, piers, placed objects) as
//! a world box in an [`Occupancy`] grid, and every surface an object may stand on as an [`Area`].
//! Placing an object then means: pick an area, orient the model the way that area wants (along
//! the street, on a lane, any way in a park), slide it to a random spot where its box fits inside
//! the area, and accept it only if the box keeps a gap to everything already there. Boxes that
//! merely touch vertically do not clash, which is what lets objects stand on roofs.

use std::f32::consts::{FRAC_PI_2, PI, TAU};

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::builder::SceneBuilder;
use super::catalogue::{Category, Footing};
use super::geometry::{Aabb, Rect};
use super::layout::Axis;
use crate::scene::{InstanceKind, Placement, Primitive};

/// Horizontal gap every placed object keeps to other solids, metres.
pub const GAP_M: f32 = 1.0;
/// How far a floating hull sits below the water surface, as a fraction of metres at scale 1.
const DRAFT_M: f32 = 0.25;
/// Street objects may overhang their sidewalk towards the road by this much; the rest of the
/// street stays a clear corridor.
const KERB_OVERHANG_M: f32 = 1.0;

/// The kinds of surface objects stand on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AreaKind {
    Roof,
    Sidewalk,
    Lane,
    Park,
    Square,
    Quay,
    Water,
    /// Residential yards: trees only.
    Garden,
}

impl AreaKind {
    fn index(self) -> usize {
        self as usize
    }

    /// The surface a category with `footing` uses for `placement`, if any.
    pub fn serving(placement: Placement, footing: Footing) -> Option<AreaKind> {
        Some(match (placement, footing) {
            (_, Footing::Water) if placement != Placement::Waterfront => return None,
            (Placement::Waterfront, Footing::Water) => AreaKind::Water,
            (Placement::Waterfront, _) => AreaKind::Quay,
            (Placement::Street, Footing::Road) => AreaKind::Lane,
            (Placement::Street, _) => AreaKind::Sidewalk,
            (Placement::Roof, _) => AreaKind::Roof,
            (Placement::Park, _) => AreaKind::Park,
            (Placement::Square, _) => AreaKind::Square,
        })
    }
}

/// A surface objects may stand on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Area {
    pub kind: AreaKind,
    pub rect: Rect,
    /// Height of the surface.
    pub z: f32,
    /// Street direction, for sidewalks and lanes.
    pub axis: Option<Axis>,
}

/// All areas of a scene, grouped by kind.
#[derive(Debug, Clone, Default)]
pub struct Areas {
    lists: [Vec<Area>; 8],
    /// Running sums of the areas' sizes, for picking an area with probability proportional to
    /// its size: a 200 m pier should get more objects than a 10 m roof.
    cumulative: [Vec<f32>; 8],
}

impl Areas {
    pub fn add(&mut self, kind: AreaKind, rect: Rect, z: f32, axis: Option<Axis>) {
        if rect.min_side() > 0.5 {
            let k = kind.index();
            let total = self.cumulative[k].last().copied().unwrap_or(0.0) + rect.area();
            self.lists[k].push(Area { kind, rect, z, axis });
            self.cumulative[k].push(total);
        }
    }

    pub fn of(&self, kind: AreaKind) -> &[Area] {
        &self.lists[kind.index()]
    }

    /// A random area of `kind`, weighted by size.
    pub fn pick(&self, kind: AreaKind, rng: &mut ChaCha8Rng) -> Option<&Area> {
        let k = kind.index();
        let total = *self.cumulative[k].last()?;
        let x = rng.random::<f32>() * total;
        let i = self.cumulative[k].partition_point(|&c| c <= x).min(self.lists[k].len() - 1);
        Some(&self.lists[k][i])
    }
}

/// A uniform grid of world boxes for clearance queries.
#[derive(Debug, Clone)]
pub struct Occupancy {
    origin: [f32; 2],
    cell: f32,
    dims: [usize; 2],
    cells: Vec<Vec<u32>>,
    boxes: Vec<Aabb>,
}

impl Occupancy {
    pub fn new(size: [f32; 2], margin: f32) -> Self {
        let cell = 40.0;
        let dims = [0, 1].map(|k| ((size[k] + 2.0 * margin) / cell).ceil().max(1.0) as usize);
        Self { origin: [-margin, -margin], cell, dims, cells: vec![Vec::new(); dims[0] * dims[1]], boxes: Vec::new() }
    }

    fn cell_range(&self, b: &Aabb, grow: f32) -> [std::ops::RangeInclusive<usize>; 2] {
        [0, 1].map(|k| {
            let to_cell = |v: f32| (((v - self.origin[k]) / self.cell).floor().max(0.0) as usize).min(self.dims[k] - 1);
            to_cell(b.min[k] - grow)..=to_cell(b.max[k] + grow)
        })
    }

    pub fn add(&mut self, b: Aabb) {
        let id = self.boxes.len() as u32;
        self.boxes.push(b);
        let [xs, ys] = self.cell_range(&b, 0.0);
        for y in ys {
            for x in xs.clone() {
                self.cells[y * self.dims[0] + x].push(id);
            }
        }
    }

    /// Whether `b` keeps `gap` horizontally from every recorded box.
    pub fn is_free(&self, b: &Aabb, gap: f32) -> bool {
        let [xs, ys] = self.cell_range(b, gap);
        ys.into_iter().all(|y| {
            xs.clone()
                .all(|x| self.cells[y * self.dims[0] + x].iter().all(|&i| !self.boxes[i as usize].clashes(b, gap)))
        })
    }
}

/// Limits shared by every placement in a scene.
pub struct Budget {
    pub max_primitives: usize,
}

/// Tries once to place an object of `cat` on a random area serving `placement`. Returns whether
/// it was placed.
pub fn try_place(
    cat: &Category,
    placement: Placement,
    areas: &Areas,
    occ: &mut Occupancy,
    out: &mut SceneBuilder,
    budget: &Budget,
    rng: &mut ChaCha8Rng,
) -> bool {
    let Some(kind) = AreaKind::serving(placement, cat.footing) else { return false };
    let Some(&area) = areas.pick(kind, rng) else { return false };
    try_place_on(cat, placement, &area, occ, out, budget, rng)
}

/// Tries once to place an object of `cat` on `area`.
pub fn try_place_on(
    cat: &Category,
    placement: Placement,
    area: &Area,
    occ: &mut Occupancy,
    out: &mut SceneBuilder,
    budget: &Budget,
    rng: &mut ChaCha8Rng,
) -> bool {
    let scale = rng.random_range(cat.scale[0]..=cat.scale[1]);
    let (colour_name, colour) = cat.palette[rng.random_range(0..cat.palette.len())];
    let model = cat.model(colour);
    if out.primitive_count() + model.parts.len() > budget.max_primitives {
        return false;
    }
    let street_yaw = |axis: Option<Axis>, rng: &mut ChaCha8Rng| {
        let base = if axis == Some(Axis::Y) { FRAC_PI_2 } else { 0.0 };
        if rng.random::<bool>() { base + PI } else { base }
    };
    let (yaw, bounds) = match area.kind {
        AreaKind::Sidewalk | AreaKind::Lane => {
            let grow = if area.kind == AreaKind::Sidewalk { KERB_OVERHANG_M } else { 0.0 };
            let bounds = match area.axis {
                Some(Axis::Y) => area.rect.shrink_xy(-grow, 0.0),
                _ => area.rect.shrink_xy(0.0, -grow),
            };
            (street_yaw(area.axis, rng), bounds)
        }
        _ => (rng.random_range(0.0..TAU), area.rect),
    };
    let z = if cat.footing == Footing::Water { area.z - DRAFT_M * scale } else { area.z };
    let mut prims = model.place(scale, yaw, [0.0, 0.0, z], 0);
    let local = Aabb::of_primitives(&prims);
    // Feasible range of the model origin so its box stays inside the bounds.
    let lo = [bounds.min[0] - local.min[0], bounds.min[1] - local.min[1]];
    let hi = [bounds.max[0] - local.max[0], bounds.max[1] - local.max[1]];
    if lo[0] > hi[0] || lo[1] > hi[1] {
        return false;
    }
    let mut offset = [rng.random_range(lo[0]..=hi[0]), rng.random_range(lo[1]..=hi[1])];
    if area.kind == AreaKind::Lane {
        // Vehicles keep to one of four lanes across the carriageway.
        let (k, min, max) = match area.axis {
            Some(Axis::Y) => (0, area.rect.min[0], area.rect.max[0]),
            _ => (1, area.rect.min[1], area.rect.max[1]),
        };
        let lane = [0.125, 0.375, 0.625, 0.875][rng.random_range(0..4)];
        let centre = min + (max - min) * lane;
        let lateral = centre - (local.min[k] + local.max[k]) * 0.5;
        if lateral < lo[k] || lateral > hi[k] {
            return false;
        }
        offset[k] = lateral;
    }
    shift(&mut prims, offset);
    let b = Aabb::of_primitives(&prims);
    if !occ.is_free(&b, GAP_M) {
        return false;
    }
    occ.add(b);
    out.add(InstanceKind::Object, cat.name, colour_name, Some(placement), prims);
    true
}

fn shift(prims: &mut [Primitive], d: [f32; 2]) {
    for p in prims {
        p.center[0] += d[0];
        p.center[1] += d[1];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::city::catalogue::category;
    use rand::SeedableRng;

    #[test]
    fn objects_fit_their_area_and_never_clash() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut areas = Areas::default();
        areas.add(AreaKind::Square, Rect::new(0.0, 0.0, 40.0, 40.0), 0.04, None);
        let mut occ = Occupancy::new([100.0, 100.0], 10.0);
        let mut out = SceneBuilder::new();
        let budget = Budget { max_primitives: 10_000 };
        let bench = category("bench").unwrap();
        let placed = (0..400)
            .filter(|_| try_place(bench, Placement::Square, &areas, &mut occ, &mut out, &budget, &mut rng))
            .count();
        assert!(placed > 20, "placed {placed}");
        let scene = out.finish(0, 0, crate::scene::Style::Downtown, [100.0, 100.0]);
        for (i, a) in scene.instances.iter().enumerate() {
            let ra = Rect::new(
                a.position[0] - a.size[0] / 2.0,
                a.position[1] - a.size[1] / 2.0,
                a.position[0] + a.size[0] / 2.0,
                a.position[1] + a.size[1] / 2.0,
            );
            assert!(Rect::new(0.0, 0.0, 40.0, 40.0).shrink(-1e-3).contains(&ra));
            assert!((a.position[2] - a.size[2] / 2.0 - 0.04).abs() < 1e-3, "stands on the square");
            for b in &scene.instances[i + 1..] {
                let rb = Rect::new(
                    b.position[0] - b.size[0] / 2.0,
                    b.position[1] - b.size[1] / 2.0,
                    b.position[0] + b.size[0] / 2.0,
                    b.position[1] + b.size[1] / 2.0,
                );
                assert!(!ra.overlaps(&rb));
            }
        }
    }

    #[test]
    fn boats_only_go_on_water() {
        assert_eq!(AreaKind::serving(Placement::Waterfront, Footing::Water), Some(AreaKind::Water));
        assert_eq!(AreaKind::serving(Placement::Park, Footing::Water), None);
        assert_eq!(AreaKind::serving(Placement::Street, Footing::Road), Some(AreaKind::Lane));
        assert_eq!(AreaKind::serving(Placement::Street, Footing::Land), Some(AreaKind::Sidewalk));
    }
}
