//! Exact ray intersections with the four primitives a city is built from, in the forms the fast
//! tracer stores them.
//!
//! Cuboids and balls repeat parry's own arithmetic (an unrotated box's slab test with the ray's
//! reciprocal direction computed once per ray, the rest through parry in the collider's pose), so
//! they report the same bits as rapier. Cylinders and cones are solved in closed form in `f64`;
//! parry finds those by GJK iteration, so the two agree to its tolerance, not bit for bit.

use rapier3d::glamx::{DQuat, DVec3, EulerRot, Quat, Vec3};
use rapier3d::parry::query::RayCast;
use rapier3d::parry::shape::{Ball, Cuboid};
use rapier3d::prelude::{Pose, Ray};

use crate::scene::{Primitive, Shape};

/// A ray with what every slab test needs precomputed.
#[derive(Debug, Clone, Copy)]
pub struct TracedRay {
    pub ray: Ray,
    /// `1 / dir` per axis, exactly as parry divides (infinite on a zero component).
    pub inv_dir: Vec3,
}

impl TracedRay {
    #[inline]
    pub fn new(ray: Ray) -> Self {
        Self {
            ray,
            inv_dir: Vec3::ONE / ray.dir,
        }
    }
}

/// One primitive, ready to be hit.
#[derive(Debug, Clone, Copy)]
pub enum Solid {
    /// An unrotated cuboid: most of a city.
    AxisBox {
        center: Vec3,
        half: Vec3,
    },
    /// A rotated cuboid, in its collider's pose.
    Box {
        pose: Pose,
        half: Vec3,
    },
    Ball {
        pose: Pose,
        radius: f32,
    },
    /// A cylinder or cone along its local `z` (a cone's apex at `+half_height`); `to_local` is
    /// the world-to-local rotation, `None` when the axis is upright (yaw does not change a
    /// round shape).
    Round {
        cone: bool,
        center: DVec3,
        to_local: Option<DQuat>,
        radius: f64,
        half_height: f64,
    },
}

impl Solid {
    /// The solid of a scene primitive whose rapier collider sits at `pose`.
    pub fn new(p: &Primitive, pose: Pose) -> Self {
        let upright = p.roll == 0.0 && p.pitch == 0.0;
        let round = |cone: bool, radius: f32, half_height: f32| Solid::Round {
            cone,
            center: Vec3::from_array(p.center).as_dvec3(),
            to_local: (!upright).then(|| {
                let [roll, pitch, yaw] = [p.roll, p.pitch, p.yaw].map(f64::from);
                DQuat::from_euler(EulerRot::ZYX, yaw, pitch, roll).inverse()
            }),
            radius: radius as f64,
            half_height: half_height as f64,
        };
        match p.shape {
            Shape::Cuboid { half_extents } if pose.rotation == Quat::IDENTITY => Solid::AxisBox {
                center: pose.translation,
                half: Vec3::from_array(half_extents),
            },
            Shape::Cuboid { half_extents } => Solid::Box {
                pose,
                half: Vec3::from_array(half_extents),
            },
            Shape::Ball { radius } => Solid::Ball { pose, radius },
            Shape::Cylinder {
                radius,
                half_height,
            } => round(false, radius, half_height),
            Shape::Cone {
                radius,
                half_height,
            } => round(true, radius, half_height),
        }
    }

    /// Distance along the ray to the solid (0 from inside it), if at most `max`.
    #[inline]
    pub fn cast(&self, r: &TracedRay, max: f32) -> Option<f32> {
        match self {
            Solid::AxisBox { center, half } => axis_box(r, *center, *half, max),
            Solid::Box { pose, half } => Cuboid::new(*half).cast_ray(pose, &r.ray, max, true),
            Solid::Ball { pose, radius } => Ball::new(*radius).cast_ray(pose, &r.ray, max, true),
            &Solid::Round {
                cone,
                center,
                to_local,
                radius,
                half_height,
            } => {
                let (o, d) = (r.ray.origin.as_dvec3() - center, r.ray.dir.as_dvec3());
                let (o, d) = match to_local {
                    Some(q) => (q * o, q * d),
                    None => (o, d),
                };
                round(cone, o, d, radius, half_height).filter(|t| *t <= max)
            }
        }
    }
}

