//! The CMA baseline's training (behaviour cloning) and its harness policy.
//!
//! Training is teacher-forced over whole episodes: a batch of episodes is unrolled step by step
//! through the GRU on the recorded observations, with the imitation loss at every real step.
//! Shorter episodes simply drop out of the loss once they end. Backpropagation is truncated: the
//! GRU state is detached and Adam steps every `truncate` steps, so memory stays bounded on
//! 200-step episodes while the state still flows forward through the whole episode.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use openvln_benchmark::eval::clamp_action;
use openvln_benchmark::policy::{Policy, PolicyError, PolicyFactory};
use openvln_nn::action::{ACTION_DIM, ActionScale};
use openvln_nn::checkpoint::{self, Sidecar};
use openvln_nn::cma::{CmaConfig, CmaNet, TextMemory};
use openvln_nn::distribution::{ActionDist, ActionSample};
use openvln_nn::features::{Batch, EpisodeContext, InstructionFeatures, observation_features};
use openvln_nn::layers::reseed;
use openvln_nn::optim::{Adam, AdamConfig};
use openvln_schemas::{Action, EpisodeStart, Observation};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::config::{Checks, LOG_STD, MAX_BATCH, MAX_EPOCHS, MAX_STEPS, MAX_WIDTH};
use crate::curves::CurveWriter;
use crate::guard::{TrainStep, optimise};
use crate::imitation::{ImitationConfig, imitation_loss, label_tensors};
use crate::instructions::InstructionBank;
use crate::samples::Trajectory;

/// The checkpoint kind of CMA models.
pub const KIND: &str = "cma";

/// The `[cma]` section of the training config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CmaTrainConfig {
    /// The architecture (default [`CmaConfig::default`]: width 64): `dim` even, in [2, 4096];
    /// `init_log_std` in [-10, 2].
    pub model: CmaConfig,
    /// The optimiser (default lr 1e-3 and gradient norm clipped to 1.0: a small recurrent model
    /// trained from scratch wants a larger step than the paper's fine-tuning lr of 1e-4; ranges
    /// on [`AdamConfig`], lr in (0, 1]). Loaded through [`crate::config::TrainConfig`], a partial
    /// `[cma.adam]` table keeps these defaults for the keys it leaves out.
    pub adam: AdamConfig,
    /// Passes over the trajectories (default 8). Range [1, 100000].
    pub epochs: usize,
    /// Episodes unrolled side by side per batch (default 8). Range [1, 65536].
    pub episodes_per_batch: usize,
    /// Truncated-BPTT window: decision steps per optimiser step (default 25, an eighth of the
    /// 200-step limit). Range [1, 10000].
    pub truncate: usize,
    /// Loss weights (default [`ImitationConfig::default`], each finite and >= 0; its grounding
    /// terms are unused: CMA has no grounding map).
    pub imitation: ImitationConfig,
    /// Seeds the initial weights and the episode order (default 0).
    pub seed: u64,
}

impl Default for CmaTrainConfig {
    fn default() -> Self {
        Self {
            model: CmaConfig::default(),
            adam: AdamConfig {
                lr: 1e-3,
                max_grad_norm: 1.0,
                ..AdamConfig::default()
            },
            epochs: 8,
            episodes_per_batch: 8,
            truncate: 25,
            imitation: ImitationConfig::default(),
            seed: 0,
        }
    }
}

impl CmaTrainConfig {
    /// The ranges documented on the fields (see [`crate::config`]).
    pub fn check(&self, c: &mut Checks) {
        c.section("model", |c| {
            let dim = self.model.dim;
            if dim % 2 == 1 || !(2..=MAX_WIDTH).contains(&dim) {
                c.fail("dim", dim, format!("even, in [2, {MAX_WIDTH}]"));
            }
            c.real("init_log_std", self.model.init_log_std, LOG_STD);
        });
        c.adam("adam", &self.adam);
        c.count("epochs", self.epochs, 1, MAX_EPOCHS);
        c.count("episodes_per_batch", self.episodes_per_batch, 1, MAX_BATCH);
        c.count("truncate", self.truncate, 1, MAX_STEPS);
        c.imitation("imitation", &self.imitation);
    }
}

