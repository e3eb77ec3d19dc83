//! A simple expert route for scripted episodes: climb above everything along the way, cruise
//! straight, descend onto a viewpoint above the target. (The benchmark's A* expert replaces this
//! for generated episodes; this one needs no search and is collision-free by construction.)

use nalgebra::Vector3;
use openvln_schemas::Vec3;

use crate::scene::Instance;
use crate::world::World;

/// Height above the target's top where the route ends, metres.
pub const VIEWPOINT_HEIGHT_M: f64 = 6.0;
/// Clearance kept above the tallest obstacle along the cruise, metres.
pub const CRUISE_CLEARANCE_M: f64 = 10.0;

/// Points every `spacing` metres along a polyline through `corners` (both ends kept).
pub fn densify(corners: &[Vector3<f64>], spacing: f64) -> Vec<Vec3> {
    let mut out: Vec<Vec3> = corners
        .first()
        .map(|c| vec![(*c).into()])
        .unwrap_or_default();
    for pair in corners.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        let n = ((b - a).norm() / spacing).ceil().max(1.0) as usize;
        out.extend((1..=n).map(|k| -> Vec3 { (a + (b - a) * (k as f64 / n as f64)).into() }));
    }
    out
}

/// Tallest surface under the straight horizontal line from `a` to `b` (and 3 m to either side).
pub fn max_height_along(world: &World, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    const TOP: f64 = 1000.0;
    let d = b - a;
    let side = Vector3::new(-d.y, d.x, 0.0)
        .try_normalize(1e-9)
        .unwrap_or_else(Vector3::x)
        * 3.0;
    let n = (d.xy().norm() / 2.0).ceil().max(1.0) as usize;
    let mut highest: f64 = 0.0;
    for k in 0..=n {
        let p = a + d * (k as f64 / n as f64);
        for offset in [Vector3::zeros(), side, -side] {
            let probe = Vector3::new(p.x + offset.x, p.y + offset.y, TOP);
            highest = highest.max(TOP - world.clearance_below(&probe, TOP, None));
        }
    }
    highest
}

/// Climb, cruise and descend from `start` to a viewpoint above `target`, sampled every `spacing` m.
pub fn climb_cruise_descend(
    world: &World,
    start: Vec3,
    target: &Instance,
    spacing: f64,
) -> Vec<Vec3> {
    let s = Vector3::from(start);
    let t = target.position.map(|v| v as f64);
    let end = Vector3::new(
        t[0],
        t[1],
        t[2] + target.size[2] as f64 / 2.0 + VIEWPOINT_HEIGHT_M,
    );
    let cruise = (max_height_along(world, &s, &end) + CRUISE_CLEARANCE_M)
        .max(s.z)
        .max(end.z);
    let corners = [
        s,
        Vector3::new(s.x, s.y, cruise),
        Vector3::new(end.x, end.y, cruise),
        end,
    ];
    densify(&corners, spacing)
}

/// Bearings tried for a scripted episode's start before giving up on a target.
pub const START_DRAWS: usize = 64;

/// A scripted episode towards `target`: start on the ground `distance` metres away (bearing chosen
/// by `seed`, redrawn until the spot is open ground), instruction naming the target, and the
/// climb-cruise-descend reference path. `None` when all [`START_DRAWS`] bearings are blocked.
pub fn scripted_episode(
    world: &World,
    target: &Instance,
    distance: f64,
    seed: u64,
) -> Option<openvln_schemas::EpisodeSpec> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ u64::from(target.id) << 20);
    let t = Vector3::new(target.position[0] as f64, target.position[1] as f64, 0.0);
    for _ in 0..START_DRAWS {
        let bearing: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let p = t + Vector3::new(bearing.cos(), bearing.sin(), 0.0) * distance;
        if !world.in_bounds(&p, -20.0) || max_height_along(world, &p, &p) > 0.5 {
            continue;
        }
        let start: Vec3 = [p.x, p.y, 0.5];
        let yaw = (t - p).y.atan2((t - p).x) + rng.random_range(-1.0..1.0);
        let reference_path = climb_cruise_descend(world, start, target, 2.0);
        return Some(openvln_schemas::EpisodeSpec {
            id: format!("scene{}-object{}-{seed}", world.scene().id, target.id),
            scene: world.scene().id,
            split: None,
            start: openvln_schemas::Pose::level(start, yaw),
            instruction: format!(
                "Take off and fly to the {} {}.",
                target.colour, target.category
            ),
            target: openvln_schemas::TargetObject {
                instance_id: target.id,
                category: target.category.clone(),
                position: target.position.map(|v| v as f64),
            },
            reference_path,
        });
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn densify_keeps_corners_and_spacing() {
        let pts = densify(
            &[
                Vector3::zeros(),
                Vector3::new(0.0, 0.0, 5.0),
                Vector3::new(10.0, 0.0, 5.0),
            ],
            2.0,
        );
        assert_eq!(pts.first(), Some(&[0.0, 0.0, 0.0]));
        assert_eq!(pts.last(), Some(&[10.0, 0.0, 5.0]));
        assert!(pts.contains(&[0.0, 0.0, 5.0]));
        for w in pts.windows(2) {
            let d = (Vector3::from(w[1]) - Vector3::from(w[0])).norm();
            assert!(d <= 2.0 + 1e-9 && d > 0.0);
        }
    }

    #[test]
    fn cruise_clears_the_tallest_building_on_the_way() {
        let world = World::new(crate::world::tests::box_scene(&[(
            [150.0, 100.0, 40.0],
            [10.0, 10.0, 40.0],
        )]));
        let target = Instance {
            id: 2,
            kind: crate::scene::InstanceKind::Object,
            category: "statue".into(),
            colour: "red".into(),
            size: [2.0, 2.0, 4.0],
            position: [200.0, 100.0, 2.0],
            placement: None,
        };
        let path = climb_cruise_descend(&world, [100.0, 100.0, 0.5], &target, 2.0);
        let top = path.iter().map(|p| p[2]).fold(0.0, f64::max);
        assert!((top - 90.0).abs() < 1e-6, "cruise at {top}");
        assert_eq!(path.last(), Some(&[200.0, 100.0, 10.0]));
    }
}
