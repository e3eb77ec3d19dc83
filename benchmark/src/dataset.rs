//! `openvln dataset generate`: the OpenVLN-City episodes, deterministic for a seed.
//!
//! For every split, episode `i` goes to scene `scenes[i % n]`. Within a scene, episodes are made
//! in parallel from their own seed (the dataset seed, split and index), so the output is the same
//! bytes whatever the thread count. An episode is drawn by picking a target object of an eligible
//! category, a start on open ground 40-330 m away, planning and flying the expert path, and writing
//! the instruction; a draw that fails any step is rejected, counted by reason, and redrawn.

use std::collections::BTreeMap;

use nalgebra::Vector3;
use openvln_schemas::{EpisodeSpec, Pose, Split, TargetObject, Vec3};
use openvln_world::city::{Group, category, generate_scene, held_out_categories, is_held_out};
use openvln_world::config::SimConfig;
use openvln_world::planner::Obstacles;
use openvln_world::scene::{Instance, InstanceKind, Scene};
use openvln_world::world::World;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::expert::{ExpertConfig, ExpertPlanner, OccupancyGrid};
use crate::instruction::{InstructionConfig, generate_instruction, verify};
use crate::splits::{Scale, SplitPlan, file_stem, split_plans};

/// Generation settings (defaults documented per field).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct DatasetConfig {
    /// Seed of the whole dataset (default 0).
    pub seed: u64,
    /// Accepted reference path lengths, metres (default 50 to 400; each in (0, 5000], min <= max).
    pub path_length_m: [f64; 2],
    /// Straight-line distance from the start to the target, metres (default 40 to 330; each in
    /// (0, 5000], min <= max).
    pub start_distance_m: [f64; 2],
    /// Draws per episode before generation fails (default 60; 1 to 10000).
    pub max_attempts: u32,
    pub expert: ExpertConfig,
    pub instruction: InstructionConfig,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            path_length_m: [50.0, 400.0],
            start_distance_m: [40.0, 330.0],
            max_attempts: 60,
            expert: ExpertConfig::default(),
            instruction: InstructionConfig::default(),
        }
    }
}

/// Longest path or start distance a dataset may ask for, metres: a few scene widths.
pub const MAX_DISTANCE_M: f64 = 5000.0;
/// Most draws per episode: beyond this a generation that cannot succeed would run for hours.
pub const MAX_ATTEMPTS: u32 = 10_000;

impl DatasetConfig {
    /// Checks every setting, the expert's and the instruction generator's included.
    pub fn validate(&self) -> Result<(), DatasetError> {
        let bad = |field: &'static str, reason: String| {
            Err(DatasetError::InvalidConfig { field, reason })
        };
        for (field, [lo, hi]) in [
            ("path_length_m", self.path_length_m),
            ("start_distance_m", self.start_distance_m),
        ] {
            if !(lo > 0.0 && hi <= MAX_DISTANCE_M && lo <= hi) {
                return bad(
                    field,
                    format!(
                        "must be [min, max] with 0 < min <= max <= {MAX_DISTANCE_M} m, got [{lo}, {hi}]"
                    ),
                );
            }
        }
        if !(1..=MAX_ATTEMPTS).contains(&self.max_attempts) {
            return bad(
                "max_attempts",
                format!("must be in 1..={MAX_ATTEMPTS}, got {}", self.max_attempts),
            );
        }
        self.expert
            .validate()
            .map_err(|e| DatasetError::InvalidConfig {
                field: "expert",
                reason: e.to_string(),
            })?;
        self.instruction
            .validate()
            .map_err(|e| DatasetError::InvalidConfig {
                field: "instruction",
                reason: e.to_string(),
            })?;
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("invalid dataset setting {field}: {reason}")]
    InvalidConfig { field: &'static str, reason: String },
    #[error(transparent)]
    Scene(#[from] openvln_world::city::CityError),
    #[error("scene {scene}: cannot build the occupancy grid: {message}")]
    Grid { scene: u32, message: String },
    #[error(
        "{split:?} episode {index} in scene {scene}: no valid episode after {attempts} draws (rejections: {rejected:?})"
    )]
    Exhausted {
        split: Split,
        index: usize,
        scene: u32,
        attempts: u32,
        rejected: BTreeMap<String, usize>,
    },
    #[error("scene {scene} has no eligible target objects for {split:?}")]
    NoTargets { scene: u32, split: Split },
}

