//! The cameras' fast ray tracer: exact hits on the city's primitives, found among few candidates.
//!
//! A camera's rays all start at one point and come in tiles of neighbouring directions, so the
//! work is split by what they share:
//! - once per scene, a uniform grid over the ground plan lists the primitives whose bounding boxes
//!   reach into each square cell ([`FastTracer::build`]);
//! - once per observation, the cells around the origin give every primitive whose box lies within
//!   the camera range, sorted by the distance from the origin to its box
//!   ([`FastTracer::candidates`]); each view keeps those its pyramid of rays reaches;
//! - once per tile of 8 x 8 pixels, the view's list is cut down to what the tile's pyramid reaches
//!   ([`Candidates::within`], order kept);
//! - per ray, the tile's candidates are tested nearest box first, and the loop stops at the first
//!   box farther than the nearest hit so far ([`FastTracer::cast_among`]), which for most rays is
//!   after one or two tests.
//!
//! Culling is conservative (boxes are grown by a millimetre) and the tests are exact
//! ([`solid`]), so the result is the nearest hit over all primitives. Among hits at the same
//! distance the lowest primitive index wins, so the answer depends on the scene alone, never on
//! what was added to or removed from the physics world before (rapier's BVH breaks such ties by
//! its history). Anything that moves (the take-off pad, UAVs) is not in the structure; the camera
//! tests those colliders, usually one or two, with parry on each ray.

pub mod solid;

use rapier3d::glamx::Vec3;
use rapier3d::prelude::*;

use crate::scene::Scene;
use solid::{Solid, TracedRay};

/// A primitive whose footprint covers more than this share of the grid's area is tested on every
/// ray instead (the ground plane).
const GLOBAL_SHARE: f32 = 0.25;
/// Bounding boxes are grown by this much (metres) when cells are filled, so a hit within rounding
/// of a cell boundary is listed on both sides of it.
const MARGIN: f32 = 1e-3;
/// Largest number of cells along one side: bounds the grid's memory for huge scenes.
const MAX_CELLS_PER_SIDE: usize = 2048;

/// Cell side of the default grid, metres. The grid only gathers candidates (once per
/// observation), so its size matters little; 8 m keeps a cell's list short.
pub const DEFAULT_CELL_M: f32 = 8.0;

/// The fast tracer of one scene's static geometry.
#[derive(Debug, Clone)]
pub struct FastTracer {
    solids: Vec<Solid>,
    /// Bounding boxes of the solids, grown by `MARGIN`.
    boxes: Vec<(Vec3, Vec3)>,
    /// Primitives tested on every ray.
    global: Vec<u32>,
    /// The grid: its corner, cell side and cells along x and y.
    origin: [f32; 2],
    cell: f32,
    dims: [usize; 2],
    /// Cell `c` lists `items[starts[c]..starts[c + 1]]`.
    starts: Vec<u32>,
    items: Vec<u32>,
}

impl FastTracer {
    /// Builds the tracer over a scene's primitives; `colliders[k]` is primitive `k`'s collider,
    /// whose pose and bounding box are used so hits agree with rapier's.
    pub fn build(scene: &Scene, colliders: &[&Collider], cell: f32) -> Self {
        assert_eq!(
            scene.primitives.len(),
            colliders.len(),
            "one collider per primitive"
        );
        let solids: Vec<Solid> = scene
            .primitives
            .iter()
            .zip(colliders)
            .map(|(p, co)| Solid::new(p, *co.position()))
            .collect();
        let boxes: Vec<(Vec3, Vec3)> = colliders
            .iter()
            .map(|co| {
                let b = co.compute_aabb();
                (b.mins - Vec3::splat(MARGIN), b.maxs + Vec3::splat(MARGIN))
            })
            .collect();
        let area = |(lo, hi): &(Vec3, Vec3)| (hi.x - lo.x) * (hi.y - lo.y);
        // The grid spans the scene's plan; primitives much bigger than it are global.
        let [w, h] = scene.size;
        let global: Vec<u32> = (0..solids.len() as u32)
            .filter(|&k| area(&boxes[k as usize]) > GLOBAL_SHARE * w * h)
            .collect();
        let gridded: Vec<u32> = (0..solids.len() as u32)
            .filter(|k| !global.contains(k))
            .collect();
        let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        for &k in &gridded {
            let (a, b) = boxes[k as usize];
            lo = lo.min(a);
            hi = hi.max(b);
        }
        if gridded.is_empty() {
            (lo, hi) = (Vec3::ZERO, Vec3::ZERO);
        }
        let side = |extent: f32| ((extent / cell).ceil() as usize).clamp(1, MAX_CELLS_PER_SIDE);
        let dims = [side(hi.x - lo.x), side(hi.y - lo.y)];
        // A cell side that fits the extent exactly in `dims` cells.
        let cell = ((hi.x - lo.x) / dims[0] as f32)
            .max((hi.y - lo.y) / dims[1] as f32)
            .max(f32::MIN_POSITIVE);
        let index = |v: f32, o: f32, n: usize| (((v - o) / cell) as usize).min(n - 1);
        let mut lists: Vec<Vec<u32>> = vec![Vec::new(); dims[0] * dims[1]];
        for &k in &gridded {
            let (a, b) = boxes[k as usize];
            for iy in index(a.y, lo.y, dims[1])..=index(b.y, lo.y, dims[1]) {
                for ix in index(a.x, lo.x, dims[0])..=index(b.x, lo.x, dims[0]) {
                    lists[iy * dims[0] + ix].push(k);
                }
            }
        }
        let mut starts = Vec::with_capacity(lists.len() + 1);
        let mut items = Vec::new();
        for list in &lists {
            starts.push(items.len() as u32);
            items.extend_from_slice(list);
        }
        starts.push(items.len() as u32);
        Self {
            solids,
            boxes,
            global,
            origin: [lo.x, lo.y],
            cell,
            dims,
            starts,
            items,
        }
    }

