//! Autograd-safe building blocks. candle's fused `LayerNorm` and `softmax_last_dim` drop
//! gradients silently, so normalisation here goes through `ops::layer_norm_slow` and attention
//! through `ops::softmax`.

use candle_core::{D, Module, Result, Tensor};
use candle_nn::{Init, Linear, VarBuilder, VarMap, linear};
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;

/// Layer normalisation over the last dimension with learned gain and bias.
#[derive(Debug, Clone)]
pub struct LayerNorm {
    gain: Tensor,
    bias: Tensor,
}

impl LayerNorm {
    pub fn new(dim: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self { gain: vb.get_with_hints(dim, "gain", Init::Const(1.0))?, bias: vb.get_with_hints(dim, "bias", Init::Const(0.0))? })
    }
}

impl Module for LayerNorm {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        candle_nn::ops::layer_norm_slow(x, &self.gain, &self.bias, 1e-5)
    }
}

/// Two-layer perceptron `in -> hidden -> out` with a normalised GELU hidden layer.
#[derive(Debug, Clone)]
pub struct Mlp {
    first: Linear,
    norm: LayerNorm,
    second: Linear,
}

impl Mlp {
    pub fn new(input: usize, hidden: usize, output: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            first: linear(input, hidden, vb.pp("first"))?,
            norm: LayerNorm::new(hidden, vb.pp("norm"))?,
            second: linear(hidden, output, vb.pp("second"))?,
        })
    }
}

impl Module for Mlp {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.second.forward(&self.norm.forward(&self.first.forward(x)?)?.gelu_erf()?)
    }
}

/// Scaled dot-product attention of `queries [B, Q, D]` over `keys`/`values [B, K, D]`. Returns the
/// attended values `[B, Q, D]` and the pre-softmax logits `[B, Q, K]`.
pub fn attention(queries: &Tensor, keys: &Tensor, values: &Tensor) -> Result<(Tensor, Tensor)> {
    let d = queries.dim(D::Minus1)? as f64;
    let logits = (queries.matmul(&keys.transpose(1, 2)?.contiguous()?)? / d.sqrt())?;
    let weights = candle_nn::ops::softmax(&logits, D::Minus1)?;
    Ok((weights.matmul(values)?, logits))
}

/// Mean over dimension 1 of `x [B, N, D]` weighted by `mask [B, N]`.
pub fn masked_mean(x: &Tensor, mask: &Tensor) -> Result<Tensor> {
    let m = mask.unsqueeze(2)?;
    let total = m.sum(1)?.clamp(1e-6, f64::INFINITY)?;
    x.broadcast_mul(&m)?.sum(1)?.broadcast_div(&total)
}

/// Redraws every randomly initialised variable of `varmap` from a seeded generator, in name
/// order, so a model's initial weights depend on `seed` alone (candle's CPU generator cannot be
/// seeded). Matrices get Kaiming-normal weights (`std = sqrt(2 / fan_in)`, candle's default for
/// linear layers), biases uniform in `+-1 / sqrt(fan_in)` of their sibling weight, learned
/// positions `N(0, 0.02)`. Constant-initialised variables (norm gains, log-std) are left alone.
pub fn reseed(varmap: &VarMap, seed: u64) -> Result<()> {
    let data = varmap.data().lock().expect("varmap lock");
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    for name in names {
        let var = &data[name];
        let dims = var.dims().to_vec();
        let n: usize = dims.iter().product();
        let values: Vec<f32> = if name.ends_with("position") {
            (0..n).map(|_| 0.02 * rng.sample::<f32, _>(StandardNormal)).collect()
        } else if dims.len() == 2 {
            let std = (2.0 / dims[1] as f32).sqrt();
            (0..n).map(|_| std * rng.sample::<f32, _>(StandardNormal)).collect()
        } else if let Some(w) = data.get(&name.replace("bias", "weight")).filter(|_| name.contains("bias")) {
            let bound = 1.0 / (w.dims()[w.dims().len() - 1] as f32).sqrt();
            (0..n).map(|_| rng.random_range(-bound..=bound)).collect()
        } else {
            continue;
        };
        var.set(&Tensor::from_vec(values, dims, var.device())?)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    #[test]
    fn layer_norm_passes_gradients() {
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
        let ln = LayerNorm::new(4, vb).unwrap();
        let x = candle_core::Var::new(&[[1f32, 2.0, 3.0, 5.0]], &Device::Cpu).unwrap();
        let y = ln.forward(x.as_tensor()).unwrap();
        let w = Tensor::new(&[[1f32, -2.0, 0.5, 3.0]], &Device::Cpu).unwrap();
        let grads = (y * w).unwrap().sum_all().unwrap().backward().unwrap();
        assert!(grads.get(x.as_tensor()).is_some());
        for v in vm.all_vars() {
            assert!(grads.get(v.as_tensor()).is_some());
        }
    }

    #[test]
    fn reseeding_is_deterministic() {
        let make = |seed| {
            let vm = VarMap::new();
            let _ = Mlp::new(3, 4, 2, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).unwrap();
            reseed(&vm, seed).unwrap();
            let data = vm.data().lock().unwrap();
            let mut keys: Vec<_> = data.keys().cloned().collect();
            keys.sort();
            keys.iter().map(|k| data[k].as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap()).collect::<Vec<_>>()
        };
        assert_eq!(make(1), make(1));
        assert_ne!(make(1), make(2));
    }

    #[test]
    fn masked_mean_ignores_padding() {
        let x = Tensor::new(&[[[1f32], [3.0], [100.0]]], &Device::Cpu).unwrap();
        let m = Tensor::new(&[[1f32, 1.0, 0.0]], &Device::Cpu).unwrap();
        assert_eq!(masked_mean(&x, &m).unwrap().to_vec2::<f32>().unwrap(), vec![vec![2.0]]);
    }
}
