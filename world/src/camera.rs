//! The UAV's five RGB-D cameras, rendered by ray casting: through the fast tracer of the city
//! ([`crate::tracer`], the default) or through rapier's query pipeline (`camera.backend`).
//!
//! Each pixel casts one ray (solid, up to the camera range) and shades the hit from
//! the primitive it belongs to: albedo, a window pattern on building walls, one directional sun
//! plus ambient light, and exponential distance fog; misses show a sky gradient. Depth is the
//! distance along the ray in metres (AirSim's DepthPerspective), clipped at the range.
//! Bands of rows of all five views are rendered in parallel with rayon.

use nalgebra::{UnitQuaternion, Vector3};
use openvln_schemas::{CameraFrame, CameraView, InstanceFrame, Pose};
use rapier3d::glamx::{Mat3, Vec3};
use rapier3d::prelude::*;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::flight::glam_quat;
use crate::scene::SKY_INSTANCE;
use crate::settings::{Interval, SettingError, check, check_int};
use crate::tracer::Candidates;
use crate::world::{SurfaceTag, World, glam_vec, surface_normal};

/// Camera settings. Defaults follow TravelUAV's cameras at a lower resolution; ranges are
/// documented per field.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// Image width in pixels. Default 64 (256 is supported); range 1..=2048.
    pub width: u32,
    /// Image height in pixels. Default 64; range 1..=2048.
    pub height: u32,
    /// Horizontal field of view in degrees (the vertical one follows the aspect). Default 90;
    /// range (0, 170): the projection diverges at 180.
    pub hfov_deg: f64,
    /// Depth range in metres: farther hits read as this value and as sky. Default 100; range
    /// (0, 10000].
    pub max_range_m: f64,
    /// Distance at which fog hides half of a surface's colour, metres. Default 250; range
    /// (0, 100000]. Fog grows as `d / (d + fog_distance)`, which is cheaper than an exponential
    /// and looks the same here.
    pub fog_distance_m: f64,
    /// Which ray tracer renders. Default `"fast"`: [`crate::tracer`] over the city's primitives,
    /// about 4x rapier's rays per second and the same pixels (see `world/tests/same_pixels.rs`);
    /// `"rapier"`: rapier's query pipeline, kept so any doubt about the fast one can be checked.
    pub backend: CameraBackend,
}

/// The ray tracer behind the cameras.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum CameraBackend {
    /// [`crate::tracer::FastTracer`] for the scene, parry for the pad and other UAVs.
    #[default]
    Fast,
    /// rapier's `QueryPipeline::cast_ray`.
    Rapier,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            width: 64,
            height: 64,
            hfov_deg: 90.0,
            max_range_m: 100.0,
            fog_distance_m: 250.0,
            backend: CameraBackend::default(),
        }
    }
}

/// Largest image side, pixels: five 2048 x 2048 views already take seconds per observation.
pub const MAX_SIDE: u32 = 2048;

#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum CameraError {
    #[error(transparent)]
    Setting(#[from] SettingError),
}

impl CameraConfig {
    /// Checks every field against its documented range.
    pub fn validate(&self) -> Result<(), CameraError> {
        check_int("camera.width", self.width, 1..=MAX_SIDE)?;
        check_int("camera.height", self.height, 1..=MAX_SIDE)?;
        check(
            "camera.hfov_deg",
            self.hfov_deg,
            Interval::open(0.0, 170.0).unit("degrees"),
        )?;
        check(
            "camera.max_range_m",
            self.max_range_m,
            Interval::above(0.0, 10_000.0).unit("m"),
        )?;
        check(
            "camera.fog_distance_m",
            self.fog_distance_m,
            Interval::above(0.0, 100_000.0).unit("m"),
        )?;
        Ok(())
    }
}

