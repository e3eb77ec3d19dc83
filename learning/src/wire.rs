//! Network inputs, rollouts and reward terms to and from their wire forms (`openvln_schemas`),
//! checked on the way in: a message with inputs of the wrong size is refused with the reason,
//! never fed to a network.

use std::sync::Arc;

use openvln_nn::action::{ACTION_DIM, ActionScale};
use openvln_nn::distribution::{ActionSample, DistRow};
use openvln_nn::features::{
    InstructionFeatures, ObsFeatures, PATCH_DIM, PATCHES, STATE_DIM, TEXT_DIM,
};
use openvln_nn::policy::{PolicyConfig, PolicyModel};
use openvln_schemas::{
    InstructionInputs, ObsInputs, RewardReply, RewardRequest, RewardTermsWire, RolloutStepWire,
    RolloutSubmission, RolloutTimes, SampleReply, ScoredWire, WeightsUpdate,
};

use crate::rollout::{Rollout, RolloutStep, RolloutTiming};
use crate::verifier::{Flown, RewardTerms, Scored};

pub fn obs_to_wire(o: &ObsFeatures) -> ObsInputs {
    ObsInputs {
        patches: o.patches.clone(),
        state: o.state.to_vec(),
    }
}

pub fn obs_from_wire(o: &ObsInputs) -> Result<ObsFeatures, String> {
    if o.patches.len() != PATCHES * PATCH_DIM {
        return Err(format!(
            "observation inputs have {} patch bytes, the networks read {}",
            o.patches.len(),
            PATCHES * PATCH_DIM
        ));
    }
    let state: [f32; STATE_DIM] = o.state.as_slice().try_into().map_err(|_| {
        format!(
            "observation inputs have a state of {} values, the networks read {STATE_DIM}",
            o.state.len()
        )
    })?;
    if !state.iter().all(|v| v.is_finite()) {
        return Err("observation state is not finite".into());
    }
    Ok(ObsFeatures {
        patches: o.patches.clone(),
        state,
    })
}

pub fn instruction_to_wire(i: &InstructionFeatures) -> InstructionInputs {
    InstructionInputs {
        tokens: i.tokens.iter().flatten().copied().collect(),
        sentence: i.sentence.clone(),
    }
}

pub fn instruction_from_wire(i: &InstructionInputs) -> Result<InstructionFeatures, String> {
    if i.sentence.len() != TEXT_DIM {
        return Err(format!(
            "instruction sentence vector has {} values, expected {TEXT_DIM}",
            i.sentence.len()
        ));
    }
    if i.tokens.is_empty() || !i.tokens.len().is_multiple_of(TEXT_DIM) {
        return Err(format!(
            "instruction tokens hold {} values, not a whole number (>= 1) of {TEXT_DIM}-vectors",
            i.tokens.len()
        ));
    }
    if !i.tokens.iter().chain(&i.sentence).all(|v| v.is_finite()) {
        return Err("instruction features are not finite".into());
    }
    Ok(InstructionFeatures {
        tokens: i.tokens.chunks(TEXT_DIM).map(|c| c.to_vec()).collect(),
        sentence: i.sentence.clone(),
    })
}

pub fn terms_to_wire(t: &RewardTerms) -> RewardTermsWire {
    RewardTermsWire {
        verifier: t.verifier,
        value: t.value,
        success: t.success,
        collision: t.collision,
        miss: t.miss,
        progress: t.progress,
    }
}

pub fn terms_from_wire(t: &RewardTermsWire) -> RewardTerms {
    RewardTerms {
        verifier: t.verifier,
        value: t.value,
        success: t.success,
        collision: t.collision,
        miss: t.miss,
        progress: t.progress,
    }
}

/// The policy a trainer's weights update describes (on the device in-process runs use),
/// refused unless it was trained for the action bounds `scale` (those a rollout flies in) and
/// its bytes are every weight of its architecture.
pub fn policy_from_update(w: &WeightsUpdate, scale: &ActionScale) -> Result<PolicyModel, String> {
    let ours = serde_json::to_value(scale).expect("scales serialise");
    if w.action_scale.as_ref() != Some(&ours) {
        return Err(format!(
            "policy weights {} of run {} are for action bounds {}, not this simulator's {ours}",
            w.version,
            w.run,
            w.action_scale
                .as_ref()
                .map_or("(none)".to_string(), |s| s.to_string())
        ));
    }
    let what = format!("policy weights {} of run {}", w.version, w.run);
    let config: PolicyConfig = serde_json::from_value(w.architecture.clone())
        .map_err(|e| format!("{what}: architecture {}: {e}", w.architecture))?;
    let model = PolicyModel::new(config, 0, &openvln_nn::default_device())
        .map_err(|e| format!("{what}: {e}"))?;
    openvln_nn::checkpoint::load_weights_bytes(&w.safetensors, &model.varmap, &what)
        .map_err(|e| e.to_string())?;
    Ok(model)
}

