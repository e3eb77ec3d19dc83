//! The fixed scene set, mirroring TravelUAV: 20 training maps and 2 unseen maps.
//!
//! Training maps (ids 0..=19) are all [`Style::Downtown`], but each derives its own density,
//! height profile, block size and palette from its id, so that a policy sees twenty different
//! cities. The unseen maps use styles no training map has: id 20 is a [`Style::Harbour`] and id
//! 21 a [`Style::ParkTown`], which tests generalisation to new layouts, not just new seeds.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use serde::Serialize;

use super::colours::{self, Named};
use super::config::CityConfig;
use super::{CityError, generator};
use crate::scene::{Scene, Style};

/// Number of maps in the set.
pub const SCENE_COUNT: u32 = 22;
/// Maps `0..TRAINING_SCENE_COUNT` are for training; the rest are unseen.
pub const TRAINING_SCENE_COUNT: u32 = 20;

/// Everything that shapes one map, derived from its id and the config.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MapParams {
    pub style: Style,
    /// Nominal block side, metres.
    pub block_size_m: f32,
    /// Each block's side varies by up to this fraction around the nominal one.
    pub block_jitter: f32,
    pub street_width_m: f32,
    pub sidewalk_width_m: f32,
    /// Street frontage of a building lot, metres.
    pub lot_frontage_m: [f32; 2],
    /// Gap between a lot's edge and its building, metres.
    pub setback_m: [f32; 2],
    /// Probability that a whole block becomes a single lot (a large complex).
    pub whole_block_share: f32,
    /// Building heights, metres; a sub-range of the config's range.
    pub height_m: [f32; 2],
    /// Exponent on a uniform draw: larger means mostly low buildings with a few towers.
    pub height_skew: f32,
    /// Centre of the tallest district as fractions of the scene size, and its radius (fraction).
    pub centre: [f32; 2],
    pub centre_radius: f32,
    /// Share of eligible buildings that get a composite shape (podium, setback, L, round).
    pub composite_share: f32,
    /// Share of low buildings that get a pitched roof.
    pub gable_share: f32,
    pub park_fraction: f32,
    pub square_fraction: f32,
    /// Blocks turned into water basins with quays.
    pub basins: u32,
    /// Harbour only: fraction of the scene depth (from `y = 0`) that is open water.
    pub sea_fraction: f32,
    pub object_count: u32,
    pub park_tree_density_per_ha: f32,
    /// Trees per hectare in residential blocks around houses.
    pub garden_tree_density_per_ha: f32,
    /// Relative share of filler objects per placement: roof, street, park, square, waterfront.
    pub placement_weights: [f32; 5],
    /// Facade colours buildings draw from.
    pub facades: Vec<Named>,
    /// Glass facades, preferred by tall towers.
    pub glass: Vec<Named>,
}

/// Whether `id` is one of the unseen (evaluation) maps.
pub fn is_unseen_map(id: u32) -> bool {
    (TRAINING_SCENE_COUNT..SCENE_COUNT).contains(&id)
}

fn check_id(id: u32) -> Result<(), CityError> {
    if id < SCENE_COUNT {
        Ok(())
    } else {
        Err(CityError::UnknownScene {
            id,
            count: SCENE_COUNT,
        })
    }
}

/// The style of map `id`.
pub fn style_of(id: u32) -> Result<Style, CityError> {
    check_id(id)?;
    Ok(match id {
        20 => Style::Harbour,
        21 => Style::ParkTown,
        _ => Style::Downtown,
    })
}

