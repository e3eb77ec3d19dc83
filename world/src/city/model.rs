//! Object models: a handful of primitives in the object's own frame, placed into the world by a
//! uniform scale, a yaw and a base point.
//!
//! Model frame: origin on the ground at the object's centre, `x` forward (the long axis of
//! vehicles and boats), `z` up, real-world metres at scale 1. Every model's lowest point is at
//! `z = 0`, so placing it at a base point stands it on that surface.

use std::f32::consts::FRAC_PI_2;

use super::geometry::Aabb;
use crate::scene::{Primitive, Shape};

/// One primitive of a model, in the model frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Part {
    pub shape: Shape,
    pub center: [f32; 3],
    /// Orientation as `Rz(yaw) * Ry(pitch) * Rx(roll)`, like [`Primitive`].
    pub rot: [f32; 3],
    pub color: [u8; 3],
}

/// A model under construction; builder functions append parts with the helpers below.
#[derive(Debug, Clone, Default)]
pub struct Model {
    pub parts: Vec<Part>,
}

impl Model {
    pub fn new() -> Self {
        Self::default()
    }

    /// An axis-aligned box of full `size` whose bottom face is centred on `base`.
    pub fn cuboid(&mut self, color: [u8; 3], base: [f32; 3], size: [f32; 3]) -> &mut Self {
        let half = [size[0] * 0.5, size[1] * 0.5, size[2] * 0.5];
        self.push(Shape::Cuboid { half_extents: half }, [base[0], base[1], base[2] + half[2]], [0.0; 3], color)
    }

    /// A box of full `size` centred on `center` with orientation `rot` (roll, pitch, yaw).
    pub fn tilted(&mut self, color: [u8; 3], center: [f32; 3], size: [f32; 3], rot: [f32; 3]) -> &mut Self {
        let half = [size[0] * 0.5, size[1] * 0.5, size[2] * 0.5];
        self.push(Shape::Cuboid { half_extents: half }, center, rot, color)
    }

    /// An upright cylinder standing on `base`.
    pub fn cylinder(&mut self, color: [u8; 3], base: [f32; 3], radius: f32, height: f32) -> &mut Self {
        let hh = height * 0.5;
        self.push(Shape::Cylinder { radius, half_height: hh }, [base[0], base[1], base[2] + hh], [0.0; 3], color)
    }

    /// An upright cone standing on `base`, apex up.
    pub fn cone(&mut self, color: [u8; 3], base: [f32; 3], radius: f32, height: f32) -> &mut Self {
        let hh = height * 0.5;
        self.push(Shape::Cone { radius, half_height: hh }, [base[0], base[1], base[2] + hh], [0.0; 3], color)
    }

    pub fn ball(&mut self, color: [u8; 3], center: [f32; 3], radius: f32) -> &mut Self {
        self.push(Shape::Ball { radius }, center, [0.0; 3], color)
    }

    /// A cylinder lying along the model's `x` axis (tanks, hulls, drums).
    pub fn cylinder_x(&mut self, color: [u8; 3], center: [f32; 3], radius: f32, length: f32) -> &mut Self {
        self.push(Shape::Cylinder { radius, half_height: length * 0.5 }, center, [0.0, FRAC_PI_2, 0.0], color)
    }

    /// A cylinder lying along the model's `y` axis (wheels on an axle, clock faces).
    pub fn cylinder_y(&mut self, color: [u8; 3], center: [f32; 3], radius: f32, length: f32) -> &mut Self {
        self.push(Shape::Cylinder { radius, half_height: length * 0.5 }, center, [FRAC_PI_2, 0.0, 0.0], color)
    }

    /// Any shape with any orientation, centred on `center`.
    pub fn push(&mut self, shape: Shape, center: [f32; 3], rot: [f32; 3], color: [u8; 3]) -> &mut Self {
        self.parts.push(Part { shape, center, rot, color });
        self
    }

    /// The model's bounding box in its own frame at scale 1.
    pub fn aabb(&self) -> Aabb {
        Aabb::of_primitives(&self.place(1.0, 0.0, [0.0; 3], 0))
    }

    /// The model's primitives in the world: scaled by `scale` about the model origin, turned by
    /// `yaw` about `z`, with the origin moved to `base`. Turning about `z` composes with each
    /// part's own `Rz * Ry * Rx` by adding yaws, so parts keep the primitive convention exactly.
    pub fn place(&self, scale: f32, yaw: f32, base: [f32; 3], instance: u32) -> Vec<Primitive> {
        let (s, c) = yaw.sin_cos();
        self.parts
            .iter()
            .map(|p| {
                let [x, y, z] = p.center.map(|v| v * scale);
                Primitive {
                    shape: scale_shape(p.shape, scale),
                    center: [base[0] + c * x - s * y, base[1] + s * x + c * y, base[2] + z],
                    roll: p.rot[0],
                    pitch: p.rot[1],
                    yaw: p.rot[2] + yaw,
                    color: p.color,
                    instance,
                }
            })
            .collect()
    }
}

fn scale_shape(shape: Shape, k: f32) -> Shape {
    match shape {
        Shape::Cuboid { half_extents } => Shape::Cuboid { half_extents: half_extents.map(|v| v * k) },
        Shape::Cylinder { radius, half_height } => Shape::Cylinder { radius: radius * k, half_height: half_height * k },
        Shape::Cone { radius, half_height } => Shape::Cone { radius: radius * k, half_height: half_height * k },
        Shape::Ball { radius } => Shape::Ball { radius: radius * k },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn placing_scales_turns_and_moves() {
        let mut m = Model::new();
        m.cuboid([1, 2, 3], [2.0, 0.0, 0.0], [2.0, 1.0, 1.0]);
        let p = m.place(2.0, FRAC_PI_2, [10.0, 20.0, 5.0], 7);
        assert_eq!(p.len(), 1);
        let b = Aabb::of_primitive(&p[0]);
        // Centre (2, 0, 0.5) scaled to (4, 0, 1), turned to (0, 4, 1), moved by the base.
        assert!((b.center()[0] - 10.0).abs() < 1e-4);
        assert!((b.center()[1] - 24.0).abs() < 1e-4);
        assert!((b.min[2] - 5.0).abs() < 1e-4);
        assert!((b.size()[0] - 2.0).abs() < 1e-4 && (b.size()[1] - 4.0).abs() < 1e-4);
        assert_eq!(p[0].instance, 7);
    }
}
