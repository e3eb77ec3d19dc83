//! The CMA baseline (cross-modal attention, Krantz et al.'s VLN-CE model as AerialVLN flies it):
//! a recurrent policy that remembers the episode in a GRU state instead of a map.
//!
//! - **Instruction**: MiniLM token embeddings projected to `dim`, then a bidirectional LSTM
//!   (`dim / 2` per direction) gives one context vector per token. Encoded once per episode
//!   ([`CmaNet::encode_instruction`]).
//! - **Vision**: the same patch embedding as the OpenVLN backbone (linear + learned position +
//!   LayerNorm + GELU) over the 80 RGB-D patches.
//! - **Memory**: a GRU over [mean-pooled patches, projected state vector], one step per decision.
//! - **Cross-modal attention**: the GRU state queries the instruction tokens (padding masked out);
//!   that text context together with the GRU state queries the patches; [state, text context,
//!   visual context] goes through an MLP to the waypoint mean and the STOP logit. The log-std is a
//!   state-independent parameter, as in the OpenVLN policy, so both share [`ActionDist`].

use candle_core::{D, DType, Device, Module, Result, Tensor};
use candle_nn::rnn::{GRU, GRUConfig, GRUState, LSTM, LSTMConfig, LSTMState, RNN};
use candle_nn::{Init, Linear, VarBuilder, gru, linear, lstm};
use serde::{Deserialize, Serialize};

use crate::action::ACTION_DIM;
use crate::distribution::ActionDist;
use crate::features::{Batch, PATCH_DIM, PATCHES, STATE_DIM, TEXT_DIM};
use crate::layers::{LayerNorm, Mlp, attention};

/// Added to the attention logits of padded tokens: their softmax weight underflows to exactly 0.
const MASKED_LOGIT: f64 = -1e9;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CmaConfig {
    /// Width of token, patch, attention and GRU features (default 64, the OpenVLN backbone's
    /// width, so the two baselines differ in architecture rather than size). Must be even: each
    /// LSTM direction gets `dim / 2`.
    pub dim: usize,
    /// Initial log standard deviation of the waypoint, normalised units (default -1.6, std 0.2,
    /// as the OpenVLN policy).
    pub init_log_std: f64,
}

impl Default for CmaConfig {
    fn default() -> Self {
        Self { dim: 64, init_log_std: -1.6 }
    }
}

/// An encoded instruction batch, computed once per episode and reused at every step.
#[derive(Debug, Clone)]
pub struct TextMemory {
    /// Per-token bi-LSTM context `[B, L, dim]` (the attention values).
    pub context: Tensor,
    /// Attention keys `[B, L, dim]`.
    pub keys: Tensor,
    /// `[B, 1, L]`, added to the attention logits: 0 for real tokens, -1e9 for padding.
    pub logit_mask: Tensor,
}

#[derive(Debug, Clone)]
pub struct CmaNet {
    dim: usize,
    token: Linear,
    forward_lstm: LSTM,
    backward_lstm: LSTM,
    patch: Linear,
    position: Tensor,
    patch_norm: LayerNorm,
    state: Linear,
    gru: GRU,
    text_query: Linear,
    text_key: Linear,
    visual_query: Linear,
    visual_key: Linear,
    head: Mlp,
    log_std: Tensor,
}

impl CmaNet {
    pub fn new(config: &CmaConfig, vb: VarBuilder) -> Result<Self> {
        let d = config.dim;
        if d < 2 || !d.is_multiple_of(2) {
            candle_core::bail!("cma dim must be even and at least 2, got {d}");
        }
        let backward = LSTMConfig { direction: candle_nn::rnn::Direction::Backward, ..Default::default() };
        Ok(Self {
            dim: d,
            token: linear(TEXT_DIM, d, vb.pp("token"))?,
            forward_lstm: lstm(d, d / 2, LSTMConfig::default(), vb.pp("lstm"))?,
            backward_lstm: lstm(d, d / 2, backward, vb.pp("lstm"))?,
            patch: linear(PATCH_DIM, d, vb.pp("patch"))?,
            position: vb.get_with_hints((PATCHES, d), "position", Init::Randn { mean: 0.0, stdev: 0.02 })?,
            patch_norm: LayerNorm::new(d, vb.pp("patch_norm"))?,
            state: linear(STATE_DIM, d, vb.pp("state"))?,
            gru: gru(2 * d, d, GRUConfig::default(), vb.pp("gru"))?,
            text_query: linear(d, d, vb.pp("text_query"))?,
            text_key: linear(d, d, vb.pp("text_key"))?,
            visual_query: linear(2 * d, d, vb.pp("visual_query"))?,
            visual_key: linear(d, d, vb.pp("visual_key"))?,
            head: Mlp::new(3 * d, 2 * d, ACTION_DIM + 1, vb.pp("head"))?,
            log_std: vb.get_with_hints(ACTION_DIM, "log_std", Init::Const(config.init_log_std))?,
        })
    }

