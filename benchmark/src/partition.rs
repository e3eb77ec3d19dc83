//! The data-scarce partition: a fixed fraction of the training episodes of every scene.

use openvln_schemas::EpisodeSpec;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

/// A partition fraction must lie in (0, 1].
pub fn check_fraction(fraction: f64) -> Result<(), String> {
    if fraction > 0.0 && fraction <= 1.0 {
        Ok(())
    } else {
        Err(format!("fraction {fraction} must be in (0, 1]"))
    }
}

/// Picks `fraction` of the episodes of each scene (at least one per scene that has any), with a
/// fixed seed, keeping the input order. The same inputs always give the same subset.
pub fn partition(
    episodes: &[EpisodeSpec],
    fraction: f64,
    seed: u64,
) -> Result<Vec<EpisodeSpec>, String> {
    check_fraction(fraction)?;
    let mut scenes: Vec<u32> = episodes.iter().map(|e| e.scene).collect();
    scenes.sort_unstable();
    scenes.dedup();
    let mut keep = vec![false; episodes.len()];
    for scene in scenes {
        let mut idx: Vec<usize> = (0..episodes.len())
            .filter(|&i| episodes[i].scene == scene)
            .collect();
        let n = ((idx.len() as f64 * fraction).round() as usize).clamp(1, idx.len());
        idx.shuffle(&mut ChaCha8Rng::seed_from_u64(
            seed ^ (u64::from(scene) << 32),
        ));
        for &i in &idx[..n] {
            keep[i] = true;
        }
    }
    Ok(episodes
        .iter()
        .zip(keep)
        .filter(|(_, k)| *k)
        .map(|(e, _)| e.clone())
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use openvln_schemas::{Pose, TargetObject};

    fn ep(i: usize, scene: u32) -> EpisodeSpec {
        EpisodeSpec {
            id: format!("e{i}"),
            scene,
            split: None,
            start: Pose::default(),
            instruction: String::new(),
            target: TargetObject {
                instance_id: 1,
                category: "x".into(),
                position: [0.0; 3],
            },
            reference_path: vec![[0.0; 3]],
        }
    }

    #[test]
    fn quarter_per_scene_reproducibly() {
        let all: Vec<_> = (0..400).map(|i| ep(i, (i % 4) as u32)).collect();
        let a = partition(&all, 0.25, 7).unwrap();
        assert_eq!(a.len(), 100);
        for s in 0..4 {
            assert_eq!(a.iter().filter(|e| e.scene == s).count(), 25);
        }
        assert_eq!(a, partition(&all, 0.25, 7).unwrap());
        assert_ne!(a, partition(&all, 0.25, 8).unwrap());
        assert!(partition(&all, 0.0, 7).is_err() && partition(&all, 1.5, 7).is_err());
    }
}
