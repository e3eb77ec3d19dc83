//! Collects primitives and instances while a scene is generated, handing out instance ids in
//! creation order so the instance list comes out sorted, as [`Scene::instance`] requires.

use super::geometry::Aabb;
use crate::scene::{GROUND_INSTANCE, Instance, InstanceKind, Placement, Primitive, Scene, Style};

#[derive(Debug, Default)]
pub struct SceneBuilder {
    primitives: Vec<Primitive>,
    instances: Vec<Instance>,
}

impl SceneBuilder {
    pub fn new() -> Self {
        Self::default()
    }

    /// The id the next instance will get; the first is the ground's.
    pub fn next_id(&self) -> u32 {
        GROUND_INSTANCE + self.instances.len() as u32
    }

    pub fn primitive_count(&self) -> usize {
        self.primitives.len()
    }

    /// Adds one instance made of `parts` (their instance ids are overwritten) and returns its id.
    /// Its size and position are the bounding box of its parts.
    pub fn add(
        &mut self,
        kind: InstanceKind,
        category: &str,
        colour: &str,
        placement: Option<Placement>,
        mut parts: Vec<Primitive>,
    ) -> u32 {
        debug_assert!(!parts.is_empty(), "an instance needs geometry");
        let id = self.next_id();
        for p in &mut parts {
            p.instance = id;
        }
        let b = Aabb::of_primitives(&parts);
        self.instances.push(Instance {
            id,
            kind,
            category: category.to_string(),
            colour: colour.to_string(),
            size: b.size(),
            position: b.center(),
            placement,
        });
        self.primitives.extend(parts);
        id
    }

    pub fn finish(self, id: u32, seed: u64, style: Style, size: [f32; 2]) -> Scene {
        Scene { id, seed, style, size, primitives: self.primitives, instances: self.instances }
    }
}
