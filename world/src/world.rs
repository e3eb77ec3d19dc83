//! A scene turned into a rapier world: one fixed collider per primitive. What the cameras need to
//! shade a hit (instance id, colour, window pattern) is packed into the collider's `user_data`,
//! and normals come from the collider's own shape and pose, so shading touches only data the ray
//! cast has just brought into cache.
//!
//! rapier's public math is glam (`f32`); our own pose math is nalgebra (`f64`). The conversions
//! live here, at the boundary.

use nalgebra::Vector3;
use rapier3d::glamx::{EulerRot, Quat, Vec3};
use rapier3d::parry::shape::TypedShape;
use rapier3d::prelude::*;

use crate::scene::{InstanceKind, Scene, Shape};
use crate::tracer::{DEFAULT_CELL_M, FastTracer};

/// `user_data` of the UAV's collider: it is not a scene surface.
pub const UAV_USER_DATA: u128 = u128::MAX;
/// Instance id the take-off pad's pixels carry.
pub const PAD_INSTANCE: u32 = u32::MAX;

const NOT_A_SURFACE_BIT: u128 = 1 << 127;
const WINDOWS_BIT: u128 = 1 << 56;
const BOX_BIT: u128 = 1 << 57;
/// Half extents of unrotated cuboids are packed in bits 64.. as three 21-bit fixed-point numbers
/// (1/128 m steps, up to 16 km), so the camera's hot path needs no shape downcast.
const HALF_SCALE: f32 = 128.0;
const HALF_MASK: u128 = (1 << 21) - 1;

/// What a collider's `user_data` says about the surface it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceTag {
    pub instance: u32,
    pub color: [u8; 3],
    /// Buildings get a window pattern on their walls.
    pub windows: bool,
    /// Half extents when the collider is an unrotated cuboid (quantised to 1/128 m).
    pub box_half: Option<Vec3>,
}

impl SurfaceTag {
    pub fn pack(self) -> u128 {
        let [r, g, b] = self.color;
        let half = self.box_half.map_or(0, |h| {
            let q = |v: f32| ((v * HALF_SCALE).round() as u128).min(HALF_MASK);
            BOX_BIT | q(h.x) << 64 | q(h.y) << 85 | q(h.z) << 106
        });
        u128::from(self.instance)
            | u128::from(r) << 32
            | u128::from(g) << 40
            | u128::from(b) << 48
            | if self.windows { WINDOWS_BIT } else { 0 }
            | half
    }

    #[inline]
    pub fn unpack(data: u128) -> Option<Self> {
        if data & NOT_A_SURFACE_BIT != 0 {
            return None;
        }
        let half = |shift: u32| ((data >> shift) & HALF_MASK) as f32 * (1.0 / HALF_SCALE);
        Some(Self {
            instance: data as u32,
            color: [(data >> 32) as u8, (data >> 40) as u8, (data >> 48) as u8],
            windows: data & WINDOWS_BIT != 0,
            box_half: (data & BOX_BIT != 0).then(|| Vec3::new(half(64), half(85), half(106))),
        })
    }
}

/// A scene's rapier world.
pub struct World {
    scene: Scene,
    pub physics: PhysicsWorld,
    pad: Option<ColliderHandle>,
    /// Primitive `k`'s collider is `statics[k]`.
    statics: Vec<ColliderHandle>,
    /// Built on first use: worlds that only fly (or render with rapier) never pay for it.
    tracer: std::sync::OnceLock<FastTracer>,
}

/// The take-off pad: half extents and colour.
const PAD_HALF_EXTENTS: [f32; 3] = [0.75, 0.75, 0.1];
const PAD_COLOR: [u8; 3] = [235, 200, 40];

/// Rapier's cylinders and cones stand along local `y`; ours along `z`.
fn y_to_z() -> Quat {
    Quat::from_rotation_x(std::f32::consts::FRAC_PI_2)
}

pub fn glam_vec(v: &Vector3<f64>) -> Vec3 {
    Vec3::new(v.x as f32, v.y as f32, v.z as f32)
}

pub fn na_vec(v: Vec3) -> Vector3<f64> {
    Vector3::new(v.x as f64, v.y as f64, v.z as f64)
}

