//! A scene: the static geometry of one city as plain data, before it becomes a rapier world.
//!
//! Everything is built from four primitive shapes. Cylinders and cones have their axis along the
//! primitive's local `z`; a cone's apex is at `+half_height`. Frames follow `openvln-schemas`
//! (ENU, z up, metres; the ground's top face is `z = 0`).

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// Instance id 0 is reserved for "nothing" (sky) in the instance channel.
pub const SKY_INSTANCE: u32 = 0;
/// The ground plane's instance id.
pub const GROUND_INSTANCE: u32 = 1;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Shape {
    Cuboid { half_extents: [f32; 3] },
    Cylinder { radius: f32, half_height: f32 },
    Cone { radius: f32, half_height: f32 },
    Ball { radius: f32 },
}

impl Shape {
    /// Half extents of the shape's local axis-aligned bounding box.
    pub fn local_half_extents(&self) -> [f32; 3] {
        match *self {
            Shape::Cuboid { half_extents } => half_extents,
            Shape::Cylinder { radius, half_height } | Shape::Cone { radius, half_height } => {
                [radius, radius, half_height]
            }
            Shape::Ball { radius } => [radius; 3],
        }
    }
}

/// One solid piece of geometry with its colour and the instance it belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Primitive {
    pub shape: Shape,
    /// Centre of the shape, world frame.
    pub center: [f32; 3],
    /// Orientation as `Rz(yaw) * Ry(pitch) * Rx(roll)`, radians.
    pub roll: f32,
    pub pitch: f32,
    pub yaw: f32,
    /// Albedo, sRGB.
    pub color: [u8; 3],
    pub instance: u32,
}

impl Primitive {
    /// An upright primitive rotated only about z.
    pub fn upright(shape: Shape, center: [f32; 3], yaw: f32, color: [u8; 3], instance: u32) -> Self {
        Self { shape, center, roll: 0.0, pitch: 0.0, yaw, color, instance }
    }
}

/// What kind of thing an instance is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InstanceKind {
    Ground,
    Road,
    Building,
    Park,
    Square,
    Water,
    Object,
}

impl InstanceKind {
    /// The kind as its serde name ("building").
    pub fn name(self) -> &'static str {
        match self {
            Self::Ground => "ground",
            Self::Road => "road",
            Self::Building => "building",
            Self::Park => "park",
            Self::Square => "square",
            Self::Water => "water",
            Self::Object => "object",
        }
    }
}

/// Where an object of a category belongs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Placement {
    Roof,
    Street,
    Park,
    Square,
    Waterfront,
}

/// A described thing in the scene: a building, a park, a placed object. Instructions name these.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Instance {
    pub id: u32,
    pub kind: InstanceKind,
    /// Catalogue category for objects ("water tower"), or a kind word ("building", "park").
    pub category: String,
    /// Colour name of the dominant colour ("red").
    pub colour: String,
    /// Size of the instance's axis-aligned bounding box, metres.
    pub size: [f32; 3],
    /// Centre of the instance's bounding box, world frame.
    pub position: [f32; 3],
    /// Where it stands (objects only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub placement: Option<Placement>,
}

/// The visual and layout style of a scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Style {
    /// Dense street grid, tall towers (the 20 training maps).
    Downtown,
    /// Unseen map: quays, water basins, warehouses, cranes.
    Harbour,
    /// Unseen map: low houses scattered among large parks.
    ParkTown,
}

/// A generated city.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    pub id: u32,
    pub seed: u64,
    pub style: Style,
    /// Extent along x and y; the scene spans `[0, size[0]] x [0, size[1]]`.
    pub size: [f32; 2],
    pub primitives: Vec<Primitive>,
    pub instances: Vec<Instance>,
}

impl Scene {
    /// A hand-made scene for tests and experiments: open ground 1 km across (top face at z = 0)
    /// with the given boxes (centre, half extents) as buildings, instance ids 2, 3, ...
    pub fn open_ground(boxes: &[([f32; 3], [f32; 3])]) -> Scene {
        let mut scene = Scene { id: 0, seed: 0, style: Style::Downtown, size: [1000.0, 1000.0], primitives: vec![], instances: vec![] };
        scene.add(InstanceKind::Ground, GROUND_INSTANCE, "ground", "grey", [500.0, 500.0, -0.5], [600.0, 600.0, 0.5], [90, 90, 90]);
        for (k, (c, h)) in boxes.iter().enumerate() {
            scene.add(InstanceKind::Building, 2 + k as u32, "building", "beige", *c, *h, [200, 180, 160]);
        }
        scene
    }

