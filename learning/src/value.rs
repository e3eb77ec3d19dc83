//! Stage 2, the value model: V(s_t, images, instruction) in [0, 1], rising along expert
//! trajectories toward the goal.
//!
//! The paper's Eq. 1 minimises sum_t gamma^t (V(s_t) - V(s_t+1)). Taken literally that is
//! ill-posed: it is unbounded below for an unbounded V, and even with V in [0, 1] it only pushes
//! V(s_0) down and every later value up. We make it well-posed with (all weights in the config):
//! - a **margin ranking** form of Eq. 1: sum_t gamma^t max(0, m - (V(s_t+1) - V(s_t))), with
//!   margin m = `margin_scale / (T - 1)` so that a trajectory of T steps fits in [0, 1];
//! - **anchors**: V(s_0) = 0 at the start and V(s_T) = 1 at the final state of a successful
//!   episode (squared errors);
//! - optionally the literal Eq. 1 term itself (weight `literal_weight`, default 0).
//!   V is bounded by a sigmoid. Its input is the frozen reference policy's backbone features, so
//!   the value model needs that policy's checkpoint (recorded in its sidecar).

use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use openvln_nn::checkpoint::{self, Sidecar};
use openvln_nn::features::Batch;
use openvln_nn::layers::reseed;
use openvln_nn::optim::{Adam, AdamConfig};
use openvln_nn::policy::PolicyModel;
use openvln_nn::value::{ValueConfig, ValueNet};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::config::{Checks, HELD_OUT, MAX_BATCH, MAX_EPOCHS, MAX_WIDTH, NON_NEGATIVE, UNIT};
use crate::curves::CurveWriter;
use crate::guard::{TrainStep, optimise};
use crate::samples::Trajectory;

pub const VALUE_KIND: &str = "value";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ValueTrainConfig {
    /// The head's architecture: `hidden` in [1, 4096] (default 64); `input` in [1, 4096] is
    /// replaced by the encoder's width when training.
    pub model: ValueConfig,
    /// Adam for the value head (default lr 1e-3, clip 1; ranges on [`AdamConfig`], lr in
    /// (0, 1]). A partial `[value.adam]` table keeps these defaults for the keys it leaves out.
    pub adam: AdamConfig,
    /// Passes over the trajectories (default 60). Range [1, 100000].
    pub epochs: usize,
    /// Trajectories per optimiser step (default 16). Range [1, 65536].
    pub episodes_per_batch: usize,
    /// Discount of Eq. 1 (default 0.99). Range [0, 1].
    pub gamma: f64,
    /// Ranking margin per trajectory, spread over its steps (default 0.5: half of [0, 1]).
    /// Range [0, 1] (values live in [0, 1]).
    pub margin_scale: f64,
    /// Weight of the ranking term (default 1). Finite and >= 0.
    pub ranking_weight: f64,
    /// Weight of the start and success anchors (default 1). Finite and >= 0.
    pub anchor_weight: f64,
    /// Weight of the literal Eq. 1 term (default 0; see the module docs). Finite and >= 0.
    pub literal_weight: f64,
    /// Share of trajectories held out to measure monotonicity (default 0.1). Range [0, 1).
    pub validation_fraction: f64,
    /// Seed (default 0).
    pub seed: u64,
}

impl Default for ValueTrainConfig {
    fn default() -> Self {
        Self {
            model: ValueConfig::default(),
            adam: AdamConfig {
                lr: 1e-3,
                max_grad_norm: 1.0,
                ..AdamConfig::default()
            },
            epochs: 60,
            episodes_per_batch: 16,
            gamma: 0.99,
            margin_scale: 0.5,
            ranking_weight: 1.0,
            anchor_weight: 1.0,
            literal_weight: 0.0,
            validation_fraction: 0.1,
            seed: 0,
        }
    }
}

impl ValueTrainConfig {
    /// The ranges documented on the fields (see [`crate::config`]).
    pub fn check(&self, c: &mut Checks) {
        c.section("model", |c| {
            c.count("input", self.model.input, 1, MAX_WIDTH);
            c.count("hidden", self.model.hidden, 1, MAX_WIDTH);
        });
        c.adam("adam", &self.adam);
        c.count("epochs", self.epochs, 1, MAX_EPOCHS);
        c.count("episodes_per_batch", self.episodes_per_batch, 1, MAX_BATCH);
        c.real("gamma", self.gamma, UNIT);
        c.real("margin_scale", self.margin_scale, UNIT);
        c.real("ranking_weight", self.ranking_weight, NON_NEGATIVE);
        c.real("anchor_weight", self.anchor_weight, NON_NEGATIVE);
        c.real("literal_weight", self.literal_weight, NON_NEGATIVE);
        c.real("validation_fraction", self.validation_fraction, HELD_OUT);
    }
}

