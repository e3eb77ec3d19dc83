//! The one decision-step loop: reset, then choose an action and step until the episode ends.
//!
//! Everything that flies episodes in-process goes through [`fly`] with its own [`Pilot`]: the
//! scripted follower, the benchmark harness's policies, training's data collection and RL
//! rollouts, and the simulator service.

use std::ops::ControlFlow;

use openvln_schemas::{Action, AssistanceLevel, EpisodeResult, EpisodeSpec, Observation};

use crate::env::{Env, SimError, StepOutcome};

/// A pilot's choice at one decision step.
#[derive(Debug, Clone, PartialEq)]
pub enum Decision {
    /// Fly this action (STOP included).
    Act(Action),
    /// The policy could not act, and why: the episode ends with
    /// [`openvln_schemas::EndReason::PolicyError`], never as a STOP.
    Fail(String),
}

/// What flies an episode through [`fly`]. Each hook also sees the environment, read-only: its
/// config, the result so far and the privileged ground truth of the latest observation
/// ([`Env::privileged`]), which a pilot must not hand to a policy.
pub trait Pilot {
    /// What stops the flight with an error instead of a result (a simulator error, or the
    /// pilot's own, e.g. a training sample that cannot be built).
    type Error: From<SimError>;

    /// Called once after reset with the first observation.
    fn start(&mut self, env: &Env, observation: &Observation) -> Result<(), Self::Error> {
        let _ = (env, observation);
        Ok(())
    }

    /// The action for `observation`.
    fn act(&mut self, env: &Env, observation: &Observation) -> Result<Decision, Self::Error>;

    /// Called after every step with its outcome. [`ControlFlow::Break`] ends the flight here even
    /// though the episode is not done (a rollout cut at its length); the result is then the
    /// running episode's.
    fn stepped(
        &mut self,
        env: &Env,
        outcome: &StepOutcome,
    ) -> Result<ControlFlow<()>, Self::Error> {
        let _ = (env, outcome);
        Ok(ControlFlow::Continue(()))
    }
}

/// Flies `spec` at `level` with `pilot` until the episode ends (or the pilot cuts it short) and
/// returns its result.
pub fn fly<P: Pilot + ?Sized>(
    env: &mut Env,
    spec: EpisodeSpec,
    level: AssistanceLevel,
    pilot: &mut P,
) -> Result<EpisodeResult, P::Error> {
    let mut observation = env.reset(spec, level)?;
    pilot.start(env, &observation)?;
    // Every step counts towards `max_steps`, where the environment ends the episode, so the
    // loop ends by then; the bound only makes that explicit.
    for _ in 0..env.config().episode.max_steps {
        let action = match pilot.act(env, &observation)? {
            Decision::Act(action) => action,
            Decision::Fail(why) => return Ok(env.end_with_policy_error(why)?),
        };
        let outcome = env.step(action)?;
        let flow = pilot.stepped(env, &outcome)?;
        if outcome.done || flow.is_break() {
            break;
        }
        observation = outcome.observation;
    }
    Ok(env.result()?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SimConfig;
    use crate::env::tests::{env, spec};
    use openvln_schemas::EndReason;

    /// Flies forward, counting hooks; fails or cuts at given steps.
    struct Probe {
        started: usize,
        acted: usize,
        stepped: usize,
        fail_at: Option<usize>,
        cut_at: Option<usize>,
    }

    impl Probe {
        fn new(fail_at: Option<usize>, cut_at: Option<usize>) -> Self {
            Self {
                started: 0,
                acted: 0,
                stepped: 0,
                fail_at,
                cut_at,
            }
        }
    }

    impl Pilot for Probe {
        type Error = SimError;
        fn start(&mut self, env: &Env, observation: &Observation) -> Result<(), SimError> {
            assert_eq!(observation.step, 0);
            assert_eq!(env.privileged().map(|p| p.step), Some(0));
            self.started += 1;
            Ok(())
        }
        fn act(&mut self, _env: &Env, observation: &Observation) -> Result<Decision, SimError> {
            assert_eq!(observation.step as usize, self.acted);
            self.acted += 1;
            Ok(match self.fail_at {
                Some(k) if k == self.acted => Decision::Fail("no idea".into()),
                _ => Decision::Act(Action::fly(3.0, 0.0, 0.0, 0.0)),
            })
        }
        fn stepped(
            &mut self,
            env: &Env,
            outcome: &StepOutcome,
        ) -> Result<ControlFlow<()>, SimError> {
            self.stepped += 1;
            assert_eq!(
                env.privileged().map(|p| p.step),
                Some(outcome.observation.step)
            );
            Ok(match self.cut_at {
                Some(k) if k == self.stepped => ControlFlow::Break(()),
                _ => ControlFlow::Continue(()),
            })
        }
    }

    #[test]
    fn the_loop_runs_to_the_step_limit_a_policy_error_or_a_cut() {
        let mut config = SimConfig::default();
        config.episode.max_steps = 4;
        let mut e = env(config);
        let s = || spec([100.0, 100.0, 10.0], 0.0);

        let mut p = Probe::new(None, None);
        let r = fly(&mut e, s(), AssistanceLevel::L3, &mut p).unwrap();
        assert_eq!((r.end_reason, r.steps), (EndReason::StepLimit, 4));
        assert_eq!((p.started, p.acted, p.stepped), (1, 4, 4));

        let mut p = Probe::new(Some(2), None);
        let r = fly(&mut e, s(), AssistanceLevel::L3, &mut p).unwrap();
        assert_eq!((r.end_reason, r.steps), (EndReason::PolicyError, 1));
        assert_eq!(r.error.as_deref(), Some("no idea"));
        assert_eq!((p.acted, p.stepped), (2, 1));

        let mut p = Probe::new(None, Some(2));
        let r = fly(&mut e, s(), AssistanceLevel::L3, &mut p).unwrap();
        assert_eq!(r.steps, 2, "cut after two steps");
        assert_eq!(e.end_reason(), None, "the episode itself is still running");
    }
}