    /// The GRU state before the first step: zeros `[b, dim]`.
    pub fn initial_state(&self, b: usize, device: &Device) -> Result<Tensor> {
        Tensor::zeros((b, self.dim), DType::F32, device)
    }

    /// Encodes the instructions of `batch` (only its `tokens` and `token_mask` are read).
    ///
    /// Each LSTM direction keeps its state unchanged across padded positions, so the backward
    /// pass, which meets the padding first, starts from zeros at the last real token exactly as
    /// without padding: padding changes nothing downstream.
    pub fn encode_instruction(&self, batch: &Batch) -> Result<TextMemory> {
        let tokens = self.token.forward(&batch.tokens)?;
        let mask = &batch.token_mask;
        let l = tokens.dim(1)?;
        let forward = run_masked(&self.forward_lstm, &tokens, mask, (0..l).collect())?;
        let backward = run_masked(&self.backward_lstm, &tokens, mask, (0..l).rev().collect())?;
        let context = Tensor::cat(&[forward, backward], D::Minus1)?;
        let keys = self.text_key.forward(&context)?;
        let logit_mask = ((1.0 - mask)? * MASKED_LOGIT)?.unsqueeze(1)?;
        Ok(TextMemory { context, keys, logit_mask })
    }

    /// One decision step of `B` episodes: `batch` holds each episode's current observation (its
    /// instruction fields are ignored: `text` carries them), `h [B, dim]` the GRU state from the
    /// previous step. Returns the action distribution and the new GRU state.
    pub fn step(&self, batch: &Batch, text: &TextMemory, h: &Tensor) -> Result<(ActionDist, Tensor)> {
        let patches = self.patch.forward(&batch.patches)?.broadcast_add(&self.position)?;
        let patches = self.patch_norm.forward(&patches)?.gelu_erf()?;
        let input = Tensor::cat(&[&patches.mean(1)?, &self.state.forward(&batch.state)?], D::Minus1)?;
        let h = self.gru.step(&input, &GRUState { h: h.clone() })?.h;

        let query = self.text_query.forward(&h)?.unsqueeze(1)?;
        let scale = (self.dim as f64).sqrt();
        let logits = (query.matmul(&text.keys.transpose(1, 2)?.contiguous()?)? / scale)?.broadcast_add(&text.logit_mask)?;
        let weights = candle_nn::ops::softmax(&logits, D::Minus1)?;
        let text_context = weights.matmul(&text.context)?.squeeze(1)?;

        let query = self.visual_query.forward(&Tensor::cat(&[&text_context, &h], D::Minus1)?)?.unsqueeze(1)?;
        let (visual_context, _) = attention(&query, &self.visual_key.forward(&patches)?, &patches)?;
        let visual_context = visual_context.squeeze(1)?;

        let out = self.head.forward(&Tensor::cat(&[&h, &text_context, &visual_context], D::Minus1)?)?;
        let b = batch.len();
        let mean = out.narrow(1, 0, ACTION_DIM)?.contiguous()?;
        let stop_logit = out.narrow(1, ACTION_DIM, 1)?.squeeze(1)?.contiguous()?;
        let log_std = self.log_std.clamp(-5.0, 1.0)?.unsqueeze(0)?.broadcast_as((b, ACTION_DIM))?.contiguous()?;
        Ok((ActionDist { mean, log_std, stop_logit }, h))
    }
}

