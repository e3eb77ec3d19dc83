//! The one non-finite guard of every training stage: each optimiser step goes through
//! [`optimise`], which refuses a non-finite loss before backpropagation and (through
//! [`Adam::step`]) a non-finite gradient, or a parameter or moment the update would make
//! non-finite, before anything changes. The error names the stage, the step and the tensor, and
//! the run stops there, so no checkpoint and no curve row is written from a broken model.

use candle_core::Tensor;
use openvln_nn::optim::Adam;
use openvln_nn::{NnError, NonFiniteKind};

use crate::LearnError;

/// Where a training stage is: its name (`sft`, `value`, `rl`, `cma`) and its counters, outermost
/// first, all 1-based (for example `rl` at iteration 3, epoch 1, minibatch 2).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TrainStep {
    pub stage: &'static str,
    pub counters: Vec<(&'static str, usize)>,
}

impl TrainStep {
    pub fn new(stage: &'static str, counters: &[(&'static str, usize)]) -> Self {
        Self {
            stage,
            counters: counters.to_vec(),
        }
    }
}

impl TrainStep {
    /// The counters as text, e.g. `iteration 3, epoch 1, minibatch 2`.
    pub fn counters(&self) -> String {
        self.counters
            .iter()
            .map(|(name, k)| format!("{name} {k}"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

fn at(step: impl FnOnce() -> TrainStep) -> impl FnOnce(NnError) -> LearnError {
    move |e| match e {
        e @ NnError::NonFinite { .. } => LearnError::NonFinite {
            at: step(),
            source: e,
        },
        e => e.into(),
    }
}

/// What one optimiser step measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stepped {
    pub loss: f64,
    /// The global gradient norm before clipping.
    pub grad_norm: f64,
}

/// One optimiser step on the scalar `loss` (called `loss_name` in errors); `step` says where the
/// stage is, for the error.
pub fn optimise(
    adam: &mut Adam,
    loss: &Tensor,
    loss_name: &str,
    step: impl FnOnce() -> TrainStep,
) -> Result<Stepped, LearnError> {
    let (loss, grad_norm) = adam.minimise(loss, loss_name).map_err(at(step))?;
    Ok(Stepped { loss, grad_norm })
}

/// The gradient norm of `loss` alone, without a step (a diagnostic); a non-finite gradient is
/// refused as in [`optimise`].
pub fn grad_norm_alone(
    adam: &Adam,
    loss: &Tensor,
    step: impl FnOnce() -> TrainStep,
) -> Result<f64, LearnError> {
    adam.grad_norm_of(loss).map_err(at(step))
}

/// Passes a measured value (a validation loss, a reward) through when it is finite; `kind` says
/// what it is in the error.
pub fn check_value(
    value: f64,
    kind: NonFiniteKind,
    name: &str,
    step: impl FnOnce() -> TrainStep,
) -> Result<f64, LearnError> {
    if value.is_finite() {
        return Ok(value);
    }
    Err(at(step)(NnError::NonFinite {
        kind,
        tensor: name.into(),
        detail: format!("{value}"),
    }))
}

impl LearnError {
    /// Adds an outer counter (e.g. RL's iteration around an update's epoch and minibatch) to a
    /// non-finite error; other errors pass unchanged.
    pub fn within(self, name: &'static str, k: usize) -> Self {
        match self {
            LearnError::NonFinite { mut at, source } => {
                at.counters.insert(0, (name, k));
                LearnError::NonFinite { at, source }
            }
            e => e,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_name_stage_counters_and_tensor() {
        let e = check_value(f64::NAN, NonFiniteKind::Loss, "validation", || {
            TrainStep::new("sft", &[("epoch", 2)])
        })
        .unwrap_err()
        .within("round", 1);
        assert_eq!(
            e.to_string(),
            "sft training stopped at round 1, epoch 2: loss `validation` is not finite (NaN); no checkpoint written"
        );
        assert_eq!(
            check_value(1.5, NonFiniteKind::Loss, "x", || unreachable!()).unwrap(),
            1.5
        );
        let other = LearnError::Data("x".into()).within("iteration", 1);
        assert_eq!(other.to_string(), "x");
    }
}
