//! Plane geometry shared by generation and verification.
//!
//! Both sides of the contract (what the generator says, what [`verify`](super::verify) accepts)
//! evaluate spatial statements with these same functions, so an instruction that verifies says
//! exactly what the geometry shows. Everything here is horizontal (x, y): bearings, "on your
//! left" and "next to" are statements about the map, not about heights.

use openvln_schemas::Vec3;
use openvln_world::scene::{Instance, InstanceKind, Placement, Scene, Shape};

/// A horizontal point, metres.
pub(crate) type P2 = [f64; 2];

/// An instance's horizontal centre.
pub(crate) fn xy(i: &Instance) -> P2 {
    [i.position[0] as f64, i.position[1] as f64]
}

pub(crate) fn dist2d(a: P2, b: P2) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Height of an instance's bounding box.
pub(crate) fn height(i: &Instance) -> f64 {
    i.size[2] as f64
}

/// Bounding-box volume, the measure behind "large" and "small".
pub(crate) fn volume(i: &Instance) -> f64 {
    i.size.iter().map(|&v| v as f64).product()
}

/// An axis-aligned horizontal rectangle: an instance's footprint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Rect {
    pub min: P2,
    pub max: P2,
}

impl Rect {
    pub fn of(i: &Instance) -> Self {
        let (c, h) = (xy(i), [i.size[0] as f64 / 2.0, i.size[1] as f64 / 2.0]);
        Self { min: [c[0] - h[0], c[1] - h[1]], max: [c[0] + h[0], c[1] + h[1]] }
    }

    pub fn contains(&self, p: P2) -> bool {
        (self.min[0]..=self.max[0]).contains(&p[0]) && (self.min[1]..=self.max[1]).contains(&p[1])
    }

    /// The rectangle's point nearest to `p`.
    pub fn nearest(&self, p: P2) -> P2 {
        [p[0].clamp(self.min[0], self.max[0]), p[1].clamp(self.min[1], self.max[1])]
    }

    /// Distance between two rectangles (0 when they touch or overlap).
    pub fn gap(&self, o: &Rect) -> f64 {
        let dx = (o.min[0] - self.max[0]).max(self.min[0] - o.max[0]).max(0.0);
        let dy = (o.min[1] - self.max[1]).max(self.min[1] - o.max[1]).max(0.0);
        dx.hypot(dy)
    }
}

/// Nearest point of a path to a query point.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Closest {
    /// Arc length (horizontal) of the nearest path point.
    pub s: f64,
    pub dist: f64,
    /// Signed offset across the local direction of travel, positive to the left.
    pub lateral: f64,
}

/// A path's horizontal projection. Vertical climbs and descents collapse to single points, so
/// "left" and "along the way" refer to where the drone travels over the map.
#[derive(Debug, Clone)]
pub(crate) struct PathGeom {
    pts: Vec<P2>,
    cum: Vec<f64>,
    pub total: f64,
}

/// Sampling step for rectangle distances, metres.
const SAMPLE_M: f64 = 1.0;

impl PathGeom {
    /// `None` when the path covers less than a metre horizontally (nothing is passed on the way).
    pub fn new(path: &[Vec3]) -> Option<Self> {
        let mut pts: Vec<P2> = Vec::new();
        for p in path {
            let q = [p[0], p[1]];
            if pts.last().is_none_or(|l| dist2d(*l, q) > 0.05) {
                pts.push(q);
            }
        }
        let mut cum = vec![0.0];
        for w in pts.windows(2) {
            cum.push(cum.last().copied().unwrap_or(0.0) + dist2d(w[0], w[1]));
        }
        let total = cum.last().copied().unwrap_or(0.0);
        (total >= 1.0).then_some(Self { pts, cum, total })
    }

    fn segments(&self) -> impl Iterator<Item = (f64, P2, P2, f64)> + '_ {
        self.pts.windows(2).zip(&self.cum).map(|(w, &s0)| (s0, w[0], w[1], dist2d(w[0], w[1])))
    }

    /// Nearest point of the path to `p` (used by the tests to cross-check `rect_closest`).
    #[cfg(test)]
    pub fn closest(&self, p: P2) -> Closest {
        let mut best = Closest { s: 0.0, dist: f64::INFINITY, lateral: 0.0 };
        for (s0, a, b, len) in self.segments() {
            let d = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
            let t = ((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]).clamp(0.0, len);
            let q = [a[0] + d[0] * t, a[1] + d[1] * t];
            let dist = dist2d(p, q);
            if dist < best.dist - 1e-9 {
                let lateral = d[0] * (p[1] - a[1]) - d[1] * (p[0] - a[0]);
                best = Closest { s: s0 + t, dist, lateral };
            }
        }
        best
    }

    /// Nearest approach of the path to a footprint, sampled every metre: the distance, the arc
    /// length there (the middle of the first stretch over the rectangle, when it passes over),
    /// and which side the rectangle is on (as in [`Closest::lateral`]).
    pub fn rect_closest(&self, r: &Rect) -> Closest {
        let mut best = Closest { s: 0.0, dist: f64::INFINITY, lateral: 0.0 };
        let mut over: Option<(f64, f64)> = None;
        let mut over_done = false;
        for (s0, a, b, len) in self.segments() {
            let d = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
            let n = (len / SAMPLE_M).ceil().max(1.0) as usize;
            for k in 0..=n {
                let t = len * k as f64 / n as f64;
                let p = [a[0] + d[0] * t, a[1] + d[1] * t];
                let q = r.nearest(p);
                let dist = dist2d(p, q);
                if dist <= 0.0 {
                    if !over_done {
                        over = Some((over.map_or(s0 + t, |o| o.0), s0 + t));
                    }
                } else if over.is_some() {
                    over_done = true;
                }
                if dist < best.dist - 1e-9 {
                    let lateral = d[0] * (q[1] - p[1]) - d[1] * (q[0] - p[0]);
                    best = Closest { s: s0 + t, dist, lateral };
                }
            }
        }
        if let Some((s_in, s_out)) = over {
            best.s = (s_in + s_out) / 2.0;
        }
        best
    }
}