    /// What rays from `origin` can hit within `range`: every primitive whose box lies within
    /// `range` of it, nearest box first.
    pub fn candidates(&self, origin: Vec3, range: f32) -> Candidates {
        let mut seen = vec![false; self.solids.len()];
        let mut found: Vec<u32> = Vec::new();
        let mut consider = |k: u32| {
            if !std::mem::replace(&mut seen[k as usize], true) {
                found.push(k);
            }
        };
        for &k in &self.global {
            consider(k);
        }
        let span = |o: f32, grid: f32, n: usize| {
            let cell =
                |v: f32| ((v - grid) / self.cell).floor().clamp(0.0, (n - 1) as f32) as usize;
            cell(o - range)..=cell(o + range)
        };
        if !self.items.is_empty() {
            for iy in span(origin.y, self.origin[1], self.dims[1]) {
                for ix in span(origin.x, self.origin[0], self.dims[0]) {
                    let c = iy * self.dims[0] + ix;
                    for &k in &self.items[self.starts[c] as usize..self.starts[c + 1] as usize] {
                        consider(k);
                    }
                }
            }
        }
        let boxes = found.into_iter().map(|k| {
            let (lo, hi) = self.boxes[k as usize];
            (k, lo, hi)
        });
        Candidates::nearest_first(origin, range, boxes)
    }

    /// The nearest of `candidates` (from [`FastTracer::candidates`] for the ray's origin, or a
    /// subset of them that keeps every primitive the ray can meet) along the ray within `max`:
    /// the same answer as [`FastTracer::cast`].
    #[inline]
    pub fn cast_among(&self, candidates: &Candidates, ray: &Ray, max: f32) -> Option<(u32, f32)> {
        let r = TracedRay::new(*ray);
        // Distances along the ray are in units of its direction's length.
        let per_metre = 1.0 / ray.dir.length();
        let (mut best, mut limit): (Option<(u32, f32)>, f32) = (None, max);
        for (&near, &k) in candidates.near.iter().zip(&candidates.ids) {
            // A hit is never nearer than its box; at equal distance a lower index still wins.
            if near * per_metre > limit {
                break;
            }
            if let Some(t) = self.solids[k as usize].cast(&r, limit)
                && best.is_none_or(|(bk, bt)| t < bt || (t == bt && k < bk))
            {
                best = Some((k, t));
                limit = t;
            }
        }
        best
    }

    /// Number of primitives, grid cells and cell entries: what the build made.
    pub fn size(&self) -> (usize, usize, usize) {
        (self.solids.len(), self.starts.len() - 1, self.items.len())
    }

    /// The nearest static primitive along one ray within `max` (solid: 0 from inside one), as
    /// its index in the scene and the distance. Gathers the candidates for this ray alone, so
    /// cameras, which share them between rays, use [`FastTracer::cast_among`].
    pub fn cast(&self, ray: &Ray, max: f32) -> Option<(u32, f32)> {
        let reach = max * ray.dir.length();
        self.cast_among(&self.candidates(ray.origin, reach), ray, max)
    }
}

/// Primitives rays from one origin may hit, nearest box first, with their boxes relative to the
/// origin (for culling to the rays of one camera tile).
#[derive(Debug, Clone, Default)]
pub struct Candidates {
    /// Distance from the origin to the box: no hit on the primitive is nearer.
    near: Vec<f32>,
    ids: Vec<u32>,
    lo: Vec<Vec3>,
    hi: Vec<Vec3>,
}

impl Candidates {
    fn push(&mut self, near: f32, id: u32, lo: Vec3, hi: Vec3) {
        self.near.push(near);
        self.ids.push(id);
        self.lo.push(lo);
        self.hi.push(hi);
    }

