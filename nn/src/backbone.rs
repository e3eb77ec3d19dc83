//! The sensing encoder and the grounding module.
//!
//! **Sensing encoder: a patch embedding, not a CNN.** Each 8x8-cell RGB-D patch is one linear
//! projection plus a learned position (per view and place). On a 2-core CPU, candle's conv
//! backward costs about 4.6x its forward; a patch embedding trains at matmul speed, and the
//! patches are exactly the units the grounding module attends over.
//!
//! **Grounding: cross-attention from instruction tokens to patches.** Every token queries all 80
//! patches; the attended values summarise "what the instruction refers to", and the mean of the
//! tokens' attention logits is a per-patch grounding map. An auxiliary loss trains that map
//! against the target's ground-truth mask (from the instance channel, our stand-in for Grounding
//! DINO). The map's peak drives the STOP head.

use candle_core::{D, Module, Result, Tensor};
use candle_nn::{Init, Linear, VarBuilder, linear};
use serde::{Deserialize, Serialize};

use crate::features::{Batch, PATCH_DIM, PATCHES, STATE_DIM, TEXT_DIM};
use crate::layers::{LayerNorm, Mlp, attention, masked_mean};
use crate::text::TextLayer;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BackboneConfig {
    /// Width of patch, token and fused features (default 64).
    pub dim: usize,
    /// A trainable text layer over the instruction's token features, whose pooled vector the
    /// fusion reads beside the sentence ([`crate::text`]; default false, the architecture of
    /// every checkpoint written before it existed).
    pub text_layer: bool,
}

impl Default for BackboneConfig {
    fn default() -> Self {
        Self {
            dim: 64,
            text_layer: false,
        }
    }
}

/// What the backbone computes for a batch.
#[derive(Debug, Clone)]
pub struct BackboneOut {
    /// Fused state features `[B, dim]`: the frozen-encoder features F of the reward verifier.
    pub features: Tensor,
    /// Grounding logits per patch `[B, PATCHES]` (target present in the patch).
    pub grounding: Tensor,
    /// Peak grounding probability `[B, 1]`.
    pub grounding_peak: Tensor,
}

#[derive(Debug, Clone)]
pub struct Backbone {
    patch: Linear,
    position: Tensor,
    patch_norm: LayerNorm,
    token: Linear,
    query: Linear,
    key: Linear,
    value: Linear,
    ground_scale: Tensor,
    ground_bias: Tensor,
    sentence: Linear,
    text: Option<TextLayer>,
    state: Linear,
    fuse_norm: LayerNorm,
    fuse: Mlp,
    out_norm: LayerNorm,
}

impl Backbone {
    pub fn new(config: &BackboneConfig, vb: VarBuilder) -> Result<Self> {
        let d = config.dim;
        let fused = 5 * d + 1 + if config.text_layer { d } else { 0 };
        Ok(Self {
            patch: linear(PATCH_DIM, d, vb.pp("patch"))?,
            position: vb.get_with_hints(
                (PATCHES, d),
                "position",
                Init::Randn {
                    mean: 0.0,
                    stdev: 0.02,
                },
            )?,
            patch_norm: LayerNorm::new(d, vb.pp("patch_norm"))?,
            token: linear(TEXT_DIM, d, vb.pp("token"))?,
            query: linear(d, d, vb.pp("query"))?,
            key: linear(d, d, vb.pp("key"))?,
            value: linear(d, d, vb.pp("value"))?,
            ground_scale: vb.get_with_hints(1, "ground_scale", Init::Const(1.0))?,
            ground_bias: vb.get_with_hints(1, "ground_bias", Init::Const(-3.0))?,
            sentence: linear(TEXT_DIM, d, vb.pp("sentence"))?,
            text: config
                .text_layer
                .then(|| TextLayer::new(d, vb.pp("text")))
                .transpose()?,
            state: linear(STATE_DIM, d, vb.pp("state"))?,
            fuse_norm: LayerNorm::new(fused, vb.pp("fuse_norm"))?,
            fuse: Mlp::new(fused, 2 * d, d, vb.pp("fuse"))?,
            out_norm: LayerNorm::new(d, vb.pp("out_norm"))?,
        })
    }

