//! Synthetic trajectories for tests and benchmarks: random images and a state-dependent expert,
//! so a model can learn the labels.

use openvln_nn::distribution::ActionSample;
use openvln_nn::features::{ObsFeatures, PATCH_DIM, PATCHES, STATE_DIM};
use openvln_schemas::{
    AssistanceLevel, Difficulty, EndReason, EpisodeMetrics, EpisodeResult, EpisodeSpec, Pose,
    TargetObject,
};
use rand::{Rng, SeedableRng};

use openvln_world::city::generate_scene;
use openvln_world::config::SimConfig;
use openvln_world::env::{Env, SimError};
use openvln_world::route::scripted_episode;
use openvln_world::world::World;

use crate::LearnError;
use crate::instructions::InstructionBank;
use crate::samples::{Step, Trajectory};

pub fn spec(id: &str) -> EpisodeSpec {
    EpisodeSpec {
        id: id.into(),
        scene: 0,
        split: None,
        start: Pose::default(),
        // About as long as the benchmark's instructions (20-45 words), so timings are realistic.
        instruction: format!(
            "Travel roughly 90 m towards your back-left, at 123 degrees to your left. Along the way you \
             will go by the tall grey building on your right and the black car on your left. Stop above \
             the red car number {id}."
        ),
        target: TargetObject {
            instance_id: 1,
            category: "car".into(),
            position: [50.0, 0.0, 2.0],
        },
        reference_path: vec![[0.0, 0.0, 5.0], [50.0, 0.0, 5.0]],
    }
}

/// The result of a successful episode (only `success` matters to the code that reads it).
pub fn successful_result(id: &str, steps: u32) -> EpisodeResult {
    EpisodeResult {
        episode_id: id.into(),
        scene: 0,
        split: None,
        level: AssistanceLevel::L1,
        steps,
        end_reason: EndReason::Stop,
        metrics: EpisodeMetrics {
            success: true,
            oracle_success: true,
            navigation_error_m: 0.0,
            spl: 1.0,
            path_length_m: 50.0,
            reference_length_m: 50.0,
            difficulty: Difficulty::Easy,
        },
        trajectory: vec![],
        hints: vec![],
        error: None,
        traveluav: None,
    }
}

pub fn synthetic_trajectories(n: usize, steps: usize, seed: u64) -> Vec<Trajectory> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|k| {
            let spec = spec(&format!("e{k}"));
            let bank = InstructionBank::hashed(&[&spec.instruction]);
            let steps = (0..steps)
                .map(|t| {
                    let mut state = [0f32; STATE_DIM];
                    state
                        .iter_mut()
                        .for_each(|s| *s = rng.random_range(-1.0..1.0));
                    let mut mask = vec![0f32; PATCHES];
                    mask[rng.random_range(0..PATCHES)] = 0.5;
                    let stop = t + 1 == steps;
                    let u = [
                        0.5 + 0.4 * state[0],
                        0.4 * state[1],
                        0.3 * state[2],
                        0.2 * state[4],
                    ];
                    Step {
                        obs: ObsFeatures {
                            patches: (0..PATCHES * PATCH_DIM).map(|_| rng.random()).collect(),
                            state,
                        },
                        target_mask: mask,
                        expert: ActionSample {
                            u: if stop { [0.0; 4] } else { u },
                            stop,
                        },
                        pose: Pose::level([5.0 * t as f64, 0.0, 5.0], 0.0),
                    }
                })
                .collect::<Vec<Step>>();
            let result = successful_result(&spec.id, steps.len() as u32);
            Trajectory {
                instruction: bank.get(&spec.instruction).unwrap(),
                spec,
                steps,
                result,
            }
        })
        .collect()
}

/// `n` scripted episodes on scene 0 (starts 80 m from their target, climb-cruise-descend paths),
/// each one an `Env` can start: the start's probe of the ground misses a wall within the
/// airframe's radius, which `Env::reset` refuses.
pub fn scripted_specs(config: &SimConfig, n: usize) -> Result<Vec<EpisodeSpec>, LearnError> {
    let scene = generate_scene(0, &config.city).map_err(SimError::from)?;
    let world = World::new(scene.clone());
    let mut env = Env::new(config.clone())?;
    let mut out = Vec::new();
    for inst in scene.objects() {
        if let Some(e) = scripted_episode(&world, inst, 80.0, out.len() as u64) {
            match env.reset(e.clone(), AssistanceLevel::L1) {
                Ok(_) => out.push(e),
                Err(SimError::InvalidEpisode { .. }) => {}
                Err(other) => return Err(other.into()),
            }
        }
        if out.len() == n {
            break;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_scripted_episode_can_start() {
        // 128 of them once included a start against a wall (`bench bus --rollouts 128` failed).
        let sim = SimConfig::default();
        let specs = scripted_specs(&sim, 128).unwrap();
        assert_eq!(specs.len(), 128);
        let mut env = Env::new(sim).unwrap();
        for e in specs {
            let id = e.id.clone();
            env.reset(e, AssistanceLevel::L1)
                .unwrap_or_else(|err| panic!("{id}: {err}"));
        }
    }
}
