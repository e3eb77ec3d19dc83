//! Stage 1, supervised pre-training (SFT): behaviour cloning of the expert's next waypoint on the
//! 25% partition, optionally with DAgger rounds. The result is both the "supervised waypoint
//! predictor" baseline and the reference policy pi_ref of RL fine-tuning.

use std::time::Instant;

use candle_core::{Device, Tensor};
use openvln_nn::NonFiniteKind;
use openvln_nn::action::ActionScale;
use openvln_nn::features::{Batch, ObsFeatures, PATCHES};
use openvln_nn::optim::{Adam, AdamConfig};
use openvln_nn::policy::{PolicyConfig, PolicyModel};
use openvln_schemas::AssistanceLevel;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::config::{Checks, HELD_OUT, MAX_BATCH, MAX_EPOCHS, UNIT};
use crate::curves::CurveWriter;
use crate::guard::{TrainStep, check_value, optimise};
use crate::imitation::{ImitationConfig, imitation_loss, label_tensors};
use crate::samples::{Step, Trajectory};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SftConfig {
    /// The policy's architecture: `backbone.dim` in [1, 4096] (default 64), `init_log_std` in
    /// [-10, 2] (default -1.6).
    pub model: PolicyConfig,
    /// Adam for SFT (default lr 1e-3, gradient norm clipped at 1; ranges on [`AdamConfig`], lr
    /// in (0, 1]). A partial `[sft.adam]` table keeps these defaults for the keys it leaves out.
    pub adam: AdamConfig,
    /// Loss weights (defaults on [`ImitationConfig`]); each finite and >= 0.
    pub imitation: ImitationConfig,
    /// Passes over the expert data (default 12). Range [1, 100000].
    pub epochs: usize,
    /// Samples per optimiser step (default 64). Range [1, 65536].
    pub batch_size: usize,
    /// DAgger rounds after the first fit (default 1; 0 = pure behaviour cloning). Each round
    /// flies the training episodes with the learner mixed in, adds the expert-labelled steps,
    /// and trains `dagger_epochs` more epochs on everything. Range [0, 100].
    pub dagger_rounds: usize,
    /// Probability that a DAgger step flies the learner's action (default 0.5). Range [0, 1].
    pub dagger_beta: f64,
    /// Epochs after each DAgger round (default 4). Range [1, 100000].
    pub dagger_epochs: usize,
    /// Assistance level the data is collected at (default L1: the hint is part of the input).
    pub level: AssistanceLevel,
    /// Share of trajectories held out to report a validation loss (default 0.1). Range [0, 1).
    pub validation_fraction: f64,
    /// Hint dropout: the probability that a training step is shown without its assistant hint,
    /// drawn afresh for every step of every epoch (default 0: never), so that the no-hint input
    /// of L3 is in distribution. Range [0, 1].
    pub hint_dropout: f64,
    /// Seed of initialisation, shuffling and DAgger mixing (default 0).
    pub seed: u64,
}

impl Default for SftConfig {
    fn default() -> Self {
        Self {
            model: PolicyConfig::default(),
            adam: AdamConfig {
                lr: 1e-3,
                max_grad_norm: 1.0,
                ..AdamConfig::default()
            },
            imitation: ImitationConfig::default(),
            epochs: 12,
            batch_size: 64,
            dagger_rounds: 1,
            dagger_beta: 0.5,
            dagger_epochs: 4,
            level: AssistanceLevel::L1,
            validation_fraction: 0.1,
            hint_dropout: 0.0,
            seed: 0,
        }
    }
}

impl SftConfig {
    /// The ranges documented on the fields (see [`crate::config`]).
    pub fn check(&self, c: &mut Checks) {
        c.policy_model("model", &self.model);
        c.adam("adam", &self.adam);
        c.imitation("imitation", &self.imitation);
        c.count("epochs", self.epochs, 1, MAX_EPOCHS);
        c.count("batch_size", self.batch_size, 1, MAX_BATCH);
        c.count("dagger_rounds", self.dagger_rounds, 0, 100);
        c.real("dagger_beta", self.dagger_beta, UNIT);
        c.count("dagger_epochs", self.dagger_epochs, 1, MAX_EPOCHS);
        c.real("validation_fraction", self.validation_fraction, HELD_OUT);
        c.real("hint_dropout", self.hint_dropout, UNIT);
    }
}