/// A primitive's footprint, for "in the park" / "on the square" containment.
#[derive(Debug, Clone, Copy)]
struct Footprint {
    center: P2,
    half: P2,
    yaw: f64,
}

impl Footprint {
    fn contains(&self, p: P2) -> bool {
        let (dx, dy) = (p[0] - self.center[0], p[1] - self.center[1]);
        let (s, c) = self.yaw.sin_cos();
        let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
        lx.abs() <= self.half[0] && ly.abs() <= self.half[1]
    }
}

/// The parts of a scene instructions talk about, looked up once per instruction.
pub(crate) struct SceneIndex<'a> {
    pub scene: &'a Scene,
    pub objects: Vec<&'a Instance>,
    pub buildings: Vec<&'a Instance>,
    /// Parks, gardens, squares, quays and water, with their primitives' footprints (a basin's
    /// quay is four strips around the water, so its bounding box would be wrong).
    areas: Vec<(&'a Instance, Vec<Footprint>)>,
}

/// An object this far or more above a building's base can be on its roof, metres.
const MIN_ROOF_Z: f64 = 1.0;
/// Slack between an object's bottom and a roof top, metres.
const ROOF_SLACK_M: f64 = 0.5;

impl<'a> SceneIndex<'a> {
    pub fn new(scene: &'a Scene) -> Self {
        let of_kind = |k: InstanceKind| scene.instances.iter().filter(move |i| i.kind == k).collect::<Vec<_>>();
        let mut areas: Vec<(&Instance, Vec<Footprint>)> = scene
            .instances
            .iter()
            .filter(|i| matches!(i.kind, InstanceKind::Park | InstanceKind::Square | InstanceKind::Water))
            .map(|i| (i, Vec::new()))
            .collect();
        for p in &scene.primitives {
            let Ok(k) = areas.binary_search_by_key(&p.instance, |a| a.0.id) else { continue };
            let h = match p.shape {
                Shape::Cuboid { half_extents } => [half_extents[0] as f64, half_extents[1] as f64],
                other => {
                    let e = other.local_half_extents();
                    [e[0] as f64, e[1] as f64]
                }
            };
            areas[k].1.push(Footprint { center: [p.center[0] as f64, p.center[1] as f64], half: h, yaw: p.yaw as f64 });
        }
        Self { scene, objects: of_kind(InstanceKind::Object), buildings: of_kind(InstanceKind::Building), areas }
    }

    pub fn instance(&self, id: u32) -> Option<&'a Instance> {
        self.scene.instance(id)
    }

    /// Objects whose centres lie within `r` of `p`.
    pub fn objects_near(&self, p: P2, r: f64) -> impl Iterator<Item = &'a Instance> + '_ {
        self.objects.iter().copied().filter(move |o| dist2d(xy(o), p) <= r)
    }

    /// The building whose roof a roof-placed object stands on.
    pub fn building_under(&self, o: &Instance) -> Option<&'a Instance> {
        if o.placement != Some(Placement::Roof) {
            return None;
        }
        let bottom = o.position[2] as f64 - o.size[2] as f64 / 2.0;
        self.buildings.iter().copied().find(|b| {
            let top = b.position[2] as f64 + b.size[2] as f64 / 2.0;
            Rect::of(b).contains(xy(o)) && bottom >= MIN_ROOF_Z && bottom <= top + ROOF_SLACK_M
        })
    }

    /// Areas (parks, squares, quays, water) whose surface contains `p`.
    pub fn areas_containing(&self, p: P2) -> impl Iterator<Item = &'a Instance> + '_ {
        self.areas.iter().filter(move |(_, f)| f.iter().any(|f| f.contains(p))).map(|(i, _)| *i)
    }

    /// Whether the area instance `area` contains `p`.
    pub fn area_contains(&self, area: u32, p: P2) -> bool {
        self.areas.iter().any(|(i, f)| i.id == area && f.iter().any(|f| f.contains(p)))
    }

    /// Every area instance (for landmarks).
    pub fn areas(&self) -> impl Iterator<Item = &'a Instance> + '_ {
        self.areas.iter().map(|(i, _)| *i)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lateral_is_positive_to_the_left_of_travel() {
        let path = PathGeom::new(&[[0.0, 0.0, 5.0], [0.0, 0.0, 20.0], [100.0, 0.0, 20.0]]).unwrap();
        assert!((path.total - 100.0).abs() < 1e-9);
        let c = path.closest([30.0, 10.0]);
        assert!((c.s - 30.0).abs() < 1e-9 && (c.dist - 10.0).abs() < 1e-9 && c.lateral > 0.0);
        assert!(path.closest([30.0, -10.0]).lateral < 0.0);
        let r = Rect { min: [40.0, -5.0], max: [60.0, 5.0] };
        let rc = path.rect_closest(&r);
        assert_eq!(rc.dist, 0.0);
        assert!((rc.s - 50.0).abs() < 1.0);
        let side = path.rect_closest(&Rect { min: [40.0, -30.0], max: [60.0, -10.0] });
        assert!((side.dist - 10.0).abs() < 1e-9 && side.lateral < 0.0);
    }

    #[test]
    fn vertical_paths_have_no_horizontal_geometry() {
        assert!(PathGeom::new(&[[1.0, 1.0, 0.0], [1.0, 1.0, 50.0]]).is_none());
    }
}