/// Counts and length histograms of a generated dataset.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct SplitSummary {
    pub episodes: usize,
    pub easy: usize,
    pub hard: usize,
    pub mean_length_m: f64,
    /// Episodes per 50 m bin of reference path length: `[0, 50)`, `[50, 100)`, ...
    pub length_histogram: Vec<usize>,
    /// Rejected draws by reason.
    pub rejected: BTreeMap<String, usize>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct DatasetSummary {
    pub seed: u64,
    pub splits: BTreeMap<String, SplitSummary>,
    pub seconds: f64,
    /// The data-scarce partition written beside the splits, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub partition: Option<PartitionRecord>,
    /// Every episode file of the dataset by name, with its count and hash (filled in by
    /// [`crate::store::write_dataset`]; readers check files against it).
    #[serde(default)]
    pub files: BTreeMap<String, crate::store::FileRecord>,
}

/// How the partition file was drawn from the training split.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PartitionRecord {
    pub fraction: f64,
    pub seed: u64,
}

pub struct Dataset {
    pub splits: Vec<(Split, Vec<EpisodeSpec>)>,
    pub summary: DatasetSummary,
}

/// Length of a polyline.
pub fn path_length(path: &[Vec3]) -> f64 {
    path.windows(2)
        .map(|w| (Vector3::from(w[1]) - Vector3::from(w[0])).norm())
        .sum()
}

fn split_code(split: Split) -> u64 {
    match split {
        Split::Train => 1,
        Split::TestSeen => 2,
        Split::TestUnseenMap => 3,
        Split::TestUnseenObject => 4,
    }
}

/// Categories that may be targets of a split: trees are scenery, never targets; held-out ones
/// only in Test-Unseen-Object.
fn eligible(instance: &Instance, held_out: bool) -> bool {
    instance.kind == InstanceKind::Object
        && is_held_out(&instance.category) == held_out
        && category(&instance.category).is_some_and(|c| c.group != Group::Tree)
}

/// Open ground under `(x, y)`: the first surface from above is ground, road, park or square, at
/// most 0.3 m high, and there is room for the UAV. Returns the surface height.
fn open_ground(world: &World, x: f64, y: f64) -> Option<f64> {
    const TOP: f64 = 1000.0;
    let from = Vector3::new(x, y, TOP);
    let ray = rapier3d::prelude::Ray::new(
        openvln_world::world::glam_vec(&from),
        rapier3d::glamx::Vec3::new(0.0, 0.0, -1.0),
    );
    let (hit, toi) = world
        .physics
        .query_pipeline()
        .cast_ray(&ray, TOP as f32 + 10.0, true)?;
    let kind = world.scene().instance(world.instance_of(hit)?)?.kind;
    let surface = TOP - toi as f64;
    let open = matches!(
        kind,
        InstanceKind::Ground | InstanceKind::Road | InstanceKind::Park | InstanceKind::Square
    );
    let obstacles = Obstacles {
        world,
        uav: None,
        pad: None,
        radius: 0.3,
    };
    (open && surface < 0.3 && obstacles.point_is_free(&Vector3::new(x, y, surface + 1.5), 1.0))
        .then_some(surface)
}

struct Item {
    split: Split,
    index: usize,
    held_out: bool,
}

