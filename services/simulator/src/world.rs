//! A scene turned into a rapier world: fixed colliders for every primitive, plus the surface data
//! the cameras need (colour, instance, local frame for normals) indexed by each collider's
//! `user_data`.
//!
//! rapier's public math is glam (`f32`); our own pose math is nalgebra (`f64`). The conversions
//! live here, at the boundary.

use nalgebra::Vector3;
use rapier3d::glamx::{EulerRot, Quat, Vec3};
use rapier3d::prelude::*;

use crate::scene::{InstanceKind, Primitive, Scene, Shape};

/// `user_data` of the UAV's collider (every other collider indexes a [`Surface`]).
pub const UAV_USER_DATA: u128 = u128::MAX;
/// Instance id the take-off pad's pixels carry.
pub const PAD_INSTANCE: u32 = u32::MAX;

/// What a camera needs to shade a hit on one primitive.
#[derive(Debug, Clone, Copy)]
pub struct Surface {
    pub shape: Shape,
    pub center: Vec3,
    pub rotation: Quat,
    /// Most primitives are upright and unrotated; their normals skip the quaternion algebra.
    pub axis_aligned: bool,
    pub color: [u8; 3],
    pub instance: u32,
    /// Buildings get a window pattern on their walls.
    pub windows: bool,
}

