//! Generator settings shared by every map of the scene set. Per-map variety (density, heights,
//! block sizes) is derived from these by [`super::scene_set::map_params`], so one config file
//! describes the whole set.

use serde::{Deserialize, Serialize};

use super::CityError;

/// Settings for the procedural city generator. Every field has a default (see [`Default`]), so a
/// TOML table only needs the fields it changes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CityConfig {
    /// Base seed, mixed with the map id into each map's seed. Default 0.
    pub seed: u64,
    /// Scene extent along x and y, metres. Default `[1000, 1000]`: about a square kilometre, the
    /// scale of a TravelUAV map.
    pub size_m: [f32; 2],
    /// Nominal side of a city block, metres (maps scale it by 0.75-1.3). Default 110.
    pub block_size_m: f32,
    /// Street width kerb to kerb plus sidewalks, metres. Default 24: wide enough that a street is a
    /// comfortable flight corridor for a drone between the facades.
    pub street_width_m: f32,
    /// Sidewalk width on each side of a street, metres. Default 4.
    pub sidewalk_width_m: f32,
    /// Building height range, metres. Default `[10, 150]`.
    pub building_height_m: [f32; 2],
    /// Fraction of blocks that are parks (before per-map variation). Default 0.12.
    pub park_fraction: f32,
    /// Fraction of blocks that are open paved squares (before per-map variation). Default 0.08.
    pub square_fraction: f32,
    /// Catalogue objects to place per scene, not counting the trees that fill parks. Default 600
    /// (about one object per 50 m of street plus roofs, parks, squares and quays).
    pub object_count: u32,
    /// Trees per hectare of park (styles scale this). Default 24.
    pub park_tree_density_per_ha: f32,
    /// How far the ground plane extends beyond the scene on every side, metres. Default 100, so a
    /// camera near the edge still sees ground rather than sky below the horizon.
    pub ground_margin_m: f32,
    /// Upper bound on primitives per scene; object and tree placement stops before exceeding it.
    /// Default 6000, which keeps ray-casting cheap.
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

impl CityConfig {
    /// Checks every field, naming the first offending one.
    pub fn validate(&self) -> Result<(), CityError> {
        let bad = |field: &'static str, reason: String| Err(CityError::InvalidConfig { field, reason });
        let finite_pos = |v: f32| v.is_finite() && v > 0.0;
        if !self.size_m.iter().all(|&v| finite_pos(v)) {
            return bad("size_m", format!("both extents must be positive and finite, got {:?}", self.size_m));
        }
        if self.size_m.iter().any(|&v| v > MAX_SIZE_M) {
            return bad("size_m", format!("extents are limited to {MAX_SIZE_M} m, got {:?}", self.size_m));
        }
        if !finite_pos(self.street_width_m) {
            return bad("street_width_m", format!("must be positive, got {}", self.street_width_m));
        }
        if !(self.sidewalk_width_m.is_finite()
            && self.sidewalk_width_m >= 0.0
            && self.sidewalk_width_m * 4.0 <= self.street_width_m)
        {
            return bad(
                "sidewalk_width_m",
                format!("must be in [0, street_width_m / 4], got {}", self.sidewalk_width_m),
            );
        }
        if !(self.block_size_m.is_finite() && self.block_size_m >= MIN_BLOCK_M) {
            return bad("block_size_m", format!("must be at least {MIN_BLOCK_M} m, got {}", self.block_size_m));
        }
        let need = MIN_BLOCK_M + 2.0 * self.street_width_m;
        if self.size_m.iter().any(|&v| v < need) {
            return bad(
                "size_m",
                format!("each extent must hold one block and two streets ({need} m), got {:?}", self.size_m),
            );
        }
        let [lo, hi] = self.building_height_m;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0) {
            return bad("building_height_m", format!("heights must be positive, got {:?}", self.building_height_m));
        }
        if lo > hi {
            return bad("building_height_m", format!("minimum {lo} exceeds maximum {hi}"));
        }
        for (field, v) in [("park_fraction", self.park_fraction), ("square_fraction", self.square_fraction)] {
            if !(0.0..=0.6).contains(&v) {
                return bad(field, format!("must be in [0, 0.6], got {v}"));
            }
        }
        if self.park_fraction + self.square_fraction > 0.8 {
            return bad("square_fraction", "park and square fractions together exceed 0.8".to_string());
        }
        if !(self.park_tree_density_per_ha.is_finite() && self.park_tree_density_per_ha >= 0.0) {
            return bad(
                "park_tree_density_per_ha",
                format!("must be non-negative, got {}", self.park_tree_density_per_ha),
            );
        }
        if !(0.0..=MAX_MARGIN_M).contains(&self.ground_margin_m) {
            return bad("ground_margin_m", format!("must be in [0, {MAX_MARGIN_M}], got {}", self.ground_margin_m));
        }
        if self.max_primitives < 1000 {
            return bad("max_primitives", format!("must be at least 1000, got {}", self.max_primitives));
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
            ("size_m", CityConfig { size_m: [0.0, 1000.0], ..Default::default() }),
            ("size_m", CityConfig { size_m: [f32::NAN, 1000.0], ..Default::default() }),
            ("size_m", CityConfig { size_m: [60.0, 1000.0], ..Default::default() }),
            ("size_m", CityConfig { size_m: [1e9, 1000.0], ..Default::default() }),
            ("ground_margin_m", CityConfig { ground_margin_m: f32::INFINITY, ..Default::default() }),
            ("building_height_m", CityConfig { building_height_m: [80.0, 40.0], ..Default::default() }),
            ("building_height_m", CityConfig { building_height_m: [-5.0, 40.0], ..Default::default() }),
            ("street_width_m", CityConfig { street_width_m: -1.0, ..Default::default() }),
            ("sidewalk_width_m", CityConfig { sidewalk_width_m: 10.0, ..Default::default() }),
            ("block_size_m", CityConfig { block_size_m: 5.0, ..Default::default() }),
            ("park_fraction", CityConfig { park_fraction: 1.5, ..Default::default() }),
            ("max_primitives", CityConfig { max_primitives: 10, ..Default::default() }),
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
