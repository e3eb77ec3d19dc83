//! Network inputs, rollouts and reward terms to and from their wire forms (`openvln_schemas`),
//! checked on the way in: a message with inputs of the wrong size is refused with the reason,
//! never fed to a network.

use std::sync::Arc;

use openvln_nn::action::ACTION_DIM;
use openvln_nn::distribution::{ActionSample, DistRow};
use openvln_nn::features::{
    InstructionFeatures, ObsFeatures, PATCH_DIM, PATCHES, STATE_DIM, TEXT_DIM,
};
use openvln_schemas::{
    InstructionInputs, ObsInputs, RewardTermsWire, RolloutStepWire, RolloutSubmission,
    RolloutTimes, SampleReply,
};

use crate::rollout::{Rollout, RolloutStep, RolloutTiming};
use crate::verifier::RewardTerms;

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
}
