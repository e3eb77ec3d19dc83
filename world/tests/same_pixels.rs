//! The fast tracer and rapier render the same pixels: a few hundred free poses in four scenes of
//! all three styles, five views each, both backends, compared pixel by pixel.
//!
//! - Instance ids are identical except where a ray grazes an edge: those pixels are counted, each
//!   is checked to be at an edge (tilting the ray by 0.1 or 0.3 mrad makes rapier see the fast
//!   tracer's answer), and their number is bounded.
//! - Where two primitives of one instance are hit at exactly the same distance (coplanar faces),
//!   the backends may report different ones, so different colours: each such tie is checked to be
//!   one, counted and bounded.
//! - Where the ids agree, depth agrees within 1e-4 m on boxes and balls (the fast tracer repeats
//!   parry's arithmetic there, so the bits agree), and RGB is identical wherever depth is.
//!   Cylinders and cones are solved in closed form here but by GJK iteration in parry, which is
//!   off by up to 1% of the distance on cones (`tracer::solid`'s tests check ours against an
//!   exact reference): those pixels are counted, bounded, and their colour differences counted.
//! - The pad and a second UAV (things that move) are seen the same way.

use nalgebra::Vector3;
use openvln_schemas::{CameraView, Pose};
use openvln_world::bench::free_poses;
use openvln_world::camera::{Camera, CameraBackend, CameraConfig, Rendered, query_pipeline};
use openvln_world::city::generate_scene;
use openvln_world::config::SimConfig;
use openvln_world::flight::Airframe;
use openvln_world::scene::SKY_INSTANCE;
use openvln_world::world::World;
use rapier3d::glamx::Quat;
use rapier3d::parry::shape::TypedShape;
use rapier3d::prelude::{ColliderHandle, Ray, RigidBodyHandle};

const DEPTH_TOLERANCE_M: f32 = 1e-4;

#[derive(Debug, Default)]
struct Tally {
    pixels: usize,
    /// Pixels whose instance ids differ (all at edges).
    grazing: usize,
    /// Pixels where two primitives of one instance are hit at the same distance, each backend
    /// reporting another one (so another colour).
    ties: usize,
    /// Pixels of boxes and balls, same id, whose depths differ in any bit (within 1e-4 m).
    flat_depth_not_bitwise: usize,
    flat_max_depth_diff: f32,
    /// Pixels of cylinders and cones, same id, whose depths differ by more than 1e-4 m (parry's
    /// GJK error: ours is checked to be where the ray enters), the largest difference, and how
    /// many of those differ in colour.
    round_beyond_tolerance: usize,
    round_max_depth_diff: f32,
    round_rgb_differs: usize,
}

impl Tally {
    fn add(&mut self, t: &Tally) {
        self.pixels += t.pixels;
        self.grazing += t.grazing;
        self.ties += t.ties;
        self.flat_depth_not_bitwise += t.flat_depth_not_bitwise;
        self.flat_max_depth_diff = self.flat_max_depth_diff.max(t.flat_max_depth_diff);
        self.round_beyond_tolerance += t.round_beyond_tolerance;
        self.round_max_depth_diff = self.round_max_depth_diff.max(t.round_max_depth_diff);
        self.round_rgb_differs += t.round_rgb_differs;
    }
}

/// The colliders each backend hits along the ray (fast, rapier).
fn colliders_hit(
    world: &World,
    ray: &Ray,
    range: f32,
    exclude: Option<RigidBodyHandle>,
) -> (Option<ColliderHandle>, Option<ColliderHandle>) {
    let fast = world.trace(ray, range, &world.moving_colliders(exclude));
    let rapier = query_pipeline(world, exclude).cast_ray(ray, range, true);
    (fast.map(|h| h.0), rapier.map(|h| h.0))
}

