//! Generator settings shared by every map of the scene set. Per-map variety (density, heights,
//! block sizes) is derived from these by [`super::scene_set::map_params`], so one config file
//! describes the whole set.

use serde::{Deserialize, Serialize};

use super::CityError;

/// Settings for the procedural city generator. Every field has a default (see [`Default`]), so a
/// TOML table only needs the fields it changes; each field's doc gives its range, checked by
/// [`CityConfig::validate`]. The ranges keep generation bounded: extents, block sizes and the
/// primitive budget cap how many blocks, lots and placement draws a scene can need.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CityConfig {
    /// Base seed, mixed with the map id into each map's seed. Default 0; any value.
    pub seed: u64,
    /// Scene extent along x and y, metres. Default `[1000, 1000]`: about a square kilometre, the
    /// scale of a TravelUAV map. Range: each in [40 + 2 `street_width_m`, 10000] (one block between two streets).
    pub size_m: [f32; 2],
    /// Nominal side of a city block, metres (maps scale it by 0.75-1.3). Default 110; range
    /// [40, 1000].
    pub block_size_m: f32,
    /// Street width kerb to kerb plus sidewalks, metres. Default 24: wide enough that a street is a
    /// comfortable flight corridor for a drone between the facades. Range [4, 100].
    pub street_width_m: f32,
    /// Sidewalk width on each side of a street, metres. Default 4; range [0, `street_width_m` / 4].
    pub sidewalk_width_m: f32,
    /// Building height range, metres. Default `[10, 150]`; minimum in [1, 1000], maximum in
    /// [minimum, 1000].
    pub building_height_m: [f32; 2],
    /// Fraction of blocks that are parks (before per-map variation). Default 0.12; range [0, 0.6].
    pub park_fraction: f32,
    /// Fraction of blocks that are open paved squares (before per-map variation). Default 0.08;
    /// range [0, 0.6], and parks plus squares at most 0.8.
    pub square_fraction: f32,
    /// Catalogue objects to place per scene, not counting the trees that fill parks. Default 600
    /// (about one object per 50 m of street plus roofs, parks, squares and quays). Range
    /// 0..=[`MAX_OBJECTS`] and at most `max_primitives` (every object has a primitive).
    pub object_count: u32,
    /// Trees per hectare of park (styles scale this). Default 24; range [0, 1000] (one tree per
    /// 10 m^2 is already a thicket).
    pub park_tree_density_per_ha: f32,
    /// How far the ground plane extends beyond the scene on every side, metres. Default 100, so a
    /// camera near the edge still sees ground rather than sky below the horizon. Range [0, 1000].
    pub ground_margin_m: f32,
    /// Upper bound on primitives per scene; object and tree placement stops before exceeding it.
    /// Default 6000, which keeps ray-casting cheap. Range 1000..=[`MAX_PRIMITIVES`].
    pub max_primitives: u32,
}

impl Default for CityConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            size_m: [1000.0, 1000.0],
            block_size_m: 110.0,
            street_width_m: 24.0,
            sidewalk_width_m: 4.0,
            building_height_m: [10.0, 150.0],
            park_fraction: 0.12,
            square_fraction: 0.08,
            object_count: 600,
            park_tree_density_per_ha: 24.0,
            ground_margin_m: 100.0,
            max_primitives: 6000,
        }
    }
}

/// Smallest block the layout will make, metres: room for one lot with setbacks.
pub(crate) const MIN_BLOCK_M: f32 = 40.0;
/// Largest scene extent, metres; the clearance grid and primitive budget are sized for cities,
/// not countries.
pub const MAX_SIZE_M: f32 = 10_000.0;
/// Largest ground margin, metres.
pub const MAX_MARGIN_M: f32 = 1_000.0;
/// Largest nominal block side, metres.
pub const MAX_BLOCK_M: f32 = 1_000.0;
/// Widest street, metres.
pub const MAX_STREET_M: f32 = 100.0;
/// Tallest building, metres.
pub const MAX_HEIGHT_M: f32 = 1_000.0;
/// Densest park, trees per hectare.
pub const MAX_TREES_PER_HA: f32 = 1_000.0;
/// Largest object count. A harbour map places 1.5 times the count, with a fixed number of draws
/// per object, so this also bounds the placement work.
pub const MAX_OBJECTS: u32 = 20_000;
/// Largest primitive budget: memory and ray-casting cost grow with it.
pub const MAX_PRIMITIVES: u32 = 100_000;

