//! The 3-D occupancy grid the expert searches.
//!
//! **Rasterisation.** Every fixed collider of the rapier world is rasterised on its own: for each
//! voxel column that crosses the collider's bounding box (grown by the inflation), the voxels whose
//! centre lies closer than `clearance + r_cell` to the shape (exact parry point-to-shape distance;
//! `r_cell = resolution * sqrt(3) / 2` is the voxel's circumradius) are marked occupied. Since
//! every shape is convex, so is its inflated version, and the occupied voxels of a column form one
//! contiguous run: the column is scanned from the bottom to the first hit and from the top down to
//! the last, and the run between is filled without further queries. This is exact in 3-D (no
//! 2.5-D height-map approximation: there is free space under tree canopies and crane jibs when it
//! is wide enough) and takes a fraction of a second for a full city, in parallel over colliders.
//!
//! **Guarantee.** Because the inflation includes the voxel's circumradius, *every point* of a free
//! voxel (boundary included) is at least `clearance` from every surface. A polyline whose points
//! all lie in free voxels, such as the search's moves and line-of-sight shortcuts, therefore keeps
//! that clearance everywhere, not only at voxel centres. The price is some conservatism (a 2 m grid
//! with 1.5 m clearance blocks voxel centres up to 3.23 m from surfaces).
//!
//! Voxels outside the scene's horizontal extent or above the ceiling do not exist and count as
//! occupied.
//!
//! **Components.** Free space is split into 26-connected components once, on runs of free voxels
//! along `x` joined with union-find, so the search can tell at once whether a goal is reachable.

use std::sync::atomic::{AtomicU64, Ordering};

use nalgebra::Vector3;
use openvln_world::world::{UAV_USER_DATA, World};
use rapier3d::glamx::Vec3 as GVec3;
use rapier3d::parry::bounding_volume::Aabb;
use rapier3d::parry::shape::Shape;
use rapier3d::prelude::Pose;
use rayon::prelude::*;

use super::{ExpertConfig, ExpertError};

/// Voxel coordinates `[x, y, z]`.
pub type Cell = [usize; 3];

/// A voxel occupancy bitset over a scene, with its free-space components. Immutable once built,
/// so it can be shared across threads.
#[derive(Clone)]
pub struct OccupancyGrid {
    resolution: f64,
    clearance: f64,
    dims: [usize; 3],
    /// 64-bit words per `x` row (rows are padded to whole words; padding bits are occupied).
    words_per_row: usize,
    /// Occupied bits; row `z * ny + y`, bit `x`.
    bits: Vec<u64>,
    components: Components,
}

impl std::fmt::Debug for OccupancyGrid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OccupancyGrid")
            .field("resolution", &self.resolution)
            .field("clearance", &self.clearance)
            .field("dims", &self.dims)
            .field("occupied", &self.occupied_count())
            .field("components", &self.components.count)
            .finish()
    }
}

/// Runs of free voxels along `x` per row, each with its component label.
#[derive(Clone)]
struct Components {
    /// Index of each row's first run in `runs` (one extra entry at the end).
    row_start: Vec<u32>,
    /// `[first x, last x]` of each run, inclusive, sorted within a row.
    runs: Vec<[u16; 2]>,
    /// Component of each run.
    label: Vec<u32>,
    count: usize,
}

impl OccupancyGrid {
    /// Builds the grid of `world` with `cfg`'s resolution, clearance and ceiling.
    pub fn from_world(world: &World, cfg: &ExpertConfig) -> Result<Self, ExpertError> {
        cfg.validate()?;
        Self::build(world, cfg.resolution_m, cfg.clearance_m, cfg.ceiling_m)
    }

