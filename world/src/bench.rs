//! `openvln bench sim`: ray casts, rendering, physics and decision steps per second, measured on
//! one thread and on all cores in one run, for both camera backends side by side.

use std::time::Instant;

use nalgebra::Vector3;
use openvln_schemas::{AssistanceLevel, EpisodeSpec, Pose};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

use crate::camera::{Camera, CameraBackend, CameraConfig};
use crate::config::SimConfig;
use crate::env::{Env, SimError};
use crate::flight::{Airframe, Controller, Reference};
use crate::planner::Obstacles;
use crate::route::scripted_episode;
use crate::scripted::fly_scripted;
use crate::world::World;

/// One measured figure.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BenchRow {
    pub what: String,
    pub threads: usize,
    pub value: f64,
    pub unit: &'static str,
}

#[derive(Debug, Clone)]
pub struct BenchOptions {
    pub scene: u32,
    /// Camera poses per rendering measurement.
    pub poses: usize,
    /// Scripted episodes per decision-step measurement (per thread count).
    pub episodes: usize,
    pub physics_steps: usize,
}

impl Default for BenchOptions {
    fn default() -> Self {
        Self {
            scene: 0,
            poses: 200,
            episodes: 4,
            physics_steps: 20_000,
        }
    }
}

/// A rayon pool of `threads` threads (measurements install their work in one).
pub fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool")
}

/// Draws allowed per wanted pose: most of a city is open air, so running out means the scene is
/// solid, not unlucky.
const DRAWS_PER_POSE: usize = 1000;

/// `n` free camera poses spread over the scene at heights in `altitude`, level, facing anywhere
/// (seeded; the camera benches and the backends' same-pixels test fly them).
pub fn free_poses(
    world: &World,
    n: usize,
    altitude: std::ops::Range<f64>,
    seed: u64,
) -> Result<Vec<Pose>, SimError> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let [w, h] = world.scene().size;
    let obstacles = Obstacles {
        world,
        uav: None,
        pad: None,
        radius: 0.3,
    };
    let mut poses = Vec::with_capacity(n);
    let budget = n.saturating_mul(DRAWS_PER_POSE);
    let mut draws = 0;
    while poses.len() < n {
        if draws == budget {
            return Err(SimError::GaveUp {
                what: format!(
                    "camera pose sampling (found {} of {n} free poses)",
                    poses.len()
                ),
                tries: draws as u64,
                budget: format!("{DRAWS_PER_POSE} draws per pose"),
            });
        }
        draws += 1;
        let p = Vector3::new(
            rng.random_range(0.0..w as f64),
            rng.random_range(0.0..h as f64),
            rng.random_range(altitude.clone()),
        );
        if obstacles.point_is_free(&p, 1.0) {
            poses.push(Pose::level(
                p.into(),
                rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            ));
        }
    }
    Ok(poses)
}

/// Bare queries: the renderer's rays cast the way it casts them (tiles for the fast tracer, one
/// query per ray for rapier), nothing shaded.
fn bare_ray_casts(world: &World, camera: &Camera, poses: &[Pose]) -> (f64, usize) {
    let start = Instant::now();
    let mut total = 0usize;
    for p in poses {
        let hits = camera.trace_views(world, p, &openvln_schemas::CameraView::ALL, None);
        total += hits.iter().map(Vec::len).sum::<usize>();
        std::hint::black_box(hits);
    }
    (start.elapsed().as_secs_f64(), total)
}

fn render_all(world: &World, camera: &Camera, poses: &[Pose]) -> f64 {
    let start = Instant::now();
    for p in poses {
        std::hint::black_box(camera.render(world, p, None));
    }
    start.elapsed().as_secs_f64()
}

fn scripted_episodes(world: &World, n: usize) -> Vec<EpisodeSpec> {
    let objects: Vec<_> = world.scene().objects().collect();
    (0..)
        .map(|k: usize| scripted_episode(world, objects[(k * 37) % objects.len()], 120.0, k as u64))
        .take(n * 8)
        .flatten()
        .take(n)
        .collect()
}

/// Flies scripted episodes to the end; returns (decision steps, seconds).
fn fly(
    config: &SimConfig,
    world_scene: &crate::scene::Scene,
    episodes: &[EpisodeSpec],
) -> (usize, f64) {
    let mut env = Env::with_scene(config.clone(), world_scene.clone()).expect("valid config");
    let start = Instant::now();
    let steps = episodes
        .iter()
        .map(|spec| {
            let r = fly_scripted(&mut env, spec.clone(), AssistanceLevel::L1, |_, _| {
                Ok::<_, SimError>(())
            });
            r.expect("scripted episode is valid").steps as usize
        })
        .sum();
    (steps, start.elapsed().as_secs_f64())
}

/// Both backends, rapier first (the ratios divide by it).
const BACKENDS: [CameraBackend; 2] = [CameraBackend::Rapier, CameraBackend::Fast];

fn backend_name(backend: CameraBackend) -> &'static str {
    match backend {
        CameraBackend::Rapier => "rapier",
        CameraBackend::Fast => "fast",
    }
}