/// The value model with the frozen encoder it reads features from.
pub struct ValueModel {
    pub config: ValueConfig,
    pub varmap: VarMap,
    pub net: ValueNet,
    /// Where the frozen encoder (the reference policy) was loaded from.
    pub encoder_dir: PathBuf,
}

impl ValueModel {
    pub fn new(
        config: ValueConfig,
        encoder_dir: PathBuf,
        seed: u64,
        device: &Device,
    ) -> Result<Self, LearnError> {
        let varmap = VarMap::new();
        let net = ValueNet::new(
            &config,
            VarBuilder::from_varmap(&varmap, DType::F32, device),
        )?;
        reseed(&varmap, seed)?;
        Ok(Self {
            config,
            varmap,
            net,
            encoder_dir,
        })
    }

    pub fn load(dir: &Path, device: &Device) -> Result<Self, LearnError> {
        let side = checkpoint::read_sidecar(dir, VALUE_KIND)?;
        let config: ValueConfig = side.config(dir)?;
        let encoder = side
            .info
            .get("encoder")
            .and_then(|e| e.as_str())
            .map(PathBuf::from)
            .ok_or_else(|| {
                LearnError::Data(format!(
                    "{}: sidecar names no encoder checkpoint",
                    dir.display()
                ))
            })?;
        let mut m = Self::new(config, encoder, 0, device)?;
        checkpoint::load_weights(dir, &mut m.varmap)?;
        Ok(m)
    }

    pub fn save(&self, dir: &Path, adam: &Adam, info: serde_json::Value) -> Result<(), LearnError> {
        let mut info = info;
        info["encoder"] = serde_json::Value::String(self.encoder_dir.display().to_string());
        checkpoint::save(
            dir,
            &self.varmap,
            &Sidecar::new(VALUE_KIND, adam.steps(), &self.config, info),
            Some(adam),
        )?;
        Ok(())
    }

    /// Values of frozen features `[B, D]`.
    pub fn values(&self, features: &Tensor) -> Result<Vec<f32>, LearnError> {
        Ok(self.net.forward(features)?.to_vec1()?)
    }
}

/// Observations per forward pass of the frozen encoder wherever a sequence of them is encoded
/// (expert trajectories, a rollout's states): a batched product may round differently from one
/// of another size, so every caller, in-process or through the value service, uses the same.
pub const FROZEN_CHUNK: usize = 64;

/// Frozen-encoder features of every step of a trajectory, `[T, D]` (no gradient), computed from
/// the clock-free inputs (`ObsFeatures::without_clock`).
pub fn trajectory_features(
    encoder: &PolicyModel,
    t: &Trajectory,
    device: &Device,
) -> Result<Tensor, LearnError> {
    let mut parts = Vec::new();
    for chunk in t.steps.chunks(FROZEN_CHUNK) {
        let inputs: Vec<_> = chunk.iter().map(|s| s.obs.without_clock()).collect();
        let items: Vec<_> = inputs.iter().map(|o| (o, t.instruction.as_ref())).collect();
        parts.push(
            encoder
                .net
                .backbone
                .forward(&Batch::new(&items, device)?)?
                .features
                .detach(),
        );
    }
    Ok(Tensor::cat(&parts, 0)?)
}

/// The loss of one trajectory's values `v [T]` (see the module docs) and its parts.
pub fn value_loss(
    v: &Tensor,
    success: bool,
    config: &ValueTrainConfig,
) -> Result<(Tensor, f64, f64), LearnError> {
    let t = v.dims()[0];
    let device = v.device();
    let mut anchor = v.get(0)?.sqr()?;
    if success {
        anchor = (anchor + (v.get(t - 1)? - 1.0)?.sqr()?)?;
    }
    let mut total = (&anchor * config.anchor_weight)?;
    let mut ranking_value = 0.0;
    if t >= 2 {
        let margin = config.margin_scale / (t - 1) as f64;
        let rise = (v.narrow(0, 1, t - 1)? - v.narrow(0, 0, t - 1)?)?;
        let discounts: Vec<f32> = (0..t - 1)
            .map(|k| config.gamma.powi(k as i32) as f32)
            .collect();
        let norm: f32 = discounts.iter().sum();
        let w = (Tensor::from_vec(discounts, t - 1, device)? / norm as f64)?;
        let ranking = ((rise.neg()? + margin)?.relu()? * &w)?.sum_all()?;
        let literal = ((rise.neg()?) * &w)?.sum_all()?;
        ranking_value = ranking.to_scalar::<f32>()? as f64;
        total =
            ((total + (ranking * config.ranking_weight)?)? + (literal * config.literal_weight)?)?;
    }
    Ok((total, ranking_value, anchor.to_scalar::<f32>()? as f64))
}