    /// Builds the grid of `world`: voxels of edge `resolution` over `[0, size] x [0, size] x
    /// [0, ceiling]`, occupied within `clearance` (plus the voxel's circumradius) of any surface.
    pub fn build(world: &World, resolution: f64, clearance: f64, ceiling: f64) -> Result<Self, ExpertError> {
        for (field, v) in [("resolution_m", resolution), ("clearance_m", clearance), ("ceiling_m", ceiling)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ExpertError::InvalidConfig { field, reason: format!("must be positive and finite, got {v}") });
            }
        }
        let [w, h] = world.scene().size;
        let dims = [
            (w as f64 / resolution).ceil().max(1.0) as usize,
            (h as f64 / resolution).ceil().max(1.0) as usize,
            (ceiling / resolution).ceil().max(1.0) as usize,
        ];
        let cells = dims.iter().map(|&d| d as u128).product::<u128>();
        if cells > u32::MAX as u128 || dims[0] > u16::MAX as usize {
            return Err(ExpertError::GridTooLarge { dims, cells });
        }
        let words_per_row = dims[0].div_ceil(64);
        let rows = dims[1] * dims[2];
        let words: Vec<AtomicU64> = (0..rows * words_per_row).map(|_| AtomicU64::new(0)).collect();

        let pad = world.pad();
        let shapes: Vec<(&dyn Shape, Pose, Aabb)> = world
            .physics
            .colliders
            .iter()
            .filter(|(handle, c)| c.user_data != UAV_USER_DATA && c.parent().is_none() && Some(*handle) != pad)
            .map(|(_, c)| (c.shape(), *c.position(), c.compute_aabb()))
            .collect();
        let raster = Raster { resolution, inflation: (clearance + resolution * 3f64.sqrt() / 2.0) as f32, dims, words_per_row };
        shapes.par_iter().for_each(|(shape, pose, aabb)| raster.rasterise(&words, *shape, pose, aabb));

        let mut bits: Vec<u64> = words.into_iter().map(AtomicU64::into_inner).collect();
        // Padding bits past the last voxel of each row are occupied.
        let tail = dims[0] % 64;
        if tail != 0 {
            let mask = !0u64 << tail;
            for r in 0..rows {
                bits[r * words_per_row + words_per_row - 1] |= mask;
            }
        }
        let components = Components::build(&bits, dims, words_per_row);
        Ok(Self { resolution, clearance, dims, words_per_row, bits, components })
    }

    pub fn resolution(&self) -> f64 {
        self.resolution
    }

    /// The clearance every point of a free voxel keeps from every surface, metres.
    pub fn clearance(&self) -> f64 {
        self.clearance
    }

    /// Voxels along x, y and z.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Top of the grid, metres.
    pub fn ceiling(&self) -> f64 {
        self.dims[2] as f64 * self.resolution
    }

    /// Number of occupied voxels.
    pub fn occupied_count(&self) -> usize {
        let padding = (self.words_per_row * 64 - self.dims[0]) * self.dims[1] * self.dims[2];
        self.bits.iter().map(|w| w.count_ones() as usize).sum::<usize>() - padding
    }

    /// Number of 26-connected components of free space.
    pub fn component_count(&self) -> usize {
        self.components.count
    }

    /// The voxel containing `p`, if it is inside the grid.
    pub fn cell_of(&self, p: &Vector3<f64>) -> Option<Cell> {
        let c = [p.x, p.y, p.z].map(|v| (v / self.resolution).floor());
        if !c.iter().all(|v| v.is_finite()) {
            return None;
        }
        self.checked_cell([c[0] as i64, c[1] as i64, c[2] as i64])
    }

    /// `c` as a voxel when it is inside the grid.
    pub fn checked_cell(&self, c: [i64; 3]) -> Option<Cell> {
        let inside = (0..3).all(|k| c[k] >= 0 && (c[k] as u64) < self.dims[k] as u64);
        inside.then(|| c.map(|v| v as usize))
    }

    /// Centre of a voxel, metres.
    pub fn center(&self, c: Cell) -> Vector3<f64> {
        Vector3::new(c[0] as f64 + 0.5, c[1] as f64 + 0.5, c[2] as f64 + 0.5) * self.resolution
    }

    /// Whether a voxel is occupied (voxels outside the grid are).
    pub fn is_occupied(&self, c: Cell) -> bool {
        if c[0] >= self.dims[0] || c[1] >= self.dims[1] || c[2] >= self.dims[2] {
            return true;
        }
        self.bit(c[0], c[2] * self.dims[1] + c[1])
    }

    /// Whether `p` lies in a free voxel (so it keeps [`OccupancyGrid::clearance`] from everything).
    pub fn is_free_point(&self, p: &Vector3<f64>) -> bool {
        self.cell_of(p).is_some_and(|c| !self.is_occupied(c))
    }

    #[inline]
    fn bit(&self, x: usize, row: usize) -> bool {
        self.bits[row * self.words_per_row + (x >> 6)] >> (x & 63) & 1 == 1
    }

    /// Occupancy by linear index `(z * ny + y) * nx + x` (the search's node ids).
    #[inline]
    pub(crate) fn occupied_index(&self, index: u32) -> bool {
        let nx = self.dims[0];
        let (row, x) = (index as usize / nx, index as usize % nx);
        self.bit(x, row)
    }

    /// Whether the straight segment from `a` to `b` passes through free voxels only (both ends
    /// included), walking the voxels it crosses (Amanatides-Woo; passing exactly through an edge or
    /// corner shared with occupied voxels is allowed, since the point belongs to the free voxels
    /// too). When true, every point of the segment keeps [`OccupancyGrid::clearance`] from every
    /// surface.
    pub fn line_of_sight(&self, a: &Vector3<f64>, b: &Vector3<f64>) -> bool {
        self.line_of_sight_where(a, b, |_| true)
    }

    /// [`OccupancyGrid::line_of_sight`] through voxels that are free and also `allowed`.
    pub fn line_of_sight_where(&self, a: &Vector3<f64>, b: &Vector3<f64>, allowed: impl Fn(Cell) -> bool) -> bool {
        let (Some(start), Some(end)) = (self.cell_of(a), self.cell_of(b)) else { return false };
        if self.is_occupied(start) || self.is_occupied(end) || !allowed(start) || !allowed(end) {
            return false;
        }
        let ga = a / self.resolution;
        let d = (b - a) / self.resolution;
        let mut cell = start.map(|v| v as i64);
        let end = end.map(|v| v as i64);
        let mut step = [0i64; 3];
        let mut t_max = [f64::INFINITY; 3];
        let mut t_delta = [f64::INFINITY; 3];
        for k in 0..3 {
            if d[k] > 0.0 {
                step[k] = 1;
                t_max[k] = (cell[k] as f64 + 1.0 - ga[k]) / d[k];
                t_delta[k] = 1.0 / d[k];
            } else if d[k] < 0.0 {
                step[k] = -1;
                t_max[k] = (ga[k] - cell[k] as f64) / -d[k];
                t_delta[k] = -1.0 / d[k];
            }
        }
        let budget = (0..3).map(|k| (end[k] - cell[k]).unsigned_abs()).sum::<u64>() + 3;
        for _ in 0..budget {
            if cell == end {
                return true;
            }
            let t = t_max[0].min(t_max[1]).min(t_max[2]);
            if t > 1.0 {
                // Float noise at the end of the segment: the end voxel is free.
                return true;
            }
            // Crossing an edge or corner exactly steps every axis at once: the crossing point
            // belongs to the (closed) voxel entered, so the voxels merely touched need not be free.
            for k in 0..3 {
                if t_max[k] <= t + 1e-9 {
                    cell[k] += step[k];
                    t_max[k] += t_delta[k];
                }
            }
            match self.checked_cell(cell) {
                Some(c) if !self.is_occupied(c) && allowed(c) => {}
                _ => return false,
            }
        }
        true
    }

    /// The free-space component of a voxel (`None` for occupied voxels).
    pub fn component(&self, c: Cell) -> Option<u32> {
        if self.is_occupied(c) {
            return None;
        }
        self.components.of(c[0], c[2] * self.dims[1] + c[1])
    }

    /// Whether two voxels are free and joined by free space (26-connected).
    pub fn connected(&self, a: Cell, b: Cell) -> bool {
        match (self.component(a), self.component(b)) {
            (Some(x), Some(y)) => x == y,
            _ => false,
        }
    }
}

