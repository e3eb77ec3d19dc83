//! Policies the evaluation harness can fly. Learned policies implement the same trait.
//!
//! A policy sees an [`EpisodeStart`] at reset (instruction, start pose, id, seed), never the
//! episode spec: only [`Oracle`], which its factory hands the reference paths, reads privileged
//! data. Every other policy acts from observations (images, state, instruction, hint) alone, which
//! is what lets a policy run as a service in another process or language.

use std::collections::HashMap;
use std::sync::Arc;

use openvln_schemas::{Action, EpisodeSpec, EpisodeStart, Observation, ScoredWaypoint, Vec3};
use openvln_world::config::EpisodeConfig;
use openvln_world::scripted::follow_reference;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Why a policy could not act. The harness ends the episode with
/// [`openvln_schemas::EndReason::PolicyError`] rather than treating it as a STOP.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct PolicyError(pub String);

impl PolicyError {
    pub fn new(e: impl std::fmt::Display) -> Self {
        Self(e.to_string())
    }
}

/// A navigation policy: one instance flies one episode at a time.
pub trait Policy: Send {
    /// Called before each episode; `start.seed` makes stochastic policies reproducible per episode.
    fn reset(&mut self, start: &EpisodeStart);
    /// The next action, or why there is none (never a STOP in place of an error).
    fn act(&mut self, observation: &Observation) -> Result<Action, PolicyError>;
    /// The log-probability of the last action [`Policy::act`] returned under the policy's
    /// distribution, for a stochastic policy that samples from one and computes it; `None` for a
    /// deterministic one (or one acting with its distribution's mode).
    fn log_prob(&self) -> Option<f64> {
        None
    }
    /// The waypoints the last [`Policy::act`] weighed, with the value each was given (a
    /// value-guided policy's candidates, for dashboards); empty for every other policy.
    fn candidates(&self) -> Vec<ScoredWaypoint> {
        Vec::new()
    }
}

/// Makes one policy per worker thread (and is handed to the policy service's batching thread).
pub trait PolicyFactory: Send + Sync {
    fn name(&self) -> String;
    fn make(&self) -> Box<dyn Policy>;
    /// The same policy flying other network weights (safetensors bytes, as a trainer broadcasts
    /// them; `what` names them in errors); `None` for a policy without such weights.
    fn with_weights(
        &self,
        _safetensors: &[u8],
        _what: &str,
    ) -> Option<Result<Box<dyn PolicyFactory>, PolicyError>> {
        None
    }
}

/// Uniformly random bounded waypoints; STOP with a small probability each step.
pub struct RandomPolicy {
    bounds: EpisodeConfig,
    /// Probability of choosing STOP at a step (default 0.02, about once in 50 steps).
    pub stop_probability: f64,
    rng: ChaCha8Rng,
}

impl RandomPolicy {
    pub fn new(bounds: EpisodeConfig) -> Self {
        Self {
            bounds,
            stop_probability: 0.02,
            rng: ChaCha8Rng::seed_from_u64(0),
        }
    }
}

impl Policy for RandomPolicy {
    fn reset(&mut self, start: &EpisodeStart) {
        self.rng = ChaCha8Rng::seed_from_u64(start.seed);
    }

    fn act(&mut self, _observation: &Observation) -> Result<Action, PolicyError> {
        if self.rng.random_bool(self.stop_probability) {
            return Ok(Action::STOP);
        }
        // Uniform over the disc of horizontal offsets (sqrt for area-uniform radius).
        let r = self.bounds.max_horizontal_m * self.rng.random::<f64>().sqrt();
        let a = self
            .rng
            .random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let up = self
            .rng
            .random_range(-self.bounds.max_vertical_m..=self.bounds.max_vertical_m);
        let yaw = self.bounds.max_yaw_change_deg.to_radians();
        Ok(Action::fly(
            r * a.cos(),
            r * a.sin(),
            up,
            self.rng.random_range(-yaw..=yaw),
        ))
    }
}

/// The paper's Fixed baseline: the same forward waypoint every step (never stops).
pub struct FixedPolicy {
    pub action: Action,
}

impl Default for FixedPolicy {
    /// 5 m forward and 1 m up: climbs away from the take-off pad, then keeps going straight.
    fn default() -> Self {
        Self {
            action: Action::fly(5.0, 0.0, 1.0, 0.0),
        }
    }
}

impl Policy for FixedPolicy {
    fn reset(&mut self, _start: &EpisodeStart) {}
    fn act(&mut self, _observation: &Observation) -> Result<Action, PolicyError> {
        Ok(self.action)
    }
}

/// Reference paths by episode id: the privileged data only the oracle reads.
pub type ReferencePaths = Arc<HashMap<String, Vec<Vec3>>>;

/// The reference paths of `episodes`.
pub fn reference_paths(episodes: &[EpisodeSpec]) -> ReferencePaths {
    Arc::new(
        episodes
            .iter()
            .map(|e| (e.id.clone(), e.reference_path.clone()))
            .collect(),
    )
}