/// The verifier's request for the rewards of `flown`.
pub fn reward_request(flown: &Flown) -> RewardRequest {
    RewardRequest {
        episode_id: flown.episode.to_string(),
        start: flown.start,
        observations: flown.observations.iter().map(|o| obs_to_wire(o)).collect(),
        instruction: instruction_to_wire(flown.instruction),
        steps: flown.steps.to_vec(),
    }
}

/// Refuses a reward request unless it has one state more than steps and every position and
/// distance is finite (its inputs are checked where they are decoded).
pub fn check_reward_request(req: &RewardRequest) -> Result<(), String> {
    if req.observations.len() != req.steps.len() + 1 {
        return Err(format!(
            "a reward request of {} states for {} steps (one more wanted)",
            req.observations.len(),
            req.steps.len()
        ));
    }
    if !req.start.iter().all(|v| v.is_finite()) {
        return Err("a reward request with a non-finite start".into());
    }
    for (t, s) in req.steps.iter().enumerate() {
        let finite = s.reached.iter().chain([&s.distance]).all(|v| v.is_finite());
        if !finite {
            return Err(format!(
                "step {t} of a reward request has a non-finite position or distance"
            ));
        }
    }
    Ok(())
}

pub fn rewards_to_wire(scored: &[Scored]) -> RewardReply {
    RewardReply {
        steps: scored
            .iter()
            .map(|s| ScoredWire {
                terms: terms_to_wire(&s.terms),
                reward: s.reward,
                terminal: s.terminal,
            })
            .collect(),
    }
}

/// The scored steps of a verifier's reply for `steps` steps, refused when it scored another
/// number of them.
pub fn rewards_from_wire(reply: &RewardReply, steps: usize) -> Result<Vec<Scored>, String> {
    if reply.steps.len() != steps {
        return Err(format!(
            "the verifier scored {} steps of a rollout of {steps}",
            reply.steps.len()
        ));
    }
    Ok(reply
        .steps
        .iter()
        .map(|s| Scored {
            terms: terms_from_wire(&s.terms),
            reward: s.reward,
            terminal: s.terminal,
        })
        .collect())
}

pub fn row_to_wire(version: u64, row: &DistRow, critic: f32) -> SampleReply {
    SampleReply::Row {
        version,
        mean: row.mean.to_vec(),
        log_std: row.log_std.to_vec(),
        stop_logit: row.stop_logit,
        critic,
    }
}

/// The distribution of a `Row` reply (None for `Stale`).
pub fn row_from_wire(r: &SampleReply) -> Result<Option<(u64, DistRow, f32)>, String> {
    let SampleReply::Row {
        version,
        mean,
        log_std,
        stop_logit,
        critic,
    } = r
    else {
        return Ok(None);
    };
    let four = |v: &[f32], what: &str| -> Result<[f32; ACTION_DIM], String> {
        v.try_into()
            .map_err(|_| format!("{what} has {} values, expected {ACTION_DIM}", v.len()))
    };
    let row = DistRow {
        mean: four(mean, "mean")?,
        log_std: four(log_std, "log_std")?,
        stop_logit: *stop_logit,
    };
    Ok(Some((*version, row, *critic)))
}

pub fn rollout_to_wire(worker: &str, lease: u64, version: u64, r: &Rollout) -> RolloutSubmission {
    RolloutSubmission {
        worker: worker.into(),
        lease,
        version,
        steps: r
            .steps
            .iter()
            .map(|s| RolloutStepWire {
                obs: obs_to_wire(&s.obs),
                u: s.sample.u.to_vec(),
                stop: s.sample.stop,
                log_prob: s.log_prob,
                critic: s.critic,
                terms: terms_to_wire(&s.terms),
                reward: s.reward,
                terminal: s.terminal,
            })
            .collect(),
        bootstrap: r.bootstrap,
        result: r.result.clone(),
        timing: RolloutTimes {
            simulation: r.timing.simulation,
            features: r.timing.features,
            services: r.timing.inference,
            total: r.timing.total,
        },
    }
}

