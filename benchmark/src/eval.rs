//! The evaluation harness: flies a policy over episodes in parallel on all cores and returns one
//! [`EpisodeResult`] per episode, in input order.

use openvln_schemas::{Action, AssistanceLevel, EpisodeResult, EpisodeSpec};
use openvln_simulator::config::{EpisodeConfig, SimConfig};
use openvln_simulator::env::{Env, SimError};
use rayon::prelude::*;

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
    policy.reset(spec, seed);
    let bounds = env.config().episode.clone();
    let mut obs = env.reset(spec.clone(), level)?;
    loop {
        let action = match policy.act(&obs).and_then(|a| clamp_action(a, &bounds)) {
            Ok(a) => a,
            Err(e) => return env.end_with_policy_error(e.0),
        };
        let out = env.step(action)?;
        if out.done {
            return env.result();
        }
        obs = out.observation;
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
    let mut order: Vec<usize> = (0..episodes.len()).collect();
    order.sort_by_key(|&i| (episodes[i].scene, i));
    let mut outcomes: Vec<(usize, Result<EpisodeResult, EvalError>)> = order
        .par_iter()
        .with_min_len(4)
        .map_init(
            || (Env::new(config.clone()), factory.make()),
            |(env, policy), &i| {
                let spec = &episodes[i];
                let fail = |source| EvalError::Episode {
                    episode: spec.id.clone(),
                    source,
                };
                let outcome = env
                    .as_mut()
                    .map_err(|e| fail(SimError::InvalidAction(e.to_string())))
                    .and_then(|env| {
                        run_episode(
                            env,
                            policy.as_mut(),
                            spec,
                            level,
                            episode_seed(&spec.id, seed),
                        )
                        .map_err(fail)
                    })
                    .and_then(|r| {
                        on_done(&r).map_err(|message| EvalError::Record {
                            episode: spec.id.clone(),
                            message,
                        })?;
                        Ok(r)
                    });
                (i, outcome)
            },
        )
        .collect();
    outcomes.sort_by_key(|(i, _)| *i);
    let (mut results, mut failures) = (Vec::new(), Vec::new());
    for (_, o) in outcomes {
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