/// Orientation of each camera relative to the UAV's heading frame (FLU).
pub fn view_rotation(view: CameraView) -> UnitQuaternion<f64> {
    use std::f64::consts::{FRAC_PI_2, PI};
    match view {
        CameraView::Front => UnitQuaternion::identity(),
        CameraView::Left => UnitQuaternion::from_euler_angles(0.0, 0.0, FRAC_PI_2),
        CameraView::Right => UnitQuaternion::from_euler_angles(0.0, 0.0, -FRAC_PI_2),
        CameraView::Rear => UnitQuaternion::from_euler_angles(0.0, 0.0, PI),
        // Pitched nose-down; the top of the image points forward.
        CameraView::Down => UnitQuaternion::from_euler_angles(0.0, FRAC_PI_2, 0.0),
    }
}

/// Side of the square pixel tiles the fast tracer culls for, and height of the bands of rows
/// rendered as one parallel task.
const TILE: usize = 8;

/// Precomputed per-pixel ray directions in the camera frame.
pub struct Camera {
    config: CameraConfig,
    rays: Vec<Vec3>,
    /// Sky colour per pixel of the horizontal views: cameras follow yaw only, so a pixel's ray
    /// elevation, and with it the sky gradient, never changes. (The down view never sees sky.)
    sky: Vec<[u8; 3]>,
    fog: FogTable,
}

/// Fog fraction `d / (d + fog_distance)` tabulated over the depth range (a division per pixel
/// was a measurable share of the shading cost).
struct FogTable {
    scale: f32,
    /// Fog fraction in 1/256ths, so blending stays in integers.
    values: [u16; FOG_STEPS + 1],
}

const FOG_STEPS: usize = 256;

impl FogTable {
    fn new(range: f32, fog_distance: f32) -> Self {
        let values = std::array::from_fn(|i| {
            let d = range * i as f32 / FOG_STEPS as f32;
            (256.0 * d / (d + fog_distance)).round() as u16
        });
        Self {
            scale: FOG_STEPS as f32 / range,
            values,
        }
    }

    #[inline]
    fn at(&self, d: f32) -> u16 {
        self.values[((d * self.scale) as usize).min(FOG_STEPS)]
    }
}

/// Unit vector towards the sun.
const SUN: [f32; 3] = [0.4212, 0.2808, 0.8625];
const SKY_HORIZON: [f32; 3] = [205.0, 218.0, 232.0];
const SKY_ZENITH: [f32; 3] = [105.0, 150.0, 215.0];
const SKY_HORIZON_U8: [u8; 3] = [205, 218, 232];

impl Camera {
    pub fn new(config: CameraConfig) -> Result<Self, CameraError> {
        config.validate()?;
        let (w, h) = (config.width as usize, config.height as usize);
        let tan_h = (config.hfov_deg.to_radians() / 2.0).tan();
        let tan_v = tan_h * h as f64 / w as f64;
        let mut rays = Vec::with_capacity(w * h);
        for v in 0..h {
            for u in 0..w {
                let left = -((2.0 * (u as f64 + 0.5) / w as f64) - 1.0) * tan_h;
                let up = -((2.0 * (v as f64 + 0.5) / h as f64) - 1.0) * tan_v;
                rays.push(glam_vec(&Vector3::new(1.0, left, up).normalize()));
            }
        }
        let fog = FogTable::new(config.max_range_m as f32, config.fog_distance_m as f32);
        let sky = rays.iter().map(|d| sky(*d)).collect();
        Ok(Self {
            config,
            rays,
            sky,
            fog,
        })
    }

    pub fn config(&self) -> &CameraConfig {
        &self.config
    }

    /// Camera-to-world rotation of one view from the UAV at `pose` (cameras follow yaw only).
    fn view_matrix(&self, pose: &Pose, view: CameraView) -> Mat3 {
        Mat3::from_quat(glam_quat(
            &(UnitQuaternion::from_euler_angles(0.0, 0.0, pose.yaw) * view_rotation(view)),
        ))
    }