/// One batch of steps as tensors: inputs, expert labels and target masks.
pub struct LabelledBatch {
    pub batch: Batch,
    pub expert_u: Tensor,
    pub expert_stop: Tensor,
    pub target_mask: Tensor,
}

/// `items` as a batch; the steps flagged in `hintless` (none when it is shorter) are shown
/// without their hint.
pub fn labelled_batch(
    items: &[(&Step, &Trajectory)],
    hintless: &[bool],
    device: &Device,
) -> Result<LabelledBatch, LearnError> {
    let dropped: Vec<Option<ObsFeatures>> = (0..items.len())
        .map(|k| {
            hintless
                .get(k)
                .is_some_and(|&h| h)
                .then(|| items[k].0.obs.without_hint())
        })
        .collect();
    let inputs: Vec<_> = items
        .iter()
        .zip(&dropped)
        .map(|((s, t), d)| (d.as_ref().unwrap_or(&s.obs), t.instruction.as_ref()))
        .collect();
    let batch = Batch::new(&inputs, device)?;
    let labels: Vec<_> = items.iter().map(|(s, _)| s.expert).collect();
    let (expert_u, expert_stop) = label_tensors(&labels, device)?;
    let masks: Vec<f32> = items
        .iter()
        .flat_map(|(s, _)| s.target_mask.iter().copied())
        .collect();
    let target_mask = Tensor::from_vec(masks, (items.len(), PATCHES), device)?;
    Ok(LabelledBatch {
        batch,
        expert_u,
        expert_stop,
        target_mask,
    })
}

/// Summary of a fit.
#[derive(Debug, Clone, Serialize)]
pub struct FitReport {
    pub samples: usize,
    pub epochs: usize,
    pub optimizer_steps: u64,
    pub first_loss: f64,
    pub final_loss: f64,
    pub validation_loss: Option<f64>,
    pub samples_per_second: f64,
}

/// Trains `model` on the steps of `train` for `epochs` epochs, logging to `curves`. Stops with
/// [`LearnError::NonFinite`] (stage `sft`, epoch counted from `epoch_offset`, minibatch) at the
/// first non-finite loss, gradient or parameter.
#[allow(clippy::too_many_arguments)]
pub fn fit(
    model: &PolicyModel,
    adam: &mut Adam,
    train: &[Trajectory],
    validation: &[Trajectory],
    scale: &ActionScale,
    config: &SftConfig,
    epochs: usize,
    curves: &mut CurveWriter,
    epoch_offset: usize,
    on_epoch: &mut dyn FnMut(usize, f64),
) -> Result<FitReport, LearnError> {
    let device = model.device();
    let items: Vec<(&Step, &Trajectory)> = train
        .iter()
        .flat_map(|t| t.steps.iter().map(move |s| (s, t)))
        .collect();
    if items.is_empty() {
        return Err(LearnError::Data("no training steps".into()));
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed ^ (epoch_offset as u64) << 32);
    let mut order: Vec<usize> = (0..items.len()).collect();
    let (mut first, mut last, mut val_loss) = (f64::NAN, f64::NAN, None);
    let started = Instant::now();
    let mut seen = 0usize;
    for epoch in 0..epochs {
        order.shuffle(&mut rng);
        let (mut sum, mut parts, mut n) = (0.0, [0.0f64; 5], 0usize);
        let e = epoch_offset + epoch + 1;
        for (b, chunk) in order.chunks(config.batch_size.max(1)).enumerate() {
            let picked: Vec<_> = chunk.iter().map(|&i| items[i]).collect();
            // No draws without dropout, so such a run keeps its shuffles.
            let hintless: Vec<bool> = match config.hint_dropout > 0.0 {
                true => picked
                    .iter()
                    .map(|_| rng.random::<f64>() < config.hint_dropout)
                    .collect(),
                false => Vec::new(),
            };
            let lb = labelled_batch(&picked, &hintless, &device)?;
            let out = model.net.forward(&lb.batch)?;
            let loss = imitation_loss(
                &out.dist,
                &lb.expert_u,
                &lb.expert_stop,
                Some((&out.backbone.grounding, &lb.target_mask)),
                scale,
                &config.imitation,
            )?;
            sum += optimise(adam, &loss.total, "imitation", || {
                TrainStep::new("sft", &[("epoch", e), ("minibatch", b + 1)])
            })?
            .loss;
            for (p, v) in parts.iter_mut().zip([
                loss.distance,
                loss.direction,
                loss.yaw,
                loss.stop,
                loss.grounding,
            ]) {
                *p += v;
            }
            n += 1;
            seen += chunk.len();
        }
        let mean = sum / n as f64;
        if epoch == 0 {
            first = mean;
        }
        last = mean;
        val_loss = match validation.is_empty() {
            true => None,
            false => {
                let v = evaluate_loss(model, validation, scale, config, &device)?;
                Some(check_value(v, NonFiniteKind::Loss, "validation", || {
                    TrainStep::new("sft", &[("epoch", e)])
                })?)
            }
        };
        let p = parts.map(|v| v / n as f64);
        let mut row = vec![
            ("loss", mean),
            ("distance", p[0]),
            ("direction", p[1]),
            ("yaw", p[2]),
            ("stop", p[3]),
            ("grounding", p[4]),
        ];
        if let Some(v) = val_loss {
            row.push(("val_loss", v));
        }
        curves.row(e as u64, &row)?;
        on_epoch(e, mean);
    }
    Ok(FitReport {
        samples: items.len(),
        epochs,
        optimizer_steps: adam.steps(),
        first_loss: first,
        final_loss: last,
        validation_loss: val_loss,
        samples_per_second: seen as f64 / started.elapsed().as_secs_f64(),
    })
}