/// The seed of map `id`: a SplitMix64 mix of the config's base seed and the id, so neighbouring
/// ids get unrelated streams.
pub fn scene_seed(id: u32, cfg: &CityConfig) -> u64 {
    let mut z = cfg.seed ^ (u64::from(id) + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Level `k` of parameter `axis` for a training map, in `[0, 1]`. Each axis visits the twenty
/// levels in its own order (multiplying by a unit mod 20 is a permutation), so every parameter
/// spans its whole range across the training maps and no two maps share a combination.
fn level(id: u32, axis: u32) -> f32 {
    const UNITS: [u32; 8] = [1, 3, 7, 9, 11, 13, 17, 19];
    let u = UNITS[axis as usize % UNITS.len()];
    ((id * u + axis * 5) % TRAINING_SCENE_COUNT) as f32 / (TRAINING_SCENE_COUNT - 1) as f32
}

fn lerp(a: f32, b: f32, t: f32) -> f32 {
    a + (b - a) * t
}

/// The parameters of map `id` under `cfg` (validated).
pub fn map_params(id: u32, cfg: &CityConfig) -> Result<MapParams, CityError> {
    cfg.validate()?;
    let style = style_of(id)?;
    let [lo, hi] = cfg.building_height_m;
    let mut rng = ChaCha8Rng::seed_from_u64(scene_seed(id, cfg) ^ 0x0FAC_ADE5);
    let base = MapParams {
        style,
        block_size_m: cfg.block_size_m,
        block_jitter: 0.25,
        street_width_m: cfg.street_width_m,
        sidewalk_width_m: cfg.sidewalk_width_m,
        lot_frontage_m: [24.0, 48.0],
        setback_m: [2.0, 5.0],
        whole_block_share: 0.08,
        height_m: [lo, hi],
        height_skew: 2.0,
        centre: [0.5, 0.5],
        centre_radius: 0.35,
        composite_share: 0.4,
        gable_share: 0.05,
        park_fraction: cfg.park_fraction,
        square_fraction: cfg.square_fraction,
        basins: 1,
        sea_fraction: 0.0,
        object_count: cfg.object_count,
        park_tree_density_per_ha: cfg.park_tree_density_per_ha,
        garden_tree_density_per_ha: 0.0,
        placement_weights: [0.2, 0.4, 0.15, 0.15, 0.10],
        facades: pick(&mut rng, colours::FACADES, 5),
        glass: pick(&mut rng, colours::GLASS_FACADES, 2),
    };
    let p = match style {
        Style::Downtown => {
            let t = |axis| level(id, axis);
            let lot_min = lerp(16.0, 28.0, t(2));
            MapParams {
                block_size_m: cfg.block_size_m * lerp(0.75, 1.3, t(0)),
                street_width_m: cfg.street_width_m * lerp(0.9, 1.15, t(1)),
                lot_frontage_m: [lot_min, lot_min + lerp(14.0, 34.0, t(3))],
                height_m: [lo, lerp(lo + (hi - lo) * 0.55, hi, t(4))],
                height_skew: lerp(1.1, 3.2, t(5)),
                centre: [lerp(0.3, 0.7, t(6)), lerp(0.7, 0.3, t(7))],
                centre_radius: lerp(0.25, 0.5, t(1)),
                composite_share: lerp(0.25, 0.6, t(3)),
                park_fraction: cfg.park_fraction * lerp(0.5, 1.5, t(6)),
                square_fraction: cfg.square_fraction * lerp(0.5, 1.5, t(7)),
                basins: 1 + u32::from(id.is_multiple_of(3)),
                ..base
            }
        }
        Style::Harbour => MapParams {
            block_size_m: cfg.block_size_m * 1.1,
            street_width_m: cfg.street_width_m * 1.1,
            lot_frontage_m: [30.0, 70.0],
            setback_m: [2.5, 6.0],
            height_m: [lo, lo + (hi - lo) * 0.35],
            height_skew: 1.8,
            centre: [0.5, 0.85],
            composite_share: 0.15,
            gable_share: 0.2,
            park_fraction: cfg.park_fraction * 0.5,
            square_fraction: cfg.square_fraction * 0.7,
            sea_fraction: 0.28,
            // Quays and piers are large: more objects keep them from looking empty.
            // Saturating: validation caps the count far below overflow, but generation must not
            // trust that it ran.
            object_count: cfg.object_count.saturating_add(cfg.object_count / 2),
            placement_weights: [0.15, 0.25, 0.08, 0.1, 0.42],
            facades: pick(&mut rng, colours::WAREHOUSE_FACADES, 3)
                .into_iter()
                .chain(pick(&mut rng, colours::FACADES, 3))
                .collect(),
            ..base
        },
        Style::ParkTown => MapParams {
            street_width_m: cfg.street_width_m * 0.85,
            lot_frontage_m: [18.0, 30.0],
            setback_m: [3.0, 7.0],
            whole_block_share: 0.0,
            height_m: [lo, hi.min(lo.max(25.0))],
            height_skew: 1.5,
            composite_share: 0.0,
            gable_share: 0.75,
            park_fraction: (cfg.park_fraction * 3.75).min(0.55),
            square_fraction: cfg.square_fraction * 0.6,
            park_tree_density_per_ha: cfg.park_tree_density_per_ha * 1.4,
            garden_tree_density_per_ha: cfg.park_tree_density_per_ha * 0.6,
            placement_weights: [0.08, 0.3, 0.4, 0.12, 0.1],
            // Leave primitive budget for the trees that make this style.
            object_count: (u64::from(cfg.object_count) * 3 / 4) as u32,
            facades: colours::HOUSE_FACADES.to_vec(),
            glass: Vec::new(),
            ..base
        },
    };
    Ok(p)
}

/// `n` distinct entries of `from` in a seeded order.
fn pick(rng: &mut ChaCha8Rng, from: &[Named], n: usize) -> Vec<Named> {
    let mut all = from.to_vec();
    for i in (1..all.len()).rev() {
        all.swap(i, rng.random_range(0..=i));
    }
    all.truncate(n.min(from.len()));
    all
}

/// Generates map `id` of the scene set.
pub fn generate_scene(id: u32, cfg: &CityConfig) -> Result<Scene, CityError> {
    let params = map_params(id, cfg)?;
    Ok(generator::generate(id, scene_seed(id, cfg), &params, cfg))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_map_to_styles() {
        for id in 0..TRAINING_SCENE_COUNT {
            assert_eq!(style_of(id).unwrap(), Style::Downtown);
            assert!(!is_unseen_map(id));
        }
        assert_eq!(style_of(20).unwrap(), Style::Harbour);
        assert_eq!(style_of(21).unwrap(), Style::ParkTown);
        assert!(is_unseen_map(20) && is_unseen_map(21) && !is_unseen_map(22));
    }

    #[test]
    fn unknown_ids_are_errors_naming_the_range() {
        let err = style_of(22).unwrap_err();
        assert_eq!(err, CityError::UnknownScene { id: 22, count: 22 });
        let msg = err.to_string();
        assert!(msg.contains("22") && msg.contains("0..=21"), "{msg}");
        assert!(generate_scene(u32::MAX, &CityConfig::default()).is_err());
    }

    #[test]
    fn training_maps_differ_in_their_parameters() {
        let cfg = CityConfig::default();
        let all: Vec<MapParams> = (0..TRAINING_SCENE_COUNT)
            .map(|id| map_params(id, &cfg).unwrap())
            .collect();
        for (i, a) in all.iter().enumerate() {
            for b in &all[i + 1..] {
                assert!(a.block_size_m != b.block_size_m || a.height_skew != b.height_skew);
            }
        }
        let blocks: Vec<f32> = all.iter().map(|p| p.block_size_m).collect();
        let (min, max) = blocks
            .iter()
            .fold((f32::MAX, 0f32), |(lo, hi), &v| (lo.min(v), hi.max(v)));
        assert!(max / min > 1.5, "block sizes {min}..{max}");
        assert!(all.iter().any(|p| p.height_m[1] >= 149.9));
    }

    #[test]
    fn seeds_depend_on_id_and_base_seed() {
        let cfg = CityConfig::default();
        assert_ne!(scene_seed(0, &cfg), scene_seed(1, &cfg));
        let other = CityConfig {
            seed: 1,
            ..Default::default()
        };
        assert_ne!(scene_seed(0, &cfg), scene_seed(0, &other));
    }
}
