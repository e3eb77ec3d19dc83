//! The instruction's trainable text layer over the frozen MiniLM token features.
//!
//! Without it the instruction reaches the fused features only as a linear map of the sentence
//! embedding, and its tokens only as grounding queries over the patches: what a token *says*
//! ("north-east", "230 m") never enters the features except through which patches it looks
//! at. This layer lets the tokens talk to each other (one self-attention block, so a number can
//! bind to its unit and a direction word to "left of"), then pools them with learned, per-token
//! scores into one instruction vector that the fusion reads beside the sentence.
//!
//! MiniLM's token features are already contextual and carry their positions, so no position is
//! added here. The pooling scores are a linear layer (reseeded with every other weight), not a
//! free query vector, so initial weights depend on the seed alone.

use candle_core::{D, Module, Result, Tensor};
use candle_nn::{Linear, VarBuilder, linear, linear_no_bias};

use crate::features::TEXT_DIM;
use crate::layers::{LayerNorm, Mlp};

/// Added to the attention logits of padding tokens: exp(-1e4) is 0 in f32.
const PADDING_LOGIT: f64 = -1e4;

#[derive(Debug, Clone)]
pub struct TextLayer {
    project: Linear,
    project_norm: LayerNorm,
    query: Linear,
    key: Linear,
    value: Linear,
    attend_norm: LayerNorm,
    mlp: Mlp,
    mlp_norm: LayerNorm,
    score: Linear,
}

impl TextLayer {
    pub fn new(dim: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            project: linear(TEXT_DIM, dim, vb.pp("project"))?,
            project_norm: LayerNorm::new(dim, vb.pp("project_norm"))?,
            query: linear(dim, dim, vb.pp("query"))?,
            // No bias: a bias on the keys adds the same q.b to every logit of a query.
            key: linear_no_bias(dim, dim, vb.pp("key"))?,
            value: linear(dim, dim, vb.pp("value"))?,
            attend_norm: LayerNorm::new(dim, vb.pp("attend_norm"))?,
            mlp: Mlp::new(dim, 2 * dim, dim, vb.pp("mlp"))?,
            mlp_norm: LayerNorm::new(dim, vb.pp("mlp_norm"))?,
            // No bias either: one constant added to every score leaves the softmax unchanged.
            score: linear_no_bias(dim, 1, vb.pp("score"))?,
        })
    }

    /// The instruction vector `[B, dim]` of `tokens [B, L, TEXT_DIM]` whose real tokens are
    /// marked 1 in `mask [B, L]`; padding changes nothing.
    pub fn forward(&self, tokens: &Tensor, mask: &Tensor) -> Result<Tensor> {
        let x = self
            .project_norm
            .forward(&self.project.forward(tokens)?)?
            .gelu_erf()?;
        // [B, L]: 0 for real tokens, PADDING_LOGIT for padding; every query and the pooling
        // ignore the padding.
        let padding = ((mask - 1.0)? * -PADDING_LOGIT)?;
        let (q, k, v) = (
            self.query.forward(&x)?,
            self.key.forward(&x)?,
            self.value.forward(&x)?,
        );
        let d = x.dim(D::Minus1)? as f64;
        let logits = (q.matmul(&k.transpose(1, 2)?.contiguous()?)? / d.sqrt())?
            .broadcast_add(&padding.unsqueeze(1)?)?;
        let attended = candle_nn::ops::softmax(&logits, D::Minus1)?.matmul(&v)?;
        let h = self.attend_norm.forward(&(x + attended)?)?;
        let h = self.mlp_norm.forward(&(&h + self.mlp.forward(&h)?)?)?;
        let scores = self.score.forward(&h)?.squeeze(D::Minus1)?.add(&padding)?;
        let weights = candle_nn::ops::softmax(&scores, D::Minus1)?;
        weights.unsqueeze(1)?.matmul(&h)?.squeeze(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap()
    }

    fn layer() -> (VarMap, TextLayer) {
        let vm = VarMap::new();
        let t = TextLayer::new(8, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).unwrap();
        crate::layers::reseed(&vm, 3).unwrap();
        (vm, t)
    }

    #[test]
    fn padding_changes_nothing_and_the_tokens_do() {
        let (_vm, t) = layer();
        let tokens = Tensor::randn(0f32, 1.0, (1, 3, TEXT_DIM), &Device::Cpu).unwrap();
        let garbage =
            (Tensor::randn(0f32, 1.0, (1, 2, TEXT_DIM), &Device::Cpu).unwrap() * 50.0).unwrap();
        let padded = Tensor::cat(&[&tokens, &garbage], 1).unwrap();
        let short = t
            .forward(
                &tokens,
                &Tensor::ones((1, 3), DType::F32, &Device::Cpu).unwrap(),
            )
            .unwrap();
        let mask = Tensor::new(&[[1f32, 1.0, 1.0, 0.0, 0.0]], &Device::Cpu).unwrap();
        let long = t.forward(&padded, &mask).unwrap();
        let diff = max_abs_diff(&short, &long);
        assert!(diff < 1e-5, "padding moved the output by {diff}");
        // The same tokens in another order with one replaced: a different vector.
        let other = Tensor::cat(
            &[
                &tokens.narrow(1, 0, 2).unwrap(),
                &garbage.narrow(1, 0, 1).unwrap(),
            ],
            1,
        )
        .unwrap();
        let changed = t
            .forward(
                &other,
                &Tensor::ones((1, 3), DType::F32, &Device::Cpu).unwrap(),
            )
            .unwrap();
        let diff = max_abs_diff(&short, &changed);
        assert!(
            diff > 1e-3,
            "a different token left the output unchanged ({diff})"
        );
    }

    #[test]
    fn every_weight_gets_a_gradient() {
        let (vm, t) = layer();
        let tokens = Tensor::randn(0f32, 1.0, (2, 4, TEXT_DIM), &Device::Cpu).unwrap();
        let mask =
            Tensor::new(&[[1f32, 1.0, 1.0, 1.0], [1.0, 1.0, 0.0, 0.0]], &Device::Cpu).unwrap();
        let out = t.forward(&tokens, &mask).unwrap();
        assert_eq!(out.dims(), &[2, 8]);
        let w = Tensor::randn(0f32, 1.0, (2, 8), &Device::Cpu).unwrap();
        let loss = (out * w).unwrap().sum_all().unwrap();
        let missing =
            crate::testing::params_without_gradient(&crate::testing::named_vars(&vm), &loss);
        assert!(missing.is_empty(), "{missing:?}");
    }
}
