//! The evaluation harness: flies a policy over episodes in parallel on all cores and returns one
//! [`EpisodeResult`] per episode, in input order.

use openvln_schemas::{Action, AssistanceLevel, EpisodeResult, EpisodeSpec};
use openvln_simulator::config::{EpisodeConfig, SimConfig};
use openvln_simulator::env::{Env, SimError};
use rayon::prelude::*;

use crate::policy::{Policy, PolicyFactory};

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("episode {episode}: {source}")]
    Episode { episode: String, source: SimError },
}

/// Keeps a policy's action inside the simulator's bounds: non-finite fields become STOP, offsets
/// and yaw are scaled or clamped to their limits. Learned policies are Gaussian and can overshoot.
pub fn clamp_action(a: Action, bounds: &EpisodeConfig) -> Action {
    if a.stop || ![a.forward, a.left, a.up, a.yaw_change].iter().all(|v| v.is_finite()) {
        return Action::STOP;
    }
    let h = a.forward.hypot(a.left);
    let scale = if h > bounds.max_horizontal_m { bounds.max_horizontal_m / h } else { 1.0 };
    let yaw = bounds.max_yaw_change_deg.to_radians();
    Action::fly(
        a.forward * scale,
        a.left * scale,
        a.up.clamp(-bounds.max_vertical_m, bounds.max_vertical_m),
        a.yaw_change.clamp(-yaw, yaw),
    )
}

/// A stable per-episode seed from its id (FNV-1a), so stochastic policies are reproducible.
pub fn episode_seed(id: &str, base: u64) -> u64 {
    id.bytes().fold(0xcbf2_9ce4_8422_2325 ^ base, |h, b| (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3))
}

/// Flies one episode to its end.
pub fn run_episode(
    env: &mut Env,
    policy: &mut dyn Policy,
    spec: &EpisodeSpec,
    level: AssistanceLevel,
    seed: u64,
) -> Result<EpisodeResult, SimError> {
    policy.reset(spec, seed);
    let bounds = env.config().episode.clone();
    let mut obs = env.reset(spec.clone(), level)?;
    loop {
        let action = clamp_action(policy.act(&obs), &bounds);
        let out = env.step(action)?;
        if out.done {
            return env.result();
        }
        obs = out.observation;
    }
}

/// Evaluates `factory`'s policy on every episode at `level`. Episodes are grouped by scene so a
/// worker rarely regenerates its city; `on_done` is called after each episode (for progress bars).
pub fn evaluate(
    config: &SimConfig,
    episodes: &[EpisodeSpec],
    factory: &dyn PolicyFactory,
    level: AssistanceLevel,
    seed: u64,
    on_done: &(dyn Fn(&EpisodeResult) + Sync),
) -> Result<Vec<EpisodeResult>, EvalError> {
    let mut order: Vec<usize> = (0..episodes.len()).collect();
    order.sort_by_key(|&i| (episodes[i].scene, i));
    let mut results: Vec<(usize, EpisodeResult)> = order
        .par_iter()
        .with_min_len(4)
        .map_init(
            || (Env::new(config.clone()), factory.make()),
            |(env, policy), &i| {
                let spec = &episodes[i];
                let fail = |source| EvalError::Episode { episode: spec.id.clone(), source };
                let env = env.as_mut().map_err(|e| fail(SimError::InvalidAction(e.to_string())))?;
                let r = run_episode(env, policy.as_mut(), spec, level, episode_seed(&spec.id, seed)).map_err(fail)?;
                on_done(&r);
                Ok((i, r))
            },
        )
        .collect::<Result<_, EvalError>>()?;
    results.sort_by_key(|(i, _)| *i);
    Ok(results.into_iter().map(|(_, r)| r).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clamping_keeps_actions_valid() {
        let b = EpisodeConfig::default();
        let a = clamp_action(Action::fly(30.0, 40.0, -9.0, 9.0), &b);
        assert!((a.forward.hypot(a.left) - 10.0).abs() < 1e-9 && a.up == -5.0 && a.yaw_change == std::f64::consts::PI);
        assert!((a.forward / a.left - 0.75).abs() < 1e-9, "direction kept");
        assert!(clamp_action(Action::fly(f64::NAN, 0.0, 0.0, 0.0), &b).stop);
        assert_eq!(clamp_action(Action::fly(1.0, 2.0, 3.0, 0.1), &b), Action::fly(1.0, 2.0, 3.0, 0.1));
    }

    #[test]
    fn seeds_differ_by_episode_and_are_stable() {
        assert_eq!(episode_seed("a", 0), episode_seed("a", 0));
        assert_ne!(episode_seed("a", 0), episode_seed("b", 0));
        assert_ne!(episode_seed("a", 0), episode_seed("a", 1));
    }
}