/// Whether the ray enters collider `h` at distance `t`, checked independently of the tracer. A
/// cylinder or cone: the point there lies on its surface (within 1 mm) and the point 2 mm before
/// it is outside, in the collider's own frame (rapier's: axis along y, a cone's apex at +y).
/// Anything else: parry's cast on that collider alone gives `t`.
fn hit_is_exact(world: &World, h: ColliderHandle, ray: &Ray, t: f32) -> bool {
    let co = &world.physics.colliders[h];
    let (radius, half) = match co.shape().as_typed_shape() {
        TypedShape::Cylinder(c) => (c.radius as f64, c.half_height as f64),
        TypedShape::Cone(c) => (c.radius as f64, c.half_height as f64),
        _ => return co.shape().cast_ray(co.position(), ray, f32::MAX, true) == Some(t),
    };
    let cone = matches!(co.shape().as_typed_shape(), TypedShape::Cone(_));
    // Signed distance-like measure: negative inside, positive outside (metres, roughly).
    let outside = |t: f32| {
        let q = co
            .position()
            .inverse_transform_point(ray.origin + ray.dir * t)
            .as_dvec3();
        let r = if cone {
            radius * (half - q.y) / (2.0 * half)
        } else {
            radius
        };
        ((q.x * q.x + q.z * q.z).sqrt() - r).max(q.y.abs() - half)
    };
    outside(t).abs() < 1e-3 && outside(t - 2e-3) > 0.0
}

/// Whether either backend's hit along the ray is a cylinder or a cone.
fn hits_round(world: &World, ray: &Ray, range: f32, exclude: Option<RigidBodyHandle>) -> bool {
    let (fast, rapier) = colliders_hit(world, ray, range, exclude);
    [fast, rapier].into_iter().flatten().any(|h| {
        matches!(
            world.physics.colliders[h].shape().as_typed_shape(),
            TypedShape::Cylinder(_) | TypedShape::Cone(_)
        )
    })
}

/// Whether rapier, with the ray tilted by 0.1 or 0.3 mrad one way or another, sees `instance`.
fn rapier_sees_nearby(
    world: &World,
    ray: &Ray,
    range: f32,
    instance: u32,
    exclude: Option<RigidBodyHandle>,
) -> bool {
    let q = query_pipeline(world, exclude);
    let across = ray.dir.any_orthonormal_vector();
    let axes = [across, ray.dir.cross(across)];
    axes.iter()
        .flat_map(|axis| {
            [1e-4f32, -1e-4, 3e-4, -3e-4].map(|angle| Quat::from_axis_angle(*axis, angle))
        })
        .any(|tilt| {
            let seen = q.cast_ray(&Ray::new(ray.origin, tilt * ray.dir), range, true);
            seen.and_then(|(h, _)| world.instance_of(h))
                .unwrap_or(SKY_INSTANCE)
                == instance
        })
}

fn compare(
    world: &World,
    camera: &Camera,
    pose: &Pose,
    a: &Rendered,
    b: &Rendered,
    exclude: Option<RigidBodyHandle>,
    t: &mut Tally,
) {
    let range = camera.config().max_range_m as f32;
    for (k, view) in CameraView::ALL.iter().enumerate() {
        let (fa, fb) = (&a.frames[k], &b.frames[k]);
        let (ia, ib) = (&a.instances[k].ids, &b.instances[k].ids);
        for (p, ray) in camera.world_rays(pose, *view).enumerate() {
            t.pixels += 1;
            if ia[p] != ib[p] {
                t.grazing += 1;
                assert!(
                    rapier_sees_nearby(world, &ray, range, ia[p], exclude),
                    "{view:?} pixel {p} from {pose:?}: fast sees {} at {} m, rapier {} at {} m, and no nearby ray of rapier's agrees",
                    ia[p],
                    fa.depth[p],
                    ib[p],
                    fb.depth[p]
                );
                continue;
            }
            let diff = (fa.depth[p] - fb.depth[p]).abs();
            let (ca, cb) = (&fa.rgb[3 * p..3 * p + 3], &fb.rgb[3 * p..3 * p + 3]);
            if diff == 0.0 {
                if ca != cb {
                    // Two primitives of one instance at exactly the same distance (where parts of
                    // a model meet): a tie, which each backend breaks its own way.
                    let (fast, rapier) = colliders_hit(world, &ray, range, exclude);
                    assert_ne!(
                        fast, rapier,
                        "{view:?} pixel {p} from {pose:?}: same hit, different colour"
                    );
                    assert!(
                        [fast, rapier].into_iter().flatten().all(|h| hit_is_exact(
                            world,
                            h,
                            &ray,
                            fa.depth[p]
                        )),
                        "{view:?} pixel {p} from {pose:?}: not a tie"
                    );
                    t.ties += 1;
                }
            } else if hits_round(world, &ray, range, exclude) {
                t.round_max_depth_diff = t.round_max_depth_diff.max(diff);
                if diff > DEPTH_TOLERANCE_M {
                    t.round_beyond_tolerance += 1;
                    t.round_rgb_differs += (ca != cb) as usize;
                    let (fast, _) = colliders_hit(world, &ray, range, exclude);
                    assert!(
                        fast.is_some_and(|h| hit_is_exact(world, h, &ray, fa.depth[p])),
                        "{view:?} pixel {p} from {pose:?}: the fast tracer's hit at {} m (rapier {} m) is not where the ray enters its solid",
                        fa.depth[p],
                        fb.depth[p]
                    );
                }
            } else {
                t.flat_depth_not_bitwise += 1;
                t.flat_max_depth_diff = t.flat_max_depth_diff.max(diff);
                assert!(
                    diff <= DEPTH_TOLERANCE_M,
                    "{view:?} pixel {p} from {pose:?} (instance {}): depth {} vs rapier {}",
                    ia[p],
                    fa.depth[p],
                    fb.depth[p]
                );
            }
        }
    }
}