    pub fn forward(&self, batch: &Batch) -> Result<BackboneOut> {
        let patches = self
            .patch
            .forward(&batch.patches)?
            .broadcast_add(&self.position)?;
        let patches = self.patch_norm.forward(&patches)?.gelu_erf()?;
        let tokens = self.token.forward(&batch.tokens)?;
        let (attended, logits) = attention(
            &self.query.forward(&tokens)?,
            &self.key.forward(&patches)?,
            &self.value.forward(&patches)?,
        )?;
        let context = masked_mean(&attended, &batch.token_mask)?;
        let grounding = masked_mean(&logits, &batch.token_mask)?
            .broadcast_mul(&self.ground_scale)?
            .broadcast_add(&self.ground_bias)?;
        let grounding_peak = candle_nn::ops::sigmoid(&grounding.max_keepdim(D::Minus1)?)?;
        // The patches the grounding map points at, pooled: "the object I was told about".
        let located = candle_nn::ops::softmax(&grounding, D::Minus1)?
            .unsqueeze(1)?
            .matmul(&patches)?
            .squeeze(1)?;
        let scene = patches.mean(1)?;
        let sentence = self.sentence.forward(&batch.sentence)?;
        let state = self.state.forward(&batch.state)?;
        let mut parts = vec![
            context,
            located,
            scene,
            sentence,
            state,
            grounding_peak.clone(),
        ];
        if let Some(text) = &self.text {
            parts.push(text.forward(&batch.tokens, &batch.token_mask)?);
        }
        let fused = Tensor::cat(&parts, D::Minus1)?;
        let features = self
            .out_norm
            .forward(&self.fuse.forward(&self.fuse_norm.forward(&fused)?)?)?;
        Ok(BackboneOut {
            features,
            grounding,
            grounding_peak,
        })
    }
}

/// Binary cross-entropy of the grounding map against the target mask (a patch is positive when
/// any of its pixels shows the target), with positives weighted by `positive_weight` because a
/// target covers a few patches of 80 at most.
pub fn grounding_loss(
    grounding: &Tensor,
    target_mask: &Tensor,
    positive_weight: f64,
) -> Result<Tensor> {
    let labels = target_mask.gt(0.0)?.to_dtype(grounding.dtype())?;
    // log(sigmoid(x)) = -softplus(-x); log(1 - sigmoid(x)) = -softplus(x)
    let pos = softplus(&grounding.neg()?)?;
    let neg = softplus(grounding)?;
    let per = ((labels.clone() * pos)? * positive_weight)?.add(&((1.0 - labels)? * neg)?)?;
    per.mean_all()
}

/// `log(1 + exp(x))`, stable for large |x|.
pub fn softplus(x: &Tensor) -> Result<Tensor> {
    // max(x, 0) + log(1 + exp(-|x|))
    x.relu()?.add(&((x.abs()?.neg()?.exp()? + 1.0)?.log()?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{batch, named_vars, params_without_gradient};
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    #[test]
    fn every_parameter_gets_a_gradient() {
        for text_layer in [false, true] {
            every_parameter_gets_a_gradient_with(BackboneConfig {
                text_layer,
                ..Default::default()
            });
        }
    }

    #[test]
    fn configs_written_before_the_text_layer_read_as_without_it() {
        let old: BackboneConfig = serde_json::from_str(r#"{"dim": 32}"#).unwrap();
        assert_eq!(
            old,
            BackboneConfig {
                dim: 32,
                text_layer: false
            }
        );
    }

    fn every_parameter_gets_a_gradient_with(config: BackboneConfig) {
        let vm = VarMap::new();
        let bb = Backbone::new(
            &config,
            VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu),
        )
        .unwrap();
        let b = batch(4, 1);
        let out = bb.forward(&b).unwrap();
        let w = Tensor::randn(0f32, 1.0, out.features.dims(), &Device::Cpu).unwrap();
        let loss = (out.features * w)
            .unwrap()
            .sum_all()
            .unwrap()
            .add(&out.grounding.sum_all().unwrap())
            .unwrap();
        assert!(params_without_gradient(&named_vars(&vm), &loss).is_empty());
        assert_eq!(out.grounding.dims(), &[4, PATCHES]);
    }

    #[test]
    fn softplus_and_grounding_loss_match_closed_forms() {
        let x = Tensor::new(&[[-30f32, 0.0, 2.0, 40.0]], &Device::Cpu).unwrap();
        let s = softplus(&x).unwrap().to_vec2::<f32>().unwrap()[0].clone();
        let want = [(-30f64).exp().ln_1p(), 2f64.ln(), 2f64.exp().ln_1p(), 40.0];
        for (a, b) in s.iter().zip(want) {
            assert!((*a as f64 - b).abs() < 1e-5, "{a} vs {b}");
        }
        // One positive patch with logit 0 (weight 2) and one negative with logit 0: (2 ln2 + ln2) / 2.
        let g = Tensor::new(&[[0f32, 0.0]], &Device::Cpu).unwrap();
        let m = Tensor::new(&[[0.3f32, 0.0]], &Device::Cpu).unwrap();
        let l = grounding_loss(&g, &m, 2.0)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!((l as f64 - 1.5 * 2f64.ln()).abs() < 1e-6);
    }
}