/// What a training run did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CmaReport {
    pub epochs: usize,
    /// Sample-weighted mean loss of the last epoch.
    pub final_loss: f64,
    /// Decision steps (samples) per epoch.
    pub samples: usize,
    pub episodes: usize,
    pub optimizer_steps: u64,
    /// Samples trained per second of wall time, over all epochs.
    pub samples_per_second: f64,
}

/// Sample-weighted sums of the loss parts over an epoch.
#[derive(Debug, Default)]
struct Totals {
    samples: usize,
    loss: f64,
    distance: f64,
    direction: f64,
    yaw: f64,
    stop: f64,
}

impl Totals {
    fn mean(&self, x: f64) -> f64 {
        x / self.samples.max(1) as f64
    }
}

/// Trains the CMA baseline on `trajectories` by imitation and saves it (weights, sidecar of kind
/// [`KIND`], optimizer state) into `out`, with the per-epoch curves in `out/curves.csv`.
/// `on_epoch(epoch, loss)` is called after each epoch (1-based). Stops with
/// [`LearnError::NonFinite`] (stage `cma`, epoch, batch, window) at the first non-finite loss,
/// gradient or parameter, before any checkpoint is written.
pub fn train_cma(
    trajectories: &[Trajectory],
    scale: &ActionScale,
    config: &CmaTrainConfig,
    out: &Path,
    on_epoch: &mut dyn FnMut(usize, f64),
) -> Result<CmaReport, LearnError> {
    let invalid = |message: &str| LearnError::Config {
        origin: "[cma]".into(),
        message: message.into(),
    };
    if config.episodes_per_batch == 0 || config.truncate == 0 {
        return Err(invalid("episodes_per_batch and truncate must be positive"));
    }
    let episodes: Vec<&Trajectory> = trajectories
        .iter()
        .filter(|t| !t.steps.is_empty())
        .collect();
    if episodes.is_empty() {
        return Err(LearnError::Data(
            "CMA training got no trajectory with steps".into(),
        ));
    }
    let samples: usize = episodes.iter().map(|t| t.steps.len()).sum();
    let device = openvln_nn::default_device();
    let varmap = VarMap::new();
    let net = CmaNet::new(
        &config.model,
        VarBuilder::from_varmap(&varmap, DType::F32, &device),
    )?;
    reseed(&varmap, config.seed)?;
    let mut adam = Adam::new(&varmap, config.adam)?;
    let mut curves = CurveWriter::create(
        &out.join("curves.csv"),
        &[
            "loss",
            "distance",
            "direction",
            "yaw",
            "stop",
            "samples_per_s",
        ],
    )?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed);
    let mut order: Vec<usize> = (0..episodes.len()).collect();
    let started = Instant::now();
    let mut final_loss = f64::NAN;
    for epoch in 1..=config.epochs {
        let epoch_start = Instant::now();
        order.shuffle(&mut rng);
        let mut totals = Totals::default();
        for (b, chunk) in order.chunks(config.episodes_per_batch).enumerate() {
            let batch: Vec<&Trajectory> = chunk.iter().map(|&i| episodes[i]).collect();
            train_batch(&net, &mut adam, &batch, scale, config, &device, &mut totals)
                .map_err(|e| e.within("batch", b + 1).within("epoch", epoch))?;
        }
        final_loss = totals.mean(totals.loss);
        let rate = totals.samples as f64 / epoch_start.elapsed().as_secs_f64().max(1e-9);
        curves.row(
            epoch as u64,
            &[
                ("loss", final_loss),
                ("distance", totals.mean(totals.distance)),
                ("direction", totals.mean(totals.direction)),
                ("yaw", totals.mean(totals.yaw)),
                ("stop", totals.mean(totals.stop)),
                ("samples_per_s", rate),
            ],
        )?;
        tracing::info!(epoch, loss = final_loss, samples_per_s = rate, "cma epoch");
        on_epoch(epoch, final_loss);
    }
    let info = serde_json::json!({
        "stage": "cma",
        "epochs": config.epochs,
        "seed": config.seed,
        "trajectories": episodes.len(),
        "samples": samples,
        "final_loss": final_loss,
        "train": config,
    });
    checkpoint::save(
        out,
        &varmap,
        &Sidecar::new(KIND, adam.steps(), &config.model, info),
        Some(&adam),
    )?;
    Ok(CmaReport {
        epochs: config.epochs,
        final_loss,
        samples,
        episodes: episodes.len(),
        optimizer_steps: adam.steps(),
        samples_per_second: (samples * config.epochs) as f64
            / started.elapsed().as_secs_f64().max(1e-9),
    })
}