/// Follows the episode's reference path and stops at its end. It validates world, planner and
/// metrics together: it should reach close to 100% SR. It is privileged (it reads the reference
/// paths), so it runs in-process only.
pub struct Oracle {
    bounds: EpisodeConfig,
    paths: ReferencePaths,
    /// The current episode's path; `None` when the episode is not among `paths`.
    path: Option<Vec<Vec3>>,
    episode: String,
}

impl Oracle {
    pub fn new(bounds: EpisodeConfig, paths: ReferencePaths) -> Self {
        Self {
            bounds,
            paths,
            path: None,
            episode: String::new(),
        }
    }
}

impl Policy for Oracle {
    fn reset(&mut self, start: &EpisodeStart) {
        self.path = self.paths.get(&start.episode_id).cloned();
        self.episode = start.episode_id.clone();
    }
    fn act(&mut self, observation: &Observation) -> Result<Action, PolicyError> {
        let path = self.path.as_ref().ok_or_else(|| {
            PolicyError(format!(
                "the oracle has no reference path for episode '{}'",
                self.episode
            ))
        })?;
        Ok(follow_reference(&observation.state, path, &self.bounds))
    }
}

/// The built-in policies by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Builtin {
    Random,
    Fixed,
    Oracle,
}

impl std::str::FromStr for Builtin {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "random" => Ok(Self::Random),
            "fixed" => Ok(Self::Fixed),
            "oracle" => Ok(Self::Oracle),
            _ => Err(format!(
                "unknown policy '{s}' (built in: random, fixed, oracle)"
            )),
        }
    }
}

pub struct BuiltinFactory {
    pub kind: Builtin,
    pub bounds: EpisodeConfig,
    /// What the oracle follows (empty for the other policies).
    pub paths: ReferencePaths,
}

impl BuiltinFactory {
    /// `episodes` are the ones the oracle may be asked to fly (the others need none).
    pub fn new(kind: Builtin, bounds: EpisodeConfig, episodes: &[EpisodeSpec]) -> Self {
        let paths = match kind {
            Builtin::Oracle => reference_paths(episodes),
            _ => ReferencePaths::default(),
        };
        Self {
            kind,
            bounds,
            paths,
        }
    }
}

impl PolicyFactory for BuiltinFactory {
    fn name(&self) -> String {
        format!("{:?}", self.kind)
    }
    fn make(&self) -> Box<dyn Policy> {
        match self.kind {
            Builtin::Random => Box::new(RandomPolicy::new(self.bounds.clone())),
            Builtin::Fixed => Box::new(FixedPolicy::default()),
            Builtin::Oracle => Box::new(Oracle::new(self.bounds.clone(), self.paths.clone())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use openvln_schemas::{Pose, TargetObject, UavState};

    fn obs() -> Observation {
        Observation {
            step: 0,
            state: UavState::default(),
            frames: vec![],
            instruction: String::new(),
            hint: None,
        }
    }

    fn spec() -> EpisodeSpec {
        EpisodeSpec {
            id: "e".into(),
            scene: 0,
            split: None,
            start: Pose::default(),
            instruction: String::new(),
            target: TargetObject {
                instance_id: 1,
                category: "x".into(),
                position: [0.0; 3],
            },
            reference_path: vec![[0.0; 3], [30.0, 0.0, 10.0]],
        }
    }

    #[test]
    fn random_actions_are_within_bounds_and_reproducible() {
        let bounds = EpisodeConfig::default();
        let mut p = RandomPolicy::new(bounds.clone());
        let start = EpisodeStart::of(&spec(), Default::default(), 3);
        p.reset(&start);
        let a: Vec<Action> = (0..200).map(|_| p.act(&obs()).unwrap()).collect();
        p.reset(&start);
        let b: Vec<Action> = (0..200).map(|_| p.act(&obs()).unwrap()).collect();
        assert_eq!(a, b);
        for x in a.iter().filter(|x| !x.stop) {
            assert!(
                x.forward.hypot(x.left) <= bounds.max_horizontal_m
                    && x.up.abs() <= bounds.max_vertical_m
            );
        }
        assert!(a.iter().any(|x| x.stop) && a.iter().filter(|x| x.stop).count() < 20);
    }

    #[test]
    fn oracle_heads_along_the_reference_path() {
        let mut p = Oracle::new(EpisodeConfig::default(), reference_paths(&[spec()]));
        p.reset(&EpisodeStart::of(&spec(), Default::default(), 0));
        let a = p.act(&obs()).unwrap();
        let mut other = spec();
        other.id = "elsewhere".into();
        p.reset(&EpisodeStart::of(&other, Default::default(), 0));
        assert!(p.act(&obs()).is_err(), "no path, no guess");
        assert!(!a.stop && a.forward > 0.0 && a.up > 0.0);
        assert_eq!("ORACLE".parse::<Builtin>(), Ok(Builtin::Oracle));
        assert!("cma".parse::<Builtin>().is_err());
    }
}