/// How well a value model ranks held-out trajectories.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ValueQuality {
    /// Share of consecutive step pairs whose value rises, percent.
    pub monotone_pct: f64,
    pub mean_start: f64,
    pub mean_end: f64,
}

pub fn quality(model: &ValueModel, features: &[Tensor]) -> Result<ValueQuality, LearnError> {
    let (mut rising, mut pairs, mut start, mut end) = (0usize, 0usize, 0.0, 0.0);
    for f in features {
        let v = model.values(f)?;
        rising += v.windows(2).filter(|w| w[1] > w[0]).count();
        pairs += v.len().saturating_sub(1);
        start += v[0] as f64;
        end += *v.last().expect("non-empty") as f64;
    }
    let n = features.len().max(1) as f64;
    Ok(ValueQuality {
        monotone_pct: 100.0 * rising as f64 / pairs.max(1) as f64,
        mean_start: start / n,
        mean_end: end / n,
    })
}

pub const VALUE_COLUMNS: [&str; 6] = [
    "value_loss",
    "ranking",
    "anchor",
    "val_monotone_pct",
    "val_start",
    "val_end",
];

/// Trains a value model on `train` trajectories with features from `encoder`; `encoder_dir` is
/// recorded so the value model can be loaded with its encoder later. Stops with
/// [`LearnError::NonFinite`] (stage `value`, epoch, minibatch) at the first non-finite loss,
/// gradient or parameter.
pub fn train_value(
    encoder: &PolicyModel,
    encoder_dir: &Path,
    train: &[Trajectory],
    validation: &[Trajectory],
    config: &ValueTrainConfig,
    curves: &mut CurveWriter,
    on_epoch: &mut dyn FnMut(usize, f64),
) -> Result<(ValueModel, Adam, ValueQuality), LearnError> {
    let device = encoder.device();
    let cfg = ValueConfig {
        input: encoder.config.backbone.dim,
        ..config.model
    };
    let model = ValueModel::new(cfg, encoder_dir.to_path_buf(), config.seed, &device)?;
    let mut adam = Adam::new(&model.varmap, config.adam)?;
    let feats: Vec<Tensor> = train
        .iter()
        .filter(|t| !t.steps.is_empty())
        .map(|t| trajectory_features(encoder, t, &device))
        .collect::<Result<_, _>>()?;
    let success: Vec<bool> = train
        .iter()
        .filter(|t| !t.steps.is_empty())
        .map(|t| t.result.metrics.success)
        .collect();
    let val: Vec<Tensor> = validation
        .iter()
        .filter(|t| !t.steps.is_empty())
        .map(|t| trajectory_features(encoder, t, &device))
        .collect::<Result<_, _>>()?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed);
    let mut order: Vec<usize> = (0..feats.len()).collect();
    let mut q = ValueQuality {
        monotone_pct: 0.0,
        mean_start: 0.0,
        mean_end: 0.0,
    };
    for epoch in 0..config.epochs {
        order.shuffle(&mut rng);
        let (mut sum, mut rank, mut anch, mut n) = (0.0, 0.0, 0.0, 0);
        for (b, chunk) in order.chunks(config.episodes_per_batch.max(1)).enumerate() {
            let mut losses = Vec::new();
            for &i in chunk {
                let (l, r, a) = value_loss(&model.net.forward(&feats[i])?, success[i], config)?;
                losses.push(l);
                rank += r;
                anch += a;
                n += 1;
            }
            let loss = (Tensor::stack(&losses, 0)?.sum_all()? / chunk.len() as f64)?;
            let at = || TrainStep::new("value", &[("epoch", epoch + 1), ("minibatch", b + 1)]);
            sum += optimise(&mut adam, &loss, "value", at)?.loss * chunk.len() as f64;
        }
        let n = n.max(1) as f64;
        let mut row = vec![
            ("value_loss", sum / n),
            ("ranking", rank / n),
            ("anchor", anch / n),
        ];
        if !val.is_empty() {
            q = quality(&model, &val)?;
            row.extend([
                ("val_monotone_pct", q.monotone_pct),
                ("val_start", q.mean_start),
                ("val_end", q.mean_end),
            ]);
        }
        curves.row(epoch as u64 + 1, &row)?;
        on_epoch(epoch + 1, sum / n);
    }
    if val.is_empty() {
        q = quality(&model, &feats)?;
    }
    Ok((model, adam, q))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::synthetic_trajectories;

    #[test]
    fn the_loss_is_zero_for_a_rising_anchored_chain_and_positive_otherwise() {
        let c = ValueTrainConfig::default();
        let good = Tensor::new(&[0f32, 0.5, 1.0], &Device::Cpu).unwrap();
        let (l, r, a) = value_loss(&good, true, &c).unwrap();
        assert!(l.to_scalar::<f32>().unwrap().abs() < 1e-6 && r == 0.0 && a == 0.0);
        // Falling by 0.2 on the second pair with margin 0.25: hinge 0.45, weight gamma / (1 + gamma).
        let bad = Tensor::new(&[0f32, 0.7, 0.5], &Device::Cpu).unwrap();
        let (_, r, a) = value_loss(&bad, true, &c).unwrap();
        let want = 0.45 * 0.99 / 1.99;
        assert!((r - want).abs() < 1e-6, "{r} vs {want}");
        assert!((a - 0.25).abs() < 1e-6, "end anchor (0.5 - 1)^2");
    }

    #[test]
    fn training_makes_values_rise_along_trajectories() {
        let trajs = synthetic_trajectories(8, 6, 3);
        let encoder = PolicyModel::new(Default::default(), 3, &Device::Cpu).unwrap();
        let dir = std::env::temp_dir().join(format!("openvln-value-{}", std::process::id()));
        let mut curves = CurveWriter::create(&dir.join("curves.csv"), &VALUE_COLUMNS).unwrap();
        let config = ValueTrainConfig {
            epochs: 80,
            ..Default::default()
        };
        let (model, adam, q) = train_value(
            &encoder,
            &dir,
            &trajs,
            &[],
            &config,
            &mut curves,
            &mut |_, _| {},
        )
        .unwrap();
        // Synthetic steps are random, but the state vector differs per step, so the training set is
        // fit: values rise and hit the anchors.
        assert!(
            q.monotone_pct > 90.0 && q.mean_start < 0.2 && q.mean_end > 0.8,
            "{q:?}"
        );
        model
            .save(&dir.join("ckpt"), &adam, serde_json::json!({}))
            .unwrap();
        let back = ValueModel::load(&dir.join("ckpt"), &Device::Cpu).unwrap();
        let f = trajectory_features(&encoder, &trajs[0], &Device::Cpu).unwrap();
        assert_eq!(model.values(&f).unwrap(), back.values(&f).unwrap());
    }

    #[test]
    fn a_blown_up_value_head_stops_training_naming_stage_step_and_tensor() {
        let trajs = synthetic_trajectories(4, 6, 3);
        let encoder = PolicyModel::new(Default::default(), 3, &Device::Cpu).unwrap();
        let dir = std::env::temp_dir().join(format!("openvln-value-nan-{}", std::process::id()));
        let mut curves = CurveWriter::create(&dir.join("curves.csv"), &VALUE_COLUMNS).unwrap();
        let mut config = ValueTrainConfig {
            epochs: 5,
            episodes_per_batch: 2,
            ..Default::default()
        };
        config.adam.lr = 1e30;
        let e = train_value(
            &encoder,
            &dir,
            &trajs,
            &[],
            &config,
            &mut curves,
            &mut |_, _| {},
        )
        .err()
        .expect("fails")
        .to_string();
        assert!(
            e.contains("value")
                && e.contains("epoch ")
                && e.contains("minibatch ")
                && e.contains('`'),
            "{e}"
        );
        let csv = std::fs::read_to_string(dir.join("curves.csv")).unwrap();
        assert!(
            !csv.to_lowercase().contains("nan") && !csv.contains("inf"),
            "{csv}"
        );
    }
}
