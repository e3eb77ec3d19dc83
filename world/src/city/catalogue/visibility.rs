//! Test-only check that every category shows up in the default camera.
//!
//! Mirrors the project's camera (64x64 pixels, 90 degree horizontal field of view, one ray per
//! pixel centre, level view) looking at a lone object from 20, 35 and 50 m at 16 bearings, eye
//! 8 m above the object's top. A category passes if at most 2 of those 48 views hit it with fewer
//! than 4 rays. Thin things (poles, chains, flags seen edge-on) fail this easily, which is why
//! street furniture in the catalogue is chunkier and larger than its real-world counterpart.

use super::catalogue;
use crate::city::geometry::{Aabb, rotation};
use crate::scene::{Primitive, Shape};

/// Distance along the ray `o + t d` to the primitive, if it is hit.
fn hit(p: &Primitive, o: [f32; 3], d: [f32; 3]) -> Option<f32> {
    let r = rotation(p.roll, p.pitch, p.yaw);
    // Into the primitive's frame: R^T (v - c).
    let local = |v: [f32; 3]| [0, 1, 2].map(|j| r[0][j] * v[0] + r[1][j] * v[1] + r[2][j] * v[2]);
    let o = local([o[0] - p.center[0], o[1] - p.center[1], o[2] - p.center[2]]);
    let d = local(d);
    let first = |ts: &[f32]| ts.iter().copied().filter(|t| *t > 0.0).reduce(f32::min);
    match p.shape {
        Shape::Cuboid { half_extents: h } => {
            let (mut t0, mut t1) = (f32::NEG_INFINITY, f32::INFINITY);
            for k in 0..3 {
                let (a, b) = ((-h[k] - o[k]) / d[k], (h[k] - o[k]) / d[k]);
                t0 = t0.max(a.min(b));
                t1 = t1.min(a.max(b));
            }
            (t0 <= t1).then_some(t0).filter(|t| *t > 0.0)
        }
        Shape::Ball { radius } => {
            let b = o[0] * d[0] + o[1] * d[1] + o[2] * d[2];
            let c = o.iter().map(|v| v * v).sum::<f32>() - radius * radius;
            let disc = b * b - c;
            (disc >= 0.0).then(|| -b - disc.sqrt()).filter(|t| *t > 0.0)
        }
        Shape::Cylinder { radius, half_height: hh } | Shape::Cone { radius, half_height: hh } => {
            // Radius at height z: constant for a cylinder, shrinking to the apex for a cone.
            let k = if matches!(p.shape, Shape::Cone { .. }) { radius / (2.0 * hh) } else { 0.0 };
            let rad = |z: f32| if k > 0.0 { k * (hh - z) } else { radius };
            let mut ts = Vec::new();
            let (a, b, c) = if k > 0.0 {
                let w = hh - o[2];
                (
                    d[0] * d[0] + d[1] * d[1] - k * k * d[2] * d[2],
                    2.0 * (o[0] * d[0] + o[1] * d[1] + k * k * w * d[2]),
                    o[0] * o[0] + o[1] * o[1] - k * k * w * w,
                )
            } else {
                (
                    d[0] * d[0] + d[1] * d[1],
                    2.0 * (o[0] * d[0] + o[1] * d[1]),
                    o[0] * o[0] + o[1] * o[1] - radius * radius,
                )
            };
            let disc = b * b - 4.0 * a * c;
            if a.abs() > 1e-12 && disc >= 0.0 {
                for t in [(-b - disc.sqrt()) / (2.0 * a), (-b + disc.sqrt()) / (2.0 * a)] {
                    if (o[2] + t * d[2]).abs() <= hh {
                        ts.push(t);
                    }
                }
            }
            for z in [-hh, hh] {
                let t = (z - o[2]) / d[2];
                let (x, y) = (o[0] + t * d[0], o[1] + t * d[1]);
                if x * x + y * y <= rad(z) * rad(z) {
                    ts.push(t);
                }
            }
            first(&ts)
        }
    }
}

/// Whether the ray meets the box at all: a cheap filter before the exact shapes.
fn crosses(b: &Aabb, o: [f32; 3], d: [f32; 3]) -> bool {
    let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
    for k in 0..3 {
        let (a, c) = ((b.min[k] - o[k]) / d[k], (b.max[k] - o[k]) / d[k]);
        t0 = t0.max(a.min(c));
        t1 = t1.min(a.max(c));
    }
    t0 <= t1
}

/// Rays of a 64x64, 90 degree view from `eye` that hit any of `prims`.
fn pixels(prims: &[Primitive], eye: [f32; 3], yaw: f32) -> usize {
    let bounds = &Aabb::of_primitives(prims);
    let (s, c) = yaw.sin_cos();
    let mut n = 0;
    for v in 0..64 {
        for u in 0..64 {
            let left = -((2.0 * (u as f32 + 0.5) / 64.0) - 1.0);
            let up = -((2.0 * (v as f32 + 0.5) / 64.0) - 1.0);
            let d = [c + s * -left, s - c * -left, up];
            let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let d = d.map(|x| x / len);
            if crosses(bounds, eye, d) && prims.iter().any(|p| hit(p, eye, d).is_some()) {
                n += 1;
            }
        }
    }
    n
}

#[test]
fn every_category_is_visible_from_20_to_50_m() {
    for cat in catalogue() {
        let prims = cat.model(cat.palette[0].1).place(cat.scale[0], 0.0, [0.0; 3], 0);
        let b = Aabb::of_primitives(&prims);
        let centre = b.center();
        let mut faint = Vec::new();
        for dist in [20.0f32, 35.0, 50.0] {
            for k in 0..16 {
                let a = k as f32 * std::f32::consts::TAU / 16.0 + 0.1;
                let eye = [centre[0] + dist * a.cos(), centre[1] + dist * a.sin(), b.max[2] + 8.0];
                let n = pixels(&prims, eye, (centre[1] - eye[1]).atan2(centre[0] - eye[0]));
                if n < 4 {
                    faint.push((dist, k, n));
                }
            }
        }
        assert!(faint.len() <= 2, "{} is faint in {} of 48 views: {faint:?}", cat.name, faint.len());
    }
}
