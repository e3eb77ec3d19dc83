//! Where an expert path ends: a free voxel centre near the target object that sees it.

use nalgebra::Vector3;
use openvln_schemas::Vec3;
use openvln_world::scene::Instance;
use openvln_world::world::{World, glam_vec};
use rapier3d::prelude::*;

use super::ExpertConfig;
use super::grid::OccupancyGrid;

/// At most this many candidates are returned (line of sight is tested in score order).
const MAX_CANDIDATES: usize = 16;
/// Penalty per degree outside the preferred elevation band, in metres of gap error.
const ELEVATION_PENALTY_M_PER_DEG: f64 = 0.2;

/// Viewpoints of `target`, best first: centres of free voxels within `viewpoint_max_distance_m`
/// of the object's centre whose line of sight to the centre first meets the object itself.
///
/// The score is the difference between the gap to the object's bounding box and
/// `viewpoint_preferred_gap_m`, plus 0.2 m per degree by which the view's elevation (seen from the
/// object's centre) falls outside `viewpoint_elevation_deg`; ties go to the lower voxel index.
pub fn viewpoint_candidates(world: &World, grid: &OccupancyGrid, target: &Instance, cfg: &ExpertConfig) -> Vec<Vec3> {
    let o = Vector3::from(target.position.map(f64::from));
    let half = Vector3::from(target.size.map(|s| f64::from(s) / 2.0));
    let reach = cfg.viewpoint_max_distance_m;
    let dims = grid.dims();
    let res = grid.resolution();
    let bound = |v: f64, k: usize| ((v / res).floor().max(0.0) as usize).min(dims[k].saturating_sub(1));
    let lo = [0, 1, 2].map(|k| bound(o[k] - reach, k));
    let hi = [0, 1, 2].map(|k| bound(o[k] + reach, k));
    let [band_lo, band_hi] = cfg.viewpoint_elevation_deg;
    let mut scored: Vec<(f64, Vector3<f64>)> = Vec::new();
    for z in lo[2]..=hi[2] {
        for y in lo[1]..=hi[1] {
            for x in lo[0]..=hi[0] {
                let c = [x, y, z];
                if grid.is_occupied(c) {
                    continue;
                }
                let p = grid.center(c);
                let offset = p - o;
                let d = offset.norm();
                if d > reach || d < 1e-6 {
                    continue;
                }
                let gap = (offset.abs() - half).sup(&Vector3::zeros()).norm();
                let elevation = (offset.z / d).asin().to_degrees();
                let off_band = (band_lo - elevation).max(elevation - band_hi).max(0.0);
                let score = (gap - cfg.viewpoint_preferred_gap_m).abs() + ELEVATION_PENALTY_M_PER_DEG * off_band;
                scored.push((score, p));
            }
        }
    }
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    let query = world.physics.query_pipeline();
    scored
        .into_iter()
        .filter(|(_, p)| {
            let to = o - p;
            let ray = Ray::new(glam_vec(p), glam_vec(&to.normalize()));
            match query.cast_ray(&ray, to.norm() as f32, true) {
                Some((h, _)) => world.instance_of(h) == Some(target.id),
                None => true,
            }
        })
        .take(MAX_CANDIDATES)
        .map(|(_, p)| p.into())
        .collect()
}

/// The best viewpoint of `target` (see [`viewpoint_candidates`]), if any.
pub fn choose_viewpoint(world: &World, grid: &OccupancyGrid, target: &Instance, cfg: &ExpertConfig) -> Option<Vec3> {
    viewpoint_candidates(world, grid, target, cfg).into_iter().next()
}