fn make_episode(
    planner: &ExpertPlanner<'_>,
    targets: &[&Instance],
    item: &Item,
    cfg: &DatasetConfig,
    rejected: &mut BTreeMap<String, usize>,
) -> Result<EpisodeSpec, DatasetError> {
    let world = planner.world();
    let scene: &Scene = world.scene();
    let seed = cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (split_code(item.split) << 56)
        ^ item.index as u64;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let [w, h] = scene.size.map(f64::from);
    let mut reject = |why: &str| *rejected.entry(why.to_string()).or_default() += 1;
    // Held-out categories stay unnamed outside Test-Unseen-Object.
    let mut unseen_words = cfg.instruction.clone();
    if !item.held_out {
        unseen_words
            .unnamed_categories
            .extend(held_out_categories().into_iter().map(str::to_string));
    }
    let words = &unseen_words;
    for attempt in 0..cfg.max_attempts {
        let target = targets[rng.random_range(0..targets.len())];
        let r = rng.random_range(cfg.start_distance_m[0]..cfg.start_distance_m[1]);
        let a = rng.random_range(0.0..std::f64::consts::TAU);
        let yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let (x, y) = (
            target.position[0] as f64 + r * a.cos(),
            target.position[1] as f64 + r * a.sin(),
        );
        if !(10.0..w - 10.0).contains(&x) || !(10.0..h - 10.0).contains(&y) {
            reject("start_outside_map");
            continue;
        }
        let Some(surface) = open_ground(world, x, y) else {
            reject("start_not_open_ground");
            continue;
        };
        let start: Vec3 = [x, y, surface + 0.5];
        let expert = match planner.plan_episode_path(start, target.id) {
            Ok(p) => p,
            Err(e) => {
                reject(e.reason());
                continue;
            }
        };
        if !(cfg.path_length_m[0]..=cfg.path_length_m[1]).contains(&expert.length_m) {
            reject("path_length");
            continue;
        }
        let pose = Pose::level(start, yaw);
        let instruction = match generate_instruction(
            scene,
            &pose,
            &expert.path,
            target.id,
            words,
            seed ^ u64::from(attempt),
        ) {
            Ok(i) => i,
            Err(_) => {
                reject("instruction");
                continue;
            }
        };
        if verify(scene, &pose, &expert.path, &instruction).is_err() {
            reject("instruction_verify");
            continue;
        }
        return Ok(EpisodeSpec {
            id: format!(
                "{}-{:02}-{:05}",
                file_stem(item.split),
                scene.id,
                item.index
            ),
            scene: scene.id,
            split: Some(item.split),
            start: pose,
            instruction: instruction.text,
            target: TargetObject {
                instance_id: target.id,
                category: target.category.clone(),
                position: target.position.map(f64::from),
            },
            reference_path: expert.plan.path,
        });
    }
    Err(DatasetError::Exhausted {
        split: item.split,
        index: item.index,
        scene: scene.id,
        attempts: cfg.max_attempts,
        rejected: rejected.clone(),
    })
}

/// Generates every split at `scale`. `on_episode` is called once per finished episode.
pub fn generate(
    cfg: &DatasetConfig,
    sim: &SimConfig,
    scale: Scale,
    on_episode: &(dyn Fn() + Sync),
) -> Result<Dataset, DatasetError> {
    generate_plans(cfg, sim, &split_plans(scale), on_episode)
}