#[test]
fn fast_tracer_renders_rapiers_pixels() {
    let config = SimConfig::default();
    let fast = Camera::new(CameraConfig {
        backend: CameraBackend::Fast,
        ..CameraConfig::default()
    })
    .unwrap();
    let rapier = Camera::new(CameraConfig {
        backend: CameraBackend::Rapier,
        ..CameraConfig::default()
    })
    .unwrap();
    let mut total = Tally::default();
    let mut poses_rendered = 0;
    // Two training maps, the harbour and the park town.
    for (scene_id, n) in [(0u32, 80usize), (7, 60), (20, 60), (21, 60)] {
        let mut world = World::new(generate_scene(scene_id, &config.city).unwrap());
        let poses = free_poses(&world, n, 3.0..80.0, u64::from(scene_id) + 1).unwrap();
        let mut t = Tally::default();
        // Both backends render the pose; the pixels are compared.
        let check = |world: &World, pose: &Pose, exclude, t: &mut Tally| {
            let (a, b) = (
                fast.render(world, pose, exclude),
                rapier.render(world, pose, exclude),
            );
            compare(world, &fast, pose, &a, &b, exclude, t);
        };
        for pose in &poses {
            check(&world, pose, None, &mut t);
        }
        // Things that move: a pad under the first pose, a second UAV 6 m ahead of the next,
        // seen by a UAV that is itself excluded from its own views.
        let p = poses[0].position_vector();
        // On the surface below, as episodes place it.
        let top = p.z - world.clearance_below(&p, 200.0, None) + 0.2;
        world.place_pad(Vector3::new(p.x, p.y, top));
        let own = Airframe::spawn(&mut world, &config.airframe, &poses[1]);
        let q = poses[2].position_vector();
        let ahead = Pose::level(
            [
                q.x + 6.0 * poses[2].yaw.cos(),
                q.y + 6.0 * poses[2].yaw.sin(),
                q.z,
            ],
            0.0,
        );
        let other = Airframe::spawn(&mut world, &config.airframe, &ahead);
        world.physics.step();
        for (pose, exclude) in [
            (&poses[0], Some(own.body)),
            (&poses[2], Some(own.body)),
            (&poses[1], Some(own.body)),
            (&poses[1], None),
        ] {
            check(&world, pose, exclude, &mut t);
        }
        let (_, ids) = fast.render_view(
            &world,
            &Pose::level([p.x, p.y, top + 5.0], 0.0),
            CameraView::Down,
            Some(other.body),
        );
        assert!(
            ids.ids.contains(&openvln_world::world::PAD_INSTANCE),
            "the pad shows in the down view"
        );
        eprintln!("scene {scene_id}: {t:?}");
        poses_rendered += poses.len() + 4;
        total.add(&t);
    }
    eprintln!("{poses_rendered} poses, all scenes: {total:?}");
    assert_eq!(total.pixels, poses_rendered * 5 * 64 * 64);
    // Edges are rare: at most 1 pixel in 10,000. Ties are coplanar faces of one model (the park
    // town's houses have most), where either answer is right: at most 1 in 1,000.
    assert!(total.grazing * 10_000 <= total.pixels, "{total:?}");
    assert!(total.ties * 1_000 <= total.pixels, "{total:?}");
    // Round solids are a small part of any view: rapier's GJK error shows on few pixels.
    assert!(
        total.round_beyond_tolerance * 100 <= total.pixels,
        "{total:?}"
    );
}
