use std::time::Instant;

use nalgebra::Vector3;
use openvln_schemas::Vec3;
use openvln_world::city::{CityConfig, generate_scene};
use openvln_world::planner::Obstacles;
use openvln_world::route::max_height_along;
use openvln_world::scene::{Instance, InstanceKind, Scene};
use openvln_world::world::World;
use rand::{Rng, SeedableRng};

use super::*;

const TARGET: u32 = 100;

/// A closed 40 m box (walls 1 m thick, roof) around (300, 300).
const ENCLOSURE: [([f32; 3], [f32; 3]); 5] = [
    ([280.0, 300.0, 15.0], [1.0, 21.0, 15.0]),
    ([320.0, 300.0, 15.0], [1.0, 21.0, 15.0]),
    ([300.0, 280.0, 15.0], [21.0, 1.0, 15.0]),
    ([300.0, 320.0, 15.0], [21.0, 1.0, 15.0]),
    ([300.0, 300.0, 30.5], [21.0, 21.0, 0.5]),
];

/// Open ground 1 km across with the given boxes (centre, half extents) as buildings.
fn box_scene(boxes: &[([f32; 3], [f32; 3])]) -> Scene {
    Scene::open_ground(boxes)
}

/// `box_scene` plus a 4 m red container (instance [`TARGET`]) standing at `at` on the ground.
fn scene_with_target(boxes: &[([f32; 3], [f32; 3])], at: [f32; 2]) -> Scene {
    let mut s = box_scene(boxes);
    s.add(InstanceKind::Object, TARGET, "container", "red", [at[0], at[1], 2.0], [2.0; 3], [220, 30, 30]);
    s
}

/// A wall across x = 130 (y 40..160) taller than the ceiling, so paths must go around it.
const WALL: ([f32; 3], [f32; 3]) = ([130.0, 100.0, 75.0], [1.0, 60.0, 75.0]);

fn v(p: Vec3) -> Vector3<f64> {
    Vector3::from(p)
}

fn obstacles(world: &World) -> Obstacles<'_> {
    Obstacles { world, uav: None, pad: None, radius: 0.3 }
}

/// Points every `step` metres along a polyline.
fn along(points: &[Vec3], step: f64) -> Vec<Vector3<f64>> {
    let mut out = vec![v(points[0])];
    for w in points.windows(2) {
        let (a, b) = (v(w[0]), v(w[1]));
        let n = ((b - a).norm() / step).ceil().max(1.0) as usize;
        out.extend((1..=n).map(|k| a + (b - a) * (k as f64 / n as f64)));
    }
    out
}

fn polyline_length(points: &[Vec3]) -> f64 {
    points.windows(2).map(|w| (v(w[1]) - v(w[0])).norm()).sum()
}

