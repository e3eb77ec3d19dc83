//! The evaluation harness: flies a policy over episodes in parallel on all cores and returns one
//! [`EpisodeResult`] per episode, in input order.

use openvln_schemas::{
    Action, AssistanceLevel, EpisodeResult, EpisodeSpec, EpisodeStart, Observation,
};
use openvln_world::config::{EpisodeConfig, SimConfig};
use openvln_world::driver::by_scene;
use openvln_world::env::{Env, SimError};
use openvln_world::episode_loop::{Decision, Pilot, fly};

use crate::policy::{Policy, PolicyError, PolicyFactory};

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("episode {episode}: {source}")]
    Episode { episode: String, source: SimError },
    #[error("episode {episode}: its result could not be recorded: {message}")]
    Record { episode: String, message: String },
}

/// Keeps a policy's action inside the simulator's bounds: offsets and yaw are scaled or clamped to
/// their limits (learned policies are Gaussian and can overshoot). A non-finite field is an error,
/// not a STOP: a broken model must not score as one that chose to stop.
pub fn clamp_action(a: Action, bounds: &EpisodeConfig) -> Result<Action, PolicyError> {
    if a.stop {
        return Ok(Action::STOP);
    }
    let fields = [
        ("forward", a.forward),
        ("left", a.left),
        ("up", a.up),
        ("yaw_change", a.yaw_change),
    ];
    if let Some((name, v)) = fields.iter().find(|(_, v)| !v.is_finite()) {
        return Err(PolicyError(format!("the policy's action has {name} = {v}")));
    }
    let h = a.forward.hypot(a.left);
    let scale = if h > bounds.max_horizontal_m {
        bounds.max_horizontal_m / h
    } else {
        1.0
    };
    let yaw = bounds.max_yaw_change_deg.to_radians();
    Ok(Action::fly(
        a.forward * scale,
        a.left * scale,
        a.up.clamp(-bounds.max_vertical_m, bounds.max_vertical_m),
        a.yaw_change.clamp(-yaw, yaw),
    ))
}

/// A stable per-episode seed from its id (FNV-1a), so stochastic policies are reproducible.
pub fn episode_seed(id: &str, base: u64) -> u64 {
    id.bytes().fold(0xcbf2_9ce4_8422_2325 ^ base, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
    })
}

/// Flies one episode to its end. A policy that cannot act ends it with
/// [`openvln_schemas::EndReason::PolicyError`].
pub fn run_episode(
    env: &mut Env,
    policy: &mut dyn Policy,
    spec: &EpisodeSpec,
    level: AssistanceLevel,
    seed: u64,
) -> Result<EpisodeResult, SimError> {
    policy.reset(&EpisodeStart::of(spec, level, seed));
    fly(env, spec.clone(), level, &mut PolicyPilot(policy))
}

/// A harness policy as the episode loop's pilot: its actions clamped to the simulator's bounds,
/// its failures ending the episode.
struct PolicyPilot<'a>(&'a mut dyn Policy);

impl Pilot for PolicyPilot<'_> {
    type Error = SimError;

    fn act(&mut self, env: &Env, observation: &Observation) -> Result<Decision, SimError> {
        let bounds = &env.config().episode;
        let action = self
            .0
            .act(observation)
            .and_then(|a| clamp_action(a, bounds));
        Ok(match action {
            Ok(action) => Decision::Act(action),
            Err(e) => Decision::Fail(e.0),
        })
    }
}

/// What an evaluation produced: a result per episode that flew (in input order) and an error per
/// episode that could not (the others still ran).
#[derive(Debug)]
pub struct Evaluation {
    pub results: Vec<EpisodeResult>,
    pub failures: Vec<EvalError>,
}

impl Evaluation {
    /// The results if every episode flew, else the first failure.
    pub fn into_result(self) -> Result<Vec<EpisodeResult>, EvalError> {
        match self.failures.into_iter().next() {
            Some(e) => Err(e),
            None => Ok(self.results),
        }
    }
}

/// Evaluates `factory`'s policy on every episode at `level`. Episodes are grouped by scene so a
/// worker rarely regenerates its city. `on_done` is called with each result as soon as it exists
/// (to record it and move a progress bar); when it fails, that episode counts as failed. One
/// episode's failure does not stop the others.
pub fn evaluate(
    config: &SimConfig,
    episodes: &[EpisodeSpec],
    factory: &dyn PolicyFactory,
    level: AssistanceLevel,
    seed: u64,
    on_done: &(dyn Fn(&EpisodeResult) -> Result<(), String> + Sync),
) -> Evaluation {
    let flown = by_scene(
        config,
        episodes,
        4,
        || factory.make(),
        |env, policy, i| {
            let spec = &episodes[i];
            let seed = episode_seed(&spec.id, seed);
            let outcome = run_episode(env, policy.as_mut(), spec, level, seed)
                .map_err(|source| EvalError::Episode {
                    episode: spec.id.clone(),
                    source,
                })
                .and_then(|r| {
                    on_done(&r).map_err(|message| EvalError::Record {
                        episode: spec.id.clone(),
                        message,
                    })?;
                    Ok(r)
                });
            Ok::<_, SimError>(outcome)
        },
    );
    // Without an environment (the config cannot build one) no episode flies.
    let outcomes = flown.unwrap_or_else(|source| {
        episodes
            .iter()
            .map(|spec| {
                Err(EvalError::Episode {
                    episode: spec.id.clone(),
                    source: source.clone(),
                })
            })
            .collect()
    });
    let (mut results, mut failures) = (Vec::new(), Vec::new());
    for o in outcomes {
        match o {
            Ok(r) => results.push(r),
            Err(e) => failures.push(e),
        }
    }
    Evaluation { results, failures }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clamping_keeps_actions_valid() {
        let b = EpisodeConfig::default();
        let a = clamp_action(Action::fly(30.0, 40.0, -9.0, 9.0), &b).unwrap();
        assert!(
            (a.forward.hypot(a.left) - 10.0).abs() < 1e-9
                && a.up == -5.0
                && a.yaw_change == std::f64::consts::PI
        );
        assert!((a.forward / a.left - 0.75).abs() < 1e-9, "direction kept");
        let e = clamp_action(Action::fly(f64::NAN, 0.0, 0.0, 0.0), &b).unwrap_err();
        assert!(e.0.contains("forward = NaN"), "{e}");
        assert_eq!(
            clamp_action(Action::fly(1.0, 2.0, 3.0, 0.1), &b),
            Ok(Action::fly(1.0, 2.0, 3.0, 0.1))
        );
        assert_eq!(clamp_action(Action::STOP, &b), Ok(Action::STOP));
    }

    #[test]
    fn seeds_differ_by_episode_and_are_stable() {
        assert_eq!(episode_seed("a", 0), episode_seed("a", 0));
        assert_ne!(episode_seed("a", 0), episode_seed("b", 0));
        assert_ne!(episode_seed("a", 0), episode_seed("a", 1));
    }
}