/// A scene's rapier world.
pub struct World {
    scene: Scene,
    pub physics: PhysicsWorld,
    /// One per scene primitive, then the take-off pad's.
    surfaces: Vec<Surface>,
    pad: Option<ColliderHandle>,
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
        let building = |p: &Primitive| {
            scene.instance(p.instance).is_some_and(|i| i.kind == InstanceKind::Building)
        };
        let mut surfaces = Vec::with_capacity(scene.primitives.len());
        for (k, p) in scene.primitives.iter().enumerate() {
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
            physics.insert_collider(
                builder.position(Pose::from_parts(center, collider_rotation)).user_data(k as u128),
                None,
            );
            surfaces.push(Surface {
                shape: p.shape,
                center,
                rotation,
                axis_aligned: rotation == Quat::IDENTITY,
                color: p.color,
                instance: p.instance,
                windows: building(p),
            });
        }
        surfaces.push(Surface {
            shape: Shape::Cuboid { half_extents: PAD_HALF_EXTENTS },
            center: Vec3::ZERO,
            rotation: Quat::IDENTITY,
            axis_aligned: true,
            color: PAD_COLOR,
            instance: PAD_INSTANCE,
            windows: false,
        });
        // Static colliders reach the broad-phase BVH (and so scene queries) only after a step.
        physics.step();
        Self { scene, physics, surfaces, pad: None }
    }

    /// Places the take-off pad with its top face centred at `top` (replacing any earlier pad).
    /// Call [`PhysicsWorld::detect_collisions`] (or step) before querying it.
    pub fn place_pad(&mut self, top: Vector3<f64>) -> ColliderHandle {
        self.remove_pad();
        let center = glam_vec(&top) - Vec3::new(0.0, 0.0, PAD_HALF_EXTENTS[2]);
        let [x, y, z] = PAD_HALF_EXTENTS;
        let index = self.surfaces.len() - 1;
        self.surfaces[index].center = center;
        let handle = self.physics.insert_collider(
            ColliderBuilder::cuboid(x, y, z).translation(center).user_data(index as u128),
            None,
        );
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

    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The scene primitive behind a collider, if it is one.
    pub fn surface(&self, collider: ColliderHandle) -> Option<&Surface> {
        let data = self.physics.colliders.get(collider)?.user_data;
        self.surfaces.get(usize::try_from(data).ok()?)
    }

    /// The instance id a collider belongs to (scene instances only).
    pub fn instance_of(&self, collider: ColliderHandle) -> Option<u32> {
        self.surface(collider).map(|s| s.instance)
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

/// Outward unit normal of `surface` at a world point on (or very near) it. Computed from the
/// primitive's analytic shape because asking rapier for normals roughly doubles the cost of a ray.
pub fn surface_normal(surface: &Surface, hit: Vec3) -> Vec3 {
    let offset = hit - surface.center;
    let local = if surface.axis_aligned { offset } else { surface.rotation.inverse() * offset };
    let n = match surface.shape {
        Shape::Cuboid { half_extents: [hx, hy, hz] } => {
            let r = Vec3::new(local.x / hx, local.y / hy, local.z / hz);
            let a = r.abs();
            if a.x >= a.y && a.x >= a.z {
                Vec3::new(r.x.signum(), 0.0, 0.0)
            } else if a.y >= a.z {
                Vec3::new(0.0, r.y.signum(), 0.0)
            } else {
                Vec3::new(0.0, 0.0, r.z.signum())
            }
        }
        Shape::Cylinder { radius, half_height } => {
            let radial = Vec3::new(local.x, local.y, 0.0);
            let to_side = radius - radial.length();
            let to_cap = half_height - local.z.abs();
            if to_cap < to_side { Vec3::new(0.0, 0.0, local.z.signum()) } else { radial.normalize_or_zero() }
        }
        Shape::Cone { radius, half_height } => {
            let radial = Vec3::new(local.x, local.y, 0.0);
            let rho = radial.length();
            let h = 2.0 * half_height;
            // Radius of the cone at this height, and the slant's unit normal.
            let r_here = radius * (half_height - local.z) / h;
            let slant = Vec3::new(h * local.x / rho.max(1e-6), h * local.y / rho.max(1e-6), radius).normalize();
            let to_side = (r_here - rho) * slant.z.max(1e-3).min(1.0);
            let to_base = local.z + half_height;
            if to_base < to_side.abs() { Vec3::new(0.0, 0.0, -1.0) } else { slant }
        }
        Shape::Ball { .. } => local.normalize_or_zero(),
    };
    if surface.axis_aligned { n } else { surface.rotation * n }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::scene::{Instance, Style};

    pub(crate) fn box_scene(boxes: &[([f32; 3], [f32; 3])]) -> Scene {
        let mut primitives = vec![Primitive::upright(
            Shape::Cuboid { half_extents: [600.0, 600.0, 0.5] },
            [500.0, 500.0, -0.5],
            0.0,
            [90, 90, 90],
            crate::scene::GROUND_INSTANCE,
        )];
        let mut instances = vec![Instance {
            id: 1,
            kind: InstanceKind::Ground,
            category: "ground".into(),
            colour: "grey".into(),
            size: [1200.0, 1200.0, 1.0],
            position: [500.0, 500.0, -0.5],
            placement: None,
        }];
        for (k, (c, h)) in boxes.iter().enumerate() {
            let id = 2 + k as u32;
            primitives.push(Primitive::upright(Shape::Cuboid { half_extents: *h }, *c, 0.0, [200, 180, 160], id));
            instances.push(Instance {
                id,
                kind: InstanceKind::Building,
                category: "building".into(),
                colour: "beige".into(),
                size: [2.0 * h[0], 2.0 * h[1], 2.0 * h[2]],
                position: *c,
                placement: None,
            });
        }
        Scene { id: 0, seed: 0, style: Style::Downtown, size: [1000.0, 1000.0], primitives, instances }
    }

    #[test]
    fn cuboid_normals_point_out_of_each_face() {
        let s = Surface {
            shape: Shape::Cuboid { half_extents: [2.0, 1.0, 3.0] },
            center: Vec3::new(10.0, 0.0, 0.0),
            rotation: Quat::from_rotation_z(std::f32::consts::FRAC_PI_2),
            axis_aligned: false,
            color: [0; 3],
            instance: 2,
            windows: false,
        };
        // Rotated 90 degrees: local +x faces world +y.
        let n = surface_normal(&s, Vec3::new(10.0, 2.0, 0.0));
        assert!((n - Vec3::Y).length() < 1e-5, "{n:?}");
        let n = surface_normal(&s, Vec3::new(10.0, 0.0, 3.0));
        assert!((n - Vec3::Z).length() < 1e-5, "{n:?}");
    }

    #[test]
    fn cylinder_and_cone_normals() {
        let cyl = Surface {
            shape: Shape::Cylinder { radius: 2.0, half_height: 5.0 },
            center: Vec3::ZERO,
            rotation: Quat::IDENTITY,
            axis_aligned: true,
            color: [0; 3],
            instance: 2,
            windows: false,
        };
        assert!((surface_normal(&cyl, Vec3::new(2.0, 0.0, 1.0)) - Vec3::X).length() < 1e-5);
        assert!((surface_normal(&cyl, Vec3::new(0.5, 0.0, 5.0)) - Vec3::Z).length() < 1e-5);
        let cone = Surface { shape: Shape::Cone { radius: 2.0, half_height: 2.0 }, ..cyl };
        assert!((surface_normal(&cone, Vec3::new(0.3, 0.2, -2.0)) + Vec3::Z).length() < 1e-5);
        let n = surface_normal(&cone, Vec3::new(1.0, 0.0, 0.0));
        assert!(n.x > 0.8 && n.z > 0.3, "{n:?}");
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