impl CityConfig {
    /// Checks every field, naming the first offending one.
    pub fn validate(&self) -> Result<(), CityError> {
        let bad =
            |field: &'static str, reason: String| Err(CityError::InvalidConfig { field, reason });
        // `contains` is false for NaN, so every check below also rejects non-finite values.
        let within = |v: f32, lo: f32, hi: f32| (lo..=hi).contains(&v);
        if !within(self.street_width_m, 4.0, MAX_STREET_M) {
            return bad(
                "street_width_m",
                format!(
                    "= {} is outside its range [4, {MAX_STREET_M}] m",
                    self.street_width_m
                ),
            );
        }
        if !within(self.sidewalk_width_m, 0.0, self.street_width_m / 4.0) {
            return bad(
                "sidewalk_width_m",
                format!(
                    "must be in [0, street_width_m / 4], got {}",
                    self.sidewalk_width_m
                ),
            );
        }
        if !within(self.block_size_m, MIN_BLOCK_M, MAX_BLOCK_M) {
            return bad(
                "block_size_m",
                format!(
                    "= {} is outside its range [{MIN_BLOCK_M}, {MAX_BLOCK_M}] m",
                    self.block_size_m
                ),
            );
        }
        // At least one block between two streets.
        let need = MIN_BLOCK_M + 2.0 * self.street_width_m;
        if !self.size_m.iter().all(|&v| within(v, need, MAX_SIZE_M)) {
            return bad(
                "size_m",
                format!(
                    "= {:?} is outside its range: each extent in [{need}, {MAX_SIZE_M}] m",
                    self.size_m
                ),
            );
        }
        let [lo, hi] = self.building_height_m;
        if !(within(lo, 1.0, MAX_HEIGHT_M) && within(hi, 1.0, MAX_HEIGHT_M)) {
            return bad(
                "building_height_m",
                format!(
                    "heights must be in [1, {MAX_HEIGHT_M}] m, got {:?}",
                    self.building_height_m
                ),
            );
        }
        if lo > hi {
            return bad(
                "building_height_m",
                format!("minimum {lo} exceeds maximum {hi}"),
            );
        }
        for (field, v) in [
            ("park_fraction", self.park_fraction),
            ("square_fraction", self.square_fraction),
        ] {
            if !within(v, 0.0, 0.6) {
                return bad(field, format!("must be in [0, 0.6], got {v}"));
            }
        }
        if self.park_fraction + self.square_fraction > 0.8 {
            return bad(
                "square_fraction",
                "park and square fractions together exceed 0.8".to_string(),
            );
        }
        if !within(self.park_tree_density_per_ha, 0.0, MAX_TREES_PER_HA) {
            return bad(
                "park_tree_density_per_ha",
                format!(
                    "= {} is outside its range [0, {MAX_TREES_PER_HA}]",
                    self.park_tree_density_per_ha
                ),
            );
        }
        if !within(self.ground_margin_m, 0.0, MAX_MARGIN_M) {
            return bad(
                "ground_margin_m",
                format!(
                    "must be in [0, {MAX_MARGIN_M}], got {}",
                    self.ground_margin_m
                ),
            );
        }
        if !(1000..=MAX_PRIMITIVES).contains(&self.max_primitives) {
            return bad(
                "max_primitives",
                format!(
                    "= {} is outside its range 1000..={MAX_PRIMITIVES}",
                    self.max_primitives
                ),
            );
        }
        if self.object_count > MAX_OBJECTS.min(self.max_primitives) {
            return bad(
                "object_count",
                format!(
                    "= {} is outside its range 0..={MAX_OBJECTS}, and must not exceed max_primitives ({})",
                    self.object_count, self.max_primitives
                ),
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_round_trips_through_toml() {
        let cfg = CityConfig::default();
        cfg.validate().unwrap();
        let text = toml::to_string(&cfg).unwrap();
        assert_eq!(toml::from_str::<CityConfig>(&text).unwrap(), cfg);
        let partial: CityConfig = toml::from_str("seed = 7\nsize_m = [600.0, 800.0]").unwrap();
        assert_eq!(partial.seed, 7);
        assert_eq!(partial.block_size_m, cfg.block_size_m);
    }

    #[test]
    fn invalid_fields_are_named() {
        let cases: Vec<(&str, CityConfig)> = vec![
            (
                "size_m",
                CityConfig {
                    size_m: [0.0, 1000.0],
                    ..Default::default()
                },
            ),
            (
                "size_m",
                CityConfig {
                    size_m: [f32::NAN, 1000.0],
                    ..Default::default()
                },
            ),
            (
                "size_m",
                CityConfig {
                    size_m: [60.0, 1000.0],
                    ..Default::default()
                },
            ),
            (
                "size_m",
                CityConfig {
                    size_m: [1e9, 1000.0],
                    ..Default::default()
                },
            ),
            (
                "ground_margin_m",
                CityConfig {
                    ground_margin_m: f32::INFINITY,
                    ..Default::default()
                },
            ),
            (
                "building_height_m",
                CityConfig {
                    building_height_m: [80.0, 40.0],
                    ..Default::default()
                },
            ),
            (
                "building_height_m",
                CityConfig {
                    building_height_m: [-5.0, 40.0],
                    ..Default::default()
                },
            ),
            (
                "street_width_m",
                CityConfig {
                    street_width_m: -1.0,
                    ..Default::default()
                },
            ),
            (
                "sidewalk_width_m",
                CityConfig {
                    sidewalk_width_m: 10.0,
                    ..Default::default()
                },
            ),
            (
                "block_size_m",
                CityConfig {
                    block_size_m: 5.0,
                    ..Default::default()
                },
            ),
            (
                "park_fraction",
                CityConfig {
                    park_fraction: 1.5,
                    ..Default::default()
                },
            ),
            (
                "max_primitives",
                CityConfig {
                    max_primitives: 10,
                    ..Default::default()
                },
            ),
            (
                "max_primitives",
                CityConfig {
                    max_primitives: u32::MAX,
                    ..Default::default()
                },
            ),
            (
                "object_count",
                CityConfig {
                    object_count: 100_000_000,
                    ..Default::default()
                },
            ),
            (
                "object_count",
                CityConfig {
                    object_count: u32::MAX,
                    ..Default::default()
                },
            ),
            (
                "object_count",
                CityConfig {
                    object_count: 1001,
                    max_primitives: 1000,
                    ..Default::default()
                },
            ),
            (
                "block_size_m",
                CityConfig {
                    block_size_m: 1e30,
                    ..Default::default()
                },
            ),
            (
                "street_width_m",
                CityConfig {
                    street_width_m: 1e6,
                    ..Default::default()
                },
            ),
            (
                "building_height_m",
                CityConfig {
                    building_height_m: [10.0, f32::INFINITY],
                    ..Default::default()
                },
            ),
            (
                "park_tree_density_per_ha",
                CityConfig {
                    park_tree_density_per_ha: 1e9,
                    ..Default::default()
                },
            ),
        ];
        for (field, cfg) in cases {
            match cfg.validate() {
                Err(CityError::InvalidConfig { field: f, reason }) => {
                    assert_eq!(f, field, "{reason}");
                    assert!(!reason.is_empty());
                }
                other => panic!("{field}: expected an error, got {other:?}"),
            }
        }
    }
}