struct Raster {
    resolution: f64,
    /// Clearance plus the voxel circumradius.
    inflation: f32,
    dims: [usize; 3],
    words_per_row: usize,
}

impl Raster {
    fn rasterise(&self, words: &[AtomicU64], shape: &dyn Shape, pose: &Pose, aabb: &Aabb) {
        let r = self.resolution as f32;
        let inf = self.inflation;
        // Voxel centres `(i + 0.5) r` within the grown box.
        let range = |lo: f32, hi: f32, n: usize| -> Option<(usize, usize)> {
            let a = ((lo - inf) / r - 0.5).ceil().max(0.0);
            let b = ((hi + inf) / r - 0.5).floor();
            (b >= a && a < n as f32 && b >= 0.0).then(|| (a as usize, (b as usize).min(n - 1)))
        };
        let (Some((x0, x1)), Some((y0, y1)), Some((z0, z1))) = (
            range(aabb.mins.x, aabb.maxs.x, self.dims[0]),
            range(aabb.mins.y, aabb.maxs.y, self.dims[1]),
            range(aabb.mins.z, aabb.maxs.z, self.dims[2]),
        ) else {
            return;
        };
        let centre = |i: usize| (i as f32 + 0.5) * r;
        let ny = self.dims[1];
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (cx, cy) = (centre(x), centre(y));
                let near = |z: usize| shape.distance_to_point(pose, GVec3::new(cx, cy, centre(z)), true) < inf;
                let Some(lo) = (z0..=z1).find(|&z| near(z)) else { continue };
                let hi = (lo + 1..=z1).rev().find(|&z| near(z)).unwrap_or(lo);
                let (word, bit) = (x >> 6, 1u64 << (x & 63));
                for z in lo..=hi {
                    words[(z * ny + y) * self.words_per_row + word].fetch_or(bit, Ordering::Relaxed);
                }
            }
        }
    }
}