/// Generates the given splits (each plan's size and scenes as stated).
pub fn generate_plans(
    cfg: &DatasetConfig,
    sim: &SimConfig,
    plans: &[SplitPlan],
    on_episode: &(dyn Fn() + Sync),
) -> Result<Dataset, DatasetError> {
    let clock = std::time::Instant::now();
    let mut by_scene: BTreeMap<u32, Vec<Item>> = BTreeMap::new();
    for plan in plans {
        for index in 0..plan.episodes {
            let scene = plan.scenes[index % plan.scenes.len()];
            by_scene.entry(scene).or_default().push(Item {
                split: plan.split,
                index,
                held_out: plan.held_out_targets,
            });
        }
    }
    let mut episodes: BTreeMap<(u64, usize), EpisodeSpec> = BTreeMap::new();
    let mut rejected: BTreeMap<Split, BTreeMap<String, usize>> = BTreeMap::new();
    for (scene_id, items) in by_scene {
        let world = World::new(generate_scene(scene_id, &sim.city)?);
        let grid =
            OccupancyGrid::from_world(&world, &cfg.expert).map_err(|e| DatasetError::Grid {
                scene: scene_id,
                message: e.to_string(),
            })?;
        let planner = ExpertPlanner::new(&world, &grid, cfg.expert.clone())
            .with_flight(sim.airframe.clone(), sim.controller.clone());
        let made: Vec<(Split, usize, EpisodeSpec, BTreeMap<String, usize>)> = items
            .par_iter()
            .map(|item| {
                let targets: Vec<&Instance> = world
                    .scene()
                    .instances
                    .iter()
                    .filter(|i| eligible(i, item.held_out))
                    .collect();
                if targets.is_empty() {
                    return Err(DatasetError::NoTargets {
                        scene: scene_id,
                        split: item.split,
                    });
                }
                let mut why = BTreeMap::new();
                let spec = make_episode(&planner, &targets, item, cfg, &mut why)?;
                on_episode();
                Ok((item.split, item.index, spec, why))
            })
            .collect::<Result<_, DatasetError>>()?;
        for (split, index, spec, why) in made {
            for (k, v) in why {
                *rejected.entry(split).or_default().entry(k).or_default() += v;
            }
            episodes.insert((split_code(split), index), spec);
        }
    }
    let mut splits = Vec::new();
    let mut summary = DatasetSummary {
        seed: cfg.seed,
        ..Default::default()
    };
    for plan in plans {
        let list: Vec<EpisodeSpec> = episodes
            .range((split_code(plan.split), 0)..(split_code(plan.split) + 1, 0))
            .map(|(_, e)| e.clone())
            .collect();
        let lengths: Vec<f64> = list
            .iter()
            .map(|e| path_length(&e.reference_path))
            .collect();
        let mut histogram = vec![0usize; 9];
        for l in &lengths {
            histogram[((l / 50.0) as usize).min(8)] += 1;
        }
        let easy = lengths
            .iter()
            .filter(|&&l| l < openvln_measures::EASY_MAX_LENGTH_M)
            .count();
        summary.splits.insert(
            file_stem(plan.split).to_string(),
            SplitSummary {
                episodes: list.len(),
                easy,
                hard: list.len() - easy,
                mean_length_m: lengths.iter().sum::<f64>() / lengths.len().max(1) as f64,
                length_histogram: histogram,
                rejected: rejected.remove(&plan.split).unwrap_or_default(),
            },
        );
        splits.push((plan.split, list));
    }
    summary.seconds = clock.elapsed().as_secs_f64();
    Ok(Dataset { splits, summary })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> Vec<SplitPlan> {
        vec![
            SplitPlan {
                split: Split::Train,
                episodes: 6,
                scenes: vec![0, 1],
                held_out_targets: false,
            },
            SplitPlan {
                split: Split::TestUnseenMap,
                episodes: 2,
                scenes: vec![21],
                held_out_targets: false,
            },
            SplitPlan {
                split: Split::TestUnseenObject,
                episodes: 3,
                scenes: vec![1],
                held_out_targets: true,
            },
        ]
    }

    #[test]
    fn generation_is_deterministic_and_episodes_are_valid() {
        let cfg = DatasetConfig::default();
        let sim = SimConfig::default();
        let a = generate_plans(&cfg, &sim, &tiny(), &|| ()).unwrap();
        let b = generate_plans(&cfg, &sim, &tiny(), &|| ()).unwrap();
        let bytes = |d: &Dataset| {
            serde_json::to_string(&d.splits.iter().map(|s| &s.1).collect::<Vec<_>>()).unwrap()
        };
        assert_eq!(bytes(&a), bytes(&b), "same seed, same bytes");
        let c = generate_plans(
            &DatasetConfig {
                seed: 1,
                ..cfg.clone()
            },
            &sim,
            &tiny(),
            &|| (),
        )
        .unwrap();
        assert_ne!(bytes(&a), bytes(&c));

        let counts: Vec<usize> = a.splits.iter().map(|s| s.1.len()).collect();
        assert_eq!(counts, vec![6, 2, 3]);
        for (split, episodes) in &a.splits {
            for (i, e) in episodes.iter().enumerate() {
                assert_eq!(e.split, Some(*split));
                let plan = tiny().into_iter().find(|p| p.split == *split).unwrap();
                assert_eq!(e.scene, plan.scenes[i % plan.scenes.len()]);
                assert_eq!(
                    is_held_out(&e.target.category),
                    plan.held_out_targets,
                    "{}",
                    e.target.category
                );
                let len = path_length(&e.reference_path);
                assert!((50.0..=400.0).contains(&len), "{} m", len);
                assert_eq!(e.reference_path[0], e.start.position);
                let end = Vector3::from(*e.reference_path.last().unwrap());
                assert!(
                    (end - Vector3::from(e.target.position)).norm() < 20.0,
                    "path ends within the success radius"
                );
                let scene = generate_scene(e.scene, &sim.city).unwrap();
                let inst = scene.instance(e.target.instance_id).unwrap();
                assert_eq!(inst.category, e.target.category);
                if !plan.held_out_targets {
                    for c in held_out_categories() {
                        assert!(
                            !e.instruction.contains(c),
                            "held-out '{c}' named in {}: {}",
                            e.id,
                            e.instruction
                        );
                    }
                }
                assert!(!e.instruction.is_empty());
            }
        }
    }
}
