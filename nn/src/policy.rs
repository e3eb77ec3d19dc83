//! The OpenVLN policy: backbone, action decoder (Gaussian waypoint + STOP head) and a critic head
//! used only as PPO's baseline.

use std::path::Path;

use candle_core::{D, DType, Device, Module, Result, Tensor};
use candle_nn::{Init, Linear, VarBuilder, VarMap, linear};
use serde::{Deserialize, Serialize};

use crate::NnError;
use crate::action::ACTION_DIM;
use crate::checkpoint::{self, Sidecar};
use crate::layers::reseed;
use crate::optim::Adam;
use crate::backbone::{Backbone, BackboneConfig, BackboneOut};
use crate::distribution::ActionDist;
use crate::features::Batch;
use crate::layers::Mlp;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PolicyConfig {
    pub backbone: BackboneConfig,
    /// Initial log standard deviation of the waypoint, normalised units (default -1.6, so std 0.2:
    /// 2 m horizontally).
    pub init_log_std: f64,
}

impl Default for PolicyConfig {
    fn default() -> Self {
        Self { backbone: BackboneConfig::default(), init_log_std: -1.6 }
    }
}

#[derive(Debug, Clone)]
pub struct PolicyNet {
    pub backbone: Backbone,
    mean: Mlp,
    log_std: Tensor,
    stop: Linear,
    critic: Mlp,
}

#[derive(Debug, Clone)]
pub struct PolicyOut {
    pub dist: ActionDist,
    /// `[B]` PPO baseline (an estimate of the return).
    pub critic: Tensor,
    pub backbone: BackboneOut,
}

impl PolicyNet {
    pub fn new(config: &PolicyConfig, vb: VarBuilder) -> Result<Self> {
        let d = config.backbone.dim;
        Ok(Self {
            backbone: Backbone::new(&config.backbone, vb.pp("backbone"))?,
            mean: Mlp::new(d, d, ACTION_DIM, vb.pp("mean"))?,
            log_std: vb.get_with_hints(ACTION_DIM, "log_std", Init::Const(config.init_log_std))?,
            stop: linear(d + 1, 1, vb.pp("stop"))?,
            critic: Mlp::new(d, d, 1, vb.pp("critic"))?,
        })
    }

    pub fn forward(&self, batch: &Batch) -> Result<PolicyOut> {
        let bb = self.backbone.forward(batch)?;
        let b = batch.len();
        let mean = self.mean.forward(&bb.features)?;
        let log_std = self.log_std.clamp(-5.0, 1.0)?.unsqueeze(0)?.broadcast_as((b, ACTION_DIM))?.contiguous()?;
        let stop_in = Tensor::cat(&[&bb.features, &bb.grounding_peak], D::Minus1)?;
        let stop_logit = self.stop.forward(&stop_in)?.squeeze(D::Minus1)?;
        let critic = self.critic_of(&bb.features)?;
        Ok(PolicyOut { dist: ActionDist { mean, log_std, stop_logit }, critic, backbone: bb })
    }

    /// `[B]` critic values of backbone features (pass detached features to train the head alone).
    pub fn critic_of(&self, features: &Tensor) -> Result<Tensor> {
        self.critic.forward(features)?.squeeze(D::Minus1)
    }
}

/// A policy with its variables: what a checkpoint holds.
pub struct PolicyModel {
    pub config: PolicyConfig,
    pub varmap: VarMap,
    pub net: PolicyNet,
}

pub const POLICY_KIND: &str = "policy";

impl PolicyModel {
    /// Fresh weights drawn from `seed`.
    pub fn new(config: PolicyConfig, seed: u64, device: &Device) -> std::result::Result<Self, NnError> {
        let varmap = VarMap::new();
        let net = PolicyNet::new(&config, VarBuilder::from_varmap(&varmap, DType::F32, device))?;
        reseed(&varmap, seed)?;
        Ok(Self { config, varmap, net })
    }

    /// Loads a policy checkpoint directory.
    pub fn load(dir: &Path, device: &Device) -> std::result::Result<(Self, Sidecar), NnError> {
        let sidecar = checkpoint::read_sidecar(dir, POLICY_KIND)?;
        let config: PolicyConfig = sidecar.config(dir)?;
        let mut model = Self::new(config, 0, device)?;
        checkpoint::load_weights(dir, &mut model.varmap)?;
        Ok((model, sidecar))
    }

    pub fn save(&self, dir: &Path, step: u64, info: serde_json::Value, optimizer: Option<&Adam>) -> std::result::Result<(), NnError> {
        checkpoint::save(dir, &self.varmap, &Sidecar::new(POLICY_KIND, step, &self.config, info), optimizer)
    }

    /// Sets the waypoint's log standard deviation (all dimensions) to `value`.
    pub fn set_log_std(&self, value: f64) -> std::result::Result<(), NnError> {
        let data = self.varmap.data().lock().expect("varmap lock");
        let var = data.get("log_std").ok_or_else(|| NnError::Input("policy has no log_std variable".into()))?;
        var.set(&var.as_tensor().ones_like()?.affine(value, 0.0)?)?;
        Ok(())
    }

    /// The device the weights live on.
    pub fn device(&self) -> Device {
        self.varmap.all_vars().first().map_or(Device::Cpu, |v| v.device().clone())
    }

    /// A copy with its own variables (e.g. the frozen reference policy pi_ref).
    pub fn duplicate(&self) -> std::result::Result<Self, NnError> {
        let copy = Self::new(self.config, 0, &self.device())?;
        let src = self.varmap.data().lock().expect("varmap lock");
        for (name, var) in copy.varmap.data().lock().expect("varmap lock").iter() {
            var.set(src[name].as_tensor())?;
        }
        drop(src);
        Ok(copy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{batch, params_without_gradient};
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    #[test]
    fn every_parameter_gets_a_gradient() {
        let vm = VarMap::new();
        let net = PolicyNet::new(&PolicyConfig::default(), VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).unwrap();
        let b = batch(6, 2);
        let out = net.forward(&b).unwrap();
        let u = Tensor::randn(0f32, 0.5, (6, ACTION_DIM), &Device::Cpu).unwrap();
        let stop = Tensor::new(&[0f32, 1.0, 0.0, 0.0, 1.0, 0.0], &Device::Cpu).unwrap();
        let loss = out.dist.log_prob(&u, &stop).unwrap().sum_all().unwrap();
        let loss = (loss + out.critic.sum_all().unwrap() + out.backbone.grounding.sum_all().unwrap()).unwrap();
        let vars: Vec<_> = vm.data().lock().unwrap().iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        let missing = params_without_gradient(&vars, &loss);
        assert!(missing.is_empty(), "no gradient: {missing:?}");
    }
}