/// Runs every measurement; `progress` is told what is being measured.
pub fn run(
    options: &BenchOptions,
    mut progress: impl FnMut(&str),
) -> Result<Vec<BenchRow>, SimError> {
    let config = SimConfig::default();
    let scene = crate::city::generate_scene(options.scene, &config.city)?;
    let world = World::new(scene.clone());
    let poses = free_poses(&world, options.poses, 10.0..60.0, 7)?;
    let all = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut threads = vec![1];
    if all > 1 {
        threads.push(all);
    }
    let mut rows = Vec::new();
    progress("building the fast tracer");
    let start = Instant::now();
    let built = World::new(scene.clone());
    let (primitives, cells, entries) = built.tracer().size();
    rows.push(BenchRow {
        what: format!(
            "fast tracer build (scene {}: {primitives} primitives, {cells} cells, {entries} entries)",
            options.scene
        ),
        threads: 1,
        value: start.elapsed().as_secs_f64() * 1e3,
        unit: "ms",
    });
    drop(built);
    for &size in &[64u32, 128] {
        for &t in &threads {
            progress(&format!("rendering {size}x{size} on {t} thread(s)"));
            let label = format!("{size}x{size}");
            // Interleaved and best of three, so a burst of load elsewhere does not skew the ratios.
            let mut bare = [f64::INFINITY; 2];
            let mut render = [f64::INFINITY; 2];
            let mut rays = 0;
            let workers = pool(t);
            for _ in 0..3 {
                for (k, backend) in BACKENDS.into_iter().enumerate() {
                    let camera = Camera::new(CameraConfig {
                        width: size,
                        height: size,
                        backend,
                        ..config.camera.clone()
                    })?;
                    let (b, n) = workers.install(|| bare_ray_casts(&world, &camera, &poses));
                    bare[k] = bare[k].min(b);
                    rays = n;
                    render[k] =
                        render[k].min(workers.install(|| render_all(&world, &camera, &poses)));
                }
            }
            for (k, backend) in BACKENDS.into_iter().enumerate() {
                let name = backend_name(backend);
                rows.push(BenchRow {
                    what: format!("raw {name} ray casts ({label} rays)"),
                    threads: t,
                    value: rays as f64 / bare[k],
                    unit: "rays/s",
                });
                rows.push(BenchRow {
                    what: format!("observations, 5 views RGB-D {label}, {name}"),
                    threads: t,
                    value: poses.len() as f64 / render[k],
                    unit: "obs/s",
                });
                rows.push(BenchRow {
                    what: format!("rendering / bare queries ({label}, {name})"),
                    threads: t,
                    value: render[k] / bare[k],
                    unit: "ratio",
                });
            }
            rows.push(BenchRow {
                what: format!("fast / rapier rays per second ({label})"),
                threads: t,
                value: bare[0] / bare[1],
                unit: "ratio",
            });
        }
    }

    progress("physics steps");
    let mut phys_world = World::new(scene.clone());
    let uav = Airframe::spawn(&mut phys_world, &config.airframe, &poses[0]);
    let controller = Controller::new(config.airframe.clone(), config.controller.clone());
    let hold = Reference::hold(poses[0].position_vector(), 0.0);
    let start = Instant::now();
    for _ in 0..options.physics_steps {
        let k = uav.kinematics(&phys_world);
        uav.apply(&mut phys_world, &controller.wrench(&hold, &k));
        phys_world.physics.step();
    }
    rows.push(BenchRow {
        what: "physics steps (UAV + controller, 1/60 s)".into(),
        threads: 1,
        value: options.physics_steps as f64 / start.elapsed().as_secs_f64(),
        unit: "steps/s",
    });

    let episodes = scripted_episodes(&world, options.episodes * all.max(1));
    for backend in BACKENDS {
        let mut config = config.clone();
        config.camera.backend = backend;
        for &t in &threads {
            progress(&format!(
                "scripted flight on {t} thread(s), {}",
                backend_name(backend)
            ));
            let (steps, secs) = if t == 1 {
                pool(1).install(|| {
                    fly(
                        &config,
                        &scene,
                        &episodes[..options.episodes.min(episodes.len())],
                    )
                })
            } else {
                // One environment per core, each rendering on its own thread.
                let chunks: Vec<_> = episodes.chunks(episodes.len().div_ceil(t).max(1)).collect();
                let start = Instant::now();
                let steps: usize = pool(t).install(|| {
                    chunks
                        .par_iter()
                        .map(|c| pool(1).install(|| fly(&config, &scene, c).0))
                        .sum()
                });
                (steps, start.elapsed().as_secs_f64())
            };
            rows.push(BenchRow {
                what: format!(
                    "decision steps, scripted flight, 5x64x64 RGB-D, {}",
                    backend_name(backend)
                ),
                threads: t,
                value: steps as f64 / secs,
                unit: "steps/s",
            });
        }
    }
    Ok(rows)
}

/// The rows as a Markdown table.
pub fn markdown(rows: &[BenchRow]) -> String {
    let mut s = String::from("| measurement | threads | value | unit |\n|---|---:|---:|---|\n");
    for r in rows {
        let v = match r.unit {
            "ratio" => format!("{:.3}", r.value),
            "ms" => format!("{:.2}", r.value),
            _ => format!("{:.0}", r.value),
        };
        s.push_str(&format!(
            "| {} | {} | {} | {} |\n",
            r.what, r.threads, v, r.unit
        ));
    }
    s
}
