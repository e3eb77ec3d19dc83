//! The value model V(s, images, instruction) in [0, 1]: a head on the frozen reference policy's
//! backbone features (which already fuse images, instruction and state). Sharing the frozen
//! encoder keeps the value model cheap to train and to run beside the verifier, which uses the
//! same features.

use candle_core::{D, Module, Result, Tensor};
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

use crate::layers::Mlp;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ValueConfig {
    /// Width of the input features (the backbone's `dim`, default 64).
    pub input: usize,
    /// Hidden width (default 64).
    pub hidden: usize,
}

impl Default for ValueConfig {
    fn default() -> Self {
        Self { input: 64, hidden: 64 }
    }
}

#[derive(Debug, Clone)]
pub struct ValueNet {
    head: Mlp,
}

impl ValueNet {
    pub fn new(config: &ValueConfig, vb: VarBuilder) -> Result<Self> {
        Ok(Self { head: Mlp::new(config.input, config.hidden, 1, vb.pp("head"))? })
    }

    /// `[B]` values in (0, 1) of features `[B, input]`.
    pub fn forward(&self, features: &Tensor) -> Result<Tensor> {
        candle_nn::ops::sigmoid(&self.head.forward(features)?.squeeze(D::Minus1)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::params_without_gradient;
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    #[test]
    fn every_parameter_gets_a_gradient_and_values_are_bounded() {
        let vm = VarMap::new();
        let net = ValueNet::new(&ValueConfig::default(), VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).unwrap();
        let x = (Tensor::randn(0f32, 1.0, (5, 64), &Device::Cpu).unwrap() * 50.0).unwrap();
        let v = net.forward(&x).unwrap();
        assert!(v.to_vec1::<f32>().unwrap().iter().all(|v| (0.0..=1.0).contains(v)));
        let vars: Vec<_> = vm.data().lock().unwrap().iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        assert!(params_without_gradient(&vars, &net.forward(&(x / 50.0).unwrap()).unwrap().sum_all().unwrap()).is_empty());
    }
}