impl World {
    pub fn new(scene: Scene) -> Self {
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vec3::new(0.0, 0.0, -9.81);
        let mut statics = Vec::with_capacity(scene.primitives.len());
        for p in &scene.primitives {
            let rotation = Quat::from_euler(EulerRot::ZYX, p.yaw, p.pitch, p.roll);
            let center = Vec3::from_array(p.center);
            let (builder, collider_rotation) = match p.shape {
                Shape::Cuboid { half_extents: [x, y, z] } => (ColliderBuilder::cuboid(x, y, z), rotation),
                Shape::Cylinder { radius, half_height } => {
                    (ColliderBuilder::cylinder(half_height, radius), rotation * y_to_z())
                }
                Shape::Cone { radius, half_height } => {
                    (ColliderBuilder::cone(half_height, radius), rotation * y_to_z())
                }
                Shape::Ball { radius } => (ColliderBuilder::ball(radius), rotation),
            };
            let windows = scene.instance(p.instance).is_some_and(|i| i.kind == InstanceKind::Building);
            let box_half = match p.shape {
                Shape::Cuboid { half_extents } if rotation == Quat::IDENTITY => Some(Vec3::from_array(half_extents)),
                _ => None,
            };
            let tag = SurfaceTag { instance: p.instance, color: p.color, windows, box_half };
            statics.push(physics.insert_collider(
                builder.position(Pose::from_parts(center, collider_rotation)).user_data(tag.pack()),
                None,
            ));
        }
        // Static colliders reach the broad-phase BVH (and so scene queries) only after a step.
        physics.step();
        Self { scene, physics, pad: None, statics, tracer: std::sync::OnceLock::new() }
    }

    /// The fast tracer over the scene's static primitives (built on the first call).
    pub fn tracer(&self) -> &FastTracer {
        self.tracer.get_or_init(|| {
            let colliders: Vec<&Collider> = self.statics.iter().map(|h| &self.physics.colliders[*h]).collect();
            FastTracer::build(&self.scene, &colliders, DEFAULT_CELL_M)
        })
    }

    /// The collider of scene primitive `k`.
    #[inline]
    pub fn static_collider(&self, k: u32) -> ColliderHandle {
        self.statics[k as usize]
    }

    /// The colliders that are not static scene geometry (the pad, every body's colliders), except
    /// those of `exclude`: what the fast tracer leaves to parry.
    pub fn moving_colliders(&self, exclude: Option<RigidBodyHandle>) -> Vec<(ColliderHandle, &Collider)> {
        let bodies = self.physics.bodies.iter().filter(|(h, _)| Some(*h) != exclude).flat_map(|(_, b)| b.colliders());
        self.pad.iter().chain(bodies).filter_map(|h| self.physics.colliders.get(*h).map(|c| (*h, c))).collect()
    }

    /// The nearest surface along the ray within `max`, through the fast tracer: the scene's
    /// primitives, then `moving` (from [`World::moving_colliders`]), which win only when strictly
    /// nearer. The same answer as rapier's `cast_ray(ray, max, true)` up to ties, grazing rays
    /// and parry's GJK error on cylinders and cones (see `world/tests/same_pixels.rs`).
    pub fn trace(&self, ray: &Ray, max: f32, moving: &[(ColliderHandle, &Collider)]) -> Option<(ColliderHandle, f32)> {
        let hit = self.tracer().cast(ray, max).map(|(k, t)| (self.statics[k as usize], t));
        self.nearer_moving(ray, max, hit, moving)
    }