/// parry's `Aabb::cast_local_ray` for the box `center ± half`, step for step (the same
/// subtraction into the box's frame, the same products), with the reciprocal taken once per ray.
#[inline]
fn axis_box(r: &TracedRay, center: Vec3, half: Vec3, max: f32) -> Option<f32> {
    let o = r.ray.origin - center;
    let (mut tmin, mut tmax) = (0.0f32, max);
    for i in 0..3 {
        if r.ray.dir[i] == 0.0 {
            if o[i] < -half[i] || o[i] > half[i] {
                return None;
            }
        } else {
            let mut near = (-half[i] - o[i]) * r.inv_dir[i];
            let mut far = (half[i] - o[i]) * r.inv_dir[i];
            if near > far {
                std::mem::swap(&mut near, &mut far);
            }
            tmin = tmin.max(near);
            tmax = tmax.min(far);
            if tmin > tmax {
                return None;
            }
        }
    }
    Some(tmin)
}

/// A cylinder (`cone` false) or cone along `z` in its own frame, solid: the nearest boundary
/// point ahead, which for a convex solid entered from outside is where the ray enters.
fn round(cone: bool, o: DVec3, d: DVec3, radius: f64, h: f64) -> Option<f32> {
    // Radius of the solid at height z.
    let k = if cone { radius / (2.0 * h) } else { 0.0 };
    let radius_at = |z: f64| if cone { k * (h - z) } else { radius };
    let inside = |p: DVec3| {
        p.z.abs() <= h && {
            let r = radius_at(p.z);
            p.x * p.x + p.y * p.y <= r * r
        }
    };
    if inside(o) {
        return Some(0.0);
    }
    let mut best = f64::INFINITY;
    let mut consider = |t: f64, on_face: bool| {
        if t >= 0.0 && t < best && on_face {
            best = t;
        }
    };
    // The flat faces: a cylinder's two caps, a cone's base.
    if d.z != 0.0 {
        let caps: &[f64] = if cone { &[-1.0] } else { &[-1.0, 1.0] };
        for &side in caps {
            let t = (side * h - o.z) / d.z;
            let (x, y) = (o.x + d.x * t, o.y + d.y * t);
            consider(t, x * x + y * y <= radius * radius);
        }
    }
    // The curved face: x^2 + y^2 = radius_at(z)^2, a quadratic a t^2 + 2 b t + c = 0.
    let w = h - o.z;
    let k2 = k * k;
    let a = d.x * d.x + d.y * d.y - k2 * d.z * d.z;
    let b = o.x * d.x + o.y * d.y + k2 * w * d.z;
    let c = o.x * o.x + o.y * o.y - if cone { k2 * w * w } else { radius * radius };
    let on_side = |t: f64| (o.z + d.z * t).abs() <= h;
    if a.abs() > 1e-12 {
        let disc = b * b - a * c;
        if disc >= 0.0 {
            let s = disc.sqrt();
            // The root without cancellation first, the other from the product of the roots.
            let q = if b > 0.0 { -b - s } else { -b + s };
            for t in [q / a, if q != 0.0 { c / q } else { f64::INFINITY }] {
                consider(t, on_side(t));
            }
        }
    } else if b != 0.0 {
        let t = -c / (2.0 * b);
        consider(t, on_side(t));
    }
    best.is_finite().then_some(best as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rapier3d::parry::shape::{Cone, Cylinder};

    fn y_to_z() -> Quat {
        Quat::from_rotation_x(std::f32::consts::FRAC_PI_2)
    }

    fn ray(o: [f32; 3], d: [f32; 3]) -> TracedRay {
        TracedRay::new(Ray::new(
            Vec3::from_array(o),
            Vec3::from_array(d).normalize(),
        ))
    }

    proptest! {
        /// Unrotated boxes give parry's bits, hit or miss, from outside and inside.
        #[test]
        fn axis_boxes_match_parry_bit_for_bit(
            c in prop::array::uniform3(-50.0f32..50.0),
            h in prop::array::uniform3(0.1f32..20.0),
            o in prop::array::uniform3(-80.0f32..80.0),
            d in prop::array::uniform3(-1.0f32..1.0),
            axis_zero in 0usize..4,
        ) {
            let mut d = d;
            if axis_zero < 3 { d[axis_zero] = 0.0; }
            prop_assume!(Vec3::from_array(d).length() > 1e-3);
            let r = ray(o, d);
            let pose = Pose::from_translation(Vec3::from_array(c));
            let parry = Cuboid::new(Vec3::from_array(h)).cast_ray(&pose, &r.ray, 100.0, true);
            let ours = Solid::AxisBox { center: pose.translation, half: Vec3::from_array(h) }.cast(&r, 100.0);
            prop_assert_eq!(ours.map(f32::to_bits), parry.map(f32::to_bits));
        }

        /// Cylinders and cones, any orientation: the exact entry point (found by marching along
        /// the ray and bisecting, in f64) to 1e-6 relative, and parry's GJK answer to its own
        /// tolerance, which is much looser (measured: 2e-4 m at 40 m on cylinders, up to 1% of
        /// the distance on cones), except for rays that graze the rim.
        #[test]
        fn round_solids_are_exact(
            cone in any::<bool>(),
            radius in 0.3f32..8.0,
            half_height in 0.3f32..15.0,
            angles in prop::array::uniform3(-3.0f32..3.0),
            upright in any::<bool>(),
            o in prop::array::uniform3(-40.0f32..40.0),
            target in prop::array::uniform3(-6.0f32..6.0),
        ) {
            let (roll, pitch, yaw) = if upright { (0.0, 0.0, angles[2]) } else { (angles[0], angles[1], angles[2]) };
            let center = [3.0, -2.0, 5.0];
            let shape = if cone { Shape::Cone { radius, half_height } } else { Shape::Cylinder { radius, half_height } };
            let p = Primitive { shape, center, roll, pitch, yaw, color: [0; 3], instance: 2 };
            let rotation = Quat::from_euler(EulerRot::ZYX, yaw, pitch, roll);
            let pose = Pose::from_parts(Vec3::from_array(center), rotation * y_to_z());
            // Aim near the centre so most rays hit.
            let dir = Vec3::from_array(center) + Vec3::from_array(target) - Vec3::from_array(o);
            prop_assume!(dir.length() > 1e-2);
            let r = ray(o, dir.to_array());
            let to_local = DQuat::from_euler(EulerRot::ZYX, yaw as f64, pitch as f64, roll as f64).inverse();
            let local = |t: f64| to_local * (r.ray.origin.as_dvec3() + r.ray.dir.as_dvec3() * t - Vec3::from_array(center).as_dvec3());
            let (radius_d, h) = (radius as f64, half_height as f64);
            let radius_at = |z: f64| if cone { radius_d * (h - z) / (2.0 * h) } else { radius_d };
            let inside = |t: f64| {
                let q = local(t);
                q.z.abs() <= h && (q.x * q.x + q.y * q.y).sqrt() <= radius_at(q.z)
            };
            let exact = marched_entry(inside, 120.0);
            let ours = Solid::new(&p, pose).cast(&r, 120.0);
            let parry = if cone {
                Cone::new(half_height, radius).cast_ray(&pose, &r.ray, 120.0, true)
            } else {
                Cylinder::new(half_height, radius).cast_ray(&pose, &r.ray, 120.0, true)
            };
            let near_rim = |t: f32| {
                let q = local(t as f64);
                let rho = (q.x * q.x + q.y * q.y).sqrt();
                (rho - radius_at(q.z.clamp(-h, h))).abs() < 2e-2 || (q.z.abs() - h).abs() < 2e-2
            };
            match (ours, exact) {
                (Some(a), Some(b)) => prop_assert!((a as f64 - b).abs() < 1e-6 * (1.0 + b), "{} vs exact {}", a, b),
                (None, None) => {}
                (a, b) => prop_assert!(near_rim(a.unwrap_or_else(|| b.unwrap() as f32)), "ours {:?} vs exact {:?} away from any rim", a, b),
            }
            match (ours, parry) {
                (Some(a), Some(b)) => prop_assert!((a - b).abs() < 1e-2 * (1.0 + b), "{} vs parry {}", a, b),
                (None, None) => {}
                (a, b) => prop_assert!(near_rim(a.or(b).unwrap()), "ours {:?} vs parry {:?} away from any rim", a, b),
            }
        }
    }

    /// The first `t` in `[0, max]` where `inside` holds: 1 cm steps, then bisection.
    fn marched_entry(inside: impl Fn(f64) -> bool, max: f64) -> Option<f64> {
        if inside(0.0) {
            return Some(0.0);
        }
        let step = 1e-2;
        let k = (1..=(max / step) as usize).find(|&k| inside(k as f64 * step))?;
        let (mut lo, mut hi) = ((k - 1) as f64 * step, k as f64 * step);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if inside(mid) { hi = mid } else { lo = mid }
        }
        Some(hi)
    }

    #[test]
    fn balls_and_rotated_boxes_are_parry_itself() {
        let pose = Pose::from_parts(Vec3::new(1.0, 2.0, 3.0), Quat::from_rotation_z(0.7));
        let r = ray([-20.0, 1.0, 3.5], [1.0, 0.1, 0.0]);
        let b = Solid::Box {
            pose,
            half: Vec3::new(2.0, 1.0, 4.0),
        }
        .cast(&r, 100.0);
        assert_eq!(
            b,
            Cuboid::new(Vec3::new(2.0, 1.0, 4.0)).cast_ray(&pose, &r.ray, 100.0, true)
        );
        assert!(b.is_some());
        let s = Solid::Ball { pose, radius: 2.0 }.cast(&r, 100.0);
        assert_eq!(s, Ball::new(2.0).cast_ray(&pose, &r.ray, 100.0, true));
        assert!(s.is_some());
    }

    /// Asserts the ray from `o` along `d` hits `s` at `t` (within `tol`), the range 100 m.
    fn assert_hit(s: &Solid, o: [f32; 3], d: [f32; 3], t: f32, tol: f32) {
        let hit = s.cast(&ray(o, d), 100.0);
        assert!(hit.is_some_and(|h| (h - t).abs() < tol), "{hit:?} vs {t}");
    }

    #[test]
    fn round_solids_by_hand() {
        // An upright cylinder r = 1, |z| <= 2 at the origin: side hit at 9, cap hit from above.
        let cyl = Primitive::upright(
            Shape::Cylinder {
                radius: 1.0,
                half_height: 2.0,
            },
            [0.0; 3],
            0.4,
            [0; 3],
            2,
        );
        let s = Solid::new(&cyl, Pose::IDENTITY);
        assert_hit(&s, [-10.0, 0.0, 0.0], [1.0, 0.0, 0.0], 9.0, 1e-6);
        assert_hit(&s, [0.5, 0.0, 10.0], [0.0, 0.0, -1.0], 8.0, 1e-6);
        assert_eq!(
            s.cast(&ray([0.0, 0.0, 0.0], [0.0, 1.0, 0.0]), 100.0),
            Some(0.0)
        );
        assert_eq!(
            s.cast(&ray([-10.0, 1.5, 0.0], [1.0, 0.0, 0.0]), 100.0),
            None
        );
        assert_eq!(s.cast(&ray([-10.0, 0.0, 0.0], [1.0, 0.0, 0.0]), 8.0), None);
        // A cone r = 2 at its base (z = -2), apex at z = 2: halfway up its radius is 1.
        let cone = Primitive::upright(
            Shape::Cone {
                radius: 2.0,
                half_height: 2.0,
            },
            [0.0; 3],
            0.0,
            [0; 3],
            2,
        );
        let s = Solid::new(&cone, Pose::IDENTITY);
        assert_hit(&s, [-10.0, 0.0, 0.0], [1.0, 0.0, 0.0], 9.0, 1e-6);
        assert_hit(&s, [0.0, 0.0, 10.0], [0.0, 0.0, -1.0], 8.0, 1e-6);
        assert_hit(&s, [1.5, 0.0, -10.0], [0.0, 0.0, 1.0], 8.0, 1e-6);
        assert_eq!(s.cast(&ray([-10.0, 0.0, 1.5], [1.0, 0.0, 0.0]), 9.0), None);
        // Lying along x (pitch 90 degrees): the cylinder's cap faces the ray.
        let mut lying = cyl;
        (lying.pitch, lying.yaw) = (std::f32::consts::FRAC_PI_2, 0.0);
        let s = Solid::new(&lying, Pose::IDENTITY);
        assert_hit(&s, [-10.0, 0.0, 0.0], [1.0, 0.0, 0.0], 8.0, 1e-5);
    }
}