/// Unrolls one batch of episodes with truncated BPTT, one Adam step per window (a non-finite
/// error names the window; the caller adds epoch and batch).
fn train_batch(
    net: &CmaNet,
    adam: &mut Adam,
    episodes: &[&Trajectory],
    scale: &ActionScale,
    config: &CmaTrainConfig,
    device: &Device,
    totals: &mut Totals,
) -> Result<(), LearnError> {
    let longest = episodes.iter().map(|e| e.steps.len()).max().unwrap_or(0);
    let mut h = net.initial_state(episodes.len(), device)?;
    for (w, start) in (0..longest).step_by(config.truncate).enumerate() {
        let end = (start + config.truncate).min(longest);
        // The text is re-encoded per window: the previous window's Adam step changed the encoder.
        let mut text: Option<TextMemory> = None;
        let (mut dists, mut labels) = (Vec::new(), Vec::new());
        for t in start..end {
            // Episodes that have ended repeat their last observation; their rows are dropped below.
            let items: Vec<(_, &InstructionFeatures)> = episodes
                .iter()
                .map(|e| (&e.steps[t.min(e.steps.len() - 1)].obs, &*e.instruction))
                .collect();
            let batch = Batch::new(&items, device)?;
            if text.is_none() {
                text = Some(net.encode_instruction(&batch)?);
            }
            let (dist, next) = net.step(&batch, text.as_ref().expect("encoded above"), &h)?;
            h = next;
            let active: Vec<u32> = (0..episodes.len() as u32)
                .filter(|&k| t < episodes[k as usize].steps.len())
                .collect();
            labels.extend(active.iter().map(|&k| episodes[k as usize].steps[t].expert));
            dists.push(if active.len() == episodes.len() {
                dist
            } else {
                select_rows(&dist, &active)?
            });
        }
        let dist = concat(&dists)?;
        let (u, stop) = label_tensors(&labels, device)?;
        let loss = imitation_loss(&dist, &u, &stop, None, scale, &config.imitation)?;
        let stepped = optimise(adam, &loss.total, "imitation", || {
            TrainStep::new("cma", &[("window", w + 1)])
        })?;
        h = h.detach();
        let n = labels.len() as f64;
        totals.samples += labels.len();
        totals.loss += n * stepped.loss;
        totals.distance += n * loss.distance;
        totals.direction += n * loss.direction;
        totals.yaw += n * loss.yaw;
        totals.stop += n * loss.stop;
    }
    Ok(())
}

fn select_rows(d: &ActionDist, rows: &[u32]) -> candle_core::Result<ActionDist> {
    let idx = Tensor::new(rows, d.mean.device())?;
    Ok(ActionDist {
        mean: d.mean.index_select(&idx, 0)?,
        log_std: d.log_std.index_select(&idx, 0)?,
        stop_logit: d.stop_logit.index_select(&idx, 0)?,
    })
}

fn concat(ds: &[ActionDist]) -> candle_core::Result<ActionDist> {
    let cat = |f: fn(&ActionDist) -> &Tensor| Tensor::cat(&ds.iter().map(f).collect::<Vec<_>>(), 0);
    Ok(ActionDist {
        mean: cat(|d| &d.mean)?,
        log_std: cat(|d| &d.log_std)?,
        stop_logit: cat(|d| &d.stop_logit)?,
    })
}

/// Makes [`CmaPolicy`]s that share one loaded model.
pub struct CmaFactory {
    net: Arc<CmaNet>,
    bank: Arc<InstructionBank>,
    scale: ActionScale,
    device: Device,
    /// The loaded checkpoint's sidecar (training info, step).
    pub sidecar: Sidecar,
}

