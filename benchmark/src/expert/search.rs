//! Weighted A* on the 26-connected occupancy grid, then string pulling into an any-angle polyline.
//!
//! Moves cost their length (1, sqrt 2 or sqrt 3 voxels); the heuristic is the exact 26-connected
//! ("octile") distance, multiplied by `heuristic_weight`. Diagonal moves may pass a voxel edge or
//! corner next to occupied voxels: the grid's inflation covers the whole closed voxel, so the move's
//! segment keeps the clearance anyway. Ties on `f` prefer the deeper node. Visited nodes live in a
//! hash map, so a query costs memory in proportion to its expansions, not to the grid.

use std::cmp::Ordering;
use std::collections::hash_map::Entry;
use std::collections::{BinaryHeap, HashMap};
use std::hash::{BuildHasherDefault, Hasher};

use nalgebra::Vector3;
use openvln_schemas::Vec3;

use super::grid::{Cell, OccupancyGrid};
use super::{ExpertConfig, ExpertError};

/// A grid path from the search.
#[derive(Debug, Clone, PartialEq)]
pub struct GridPath {
    /// The string-pulled polyline: the exact start, the corners, the exact goal.
    pub corners: Vec<Vec3>,
    /// Voxels of the raw A* path, start to goal.
    pub cells: Vec<Cell>,
    pub expansions: usize,
}

/// Finds a polyline from `start` to `goal` (both must lie in free voxels) through free voxels.
///
/// With a cruise floor (`min_cruise_altitude_m`) the search first keeps to it away from the
/// terminals, and retries without it when that finds nothing.
pub fn find_path(grid: &OccupancyGrid, start: &Vector3<f64>, goal: &Vector3<f64>, cfg: &ExpertConfig) -> Result<GridPath, ExpertError> {
    let s = grid.cell_of(start).filter(|c| !grid.is_occupied(*c)).ok_or(ExpertError::StartBlocked { start: (*start).into() })?;
    let g = grid.cell_of(goal).filter(|c| !grid.is_occupied(*c)).ok_or(ExpertError::GoalBlocked { goal: (*goal).into() })?;
    if !grid.connected(s, g) {
        return Err(ExpertError::NoPath { reason: "the goal is not connected to the start's free space".into() });
    }
    let floor = cfg.min_cruise_altitude_m.map(|a| {
        let z = (a / grid.resolution() - 0.5).ceil().max(0.0) as usize;
        let r = cfg.terminal_radius_m / grid.resolution();
        Floor { z, radius_sq: r * r, terminals: [[s[0], s[1]], [g[0], g[1]]] }
    });
    let (cells, expansions, floor) = match astar(grid, s, g, cfg, floor.as_ref()) {
        Err(ExpertError::NoPath { .. }) if floor.is_some() => {
            let (cells, expansions) = astar(grid, s, g, cfg, None)?;
            (cells, expansions, None)
        }
        other => {
            let (cells, expansions) = other?;
            (cells, expansions, floor)
        }
    };
    let mut points: Vec<Vector3<f64>> = cells.iter().map(|c| grid.center(*c)).collect();
    points[0] = *start;
    *points.last_mut().expect("a path has a start") = *goal;
    let allowed = |c: Cell| floor.as_ref().is_none_or(|f| f.allows(c[0], c[1], c[2]));
    let corners = pull_string_where(grid, &points, allowed).into_iter().map(Into::into).collect();
    Ok(GridPath { corners, cells, expansions })
}

/// Greedy string pulling: from each kept point, skips ahead to the last point still in line of
/// sight (through free voxels). Adjacent points are always kept as a fallback.
pub fn pull_string(grid: &OccupancyGrid, points: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    pull_string_where(grid, points, |_| true)
}

/// [`pull_string`] with shortcuts only through voxels that are also `allowed`.
fn pull_string_where(grid: &OccupancyGrid, points: &[Vector3<f64>], allowed: impl Fn(Cell) -> bool) -> Vec<Vector3<f64>> {
    let Some(&first) = points.first() else { return Vec::new() };
    let mut out = vec![first];
    let mut i = 0;
    while i + 1 < points.len() {
        let mut j = i + 1;
        while j + 1 < points.len() && grid.line_of_sight_where(&points[i], &points[j + 1], &allowed) {
            j += 1;
        }
        out.push(points[j]);
        i = j;
    }
    out
}

struct Floor {
    /// Lowest voxel layer allowed away from the terminals.
    z: usize,
    /// Squared horizontal radius around the terminals, voxels.
    radius_sq: f64,
    terminals: [[usize; 2]; 2],
}

impl Floor {
    fn allows(&self, x: usize, y: usize, z: usize) -> bool {
        z >= self.z
            || self.terminals.iter().any(|t| {
                let (dx, dy) = (x as f64 - t[0] as f64, y as f64 - t[1] as f64);
                dx * dx + dy * dy <= self.radius_sq
            })
    }
}