/// A handed-in rollout as the update reads it (`instruction`: the episode's, from the trainer's
/// own bank); its timing is the worker's (`inference` = waiting for the services).
pub fn rollout_from_wire(
    s: &RolloutSubmission,
    instruction: Arc<InstructionFeatures>,
) -> Result<Rollout, String> {
    let mut steps = Vec::with_capacity(s.steps.len());
    for (k, w) in s.steps.iter().enumerate() {
        let u: [f32; ACTION_DIM] = w.u.as_slice().try_into().map_err(|_| {
            format!(
                "step {}: waypoint of {} values, expected {ACTION_DIM}",
                k + 1,
                w.u.len()
            )
        })?;
        steps.push(RolloutStep {
            obs: obs_from_wire(&w.obs).map_err(|e| format!("step {}: {e}", k + 1))?,
            sample: ActionSample { u, stop: w.stop },
            log_prob: w.log_prob,
            critic: w.critic,
            terms: terms_from_wire(&w.terms),
            reward: w.reward,
            terminal: w.terminal,
        });
    }
    if steps.is_empty() {
        return Err("a rollout of no steps".into());
    }
    Ok(Rollout {
        instruction,
        steps,
        bootstrap: s.bootstrap,
        result: s.result.clone(),
        timing: RolloutTiming {
            simulation: s.timing.simulation,
            features: s.timing.features,
            inference: s.timing.services,
            total: s.timing.total,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::synthetic_trajectories;
    use openvln_schemas::StepEnd;

    #[test]
    fn inputs_round_trip_and_wrong_sizes_are_refused() {
        let t = &synthetic_trajectories(1, 2, 3)[0];
        let o = &t.steps[0].obs;
        assert_eq!(&obs_from_wire(&obs_to_wire(o)).unwrap(), o);
        let i = instruction_from_wire(&instruction_to_wire(&t.instruction)).unwrap();
        assert_eq!(&i, t.instruction.as_ref());
        let mut bad = obs_to_wire(o);
        bad.patches.pop();
        assert!(obs_from_wire(&bad).unwrap_err().contains("patch bytes"));
        let mut bad = obs_to_wire(o);
        bad.state.push(0.0);
        assert!(obs_from_wire(&bad).unwrap_err().contains("state"));
        let mut bad = instruction_to_wire(&t.instruction);
        bad.tokens.pop();
        assert!(instruction_from_wire(&bad).unwrap_err().contains("tokens"));
    }

    #[test]
    fn reward_requests_round_trip_and_bad_ones_are_refused() {
        let t = &synthetic_trajectories(1, 2, 3)[0];
        let (a, b) = (&t.steps[0].obs, &t.steps[1].obs);
        let end = StepEnd {
            reached: [2.0, 2.0, 3.0],
            distance: 40.0,
            terminal: true,
            time_limit: false,
            success: false,
            collided: true,
        };
        let observations = [a, b];
        let flown = Flown {
            episode: "e",
            start: [1.0, 2.0, 3.0],
            observations: &observations,
            instruction: &t.instruction,
            steps: &[end],
        };
        let req = reward_request(&flown);
        check_reward_request(&req).unwrap();
        assert_eq!(req.steps, [end]);
        let mut short = req.clone();
        short.observations.pop();
        assert!(
            check_reward_request(&short)
                .unwrap_err()
                .contains("1 states for 1 steps")
        );
        let mut nan = req.clone();
        nan.steps[0].distance = f64::NAN;
        assert!(check_reward_request(&nan).unwrap_err().contains("step 0"));
        let scored = [Scored {
            terms: RewardTerms {
                collision: 1.0,
                ..RewardTerms::default()
            },
            reward: -1.0,
            terminal: true,
        }];
        let reply = rewards_to_wire(&scored);
        assert_eq!(rewards_from_wire(&reply, 1).unwrap(), scored);
        assert!(
            rewards_from_wire(&reply, 2)
                .unwrap_err()
                .contains("scored 1 steps of a rollout of 2")
        );
    }

    #[test]
    fn a_policy_comes_back_from_its_update_and_other_bounds_are_refused() {
        let t = &synthetic_trajectories(1, 2, 3)[0];
        let device = openvln_nn::default_device();
        let trained = PolicyModel::new(PolicyConfig::default(), 7, &device).unwrap();
        let scale = ActionScale::default();
        let update = WeightsUpdate {
            run: "r".into(),
            version: 3,
            architecture: serde_json::to_value(trained.config).unwrap(),
            action_scale: Some(serde_json::to_value(scale).unwrap()),
            safetensors: openvln_nn::checkpoint::weights_bytes(&trained.varmap).unwrap(),
        };
        let loaded = policy_from_update(&update, &scale).unwrap();
        let (obs, ins) = (&t.steps[0].obs, t.instruction.as_ref());
        let (a, b) = (
            crate::learned::policy_row(&trained, obs, ins).unwrap(),
            crate::learned::policy_row(&loaded, obs, ins).unwrap(),
        );
        assert_eq!(a, b, "the same bits");
        let wider = ActionScale {
            horizontal_m: 20.0,
            ..scale
        };
        let e = policy_from_update(&update, &wider).err().unwrap();
        assert!(e.contains("action bounds"), "{e}");
        let mut cut = update.clone();
        cut.safetensors.truncate(cut.safetensors.len() / 2);
        let e = policy_from_update(&cut, &scale).err().unwrap();
        assert!(e.contains("policy weights 3 of run r"), "{e}");
        let mut other = update;
        other.architecture = serde_json::json!({ "no_such_field": 1 });
        let e = policy_from_update(&other, &scale).err().unwrap();
        assert!(e.contains("architecture"), "{e}");
    }
}