    /// World-frame rays of one view from the UAV at `pose`, row-major.
    pub fn world_rays(&self, pose: &Pose, view: CameraView) -> impl Iterator<Item = Ray> + '_ {
        let rot = self.view_matrix(pose, view);
        let origin = glam_vec(&pose.position_vector());
        self.rays.iter().map(move |d| Ray::new(origin, rot * *d))
    }

    /// Renders all five views from `pose`, ignoring the colliders of `exclude` (the UAV itself).
    /// The rows of all views form one parallel job, so short views do not leave cores idle.
    pub fn render(&self, world: &World, pose: &Pose, exclude: Option<RigidBodyHandle>) -> Rendered {
        self.render_views(world, pose, &CameraView::ALL, exclude)
    }

    pub fn render_view(
        &self,
        world: &World,
        pose: &Pose,
        view: CameraView,
        exclude: Option<RigidBodyHandle>,
    ) -> (CameraFrame, InstanceFrame) {
        let mut r = self.render_views(world, pose, &[view], exclude);
        match (r.frames.pop(), r.instances.pop()) {
            (Some(frame), Some(ids)) => (frame, ids),
            _ => unreachable!("one view requested, one rendered"),
        }
    }

    pub fn render_views(
        &self,
        world: &World,
        pose: &Pose,
        views: &[CameraView],
        exclude: Option<RigidBodyHandle>,
    ) -> Rendered {
        let (w, h) = (self.config.width as usize, self.config.height as usize);
        let range = self.config.max_range_m as f32;
        let fog = &self.fog;
        let mut frames: Vec<CameraFrame> = views
            .iter()
            .map(|&view| CameraFrame {
                view,
                width: w as u32,
                height: h as u32,
                rgb: vec![0; w * h * 3],
                depth: vec![0.0; w * h],
            })
            .collect();
        let mut instances: Vec<InstanceFrame> = views
            .iter()
            .map(|&view| InstanceFrame {
                view,
                width: w as u32,
                height: h as u32,
                ids: vec![0; w * h],
            })
            .collect();
        let shared = self.prepare(world, pose, views, exclude);
        // Bands of TILE rows of every view, written in place.
        let bands: Vec<_> = frames
            .iter_mut()
            .zip(instances.iter_mut())
            .enumerate()
            .flat_map(|(v, (f, ids))| {
                f.rgb
                    .chunks_mut(w * 3 * TILE)
                    .zip(f.depth.chunks_mut(w * TILE))
                    .zip(ids.ids.chunks_mut(w * TILE))
                    .enumerate()
                    .map(move |(b, ((rgb, depth), inst))| (v, b * TILE, rgb, depth, inst))
            })
            .collect();
        bands.into_par_iter().for_each(|(v, y0, rgb, depth, inst)| {
            // Two passes over the band: all ray casts first, then all shading, so neither
            // loop's branches and caches are disturbed by the other's.
            let (rays, hits) = self.trace_band(world, &shared, v, y0, depth.len() / w);
            let skies = &self.sky[y0 * w..y0 * w + rays.len()];
            let down = views[v] == CameraView::Down;
            for (k, (ray, hit)) in rays.iter().zip(hits).enumerate() {
                let (colour, d, id) =
                    match hit.and_then(|(c, toi)| world.surface(c).map(|s| (s, toi))) {
                        Some(((collider, tag), toi)) => {
                            (shade(collider, tag, ray, toi, fog), toi, tag.instance)
                        }
                        None => (
                            if down { sky(ray.dir) } else { skies[k] },
                            range,
                            SKY_INSTANCE,
                        ),
                    };
                rgb[3 * k..3 * k + 3].copy_from_slice(&colour);
                depth[k] = d;
                inst[k] = id;
            }
        });
        Rendered { frames, instances }
    }

    /// Every pixel's ray of `views` from `pose`, cast as [`Camera::render_views`] casts them but
    /// not shaded: per view, row-major, the collider hit and its distance. (What `openvln bench
    /// sim` times as a backend's bare ray casts.)
    pub fn trace_views(
        &self,
        world: &World,
        pose: &Pose,
        views: &[CameraView],
        exclude: Option<RigidBodyHandle>,
    ) -> Vec<Vec<Hit>> {
        let (w, h) = (self.config.width as usize, self.config.height as usize);
        let shared = self.prepare(world, pose, views, exclude);
        let mut out = vec![vec![None; w * h]; views.len()];
        let bands: Vec<_> = out
            .iter_mut()
            .enumerate()
            .flat_map(|(v, hits)| {
                hits.chunks_mut(w * TILE)
                    .enumerate()
                    .map(move |(b, band)| (v, b * TILE, band))
            })
            .collect();
        bands.into_par_iter().for_each(|(v, y0, band)| {
            band.copy_from_slice(&self.trace_band(world, &shared, v, y0, band.len() / w).1);
        });
        out
    }

    /// What all bands of one render share: for the fast tracer, the colliders that move (with
    /// their boxes) and, per view, the primitives within range of the origin that the view can
    /// see.
    fn prepare<'w>(
        &self,
        world: &'w World,
        pose: &Pose,
        views: &[CameraView],
        exclude: Option<RigidBodyHandle>,
    ) -> Shared<'w> {
        let (w, h) = (self.config.width as usize, self.config.height as usize);
        let origin = glam_vec(&pose.position_vector());
        let range = self.config.max_range_m as f32;
        let rotations: Vec<Mat3> = views.iter().map(|&v| self.view_matrix(pose, v)).collect();
        let (moving, seen) = match self.config.backend {
            CameraBackend::Fast => {
                let near = world.tracer().candidates(origin, range);
                let seen = rotations
                    .iter()
                    .map(|rot| {
                        let dirs = [0, w - 1, w * (h - 1), w * h - 1].map(|k| *rot * self.rays[k]);
                        near.within(&[dirs[0], dirs[1], dirs[3], dirs[2]])
                    })
                    .collect();
                (world.moving_colliders(exclude), seen)
            }
            CameraBackend::Rapier => (Vec::new(), Vec::new()),
        };
        let moving_boxes = Candidates::of_boxes(
            origin,
            moving.iter().enumerate().map(|(i, (_, co))| {
                let b = co.compute_aabb();
                (i as u32, b.mins, b.maxs)
            }),
        );
        Shared {
            origin,
            rotations,
            exclude,
            moving,
            moving_boxes,
            seen,
        }
    }

    /// Casts the rays of `rows` rows of view `v` from row `y0` on: the rays and what they hit.
    fn trace_band(
        &self,
        world: &World,
        shared: &Shared,
        v: usize,
        y0: usize,
        rows: usize,
    ) -> (Vec<Ray>, Vec<Hit>) {
        let w = self.config.width as usize;
        let range = self.config.max_range_m as f32;
        let rot = shared.rotations[v];
        let rays: Vec<Ray> = self.rays[y0 * w..(y0 + rows) * w]
            .iter()
            .map(|dir| Ray::new(shared.origin, rot * *dir))
            .collect();
        let hits = match self.config.backend {
            CameraBackend::Fast => {
                let tracer = world.tracer();
                let mut hits = vec![None; rays.len()];
                // Tiles of TILE x TILE pixels: each ray is tested only against what its tile's
                // pyramid can see, nearest first.
                for x0 in (0..w).step_by(TILE) {
                    let x1 = (x0 + TILE).min(w);
                    let dir = |x: usize, y: usize| rays[y * w + x].dir;
                    let corners = [
                        dir(x0, 0),
                        dir(x1 - 1, 0),
                        dir(x1 - 1, rows - 1),
                        dir(x0, rows - 1),
                    ];
                    let tile = shared.seen[v].within(&corners);
                    let movers = shared.moving_boxes.within(&corners);
                    for y in 0..rows {
                        for k in y * w + x0..y * w + x1 {
                            let hit = tracer
                                .cast_among(&tile, &rays[k], range)
                                .map(|(p, t)| (world.static_collider(p), t));
                            let moving = movers.ids().iter().map(|&i| &shared.moving[i as usize]);
                            hits[k] = world.nearer_moving(&rays[k], range, hit, moving);
                        }
                    }
                }
                hits
            }
            CameraBackend::Rapier => {
                // QueryPipeline is not Sync, so each task builds its own (cheap).
                let query = query_pipeline(world, shared.exclude);
                rays.iter()
                    .map(|ray| query.cast_ray(ray, range, true))
                    .collect()
            }
        };
        (rays, hits)
    }
}