    /// Candidates made of any boxes (world frame, with ids of the caller's) seen from `origin`,
    /// nearest first: the colliders that move, culled per tile like the scene's.
    pub fn of_boxes(origin: Vec3, boxes: impl IntoIterator<Item = (u32, Vec3, Vec3)>) -> Self {
        let grown = boxes
            .into_iter()
            .map(|(id, lo, hi)| (id, lo - Vec3::splat(MARGIN), hi + Vec3::splat(MARGIN)));
        Self::nearest_first(origin, f32::INFINITY, grown)
    }

    /// The boxes (world frame, grown already) within `range` of `origin`, nearest first (ties by
    /// id).
    fn nearest_first(
        origin: Vec3,
        range: f32,
        boxes: impl IntoIterator<Item = (u32, Vec3, Vec3)>,
    ) -> Self {
        let mut found: Vec<(f32, u32, Vec3, Vec3)> = boxes
            .into_iter()
            .filter_map(|(id, lo, hi)| {
                let near = (lo - origin).max(origin - hi).max(Vec3::ZERO).length();
                (near <= range).then_some((near, id, lo - origin, hi - origin))
            })
            .collect();
        found.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut out = Candidates::default();
        for (near, id, lo, hi) in found {
            out.push(near, id, lo, hi);
        }
        out
    }

    /// The ids, nearest box first.
    pub fn ids(&self) -> &[u32] {
        &self.ids
    }

    pub fn len(&self) -> usize {
        self.ids.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// The candidates whose boxes reach into the pyramid from the origin spanned by the four
    /// `corners` (ray directions, in order around it, less than 180 degrees apart): every
    /// primitive a ray inside it can hit. Order is kept.
    pub fn within(&self, corners: &[Vec3; 4]) -> Candidates {
        let centre = corners.iter().copied().sum::<Vec3>();
        let planes: [Vec3; 4] = std::array::from_fn(|i| {
            let n = corners[i].cross(corners[(i + 1) % 4]).normalize_or_zero();
            if n.dot(centre) < 0.0 { -n } else { n }
        });
        let mut out = Candidates::default();
        for i in 0..self.ids.len() {
            let (lo, hi) = (self.lo[i], self.hi[i]);
            // A box is out when even its corner farthest along a plane's normal is behind it.
            let inside = planes.iter().all(|n| {
                let far = Vec3::select(n.cmpgt(Vec3::ZERO), hi, lo);
                n.dot(far) >= 0.0
            });
            if inside {
                out.push(self.near[i], self.ids[i], lo, hi);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::city::{CityConfig, generate_scene};
    use crate::world::World;
    use rand::{Rng, SeedableRng};

    /// The nearest hit over every primitive, lowest index first among equals.
    fn brute_force(tracer: &FastTracer, ray: &Ray, max: f32) -> Option<(u32, f32)> {
        let r = TracedRay::new(*ray);
        let mut best: Option<(u32, f32)> = None;
        for (k, s) in tracer.solids.iter().enumerate() {
            if let Some(t) = s.cast(&r, max)
                && best.is_none_or(|(_, b)| t < b)
            {
                best = Some((k as u32, t));
            }
        }
        best
    }

    #[test]
    fn culled_candidates_give_the_nearest_hit_over_all_primitives() {
        let world = World::new(generate_scene(21, &CityConfig::default()).unwrap());
        let tracer = world.tracer();
        let [w, h] = world.scene().size;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (mut hits, mut rays) = (0, 0);
        for _ in 0..60 {
            let origin = Vec3::new(
                rng.random_range(0.0..w),
                rng.random_range(0.0..h),
                rng.random_range(1.0..60.0),
            );
            let range = 100.0;
            let near = tracer.candidates(origin, range);
            // A random pyramid of rays 2-20 degrees wide, and rays inside it.
            let axis = Vec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..0.5),
            )
            .normalize();
            let u = axis.any_orthonormal_vector();
            let v = axis.cross(u);
            let half = rng.random_range(0.02..0.17f32);
            let corners = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                .map(|(a, b)| (axis + (u * a + v * b) * half).normalize());
            let tile = near.within(&corners);
            assert!(tile.len() <= near.len());
            for _ in 0..40 {
                let (a, b) = (
                    rng.random_range(-1.0..=1.0f32),
                    rng.random_range(-1.0..=1.0f32),
                );
                let dir = (axis + (u * a + v * b) * half).normalize();
                let ray = Ray::new(origin, dir);
                let expect = brute_force(tracer, &ray, range);
                assert_eq!(tracer.cast_among(&tile, &ray, range), expect, "ray {ray:?}");
                // Unnormalised directions measure distance in their own length.
                let long = Ray::new(origin, dir * 2.5);
                assert_eq!(
                    tracer.cast(&long, range),
                    brute_force(tracer, &long, range),
                    "ray {long:?}"
                );
                hits += expect.is_some() as usize;
                rays += 1;
            }
        }
        assert!(
            hits > rays / 3,
            "{hits} of {rays} rays hit: the test should mostly hit things"
        );
    }
}