impl Components {
    fn build(bits: &[u64], dims: [usize; 3], words_per_row: usize) -> Self {
        let [nx, ny, nz] = dims;
        let rows = ny * nz;
        let mut row_start = Vec::with_capacity(rows + 1);
        let mut runs: Vec<[u16; 2]> = Vec::new();
        for r in 0..rows {
            row_start.push(runs.len() as u32);
            let row = &bits[r * words_per_row..(r + 1) * words_per_row];
            let mut x = 0;
            while x < nx {
                // Skip occupied voxels, then take the free run.
                while x < nx && row[x >> 6] >> (x & 63) & 1 == 1 {
                    x += 1;
                }
                if x >= nx {
                    break;
                }
                let first = x;
                while x < nx && row[x >> 6] >> (x & 63) & 1 == 0 {
                    x += 1;
                }
                runs.push([first as u16, (x - 1) as u16]);
            }
        }
        row_start.push(runs.len() as u32);

        let mut parent: Vec<u32> = (0..runs.len() as u32).collect();
        fn find(parent: &mut [u32], mut i: u32) -> u32 {
            while parent[i as usize] != i {
                let p = parent[parent[i as usize] as usize];
                parent[i as usize] = p;
                i = p;
            }
            i
        }
        let row_runs = |r: usize| row_start[r] as usize..row_start[r + 1] as usize;
        for z in 0..nz {
            for y in 0..ny {
                let r = z * ny + y;
                // Forward neighbour rows; with their mirror images they cover all eight.
                for (dy, dz) in [(1i64, 0i64), (-1, 1), (0, 1), (1, 1)] {
                    let (y2, z2) = (y as i64 + dy, z as i64 + dz);
                    if y2 < 0 || y2 >= ny as i64 || z2 >= nz as i64 {
                        continue;
                    }
                    let other = row_runs(z2 as usize * ny + y2 as usize);
                    for a in row_runs(r) {
                        let [a0, a1] = runs[a].map(i64::from);
                        // Runs of the other row touching [a0 - 1, a1 + 1] (26-connectivity).
                        let from = other.start + runs[other.clone()].partition_point(|b| i64::from(b[1]) < a0 - 1);
                        for (b, run) in runs.iter().enumerate().take(other.end).skip(from) {
                            if i64::from(run[0]) > a1 + 1 {
                                break;
                            }
                            let (ra, rb) = (find(&mut parent, a as u32), find(&mut parent, b as u32));
                            if ra != rb {
                                parent[ra.max(rb) as usize] = ra.min(rb);
                            }
                        }
                    }
                }
            }
        }
        let label: Vec<u32> = (0..runs.len() as u32).map(|i| find(&mut parent, i)).collect();
        let count = label.iter().enumerate().filter(|&(i, &root)| root == i as u32).count();
        Self { row_start, runs, label, count }
    }

    fn of(&self, x: usize, row: usize) -> Option<u32> {
        let range = self.row_start[row] as usize..self.row_start[row + 1] as usize;
        let runs = &self.runs[range.clone()];
        let k = runs.partition_point(|r| (r[1] as usize) < x);
        (k < runs.len() && runs[k][0] as usize <= x).then(|| self.label[range.start + k])
    }
}