/// What a pixel's ray hit: the collider and the distance.
pub type Hit = Option<(ColliderHandle, f32)>;

/// See [`Camera::prepare`].
struct Shared<'w> {
    origin: Vec3,
    rotations: Vec<Mat3>,
    exclude: Option<RigidBodyHandle>,
    moving: Vec<(ColliderHandle, &'w Collider)>,
    /// Their bounding boxes, for culling per tile.
    moving_boxes: Candidates,
    seen: Vec<Candidates>,
}

/// One render of some views: what each view shows (a policy's input) and, view for view, the
/// instance ids its pixels see (ground truth for the assistant, supervision and tests).
#[derive(Debug, Clone, PartialEq)]
pub struct Rendered {
    pub frames: Vec<CameraFrame>,
    pub instances: Vec<InstanceFrame>,
}

/// The query pipeline cameras use: everything but the UAV's own body.
pub fn query_pipeline(world: &World, exclude: Option<RigidBodyHandle>) -> QueryPipeline<'_> {
    let filter = match exclude {
        Some(b) => QueryFilter::default().exclude_rigid_body(b),
        None => QueryFilter::default(),
    };
    world.physics.query_pipeline_with_filter(filter)
}

fn sky(dir: Vec3) -> [u8; 3] {
    let z = dir.z.clamp(0.0, 1.0);
    let t = z * (2.0 - z);
    std::array::from_fn(|i| (SKY_HORIZON[i] + (SKY_ZENITH[i] - SKY_HORIZON[i]) * t) as u8)
}