#[test]
fn config_round_trips_and_rejects_unknown_fields() {
    let cfg = ExpertConfig::default();
    let json = serde_json::to_string(&cfg).unwrap();
    assert_eq!(serde_json::from_str::<ExpertConfig>(&json).unwrap(), cfg);
    let partial: ExpertConfig = serde_json::from_str(r#"{"resolution_m": 1.0}"#).unwrap();
    assert_eq!(partial.resolution_m, 1.0);
    assert_eq!(partial.clearance_m, 1.5);
    assert!(serde_json::from_str::<ExpertConfig>(r#"{"resolutoin_m": 1.0}"#).is_err());
    let bad = ExpertConfig { heuristic_weight: 0.5, ..ExpertConfig::default() };
    assert!(matches!(bad.validate(), Err(ExpertError::InvalidConfig { field: "heuristic_weight", .. })));
}

#[test]
fn grid_marks_a_box_occupied_and_open_air_free() {
    // A 10 x 10 x 40 m box centred at (100, 100, 20).
    let world = World::new(box_scene(&[([100.0, 100.0, 20.0], [5.0, 5.0, 20.0])]));
    let cfg = ExpertConfig::default();
    let grid = OccupancyGrid::from_world(&world, &cfg).unwrap();
    assert_eq!(grid.dims(), [500, 500, 60]);
    let occupied = |p: [f64; 3]| !grid.is_free_point(&Vector3::from(p));
    assert!(occupied([100.0, 100.0, 20.0]), "inside the box");
    assert!(occupied([106.0, 100.0, 20.0]), "1 m from the face");
    assert!(occupied([100.0, 100.0, 41.0]), "1 m above the roof");
    assert!(!occupied([111.0, 100.0, 20.0]), "6 m from the face");
    assert!(!occupied([100.0, 100.0, 47.0]), "7 m above the roof");
    assert!(!occupied([300.0, 300.0, 50.0]), "open air");
    assert!(occupied([300.0, 300.0, 1.0]), "the ground layer is within the clearance");
    assert!(!occupied([300.0, 300.0, 5.0]), "5 m up is free");
    assert!(occupied([-1.0, 300.0, 50.0]) && occupied([300.0, 300.0, 121.0]), "outside the grid");
    // Each x-row of the box's core is blocked over the box plus the inflation.
    let in_row = (0..500).filter(|&x| grid.is_occupied([x, 50, 10])).count();
    assert!((7..=10).contains(&in_row), "{in_row} voxels");
    // Every point of every free voxel near the box keeps the clearance (exact check).
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let o = obstacles(&world);
    let mut checked = 0;
    while checked < 2000 {
        let p = Vector3::new(rng.random_range(88.0..112.0), rng.random_range(88.0..112.0), rng.random_range(3.0..50.0));
        if grid.is_free_point(&p) {
            assert!(o.point_is_free(&p, cfg.clearance_m - 0.3 - 1e-3), "{p:?} is free but too close");
            checked += 1;
        }
    }
    assert_eq!(grid.component_count(), 1, "open space is one component");
}

#[test]
fn enclosed_space_is_its_own_component() {
    let walls = ENCLOSURE;
    let world = World::new(box_scene(&walls));
    let grid = OccupancyGrid::from_world(&world, &ExpertConfig::default()).unwrap();
    let inside = grid.cell_of(&Vector3::new(300.0, 300.0, 15.0)).unwrap();
    let outside = grid.cell_of(&Vector3::new(200.0, 200.0, 15.0)).unwrap();
    let above = grid.cell_of(&Vector3::new(300.0, 300.0, 60.0)).unwrap();
    assert!(grid.component(inside).is_some());
    assert!(!grid.connected(inside, outside));
    assert!(grid.connected(above, outside));
    assert_eq!(grid.component_count(), 2);
}

#[test]
fn search_goes_around_a_wall_and_keeps_clear() {
    let world = World::new(box_scene(&[WALL]));
    let cfg = ExpertConfig::default();
    let grid = OccupancyGrid::from_world(&world, &cfg).unwrap();
    let (start, goal) = (Vector3::new(100.0, 100.0, 11.0), Vector3::new(160.0, 100.0, 11.0));
    assert!(!grid.line_of_sight(&start, &goal), "the wall blocks the straight line");
    let path = find_path(&grid, &start, &goal, &cfg).unwrap();
    assert_eq!(v(path.corners[0]), start);
    assert_eq!(v(*path.corners.last().unwrap()), goal);
    assert!(path.corners.len() >= 3, "{:?}", path.corners);
    // Around the end of the wall (y beyond 40 or 160 plus the clearance), not over it.
    assert!(path.corners.iter().any(|c| c[1] < 38.0 || c[1] > 162.0), "{:?}", path.corners);
    for w in path.corners.windows(2) {
        assert!(grid.line_of_sight(&v(w[0]), &v(w[1])));
    }
    let o = obstacles(&world);
    for p in along(&path.corners, 0.5) {
        assert!(o.point_is_free(&p, cfg.clearance_m - 0.3 - 1e-3), "{p:?}");
    }
    let length = polyline_length(&path.corners);
    assert!(length >= (goal - start).norm());
    // String pulling makes it nearly the shortest way around: about 2 x hypot(30, 64) = 141 m.
    assert!(length < 160.0, "length {length}");

    let tiny = ExpertConfig { max_expansions: 10, ..cfg.clone() };
    assert!(matches!(find_path(&grid, &start, &goal, &tiny), Err(ExpertError::BudgetExceeded { .. })));
    let inside_wall = Vector3::new(130.0, 100.0, 11.0);
    assert!(matches!(find_path(&grid, &start, &inside_wall, &cfg), Err(ExpertError::GoalBlocked { .. })));
}

#[test]
fn episode_path_takes_off_avoids_the_wall_and_flies_clean() {
    let world = World::new(scene_with_target(&[WALL], [170.0, 100.0]));
    let cfg = ExpertConfig::default();
    let grid = OccupancyGrid::from_world(&world, &cfg).unwrap();
    let planner = ExpertPlanner::new(&world, &grid, cfg.clone());
    let start = [100.0, 100.0, 0.5];
    let expert = planner.plan_episode_path(start, TARGET).unwrap();

    // Vertical take-off first, then the search from the first free voxel.
    assert_eq!(expert.corners[0], start);
    assert_eq!(expert.corners[1][..2], start[..2]);
    assert!(expert.corners[1][2] > 3.0 && expert.corners[1][2] < 8.0, "{:?}", expert.corners);
    // The path: starts at the start, ends at the viewpoint, points every 2 m.
    assert_eq!(expert.path[0], start);
    assert_eq!(*expert.path.last().unwrap(), expert.viewpoint);
    for w in expert.path.windows(2) {
        let d = (v(w[1]) - v(w[0])).norm();
        assert!(d <= cfg.sample_spacing_m + 1e-6 && d > 1e-9, "spacing {d}");
    }
    let target = Vector3::new(170.0, 100.0, 2.0);
    let to_target = (v(expert.viewpoint) - target).norm();
    assert!(to_target <= cfg.viewpoint_max_distance_m + 1e-9, "{to_target}");
    assert!(expert.length_m >= (v(expert.viewpoint) - v(start)).norm());
    // Every sampled point keeps the checked clearance from everything but the ground at take-off.
    let o = obstacles(&world);
    for p in expert.path.iter().map(|p| v(*p)).filter(|p| p.z > 1.5) {
        assert!(o.point_is_free(&p, cfg.check_clearance_m - 1e-3), "{p:?}");
    }
    assert!(expert.path.iter().all(|p| !(129.0..=131.0).contains(&p[0]) || p[1] < 40.0 || p[1] > 160.0));
    // The flight check flew it without contact and tracked it closely.
    let f = &expert.flight;
    assert!(f.used_pad);
    assert!(f.max_tracking_error_m < 1.0, "{f:?}");
    assert!(f.final_error_m < 0.5, "{f:?}");
    assert!(f.flown_m >= expert.length_m * 0.9, "{f:?} vs {}", expert.length_m);

    // The pooled flight world is reused and the check is repeatable.
    let again = planner.verify(&expert.trajectory).unwrap();
    assert_eq!(again, expert.flight);
}

#[test]
fn smoothing_that_cuts_a_corner_is_refined() {
    // A pillar at a sharp corner of the polyline: the direct spline would cut the corner.
    let world = World::new(box_scene(&[([110.0, 110.0, 30.0], [8.0, 8.0, 30.0])]));
    let cfg = ExpertConfig::default();
    let corners = [Vector3::new(100.0, 98.0, 10.0), Vector3::new(121.0, 98.0, 10.0), Vector3::new(121.0, 125.0, 10.0)];
    let traj = smooth_path(&world, &corners, &[], 0.3, &cfg).unwrap();
    let o = obstacles(&world);
    let n = 2000;
    for k in 0..=n {
        let p = traj.position(traj.duration() * k as f64 / n as f64);
        assert!(o.point_is_free(&p, cfg.check_clearance_m - 1e-3), "{p:?}");
    }
    assert!((traj.end() - corners[2]).norm() < 1e-6);
}

#[test]
fn an_enclosed_target_has_no_path() {
    let walls = ENCLOSURE;
    let world = World::new(scene_with_target(&walls, [300.0, 300.0]));
    let cfg = ExpertConfig::default();
    let grid = OccupancyGrid::from_world(&world, &cfg).unwrap();
    let target = world.scene().instance(TARGET).unwrap();
    let viewpoint = choose_viewpoint(&world, &grid, target, &cfg).expect("there is room inside the box");
    let clock = Instant::now();
    let err = find_path(&grid, &Vector3::new(200.0, 200.0, 20.0), &v(viewpoint), &cfg).unwrap_err();
    assert!(matches!(err, ExpertError::NoPath { .. }), "{err}");
    let err = ExpertPlanner::new(&world, &grid, cfg).plan_episode_path([200.0, 200.0, 0.5], TARGET).unwrap_err();
    assert!(matches!(err, ExpertError::NoPath { .. }), "{err}");
    assert_eq!(err.reason(), "no_path");
    assert!(err.to_string().contains("connected"), "{err}");
    assert!(clock.elapsed().as_secs_f64() < 1.0, "reported without searching");
    let err = ExpertPlanner::new(&world, &grid, ExpertConfig::default()).plan_episode_path([200.0, 200.0, 0.5], 7).unwrap_err();
    assert!(matches!(err, ExpertError::UnknownTarget { id: 7, .. }));
}

#[test]
fn an_air_start_is_used_as_is_and_the_cruise_floor_holds() {
    let world = World::new(scene_with_target(&[], [400.0, 100.0]));
    let cfg = ExpertConfig { min_cruise_altitude_m: Some(30.0), ..ExpertConfig::default() };
    let grid = OccupancyGrid::from_world(&world, &cfg).unwrap();
    let planner = ExpertPlanner::new(&world, &grid, cfg.clone());
    let start = [100.0, 100.0, 11.0];
    let expert = planner.plan_reference(start, TARGET).unwrap();
    assert_eq!(expert.corners[0], start);
    assert!(expert.corners[1][0] > start[0] + 1.0, "no take-off from an air start: {:?}", expert.corners);
    // Away from the terminals the path keeps to the floor (voxel centres at 31 m and up).
    let far = |p: &Vec3| (p[0] - start[0]).abs() > cfg.terminal_radius_m + 5.0 && (p[0] - 400.0).abs() > cfg.terminal_radius_m + 5.0;
    assert!(expert.corners.iter().filter(|p| far(p)).all(|p| p[2] >= 30.0), "{:?}", expert.corners);
    assert!(expert.path.iter().filter(|p| far(p)).all(|p| p[2] >= 29.0), "{:?} {:?}", expert.corners, expert.path.iter().filter(|p| far(p) && p[2] < 29.0).collect::<Vec<_>>());
    let low = ExpertPlanner::new(&world, &grid, ExpertConfig::default()).plan_reference(start, TARGET).unwrap();
    assert!(low.length_m < expert.length_m, "the floor costs a detour");
}

#[test]
fn planner_and_grid_are_shareable_across_threads() {
    fn sync<T: Sync + Send>() {}
    sync::<OccupancyGrid>();
    sync::<ExpertPlanner<'static>>();
    sync::<ExpertPath>();
}

#[test]
fn a_blocked_take_off_is_reported() {
    // A slab 3 m above the start covers it: no free voxel straight up or within 6 m.
    let world = World::new(scene_with_target(&[([100.0, 100.0, 3.5], [30.0, 30.0, 0.5])], [300.0, 300.0]));
    let grid = OccupancyGrid::from_world(&world, &ExpertConfig::default()).unwrap();
    let err = ExpertPlanner::new(&world, &grid, ExpertConfig::default()).plan_episode_path([100.0, 100.0, 0.5], TARGET).unwrap_err();
    assert!(matches!(err, ExpertError::StartBlocked { .. }), "{err}");
}

/// Open-ground starts 50-400 m from random objects of a scene.
fn random_pairs(world: &World, n: usize, seed: u64) -> Vec<(Vec3, u32)> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let objects: Vec<&Instance> = world.scene().objects().collect();
    let [w, h] = world.scene().size;
    let o = obstacles(world);
    let mut pairs = Vec::new();
    while pairs.len() < n {
        let target = objects[rng.random_range(0..objects.len())];
        let t = Vector3::new(target.position[0] as f64, target.position[1] as f64, 0.0);
        let d = rng.random_range(50.0..400.0);
        let bearing: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let p = t + Vector3::new(bearing.cos(), bearing.sin(), 0.0) * d;
        if p.x < 10.0 || p.y < 10.0 || p.x > w as f64 - 10.0 || p.y > h as f64 - 10.0 {
            continue;
        }
        // Open ground: nothing above the spot, nothing within 2 m around it.
        if max_height_along(world, &p, &p) > 0.5 || !o.point_is_free(&Vector3::new(p.x, p.y, 2.5), 1.7) {
            continue;
        }
        pairs.push(([p.x, p.y, 0.5], target.id));
    }
    pairs
}

#[test]
fn most_episodes_on_a_generated_scene_succeed() {
    let world = World::new(generate_scene(0, &CityConfig::default()).unwrap());
    let cfg = ExpertConfig::default();
    let clock = Instant::now();
    let grid = OccupancyGrid::from_world(&world, &cfg).unwrap();
    let build = clock.elapsed().as_secs_f64();
    let planner = ExpertPlanner::new(&world, &grid, cfg.clone());
    let pairs = random_pairs(&world, 20, 3);
    // In parallel: the planner shares the grid and pools its flight worlds.
    use rayon::prelude::*;
    let results: Vec<_> = pairs.par_iter().map(|(start, target)| planner.plan_episode_path(*start, *target)).collect();
    let mut ok = 0;
    for ((start, target), result) in pairs.iter().zip(results) {
        match result {
            Ok(e) => {
                ok += 1;
                assert_eq!(e.path[0], *start);
                assert_eq!(*e.path.last().unwrap(), e.viewpoint);
                let object = Vector3::from(world.scene().instance(*target).unwrap().position.map(f64::from));
                assert!((v(e.viewpoint) - object).norm() <= cfg.viewpoint_max_distance_m + 1e-9);
                assert!(e.length_m >= (v(e.viewpoint) - v(*start)).norm() - 1e-6);
                let corners: Vec<_> = e.corners.iter().map(|c| v(*c)).collect();
                for p in &e.path {
                    let d = super::smooth::distance_to_polyline(&v(*p), &corners);
                    assert!(d <= cfg.max_deviation_m + 1e-6, "{p:?} strays {d} m");
                }
            }
            Err(e) => eprintln!("episode {start:?} -> {target}: {e}"),
        }
    }
    eprintln!("scene 0: grid {:.3} s, {ok}/{} episodes planned and flown", build, pairs.len());
    assert!(ok * 5 >= pairs.len() * 4, "only {ok} of {} succeeded", pairs.len());
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Timing figures; run with `cargo test --release -p openvln-benchmark expert_timing -- --ignored --nocapture`.
#[test]
#[ignore]
fn expert_timing() {
    let cfg = ExpertConfig::default();
    for id in [0u32, 20, 21] {
        let world = World::new(generate_scene(id, &CityConfig::default()).unwrap());
        let clock = Instant::now();
        let grid = OccupancyGrid::from_world(&world, &cfg).unwrap();
        let build = clock.elapsed().as_secs_f64();
        eprintln!(
            "scene {id}: grid {:?} built in {:.3} s, {:.1} % occupied, {} components",
            grid.dims(),
            build,
            100.0 * grid.occupied_count() as f64 / grid.dims().iter().product::<usize>() as f64,
            grid.component_count()
        );
        let planner = ExpertPlanner::new(&world, &grid, cfg.clone());
        let n = if id == 0 { 200 } else { 50 };
        let pairs = random_pairs(&world, n, 11 + id as u64);
        let (mut plan_s, mut fly_s, mut expansions, mut lengths) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let (mut pieces, mut flight_s, mut tracking) = (Vec::new(), Vec::new(), Vec::new());
        let mut failures = std::collections::BTreeMap::new();
        for (start, target) in &pairs {
            let clock = Instant::now();
            let planned = planner.plan_reference(*start, *target);
            plan_s.push(clock.elapsed().as_secs_f64());
            let plan = match planned {
                Ok(p) => p,
                Err(e) => {
                    *failures.entry(e.reason()).or_insert(0) += 1;
                    continue;
                }
            };
            expansions.push(plan.expansions as f64);
            pieces.push(plan.trajectory.pieces().len() as f64);
            lengths.push(plan.length_m);
            let clock = Instant::now();
            let flown = planner.verify(&plan.trajectory);
            fly_s.push(clock.elapsed().as_secs_f64());
            match flown {
                Ok(f) => {
                    flight_s.push(f.duration_s);
                    tracking.push(f.max_tracking_error_m);
                }
                Err(e) => {
                    eprintln!("  rejected: {e}");
                    *failures.entry(e.reason()).or_insert(0) += 1;
                }
            }
        }
        for v in [&mut plan_s, &mut fly_s, &mut expansions, &mut lengths] {
            v.sort_by(f64::total_cmp);
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        eprintln!(
            "  {} episodes: planning mean {:.2} ms p95 {:.2} ms max {:.2} ms; flight check mean {:.1} ms p95 {:.1} ms; \
             expansions mean {:.0} p95 {:.0}; path length mean {:.0} m; pieces mean {:.2}; simulated flight mean {:.0} s; \
             max tracking error mean {:.2} m worst {:.2} m; failures {failures:?}",
            pairs.len(),
            1e3 * mean(&plan_s),
            1e3 * percentile(&plan_s, 0.95),
            1e3 * plan_s.last().copied().unwrap_or(0.0),
            1e3 * mean(&fly_s),
            1e3 * percentile(&fly_s, 0.95),
            mean(&expansions),
            percentile(&expansions, 0.95),
            mean(&lengths),
            mean(&pieces),
            mean(&flight_s),
            mean(&tracking),
            tracking.iter().copied().fold(0.0, f64::max),
        );
    }
}