/// Runs `rnn` over `x [B, L, d]` in the order `order`, holding the state where `mask [B, L]` is
/// 0. Returns the hidden states `[B, L, hidden]` in sequence (not run) order.
fn run_masked(rnn: &LSTM, x: &Tensor, mask: &Tensor, order: Vec<usize>) -> Result<Tensor> {
    let (b, l, _) = x.dims3()?;
    let mut state = rnn.zero_state(b)?;
    let mut out: Vec<Option<Tensor>> = vec![None; l];
    for t in order {
        let keep = mask.narrow(1, t, 1)?; // [B, 1]
        let next = rnn.step(&x.narrow(1, t, 1)?.squeeze(1)?, &state)?;
        let blend = |new: &Tensor, old: &Tensor| -> Result<Tensor> { old.add(&(new - old)?.broadcast_mul(&keep)?) };
        state = LSTMState { h: blend(&next.h, &state.h)?, c: blend(&next.c, &state.c)? };
        out[t] = Some(state.h.clone());
    }
    let out: Vec<Tensor> = out.into_iter().map(|h| h.expect("every position visited")).collect();
    Tensor::stack(&out, 1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checkpoint::{Sidecar, load_weights, read_sidecar, save};
    use crate::testing::{batch, instruction, observation, params_without_gradient};
    use candle_nn::VarMap;

    fn net(config: &CmaConfig) -> (VarMap, CmaNet) {
        let vm = VarMap::new();
        let net = CmaNet::new(config, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).unwrap();
        (vm, net)
    }

    /// Means and stop logits of `steps` steps over the same observations.
    fn unroll(net: &CmaNet, b: &Batch, steps: usize) -> Vec<f32> {
        let text = net.encode_instruction(b).unwrap();
        let mut h = net.initial_state(b.len(), &Device::Cpu).unwrap();
        let mut out = Vec::new();
        for _ in 0..steps {
            let (dist, next) = net.step(b, &text, &h).unwrap();
            out.extend(dist.mean.flatten_all().unwrap().to_vec1::<f32>().unwrap());
            out.extend(dist.stop_logit.to_vec1::<f32>().unwrap());
            h = next;
        }
        out
    }

    #[test]
    fn every_parameter_gets_a_gradient_over_an_unrolled_sequence() {
        let (vm, net) = net(&CmaConfig::default());
        let text = net.encode_instruction(&batch(4, 0)).unwrap();
        let mut h = net.initial_state(4, &Device::Cpu).unwrap();
        let stop = Tensor::new(&[0f32, 1.0, 0.0, 0.0], &Device::Cpu).unwrap();
        let mut loss = Tensor::new(0f32, &Device::Cpu).unwrap();
        for t in 0..3 {
            let (dist, next) = net.step(&batch(4, 10 * t), &text, &h).unwrap();
            let u = Tensor::randn(0f32, 0.5, (4, ACTION_DIM), &Device::Cpu).unwrap();
            loss = (loss + dist.log_prob(&u, &stop).unwrap().sum_all().unwrap()).unwrap();
            h = next;
        }
        let vars: Vec<_> = vm.data().lock().unwrap().iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        let missing = params_without_gradient(&vars, &loss);
        assert!(missing.is_empty(), "no gradient: {missing:?}");
    }

    #[test]
    fn padded_tokens_change_nothing() {
        let (_, net) = net(&CmaConfig::default());
        let (o, short, long) = (observation(1), instruction(3, 2), instruction(7, 3));
        let alone = Batch::new(&[(&o, &short)], &Device::Cpu).unwrap();
        let mut padded = Batch::new(&[(&o, &short), (&o, &long)], &Device::Cpu).unwrap();
        // Garbage in the padding must not matter either.
        let garbage = Tensor::randn(0f32, 3.0, (1, 4, TEXT_DIM), &Device::Cpu).unwrap();
        let row0 = Tensor::cat(&[padded.tokens.narrow(1, 0, 3).unwrap().narrow(0, 0, 1).unwrap(), garbage], 1).unwrap();
        padded.tokens = Tensor::cat(&[row0, padded.tokens.narrow(0, 1, 1).unwrap()], 0).unwrap();
        let a = unroll(&net, &alone, 3);
        let b = unroll(&net, &padded, 3);
        // Row 0 of each step's (mean [2, 4], stop [2]) block.
        let b0: Vec<f32> =
            b.chunks(2 * (ACTION_DIM + 1)).flat_map(|c| [&c[..ACTION_DIM], &c[2 * ACTION_DIM..2 * ACTION_DIM + 1]].concat()).collect();
        assert_eq!(a.len(), b0.len());
        for (x, y) in a.iter().zip(&b0) {
            assert!((x - y).abs() < 1e-5, "{a:?} vs {b0:?}");
        }
    }

    #[test]
    fn checkpoint_round_trips() {
        let dir = std::env::temp_dir().join(format!("openvln-cma-ckpt-{}", std::process::id()));
        let config = CmaConfig { dim: 16, ..Default::default() };
        let (vm, a) = net(&config);
        save(&dir, &vm, &Sidecar::new("cma", 3, &config, serde_json::json!({"seed": 1})), None).unwrap();
        let read = read_sidecar(&dir, "cma").unwrap();
        let config2: CmaConfig = read.config(&dir).unwrap();
        assert_eq!(config2, config);
        let (mut vm2, b) = net(&config2);
        let x = batch(3, 5);
        assert_ne!(unroll(&a, &x, 2), unroll(&b, &x, 2), "fresh weights differ");
        load_weights(&dir, &mut vm2).unwrap();
        assert_eq!(unroll(&a, &x, 2), unroll(&b, &x, 2));
        assert!(read_sidecar(&dir, "policy").is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn odd_widths_are_refused_and_configs_reject_unknown_fields() {
        let vm = VarMap::new();
        assert!(CmaNet::new(&CmaConfig { dim: 15, ..Default::default() }, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).is_err());
        assert!(serde_json::from_str::<CmaConfig>(r#"{"dimm": 3}"#).is_err());
        assert_eq!(serde_json::from_str::<CmaConfig>("{}").unwrap(), CmaConfig::default());
    }
}