fn shade(collider: &Collider, surface: SurfaceTag, ray: &Ray, toi: f32, fog: &FogTable) -> [u8; 3] {
    let hit = ray.origin + ray.dir * toi;
    let n = surface_normal(collider, &surface, hit);
    let sun = Vec3::from_array(SUN);
    let mut light = 0.5 + 0.5 * n.dot(sun).max(0.0);
    let mut albedo = surface.color.map(|c| c as f32);
    if surface.windows && n.z.abs() < 0.5 {
        // Floors every 3.5 m and window bays every 3 m along the wall.
        let along = if n.x.abs() > n.y.abs() { hit.y } else { hit.x };
        // Fractional part without libm: `floor` and `rem_euclid` are calls on baseline x86-64.
        let frac = |x: f32| {
            let f = x - (x as i32) as f32;
            if f < 0.0 { f + 1.0 } else { f }
        };
        let floor = frac(hit.z * (1.0 / 3.5));
        let bay = frac(along * (1.0 / 3.0));
        if (0.3..0.8).contains(&floor) && (0.2..0.8).contains(&bay) && hit.z > 1.0 {
            albedo = [
                albedo[0] * 0.35 + 30.0,
                albedo[1] * 0.4 + 40.0,
                albedo[2] * 0.45 + 60.0,
            ];
            light = light.max(0.7);
        }
    }
    // Integer blending: float-to-u8 casts were a visible share of the per-pixel cost.
    let f = u32::from(fog.at(toi));
    let light = (light * 256.0) as u32;
    std::array::from_fn(|i| {
        let lit = ((albedo[i] as u32 * light) >> 8).min(255);
        let sky = SKY_HORIZON_U8[i] as u32;
        ((lit * (256 - f) + sky * f) >> 8) as u8
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::tests::box_scene;

    /// Independent slab test of a ray against axis-aligned boxes (and the ground below z = 0).
    fn brute_force_depth(o: Vec3, d: Vec3, boxes: &[([f32; 3], [f32; 3])], range: f32) -> f32 {
        let mut best = range;
        let mut all = boxes.to_vec();
        all.push(([500.0, 500.0, -0.5], [600.0, 600.0, 0.5]));
        for (c, h) in all {
            let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
            for a in 0..3 {
                let (lo, hi) = (c[a] - h[a], c[a] + h[a]);
                if d[a].abs() < 1e-9 {
                    if o[a] < lo || o[a] > hi {
                        t0 = f32::INFINITY;
                    }
                } else {
                    let (ta, tb) = ((lo - o[a]) / d[a], (hi - o[a]) / d[a]);
                    t0 = t0.max(ta.min(tb));
                    t1 = t1.min(ta.max(tb));
                }
            }
            if t0 <= t1 && t0 < best {
                best = t0;
            }
        }
        best
    }

    #[test]
    fn depth_matches_brute_force_ray_box_intersection() {
        let boxes = [
            ([130.0, 100.0, 20.0], [5.0, 8.0, 20.0]),
            ([100.0, 140.0, 10.0], [10.0, 3.0, 10.0]),
            ([60.0, 90.0, 40.0], [6.0, 6.0, 40.0]),
            ([100.0, 100.0, 2.0], [2.0, 2.0, 2.0]),
        ];
        let world = World::new(box_scene(&boxes));
        let cam = Camera::new(CameraConfig {
            width: 48,
            height: 48,
            ..Default::default()
        })
        .unwrap();
        let pose = Pose::level([100.0, 100.0, 15.0], 0.3);
        let (mut checked, mut hits) = (0, 0);
        for view in CameraView::ALL {
            let (frame, ids) = cam.render_view(&world, &pose, view, None);
            for (k, ray) in cam.world_rays(&pose, view).enumerate() {
                let expect = brute_force_depth(ray.origin, ray.dir, &boxes, 100.0);
                assert!(
                    (frame.depth[k] - expect).abs() < 0.02,
                    "{view:?} pixel {k}: depth {} vs brute force {expect}",
                    frame.depth[k]
                );
                checked += 1;
                hits += (expect < 100.0) as usize;
                assert_eq!(frame.depth[k] >= 100.0, ids.ids[k] == SKY_INSTANCE);
            }
        }
        assert_eq!(checked, 5 * 48 * 48);
        assert!(
            hits > checked / 3,
            "the scene should fill much of the views ({hits} hits)"
        );
    }

    #[test]
    fn views_look_where_they_should() {
        // A tall box 30 m east: seen by the front camera at yaw 0, by the left camera at yaw -90 deg.
        let world = World::new(box_scene(&[([130.0, 100.0, 50.0], [5.0, 20.0, 50.0])]));
        let cam = Camera::new(CameraConfig::default()).unwrap();
        let centre = (32 * 64 + 32) as usize;
        let (east, _) = cam.render_view(
            &world,
            &Pose::level([100.0, 100.0, 20.0], 0.0),
            CameraView::Front,
            None,
        );
        assert!(
            (east.depth[centre] - 25.0).abs() < 0.05,
            "{}",
            east.depth[centre]
        );
        let (left, _) = cam.render_view(
            &world,
            &Pose::level([100.0, 100.0, 20.0], -std::f64::consts::FRAC_PI_2),
            CameraView::Left,
            None,
        );
        assert!((left.depth[centre] - 25.0).abs() < 0.05);
        let (down, down_ids) = cam.render_view(
            &world,
            &Pose::level([100.0, 100.0, 20.0], 0.0),
            CameraView::Down,
            None,
        );
        assert!((down.depth[centre] - 20.0).abs() < 0.05);
        assert_eq!(down_ids.ids[centre], crate::scene::GROUND_INSTANCE);
        // Sky above the horizon in the rear view.
        let (_, rear_ids) = cam.render_view(
            &world,
            &Pose::level([100.0, 100.0, 20.0], 0.0),
            CameraView::Rear,
            None,
        );
        assert_eq!(rear_ids.ids[64 + 32], SKY_INSTANCE);
    }

    #[test]
    fn bad_camera_config_is_rejected() {
        let e = Camera::new(CameraConfig {
            width: 0,
            ..Default::default()
        })
        .err()
        .unwrap();
        assert_eq!(
            e.to_string(),
            "camera.width = 0 is outside its range 1..=2048"
        );
        assert!(
            Camera::new(CameraConfig {
                hfov_deg: f64::NAN,
                ..Default::default()
            })
            .is_err()
        );
    }
}
