//! Policies the evaluation harness can fly. Learned policies implement the same trait.
//!
//! A policy sees the episode spec at reset. Only [`Oracle`] may read its reference path and target;
//! every other policy must act from observations (images, state, instruction, hint) alone.

use openvln_schemas::{Action, EpisodeSpec, Observation, Vec3};
use openvln_simulator::config::EpisodeConfig;
use openvln_simulator::scripted::follow_reference;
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
    /// Called before each episode; `seed` makes stochastic policies reproducible per episode.
    fn reset(&mut self, spec: &EpisodeSpec, seed: u64);
    /// The next action, or why there is none (never a STOP in place of an error).
    fn act(&mut self, observation: &Observation) -> Result<Action, PolicyError>;
}

/// Makes one policy per worker thread.
pub trait PolicyFactory: Sync {
    fn name(&self) -> String;
    fn make(&self) -> Box<dyn Policy>;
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
    fn reset(&mut self, _spec: &EpisodeSpec, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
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
    fn reset(&mut self, _spec: &EpisodeSpec, _seed: u64) {}
    fn act(&mut self, _observation: &Observation) -> Result<Action, PolicyError> {
        Ok(self.action)
    }
}

/// Follows the episode's reference path and stops at its end. It validates world, planner and
/// metrics together: it should reach close to 100% SR.
pub struct Oracle {
    bounds: EpisodeConfig,
    path: Vec<Vec3>,
}

impl Oracle {
    pub fn new(bounds: EpisodeConfig) -> Self {
        Self {
            bounds,
            path: Vec::new(),
        }
    }
}

impl Policy for Oracle {
    fn reset(&mut self, spec: &EpisodeSpec, _seed: u64) {
        self.path = spec.reference_path.clone();
    }
    fn act(&mut self, observation: &Observation) -> Result<Action, PolicyError> {
        Ok(follow_reference(
            &observation.state,
            &self.path,
            &self.bounds,
        ))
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
}

impl PolicyFactory for BuiltinFactory {
    fn name(&self) -> String {
        format!("{:?}", self.kind)
    }
    fn make(&self) -> Box<dyn Policy> {
        match self.kind {
            Builtin::Random => Box::new(RandomPolicy::new(self.bounds.clone())),
            Builtin::Fixed => Box::new(FixedPolicy::default()),
            Builtin::Oracle => Box::new(Oracle::new(self.bounds.clone())),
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
        p.reset(&spec(), 3);
        let a: Vec<Action> = (0..200).map(|_| p.act(&obs()).unwrap()).collect();
        p.reset(&spec(), 3);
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
        let mut p = Oracle::new(EpisodeConfig::default());
        p.reset(&spec(), 0);
        let a = p.act(&obs()).unwrap();
        assert!(!a.stop && a.forward > 0.0 && a.up > 0.0);
        assert_eq!("ORACLE".parse::<Builtin>(), Ok(Builtin::Oracle));
        assert!("cma".parse::<Builtin>().is_err());
    }
}