impl CmaFactory {
    /// Loads the CMA checkpoint in `dir`. `bank` must hold the features of every instruction the
    /// harness will fly; `scale` must be the action bounds the model was trained with.
    pub fn load(
        dir: &Path,
        bank: Arc<InstructionBank>,
        scale: ActionScale,
    ) -> Result<Self, LearnError> {
        let sidecar = checkpoint::read_sidecar(dir, KIND)?;
        let config: CmaConfig = sidecar.config(dir)?;
        let device = openvln_nn::default_device();
        let mut varmap = VarMap::new();
        let net = CmaNet::new(
            &config,
            VarBuilder::from_varmap(&varmap, DType::F32, &device),
        )?;
        checkpoint::load_weights(dir, &mut varmap)?;
        Ok(Self {
            net: Arc::new(net),
            bank,
            scale,
            device,
            sidecar,
        })
    }

    pub fn policy(&self) -> CmaPolicy {
        CmaPolicy {
            net: self.net.clone(),
            bank: self.bank.clone(),
            scale: self.scale,
            device: self.device.clone(),
            instruction: String::new(),
            episode: None,
        }
    }
}

impl PolicyFactory for CmaFactory {
    fn name(&self) -> String {
        "CMA".into()
    }

    fn make(&self) -> Box<dyn Policy> {
        Box::new(self.policy())
    }
}

/// What the policy remembers within one episode.
struct EpisodeMemory {
    instruction: Arc<InstructionFeatures>,
    text: TextMemory,
    /// GRU state after the last step.
    h: Tensor,
    context: EpisodeContext,
}

/// The CMA baseline flying one episode at a time, deterministically (the distribution's mode).
pub struct CmaPolicy {
    net: Arc<CmaNet>,
    bank: Arc<InstructionBank>,
    scale: ActionScale,
    device: Device,
    /// The spec's instruction, used when observations carry none.
    instruction: String,
    episode: Option<EpisodeMemory>,
}

impl CmaPolicy {
    fn try_act(&mut self, obs: &Observation) -> Result<Action, LearnError> {
        if self.episode.is_none() {
            let text = if obs.instruction.is_empty() {
                &self.instruction
            } else {
                &obs.instruction
            };
            let instruction = self.bank.get(text)?;
            // The odometry origin is the first observed pose, as when the trajectories were recorded.
            let context = EpisodeContext {
                start: obs.state.pose,
                previous: [0.0; ACTION_DIM],
            };
            let features = observation_features(obs, &context)?;
            let text = self
                .net
                .encode_instruction(&Batch::new(&[(&features, &instruction)], &self.device)?)?;
            let h = self.net.initial_state(1, &self.device)?;
            self.episode = Some(EpisodeMemory {
                instruction,
                text,
                h,
                context,
            });
        }
        let bounds = crate::samples::action_bounds(&self.scale);
        let ep = self.episode.as_mut().expect("set above");
        let features = observation_features(obs, &ep.context)?;
        let batch = Batch::new(&[(&features, &ep.instruction)], &self.device)?;
        let (dist, h) = self.net.step(&batch, &ep.text, &ep.h)?;
        ep.h = h;
        let ActionSample { u, stop } = dist.rows()?[0].mode();
        let action = clamp_action(self.scale.action(&u, stop), &bounds)?;
        if !action.stop {
            // The previous waypoint as the recorder stored it: the clamped action, normalised.
            ep.context.previous = self.scale.normalise(&action);
        }
        Ok(action)
    }
}

impl Policy for CmaPolicy {
    fn reset(&mut self, start: &EpisodeStart) {
        self.instruction = start.instruction.clone();
        self.episode = None;
    }

