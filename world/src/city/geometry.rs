//! Axis-aligned rectangles and boxes: the only geometry the generator reasons with.
//!
//! Layout (blocks, lots, streets) is all axis-aligned, and clearance between placed things is
//! checked on world-frame bounding boxes, so two small types cover every test the generator makes.

use crate::scene::{Primitive, Shape};

/// A rectangle in the ground plane, `min <= max` component-wise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    pub min: [f32; 2],
    pub max: [f32; 2],
}

impl Rect {
    pub fn new(x0: f32, y0: f32, x1: f32, y1: f32) -> Self {
        Self { min: [x0.min(x1), y0.min(y1)], max: [x0.max(x1), y0.max(y1)] }
    }

    pub fn width(&self) -> f32 {
        self.max[0] - self.min[0]
    }

    pub fn depth(&self) -> f32 {
        self.max[1] - self.min[1]
    }

    pub fn min_side(&self) -> f32 {
        self.width().min(self.depth())
    }

    pub fn area(&self) -> f32 {
        self.width() * self.depth()
    }

    pub fn center(&self) -> [f32; 2] {
        [(self.min[0] + self.max[0]) * 0.5, (self.min[1] + self.max[1]) * 0.5]
    }

    /// The rectangle moved inwards by `m` on every side (outwards for negative `m`). Shrinking
    /// past the centre collapses to the centre line instead of inverting.
    pub fn shrink(&self, m: f32) -> Rect {
        self.shrink_xy(m, m)
    }

    pub fn shrink_xy(&self, mx: f32, my: f32) -> Rect {
        let c = self.center();
        let hx = (self.width() * 0.5 - mx).max(0.0);
        let hy = (self.depth() * 0.5 - my).max(0.0);
        Rect::new(c[0] - hx, c[1] - hy, c[0] + hx, c[1] + hy)
    }

    /// The same rectangle moved so its centre is `c`.
    pub fn centred_on(&self, c: [f32; 2]) -> Rect {
        let (hx, hy) = (self.width() * 0.5, self.depth() * 0.5);
        Rect::new(c[0] - hx, c[1] - hy, c[0] + hx, c[1] + hy)
    }

    pub fn contains(&self, other: &Rect) -> bool {
        other.min[0] >= self.min[0]
            && other.min[1] >= self.min[1]
            && other.max[0] <= self.max[0]
            && other.max[1] <= self.max[1]
    }

    /// Whether the interiors intersect (touching edges do not count).
    pub fn overlaps(&self, other: &Rect) -> bool {
        self.min[0] < other.max[0]
            && other.min[0] < self.max[0]
            && self.min[1] < other.max[1]
            && other.min[1] < self.max[1]
    }
}

/// An axis-aligned box in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    pub min: [f32; 3],
    pub max: [f32; 3],
}

impl Aabb {
    /// The empty box: the identity of [`Aabb::union`].
    pub const EMPTY: Aabb = Aabb { min: [f32::INFINITY; 3], max: [f32::NEG_INFINITY; 3] };

    pub fn union(&self, other: &Aabb) -> Aabb {
        let mut out = *self;
        for k in 0..3 {
            out.min[k] = out.min[k].min(other.min[k]);
            out.max[k] = out.max[k].max(other.max[k]);
        }
        out
    }

    pub fn size(&self) -> [f32; 3] {
        [self.max[0] - self.min[0], self.max[1] - self.min[1], self.max[2] - self.min[2]]
    }

    pub fn center(&self) -> [f32; 3] {
        [(self.min[0] + self.max[0]) * 0.5, (self.min[1] + self.max[1]) * 0.5, (self.min[2] + self.max[2]) * 0.5]
    }

    pub fn footprint(&self) -> Rect {
        Rect { min: [self.min[0], self.min[1]], max: [self.max[0], self.max[1]] }
    }

