//! Procedural cities and the object catalogue.
//!
//! [`generate_scene`] builds map `id` of the fixed scene set ([`SCENE_COUNT`] maps: twenty
//! Downtown training maps and two unseen maps in other styles) as a [`Scene`] of primitives and
//! described instances. Generation is a pure function of the map id and the [`CityConfig`]: the
//! same inputs give a bit-identical scene ([`Scene::content_hash`]).
//!
//! Module map:
//! * [`config`]: generator settings and their validation;
//! * [`scene_set`]: map ids, styles, seeds and per-map parameters;
//! * `layout`: street grid and block uses; `buildings`: lots and building shapes;
//! * [`catalogue`]: object categories, their models, palettes and held-out flags;
//! * `placement` and `objects`: where objects and trees go, with clearance checks;
//! * `generator`: assembles the scene; [`colours`]: named colours; [`model`]: object models.
//!
//! [`Scene`]: crate::scene::Scene
//! [`Scene::content_hash`]: crate::scene::Scene::content_hash

pub mod catalogue;
pub mod colours;
pub mod config;
pub mod model;
pub mod scene_set;

mod builder;
mod buildings;
mod generator;
mod geometry;
mod layout;
mod objects;
mod placement;

#[cfg(test)]
mod tests;

pub use catalogue::{Category, Footing, Group, catalogue, category, held_out_categories, is_held_out};
pub use config::CityConfig;
pub use scene_set::{
    MapParams, SCENE_COUNT, TRAINING_SCENE_COUNT, generate_scene, is_unseen_map, map_params, scene_seed, style_of,
};

/// Why a scene could not be generated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CityError {
    #[error("unknown scene id {id}: valid ids are 0..={}", .count - 1)]
    UnknownScene { id: u32, count: u32 },
    #[error("invalid city config: {field}: {reason}")]
    InvalidConfig { field: &'static str, reason: String },
}