    /// `hit`, or the nearest of `moving` along the ray if it is strictly nearer.
    #[inline]
    pub fn nearer_moving<'a>(
        &self,
        ray: &Ray,
        max: f32,
        mut hit: Option<(ColliderHandle, f32)>,
        moving: impl IntoIterator<Item = &'a (ColliderHandle, &'a Collider)>,
    ) -> Option<(ColliderHandle, f32)> {
        for (h, co) in moving {
            let limit = hit.map_or(max, |(_, t)| t);
            if let Some(t) = co.shape().cast_ray(co.position(), ray, limit, true)
                && hit.is_none_or(|(_, best)| t < best)
            {
                hit = Some((*h, t));
            }
        }
        hit
    }

    /// Places the take-off pad with its top face centred at `top` (replacing any earlier pad).
    /// Call [`PhysicsWorld::detect_collisions`] (or step) before querying it.
    pub fn place_pad(&mut self, top: Vector3<f64>) -> ColliderHandle {
        self.remove_pad();
        let center = glam_vec(&top) - Vec3::new(0.0, 0.0, PAD_HALF_EXTENTS[2]);
        let [x, y, z] = PAD_HALF_EXTENTS;
        let tag = SurfaceTag {
            instance: PAD_INSTANCE,
            color: PAD_COLOR,
            windows: false,
            box_half: Some(Vec3::from_array(PAD_HALF_EXTENTS)),
        };
        let handle =
            self.physics.insert_collider(ColliderBuilder::cuboid(x, y, z).translation(center).user_data(tag.pack()), None);
        self.pad = Some(handle);
        handle
    }

    pub fn remove_pad(&mut self) {
        if let Some(h) = self.pad.take() {
            self.physics.remove_collider(h);
        }
    }

    pub fn pad(&self) -> Option<ColliderHandle> {
        self.pad
    }

    /// The scene this world was built from (to build a fresh world of it).
    pub fn into_scene(self) -> Scene {
        self.scene
    }

    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The surface a live collider is, with the collider itself (the UAV is none).
    #[inline]
    pub fn surface(&self, collider: ColliderHandle) -> Option<(&Collider, SurfaceTag)> {
        let co = self.physics.colliders.get(collider)?;
        SurfaceTag::unpack(co.user_data).map(|t| (co, t))
    }

    /// The instance id a collider belongs to (scene instances and the pad).
    pub fn instance_of(&self, collider: ColliderHandle) -> Option<u32> {
        self.surface(collider).map(|(_, t)| t.instance)
    }

    /// Whether the point lies within the scene's horizontal bounds extended by `margin`.
    pub fn in_bounds(&self, p: &Vector3<f64>, margin: f64) -> bool {
        let [w, h] = self.scene.size;
        p.x >= -margin && p.y >= -margin && p.x <= w as f64 + margin && p.y <= h as f64 + margin
    }

    /// Distance straight down from `p` to the first surface (ignoring `exclude`), up to `max`.
    pub fn clearance_below(&self, p: &Vector3<f64>, max: f64, exclude: Option<RigidBodyHandle>) -> f64 {
        let mut filter = QueryFilter::default();
        if let Some(b) = exclude {
            filter = filter.exclude_rigid_body(b);
        }
        let ray = Ray::new(glam_vec(p), Vec3::new(0.0, 0.0, -1.0));
        self.physics
            .query_pipeline_with_filter(filter)
            .cast_ray(&ray, max as f32, true)
            .map_or(max, |(_, toi)| toi as f64)
    }
}

/// Outward unit normal of a collider at a world point on (or very near) its surface. Computed
/// from the analytic shape because asking rapier for normals roughly doubles the cost of a ray.
/// Shapes are in rapier's local frames (cylinders and cones along `y`, cone apex at `+y`).
#[inline]
pub fn surface_normal(collider: &Collider, tag: &SurfaceTag, hit: Vec3) -> Vec3 {
    let pose = collider.position();
    if let Some(half) = tag.box_half {
        return cuboid_normal((hit - pose.translation) / half);
    }
    let rotated = pose.rotation != Quat::IDENTITY;
    let offset = hit - pose.translation;
    let local = if rotated { pose.rotation.inverse() * offset } else { offset };
    let n = match collider.shape().as_typed_shape() {
        TypedShape::Cuboid(c) => cuboid_normal(local / c.half_extents),
        TypedShape::Cylinder(c) => {
            let radial = Vec3::new(local.x, 0.0, local.z);
            let to_side = c.radius - radial.length();
            let to_cap = c.half_height - local.y.abs();
            if to_cap < to_side { Vec3::new(0.0, local.y.signum(), 0.0) } else { radial.normalize_or_zero() }
        }
        TypedShape::Cone(c) => {
            let (radius, half_height) = (c.radius, c.half_height);
            let rho = Vec3::new(local.x, 0.0, local.z).length().max(1e-6);
            let h = 2.0 * half_height;
            // Radius of the cone at this height, and the slant's unit normal.
            let r_here = radius * (half_height - local.y) / h;
            let slant = Vec3::new(h * local.x / rho, radius, h * local.z / rho).normalize();
            let to_side = (r_here - rho) * slant.y.clamp(1e-3, 1.0);
            let to_base = local.y + half_height;
            if to_base < to_side.abs() { Vec3::new(0.0, -1.0, 0.0) } else { slant }
        }
        _ => local.normalize_or_zero(),
    };
    if rotated { pose.rotation * n } else { n }
}