    /// Adds one axis-aligned box as a new instance (ids must stay increasing).
    #[allow(clippy::too_many_arguments)]
    pub fn add(
        &mut self,
        kind: InstanceKind,
        id: u32,
        category: &str,
        colour: &str,
        center: [f32; 3],
        half_extents: [f32; 3],
        color: [u8; 3],
    ) {
        self.primitives.push(Primitive::upright(Shape::Cuboid { half_extents }, center, 0.0, color, id));
        self.instances.push(Instance {
            id,
            kind,
            category: category.into(),
            colour: colour.into(),
            size: half_extents.map(|h| 2.0 * h),
            position: center,
            placement: None,
        });
    }

    pub fn instance(&self, id: u32) -> Option<&Instance> {
        // Instances are stored sorted by id, so a binary search suffices.
        self.instances.binary_search_by_key(&id, |i| i.id).ok().map(|k| &self.instances[k])
    }

    /// The scene as the wire contract carries it (dashboards and recordings draw it).
    pub fn geometry(&self) -> openvln_schemas::SceneGeometry {
        use openvln_schemas::{PrimitiveShape, ScenePrimitive};
        let primitives = self
            .primitives
            .iter()
            .map(|p| {
                let shape = match p.shape {
                    Shape::Cuboid { .. } => PrimitiveShape::Cuboid,
                    Shape::Cylinder { .. } => PrimitiveShape::Cylinder,
                    Shape::Cone { .. } => PrimitiveShape::Cone,
                    Shape::Ball { .. } => PrimitiveShape::Ball,
                };
                ScenePrimitive {
                    shape,
                    center: p.center,
                    half_extents: p.shape.local_half_extents(),
                    roll: p.roll,
                    pitch: p.pitch,
                    yaw: p.yaw,
                    color: p.color,
                    kind: self.instance(p.instance).map_or("other", |i| i.kind.name()).into(),
                }
            })
            .collect();
        openvln_schemas::SceneGeometry { scene: self.id, size: self.size, primitives }
    }

    pub fn objects(&self) -> impl Iterator<Item = &Instance> {
        self.instances.iter().filter(|i| i.kind == InstanceKind::Object)
    }

    /// Height of the tallest primitive top, metres.
    pub fn max_height(&self) -> f32 {
        self.primitives
            .iter()
            .map(|p| {
                let h = p.shape.local_half_extents();
                let up = if p.roll == 0.0 && p.pitch == 0.0 { h[2] } else { h.into_iter().fold(0.0, f32::max) };
                p.center[2] + up
            })
            .fold(0.0, f32::max)
    }

    /// SHA-256 over every primitive and instance, bit for bit: equal hashes mean equal scenes.
    pub fn content_hash(&self) -> String {
        let mut h = Sha256::new();
        h.update(self.id.to_le_bytes());
        h.update(self.seed.to_le_bytes());
        h.update(serde_json::to_vec(&(self.style, self.size)).expect("scene header serialises"));
        for p in &self.primitives {
            let (tag, vals): (u8, [f32; 3]) = match p.shape {
                Shape::Cuboid { half_extents } => (0, half_extents),
                Shape::Cylinder { radius, half_height } => (1, [radius, half_height, 0.0]),
                Shape::Cone { radius, half_height } => (2, [radius, half_height, 0.0]),
                Shape::Ball { radius } => (3, [radius, 0.0, 0.0]),
            };
            h.update([tag]);
            for v in vals.iter().chain(&p.center).chain(&[p.roll, p.pitch, p.yaw]) {
                h.update(v.to_bits().to_le_bytes());
            }
            h.update(p.color);
            h.update(p.instance.to_le_bytes());
        }
        for i in &self.instances {
            h.update(serde_json::to_vec(i).expect("instance serialises"));
        }
        h.finalize().iter().map(|b| format!("{b:02x}")).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn geometry_carries_every_primitive_with_its_kind() {
        let scene = Scene::open_ground(&[([10.0, 20.0, 5.0], [2.0, 3.0, 5.0])]);
        let g = scene.geometry();
        assert_eq!(g.primitives.len(), scene.primitives.len());
        let kinds: Vec<&str> = g.primitives.iter().map(|p| p.kind.as_str()).collect();
        assert_eq!(kinds, ["ground", "building"]);
        assert_eq!(g.primitives[1].center, [10.0, 20.0, 5.0]);
        assert_eq!(g.primitives[1].half_extents, [2.0, 3.0, 5.0]);
        for k in [
            InstanceKind::Ground,
            InstanceKind::Road,
            InstanceKind::Building,
            InstanceKind::Park,
            InstanceKind::Square,
            InstanceKind::Water,
            InstanceKind::Object,
        ] {
            assert_eq!(serde_json::to_value(k).unwrap(), k.name(), "{k:?}");
        }
    }
}
