//! An episode's observations do not depend on what the same `Env` flew before: flying 32
//! scripted episodes one after another on one `Env` gives, for each, exactly what a fresh `Env`
//! gives. With the fast tracer (the default camera backend) this holds as it is: it breaks ties
//! between surfaces at the same distance by primitive index. With the rapier backend it needs
//! `episode.fresh_world`: rapier's incrementally optimised query BVH decides between two surfaces
//! at the same distance by history (two of these episodes see a few pixels in another colour).

use openvln_learning::synthetic::scripted_specs;
use openvln_schemas::{AssistanceLevel, EpisodeSpec, Observation};
use openvln_world::camera::CameraBackend;
use openvln_world::config::SimConfig;
use openvln_world::env::{Env, SimError};
use openvln_world::scripted::fly_scripted;

fn observations(env: &mut Env, spec: &EpisodeSpec) -> Vec<Observation> {
    let mut obs = Vec::new();
    fly_scripted::<SimError>(env, spec.clone(), AssistanceLevel::L1, |o, _| {
        obs.push(o.clone());
        Ok(())
    })
    .unwrap();
    obs
}

/// Panics at the first episode that sees anything else after others than on a fresh `Env`.
fn episodes_see_the_same_whatever_the_env_flew_before(sim: SimConfig) {
    let specs = scripted_specs(&sim, 32).unwrap();
    let mut used = Env::new(sim.clone()).unwrap();
    for (k, spec) in specs.iter().enumerate() {
        let after_others = observations(&mut used, spec);
        let fresh = observations(&mut Env::new(sim.clone()).unwrap(), spec);
        if let Some(t) = after_others.iter().zip(&fresh).position(|(a, b)| a != b) {
            panic!(
                "episode {k} ({}): step {t} differs after {k} other episodes",
                spec.id
            );
        }
        assert_eq!(after_others.len(), fresh.len(), "episode {k}");
    }
}

#[test]
fn with_the_fast_tracer_episodes_see_the_same_whatever_the_env_flew_before() {
    let sim = SimConfig::default();
    assert_eq!(sim.camera.backend, CameraBackend::Fast);
    assert!(!sim.episode.fresh_world);
    episodes_see_the_same_whatever_the_env_flew_before(sim);
}

#[test]
fn with_rapier_and_fresh_worlds_episodes_see_the_same_whatever_the_env_flew_before() {
    let mut sim = SimConfig::default();
    sim.camera.backend = CameraBackend::Rapier;
    sim.episode.fresh_world = true;
    episodes_see_the_same_whatever_the_env_flew_before(sim);
}