    /// Whether the boxes intersect once grown by `gap` in x and y. Vertically, boxes that merely
    /// touch (an object standing on a roof) do not count as intersecting.
    pub fn clashes(&self, other: &Aabb, gap: f32) -> bool {
        const TOUCH: f32 = 1e-3;
        self.min[0] < other.max[0] + gap
            && other.min[0] < self.max[0] + gap
            && self.min[1] < other.max[1] + gap
            && other.min[1] < self.max[1] + gap
            && self.min[2] < other.max[2] - TOUCH
            && other.min[2] < self.max[2] - TOUCH
    }

    /// The world-frame bounding box of one primitive.
    pub fn of_primitive(p: &Primitive) -> Aabb {
        let half = world_half_extents(&p.shape, p.roll, p.pitch, p.yaw);
        let c = p.center;
        Aabb {
            min: [c[0] - half[0], c[1] - half[1], c[2] - half[2]],
            max: [c[0] + half[0], c[1] + half[1], c[2] + half[2]],
        }
    }

    pub fn of_primitives<'a>(prims: impl IntoIterator<Item = &'a Primitive>) -> Aabb {
        prims.into_iter().fold(Aabb::EMPTY, |acc, p| acc.union(&Aabb::of_primitive(p)))
    }
}

/// `Rz(yaw) * Ry(pitch) * Rx(roll)`, the orientation convention of [`Primitive`].
pub fn rotation(roll: f32, pitch: f32, yaw: f32) -> [[f32; 3]; 3] {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
}

/// Half extents of a rotated shape's world bounding box. Cylinders and cones use the exact disc
/// bound, so an upright cylinder's box stays `radius` wide at any yaw (a box bound would grow it
/// by up to 41% and make round things look bigger than they are to the clearance checks).
fn world_half_extents(shape: &Shape, roll: f32, pitch: f32, yaw: f32) -> [f32; 3] {
    let r = rotation(roll, pitch, yaw);
    match *shape {
        Shape::Ball { radius } => [radius; 3],
        Shape::Cuboid { half_extents: h } => {
            let mut out = [0.0; 3];
            for (i, row) in r.iter().enumerate() {
                out[i] = row[0].abs() * h[0] + row[1].abs() * h[1] + row[2].abs() * h[2];
            }
            out
        }
        Shape::Cylinder { radius, half_height } | Shape::Cone { radius, half_height } => {
            let mut out = [0.0; 3];
            for (i, row) in r.iter().enumerate() {
                let axis = row[2];
                out[i] = axis.abs() * half_height + radius * (1.0 - axis * axis).max(0.0).sqrt();
            }
            out
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f32::consts::FRAC_PI_2;

    #[test]
    fn rotated_cuboid_box_swaps_axes() {
        let p = Primitive::upright(Shape::Cuboid { half_extents: [2.0, 1.0, 0.5] }, [0.0; 3], FRAC_PI_2, [0; 3], 2);
        let b = Aabb::of_primitive(&p);
        assert!((b.max[0] - 1.0).abs() < 1e-5 && (b.max[1] - 2.0).abs() < 1e-5);
    }

    #[test]
    fn lying_cylinder_spans_its_axis() {
        let mut p = Primitive::upright(Shape::Cylinder { radius: 1.0, half_height: 3.0 }, [0.0; 3], 0.0, [0; 3], 2);
        p.pitch = FRAC_PI_2;
        let b = Aabb::of_primitive(&p);
        assert!((b.max[0] - 3.0).abs() < 1e-5 && (b.max[1] - 1.0).abs() < 1e-5);
        assert!((b.max[2] - 1.0).abs() < 1e-5);
    }

    #[test]
    fn touching_boxes_do_not_clash_vertically() {
        let low = Aabb { min: [0.0; 3], max: [10.0, 10.0, 5.0] };
        let high = Aabb { min: [2.0, 2.0, 5.0], max: [4.0, 4.0, 7.0] };
        assert!(!low.clashes(&high, 0.5));
        let sunk = Aabb { min: [2.0, 2.0, 4.0], max: [4.0, 4.0, 7.0] };
        assert!(low.clashes(&sunk, 0.0));
    }
}
