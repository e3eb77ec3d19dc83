//! The behaviour-cloning loss, shared by SFT and the CMA baseline.
//!
//! For steps where the expert flies on (TravelUAV's waypoint loss): L1 between the predicted and
//! the expert displacement lengths (in units of the horizontal bound) plus `1 - cos` between their
//! directions, an L1 term on the yaw change, and a Gaussian NLL with the mean held fixed so that
//! the log-std learns the residual spread (RL starts from a calibrated exploration noise). For all
//! steps: weighted binary cross-entropy of the STOP head. Optionally the grounding map against the
//! target mask.

use candle_core::{D, Device, Tensor};
use openvln_nn::action::{ACTION_DIM, ActionScale};
use openvln_nn::backbone::{grounding_loss, softplus};
use openvln_nn::distribution::{ActionDist, ActionSample};
use serde::{Deserialize, Serialize};

use crate::LearnError;

/// The loss weights; every one must be finite and >= 0 (checked with the stage's config).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImitationConfig {
    /// Weight of the L1 distance term (default 1).
    pub distance_weight: f64,
    /// Weight of the 1 - cos direction term (default 1).
    pub direction_weight: f64,
    /// Weight of the L1 yaw-change term, normalised units (default 0.5).
    pub yaw_weight: f64,
    /// Weight of the STOP cross-entropy (default 1).
    pub stop_weight: f64,
    /// Weight of STOP-positive steps inside that cross-entropy (default 10: one step in ~25 stops).
    pub stop_positive_weight: f64,
    /// Weight of the log-std NLL (default 0.05).
    pub log_std_weight: f64,
    /// Weight of the grounding auxiliary loss (default 0.5).
    pub grounding_weight: f64,
    /// Weight of target-positive patches in the grounding loss (default 10).
    pub grounding_positive_weight: f64,
}

impl Default for ImitationConfig {
    fn default() -> Self {
        Self {
            distance_weight: 1.0,
            direction_weight: 1.0,
            yaw_weight: 0.5,
            stop_weight: 1.0,
            stop_positive_weight: 10.0,
            log_std_weight: 0.05,
            grounding_weight: 0.5,
            grounding_positive_weight: 10.0,
        }
    }
}

/// The loss and its parts (for the training curves).
#[derive(Debug, Clone)]
pub struct ImitationLoss {
    pub total: Tensor,
    pub distance: f64,
    pub direction: f64,
    pub yaw: f64,
    pub stop: f64,
    pub grounding: f64,
}

/// Expert labels of a batch as tensors: `u [B, 4]` and `stop [B]`.
pub fn label_tensors(
    labels: &[ActionSample],
    device: &Device,
) -> Result<(Tensor, Tensor), LearnError> {
    let u: Vec<f32> = labels.iter().flat_map(|l| l.u).collect();
    let stop: Vec<f32> = labels
        .iter()
        .map(|l| if l.stop { 1.0 } else { 0.0 })
        .collect();
    Ok((
        Tensor::from_vec(u, (labels.len(), ACTION_DIM), device)?,
        Tensor::from_vec(stop, labels.len(), device)?,
    ))
}

fn masked_mean(x: &Tensor, mask: &Tensor) -> candle_core::Result<Tensor> {
    (x * mask)?
        .sum_all()?
        .broadcast_div(&mask.sum_all()?.clamp(1.0, f64::INFINITY)?)
}

pub fn imitation_loss(
    dist: &ActionDist,
    expert_u: &Tensor,
    expert_stop: &Tensor,
    grounding: Option<(&Tensor, &Tensor)>,
    scale: &ActionScale,
    config: &ImitationConfig,
) -> Result<ImitationLoss, LearnError> {
    let device = dist.mean.device();
    let go = (1.0 - expert_stop)?;
    let metres = Tensor::new(
        &[
            scale.horizontal_m as f32,
            scale.horizontal_m as f32,
            scale.vertical_m as f32,
        ],
        device,
    )?;
    let predicted = dist.mean.narrow(1, 0, 3)?.broadcast_mul(&metres)?;
    let expert = expert_u.narrow(1, 0, 3)?.broadcast_mul(&metres)?;
    let (pn, en) = (
        predicted.sqr()?.sum(D::Minus1)?.sqrt()?,
        expert.sqr()?.sum(D::Minus1)?.sqrt()?,
    );
    let distance = masked_mean(&((&pn - &en)?.abs()? / scale.horizontal_m)?, &go)?;
    let cos = (&predicted * &expert)?
        .sum(D::Minus1)?
        .div(&((&pn * &en)? + 1e-6)?)?;
    let direction = masked_mean(&(1.0 - cos)?, &go)?;
    let yaw = masked_mean(
        &(dist.mean.narrow(1, 3, 1)? - expert_u.narrow(1, 3, 1)?)?
            .abs()?
            .squeeze(1)?,
        &go,
    )?;
    let held = ActionDist {
        mean: dist.mean.detach(),
        log_std: dist.log_std.clone(),
        stop_logit: dist.stop_logit.clone(),
    };
    let nll = masked_mean(&held.gaussian_log_prob(expert_u)?.neg()?, &go)?;
    let bce = ((expert_stop * softplus(&dist.stop_logit.neg()?)?)? * config.stop_positive_weight)?
        .add(&(&go * softplus(&dist.stop_logit)?)?)?
        .mean_all()?;
    let mut total =
        ((&distance * config.distance_weight)? + (&direction * config.direction_weight)?)?;
    total = ((total + (&yaw * config.yaw_weight)?)? + (&bce * config.stop_weight)?)?;
    total = (total + (&nll * config.log_std_weight)?)?;
    let mut g = 0.0;
    if let Some((logits, mask)) = grounding {
        let gl = grounding_loss(logits, mask, config.grounding_positive_weight)?;
        g = gl.to_scalar::<f32>()? as f64;
        total = (total + (gl * config.grounding_weight)?)?;
    }
    let f = |t: &Tensor| -> Result<f64, LearnError> { Ok(t.to_scalar::<f32>()? as f64) };
    Ok(ImitationLoss {
        distance: f(&distance)?,
        direction: f(&direction)?,
        yaw: f(&yaw)?,
        stop: f(&bce)?,
        grounding: g,
        total,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loss_is_zero_direction_for_a_parallel_prediction_and_counts_distance() {
        let dev = Device::Cpu;
        let dist = ActionDist {
            mean: Tensor::new(&[[0.5f32, 0.0, 0.0, 0.1], [0.0, 0.0, 0.0, 0.0]], &dev).unwrap(),
            log_std: Tensor::new(&[[0f32; 4], [0f32; 4]], &dev).unwrap(),
            stop_logit: Tensor::new(&[-20f32, 20.0], &dev).unwrap(),
        };
        // Step 0: expert flies 10 m forward (u = 1), predicted 5 m forward; step 1: expert stops.
        let u = Tensor::new(&[[1f32, 0.0, 0.0, 0.1], [0.0, 0.0, 0.0, 0.0]], &dev).unwrap();
        let stop = Tensor::new(&[0f32, 1.0], &dev).unwrap();
        let l = imitation_loss(
            &dist,
            &u,
            &stop,
            None,
            &ActionScale::default(),
            &ImitationConfig::default(),
        )
        .unwrap();
        assert!(l.direction.abs() < 1e-5, "same direction");
        assert!(
            (l.distance - 0.5).abs() < 1e-5,
            "5 m short of 10 m is half the bound"
        );
        assert!(l.yaw.abs() < 1e-6);
        assert!(l.stop < 1e-6, "confident and right");
    }
}