/// The face normal of a box at a point given relative to its half extents.
#[inline]
fn cuboid_normal(r: Vec3) -> Vec3 {
    let a = r.abs();
    if a.x >= a.y && a.x >= a.z {
        Vec3::new(r.x.signum(), 0.0, 0.0)
    } else if a.y >= a.z {
        Vec3::new(0.0, r.y.signum(), 0.0)
    } else {
        Vec3::new(0.0, 0.0, r.z.signum())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::scene::Primitive;

    pub(crate) fn box_scene(boxes: &[([f32; 3], [f32; 3])]) -> Scene {
        Scene::open_ground(boxes)
    }

    /// The collider of the single primitive added to an empty box scene.
    fn world_with(shape: Shape, center: [f32; 3], yaw: f32) -> World {
        let mut scene = box_scene(&[]);
        scene.primitives.push(Primitive::upright(shape, center, yaw, [9, 9, 9], 1));
        World::new(scene)
    }

    fn normal_at(world: &World, hit: Vec3) -> Vec3 {
        let (co, tag) = world.physics.colliders.iter().last().map(|(h, _)| world.surface(h).unwrap()).unwrap();
        surface_normal(co, &tag, hit)
    }

    #[test]
    fn cuboid_normals_point_out_of_each_face() {
        // Rotated 90 degrees: local +x faces world +y.
        let w = world_with(Shape::Cuboid { half_extents: [2.0, 1.0, 3.0] }, [10.0, 0.0, 0.0], std::f32::consts::FRAC_PI_2);
        let n = normal_at(&w, Vec3::new(10.0, 2.0, 0.0));
        assert!((n - Vec3::Y).length() < 1e-5, "{n:?}");
        let n = normal_at(&w, Vec3::new(10.0, 0.0, 3.0));
        assert!((n - Vec3::Z).length() < 1e-5, "{n:?}");
    }

    #[test]
    fn axis_aligned_box_normals_use_the_packed_extents() {
        let w = world_with(Shape::Cuboid { half_extents: [2.0, 1.0, 3.0] }, [10.0, 0.0, 0.0], 0.0);
        assert!((normal_at(&w, Vec3::new(12.0, 0.2, 0.0)) - Vec3::X).length() < 1e-6);
        assert!((normal_at(&w, Vec3::new(10.5, -1.0, 0.3)) + Vec3::Y).length() < 1e-6);
        assert!((normal_at(&w, Vec3::new(9.0, 0.5, 3.0)) - Vec3::Z).length() < 1e-6);
    }

    #[test]
    fn cylinder_and_cone_normals() {
        let cyl = world_with(Shape::Cylinder { radius: 2.0, half_height: 5.0 }, [0.0; 3], 0.0);
        assert!((normal_at(&cyl, Vec3::new(2.0, 0.0, 1.0)) - Vec3::X).length() < 1e-5);
        assert!((normal_at(&cyl, Vec3::new(0.5, 0.0, 5.0)) - Vec3::Z).length() < 1e-5);
        let cone = world_with(Shape::Cone { radius: 2.0, half_height: 2.0 }, [0.0; 3], 0.0);
        assert!((normal_at(&cone, Vec3::new(0.3, 0.2, -2.0)) + Vec3::Z).length() < 1e-5);
        let n = normal_at(&cone, Vec3::new(1.0, 0.0, 0.0));
        assert!(n.x > 0.8 && n.z > 0.3, "{n:?}");
    }

    #[test]
    fn surface_tags_round_trip() {
        let t = SurfaceTag { instance: 123_456, color: [1, 2, 250], windows: true, box_half: None };
        assert_eq!(SurfaceTag::unpack(t.pack()), Some(t));
        let b = SurfaceTag { box_half: Some(Vec3::new(600.0, 0.5, 75.25)), ..t };
        assert_eq!(SurfaceTag::unpack(b.pack()), Some(b));
        let pad = SurfaceTag { instance: PAD_INSTANCE, color: [0; 3], windows: false, box_half: None };
        assert_eq!(SurfaceTag::unpack(pad.pack()), Some(pad));
        assert_eq!(SurfaceTag::unpack(UAV_USER_DATA), None);
    }

    #[test]
    fn world_answers_ray_queries_after_construction() {
        let world = World::new(box_scene(&[([100.0, 100.0, 20.0], [5.0, 5.0, 20.0])]));
        let ray = Ray::new(Vec3::new(80.0, 100.0, 10.0), Vec3::X);
        let (h, toi) = world.physics.query_pipeline().cast_ray(&ray, 100.0, true).expect("hit");
        assert!((toi - 15.0).abs() < 1e-3);
        assert_eq!(world.instance_of(h), Some(2));
        assert!((world.clearance_below(&Vector3::new(300.0, 300.0, 12.0), 50.0, None) - 12.0).abs() < 1e-3);
    }
}