    fn act(&mut self, observation: &Observation) -> Result<Action, PolicyError> {
        self.try_act(observation)
            .map_err(|e| PolicyError(format!("CMA policy at step {}: {e}", observation.step)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::Step;
    use openvln_nn::features::{ObsFeatures, PATCH_DIM, PATCHES, STATE_DIM};
    use openvln_schemas::{CameraFrame, CameraView, EpisodeSpec, Pose, TargetObject, UavState};
    use rand::Rng;

    const TEXTS: [&str; 4] = [
        "fly to the red car",
        "land on the blue roof",
        "go past the tower to the tree",
        "find the bus",
    ];

    fn spec(k: usize) -> EpisodeSpec {
        EpisodeSpec {
            id: format!("e{k}"),
            scene: 0,
            split: None,
            start: Pose::default(),
            instruction: TEXTS[k].into(),
            target: TargetObject {
                instance_id: 1,
                category: "car".into(),
                position: [20.0, 0.0, 0.0],
            },
            reference_path: vec![[0.0; 3], [20.0, 0.0, 0.0]],
        }
    }

    /// The expert's label as a simple function of the state vector, so it is learnable.
    fn label(state: &[f32; STATE_DIM]) -> ActionSample {
        ActionSample {
            u: [
                0.5 + 0.3 * state[0],
                0.4 * state[1],
                0.3 * state[2],
                0.2 * state[3],
            ],
            stop: state[4] > 0.7,
        }
    }

    fn trajectories(bank: &InstructionBank) -> Vec<Trajectory> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        (0..4)
            .map(|k| {
                let steps = (0..5 + 2 * k)
                    .map(|_| {
                        let mut state = [0f32; STATE_DIM];
                        state
                            .iter_mut()
                            .for_each(|s| *s = rng.random_range(-1.0..1.0));
                        let obs = ObsFeatures {
                            patches: (0..PATCHES * PATCH_DIM).map(|_| rng.random()).collect(),
                            state,
                        };
                        Step {
                            expert: label(&obs.state),
                            obs,
                            target_mask: vec![0.0; PATCHES],
                            pose: Pose::default(),
                        }
                    })
                    .collect::<Vec<_>>();
                let result =
                    crate::synthetic::successful_result(&format!("e{k}"), steps.len() as u32);
                Trajectory {
                    spec: spec(k),
                    instruction: bank.get(TEXTS[k]).unwrap(),
                    steps,
                    result,
                }
            })
            .collect()
    }

    fn observation(instruction: &str, step: u32) -> Observation {
        let n = 32 * 32;
        let frames = CameraView::ALL
            .iter()
            .map(|&view| CameraFrame {
                view,
                width: 32,
                height: 32,
                rgb: vec![90; 3 * n],
                depth: vec![40.0; n],
            })
            .collect();
        Observation {
            step,
            state: UavState::default(),
            frames,
            instruction: instruction.into(),
            hint: None,
        }
    }

    #[test]
    fn imitation_lowers_the_loss_and_the_checkpoint_flies() {
        let bank = Arc::new(InstructionBank::hashed(&TEXTS));
        let data = trajectories(&bank);
        let config = CmaTrainConfig {
            model: CmaConfig {
                dim: 32,
                ..Default::default()
            },
            adam: AdamConfig {
                lr: 3e-3,
                max_grad_norm: 1.0,
                ..Default::default()
            },
            epochs: 12,
            episodes_per_batch: 2,
            truncate: 4,
            ..Default::default()
        };
        let dir = std::env::temp_dir().join(format!("openvln-cma-train-{}", std::process::id()));
        let mut losses = Vec::new();
        let started = Instant::now();
        let report = train_cma(
            &data,
            &ActionScale::default(),
            &config,
            &dir,
            &mut |_, l| losses.push(l),
        )
        .unwrap();
        eprintln!(
            "cma tiny run: {:.2} s, losses {losses:?}",
            started.elapsed().as_secs_f64()
        );
        assert_eq!(losses.len(), 12);
        assert_eq!(report.samples, 5 + 7 + 9 + 11);
        assert!(report.final_loss < 0.7 * losses[0], "{losses:?}");
        // Three windows of 4 for the longest episodes, two batches per epoch.
        assert!(report.optimizer_steps >= 12 * 4);
        let csv = std::fs::read_to_string(dir.join("curves.csv")).unwrap();
        assert!(
            csv.starts_with("step,loss,distance,direction,yaw,stop,samples_per_s\n")
                && csv.lines().count() == 13
        );

        let factory = CmaFactory::load(&dir, bank.clone(), ActionScale::default()).unwrap();
        assert_eq!(factory.sidecar.info["trajectories"], 4);
        assert_eq!(factory.name(), "CMA");
        let mut policy = factory.make();
        let fly = |p: &mut Box<dyn Policy>, spec: &EpisodeSpec, text: &str| -> Vec<Action> {
            p.reset(&EpisodeStart::of(spec, Default::default(), 0));
            (0..3)
                .map(|t| p.act(&observation(text, t)).unwrap())
                .collect()
        };
        // The spec's instruction is used when the observation carries none.
        let a = fly(&mut policy, &spec(0), "");
        let b = fly(&mut policy, &spec(1), TEXTS[0]);
        assert!(a.iter().all(|x| {
            [x.forward, x.left, x.up, x.yaw_change]
                .iter()
                .all(|v| v.is_finite())
        }));
        assert_eq!(a, b, "reset forgets the episode; deterministic acting");
        // An unknown instruction is the policy's failure, never a STOP.
        policy.reset(&EpisodeStart::of(&spec(0), Default::default(), 0));
        let e = policy.act(&observation("never seen", 0)).unwrap_err();
        assert!(
            e.0.contains("no embedding for instruction 'never seen'"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn training_is_deterministic_for_a_seed() {
        let bank = InstructionBank::hashed(&TEXTS);
        let data = trajectories(&bank);
        let model = CmaConfig {
            dim: 16,
            ..Default::default()
        };
        let config = CmaTrainConfig {
            model,
            epochs: 2,
            episodes_per_batch: 3,
            truncate: 3,
            ..Default::default()
        };
        let run = |k: u32| {
            let dir =
                std::env::temp_dir().join(format!("openvln-cma-det-{}-{k}", std::process::id()));
            let mut losses = Vec::new();
            train_cma(
                &data,
                &ActionScale::default(),
                &config,
                &dir,
                &mut |_, l| losses.push(l),
            )
            .unwrap();
            let _ = std::fs::remove_dir_all(&dir);
            losses
        };
        assert_eq!(run(0), run(1));
    }

    #[test]
    fn config_defaults_and_unknown_keys() {
        let c: CmaTrainConfig = toml::from_str("epochs = 3\n[model]\ndim = 32\n").unwrap();
        assert_eq!(
            (c.epochs, c.model.dim, c.adam.lr, c.truncate),
            (3, 32, 1e-3, 25)
        );
        assert!(toml::from_str::<CmaTrainConfig>("epoch = 3").is_err());
        let round: CmaTrainConfig =
            toml::from_str(&toml::to_string(&CmaTrainConfig::default()).unwrap()).unwrap();
        assert_eq!(round, CmaTrainConfig::default());
    }

    #[test]
    fn a_blown_up_run_stops_and_writes_no_checkpoint() {
        let bank = InstructionBank::hashed(&TEXTS);
        let data = trajectories(&bank);
        let config = CmaTrainConfig {
            model: CmaConfig {
                dim: 16,
                ..Default::default()
            },
            adam: AdamConfig {
                lr: 1e30,
                max_grad_norm: 1.0,
                ..Default::default()
            },
            epochs: 4,
            episodes_per_batch: 2,
            truncate: 4,
            ..Default::default()
        };
        let dir = std::env::temp_dir().join(format!("openvln-cma-nan-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let e = train_cma(
            &data,
            &ActionScale::default(),
            &config,
            &dir,
            &mut |_, _| {},
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("cma") && e.contains("epoch ") && e.contains("window ") && e.contains('`'),
            "{e}"
        );
        assert!(
            !dir.join(checkpoint::WEIGHTS).exists() && !dir.join(checkpoint::SIDECAR).exists(),
            "no checkpoint"
        );
        let csv = std::fs::read_to_string(dir.join("curves.csv")).unwrap();
        assert!(
            !csv.to_lowercase().contains("nan") && !csv.contains("inf"),
            "{csv}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