/// Mean imitation loss over the steps of `trajectories`, without training.
pub fn evaluate_loss(
    model: &PolicyModel,
    trajectories: &[Trajectory],
    scale: &ActionScale,
    config: &SftConfig,
    device: &Device,
) -> Result<f64, LearnError> {
    let items: Vec<(&Step, &Trajectory)> = trajectories
        .iter()
        .flat_map(|t| t.steps.iter().map(move |s| (s, t)))
        .collect();
    let (mut sum, mut n) = (0.0, 0);
    for chunk in items.chunks(config.batch_size.max(1)) {
        let lb = labelled_batch(chunk, &[], device)?;
        let out = model.net.forward(&lb.batch)?;
        let l = imitation_loss(
            &out.dist,
            &lb.expert_u,
            &lb.expert_stop,
            Some((&out.backbone.grounding, &lb.target_mask)),
            scale,
            &config.imitation,
        )?;
        sum += l.total.to_scalar::<f32>()? as f64 * chunk.len() as f64;
        n += chunk.len();
    }
    Ok(sum / n.max(1) as f64)
}

pub const SFT_COLUMNS: [&str; 7] = [
    "loss",
    "distance",
    "direction",
    "yaw",
    "stop",
    "grounding",
    "val_loss",
];

/// Splits trajectories into (train, validation) by a seeded shuffle.
pub fn split_validation(
    mut trajectories: Vec<Trajectory>,
    fraction: f64,
    seed: u64,
) -> (Vec<Trajectory>, Vec<Trajectory>) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed.wrapping_add(17));
    trajectories.shuffle(&mut rng);
    let n_val = ((trajectories.len() as f64) * fraction).round() as usize;
    let n_val = n_val.min(trajectories.len().saturating_sub(1));
    let val = trajectories.split_off(trajectories.len() - n_val);
    (trajectories, val)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::synthetic_trajectories;

    #[test]
    fn a_tiny_run_lowers_the_loss_and_round_trips() {
        let trajs = synthetic_trajectories(6, 8, 1);
        let config = SftConfig {
            epochs: 15,
            batch_size: 16,
            ..Default::default()
        };
        let model = PolicyModel::new(config.model, 1, &Device::Cpu).unwrap();
        let mut adam = Adam::new(&model.varmap, config.adam).unwrap();
        let dir = std::env::temp_dir().join(format!("openvln-sft-{}", std::process::id()));
        let mut curves = CurveWriter::create(&dir.join("curves.csv"), &SFT_COLUMNS).unwrap();
        let r = fit(
            &model,
            &mut adam,
            &trajs,
            &trajs[..1],
            &ActionScale::default(),
            &config,
            15,
            &mut curves,
            0,
            &mut |_, _| {},
        )
        .unwrap();
        assert!(r.final_loss < 0.7 * r.first_loss, "{r:?}");
        model
            .save(&dir, adam.steps(), serde_json::json!({}), Some(&adam))
            .unwrap();
        let (loaded, side) = PolicyModel::load(&dir, &Device::Cpu).unwrap();
        assert_eq!(side.step, adam.steps());
        let items: Vec<_> = trajs[0].steps.iter().map(|s| (s, &trajs[0])).collect();
        let lb = labelled_batch(&items, &[], &Device::Cpu).unwrap();
        let a = model
            .net
            .forward(&lb.batch)
            .unwrap()
            .dist
            .mean
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let b = loaded
            .net
            .forward(&lb.batch)
            .unwrap()
            .dist
            .mean
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        assert_eq!(a, b);
        // Hint dropout shows the flagged steps as at L3 and leaves the others as they are.
        let flags: Vec<bool> = (0..items.len()).map(|k| k % 2 == 0).collect();
        let dropped = labelled_batch(&items, &flags, &Device::Cpu).unwrap();
        let rows = dropped.batch.state.to_vec2::<f32>().unwrap();
        for (k, (row, (step, _))) in rows.iter().zip(&items).enumerate() {
            let want = match flags[k] {
                true => step.obs.without_hint().state,
                false => step.obs.state,
            };
            assert_ne!(step.obs.without_hint().state, step.obs.state, "step {k}");
            assert_eq!(row.as_slice(), want.as_slice(), "step {k}");
        }
    }

    fn nan_into(model: &PolicyModel, name: &str) {
        let var = model.varmap.data().lock().unwrap()[name].clone();
        var.set(&(var.as_tensor() * f64::NAN).unwrap()).unwrap();
    }

    #[test]
    fn a_non_finite_loss_stops_the_fit_naming_stage_step_and_tensor() {
        let trajs = synthetic_trajectories(4, 6, 2);
        let config = SftConfig {
            batch_size: 8,
            ..Default::default()
        };
        let dir = std::env::temp_dir().join(format!("openvln-sft-nan-{}", std::process::id()));
        let run = |model: &PolicyModel, adam: AdamConfig| {
            let mut adam = Adam::new(&model.varmap, adam).unwrap();
            let mut curves = CurveWriter::create(&dir.join("curves.csv"), &SFT_COLUMNS).unwrap();
            let e = fit(
                model,
                &mut adam,
                &trajs,
                &trajs[..1],
                &ActionScale::default(),
                &config,
                3,
                &mut curves,
                0,
                &mut |_, _| {},
            );
            e.expect_err("a non-finite run fails").to_string()
        };
        // An injected NaN: the first loss is NaN, nothing is logged.
        let model = PolicyModel::new(config.model, 1, &Device::Cpu).unwrap();
        nan_into(&model, "log_std");
        let e = run(&model, config.adam);
        assert!(
            e.contains("sft")
                && e.contains("epoch 1, minibatch 1")
                && e.contains("loss `imitation`"),
            "{e}"
        );
        let csv = std::fs::read_to_string(dir.join("curves.csv")).unwrap();
        assert_eq!(csv.lines().count(), 1, "header only: {csv}");
        // A learning rate of 1e30 blows up within the first epochs; the error names a tensor.
        let model = PolicyModel::new(config.model, 1, &Device::Cpu).unwrap();
        let e = run(
            &model,
            AdamConfig {
                lr: 1e30,
                ..config.adam
            },
        );
        assert!(
            e.contains("sft")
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