/// Exact 26-connected distance in voxels.
fn octile(d: [i64; 3]) -> f32 {
    let mut a = d.map(|v| v.unsigned_abs() as f32);
    a.sort_by(|x, y| y.total_cmp(x));
    let (hi, mid, lo) = (a[0], a[1], a[2]);
    (3f32.sqrt() - 2f32.sqrt()) * lo + (2f32.sqrt() - 1.0) * mid + hi
}

#[derive(Clone, Copy)]
struct Open {
    f: f32,
    g: f32,
    node: u32,
}

impl PartialEq for Open {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Open {}
impl PartialOrd for Open {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Open {
    /// Max-heap order: smallest `f` first, then largest `g`, then node id (for determinism).
    fn cmp(&self, other: &Self) -> Ordering {
        other.f.total_cmp(&self.f).then(self.g.total_cmp(&other.g)).then(other.node.cmp(&self.node))
    }
}

struct Node {
    g: f32,
    parent: u32,
    closed: bool,
}

/// Multiplicative hashing for `u32` node ids (the std SipHash is several times slower here).
#[derive(Default)]
struct IdHasher(u64);

impl Hasher for IdHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0.rotate_left(8) ^ u64::from(b)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        }
    }
    fn write_u32(&mut self, v: u32) {
        self.0 = (u64::from(v)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    }
}

fn astar(grid: &OccupancyGrid, start: Cell, goal: Cell, cfg: &ExpertConfig, floor: Option<&Floor>) -> Result<(Vec<Cell>, usize), ExpertError> {
    let [nx, ny, nz] = grid.dims();
    let index = |c: Cell| ((c[2] * ny + c[1]) * nx + c[0]) as u32;
    let decode = |i: u32| {
        let i = i as usize;
        [i % nx, (i / nx) % ny, i / (nx * ny)]
    };
    let weight = cfg.heuristic_weight as f32;
    let goal_i = goal.map(|v| v as i64);
    let h = |c: Cell| weight * octile([c[0] as i64 - goal_i[0], c[1] as i64 - goal_i[1], c[2] as i64 - goal_i[2]]);
    let mut moves = Vec::with_capacity(26);
    for dz in -1i64..=1 {
        for dy in -1i64..=1 {
            for dx in -1i64..=1 {
                if (dx, dy, dz) != (0, 0, 0) {
                    let cost = ((dx * dx + dy * dy + dz * dz) as f32).sqrt();
                    moves.push((dx, dy, dz, cost));
                }
            }
        }
    }

    let mut nodes: HashMap<u32, Node, BuildHasherDefault<IdHasher>> = HashMap::default();
    nodes.reserve(4096);
    let mut open = BinaryHeap::with_capacity(4096);
    let (s, g) = (index(start), index(goal));
    nodes.insert(s, Node { g: 0.0, parent: s, closed: false });
    open.push(Open { f: h(start), g: 0.0, node: s });
    let mut expansions = 0;
    while let Some(Open { g: g_here, node, .. }) = open.pop() {
        let entry = nodes.get_mut(&node).expect("open nodes are recorded");
        if entry.closed || g_here > entry.g {
            continue;
        }
        entry.closed = true;
        if node == g {
            let mut cells = vec![goal];
            let mut at = node;
            while at != s {
                at = nodes[&at].parent;
                cells.push(decode(at));
            }
            cells.reverse();
            return Ok((cells, expansions));
        }
        expansions += 1;
        if expansions > cfg.max_expansions {
            return Err(ExpertError::BudgetExceeded { expansions: cfg.max_expansions });
        }
        let [x, y, z] = decode(node);
        for &(dx, dy, dz, cost) in &moves {
            let (x2, y2, z2) = (x as i64 + dx, y as i64 + dy, z as i64 + dz);
            if x2 < 0 || y2 < 0 || z2 < 0 || x2 >= nx as i64 || y2 >= ny as i64 || z2 >= nz as i64 {
                continue;
            }
            let c = [x2 as usize, y2 as usize, z2 as usize];
            let next = index(c);
            if grid.occupied_index(next) || floor.is_some_and(|f| !f.allows(c[0], c[1], c[2])) {
                continue;
            }
            let g_next = g_here + cost;
            match nodes.entry(next) {
                Entry::Occupied(mut e) => {
                    let n = e.get_mut();
                    if n.closed || g_next >= n.g {
                        continue;
                    }
                    n.g = g_next;
                    n.parent = node;
                }
                Entry::Vacant(e) => {
                    e.insert(Node { g: g_next, parent: node, closed: false });
                }
            }
            open.push(Open { f: g_next + h(c), g: g_next, node: next });
        }
    }
    Err(ExpertError::NoPath { reason: format!("the search exhausted the reachable space after {expansions} expansions") })
}
