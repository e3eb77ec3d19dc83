//! The stages as runs: each reads episodes and checkpoints, writes a checkpoint directory with
//! `curves.csv` and `summary.json`. The CLI's `openvln train ...` calls these.
//!
//! Each run first checks its config section against the documented ranges (also for configs
//! built in code), and stops with [`LearnError::NonFinite`] at the first non-finite loss,
//! gradient or parameter (see [`crate::guard`]): no checkpoint is then written.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use openvln_benchmark::eval::evaluate;
use openvln_benchmark::policy::PolicyFactory;
use openvln_measures::SummaryTable;
use openvln_nn::default_device;
use openvln_nn::optim::Adam;
use openvln_nn::policy::PolicyModel;
use openvln_schemas::EpisodeSpec;
use openvln_world::config::SimConfig;
use rand::SeedableRng;
use rand::seq::IndexedRandom;
use serde::Serialize;

use crate::LearnError;
use crate::cma::{CmaTrainConfig, train_cma};
use crate::config::check_section;
use crate::curves::CurveWriter;
use crate::diagnostics::{RolloutView, rollout_diagnostics};
use crate::instructions::InstructionBank;
use crate::learned::{LearnedFactory, policy_row};
use crate::ppo::{RlConfig, UpdateStep, rl_columns, update};
use crate::rollout::{RolloutModels, collect_rollouts};
use crate::samples::{Learner, Trajectory, action_scale, collect};
use crate::sft::{SFT_COLUMNS, SftConfig, fit, split_validation};
use crate::value::{VALUE_COLUMNS, ValueModel, ValueTrainConfig, train_value};
use crate::verifier::{ExpertReferences, expert_references};

/// Reports progress: (what, done, total).
pub type Progress<'a> = &'a (dyn Fn(&str, u64, u64) + Sync);

/// The episodes and instruction features a run trains on.
pub struct RunData {
    pub sim: SimConfig,
    /// Training episodes (the 25% partition, or the full training split for CMA).
    pub train: Vec<EpisodeSpec>,
    /// Validation slice for RL (training-split episodes outside the partition).
    pub validation: Vec<EpisodeSpec>,
    pub bank: Arc<InstructionBank>,
}

/// Validation slice: training-split episodes outside the partition, first `n` by id order.
fn validation_slice(
    train: Vec<EpisodeSpec>,
    partition: &[EpisodeSpec],
    n: usize,
) -> Vec<EpisodeSpec> {
    let used: std::collections::HashSet<&str> = partition.iter().map(|e| e.id.as_str()).collect();
    let mut rest: Vec<EpisodeSpec> = train
        .into_iter()
        .filter(|e| !used.contains(e.id.as_str()))
        .collect();
    rest.sort_by(|a, b| a.id.cmp(&b.id));
    rest.truncate(n);
    rest
}

impl RunData {
    /// The episodes of the dataset in `data` (written by `openvln dataset generate`): the 25%
    /// partition and `validation_episodes` of the rest of the training split, or with
    /// `full_train` the whole training split; with the instructions' MiniLM features (cached in
    /// the dataset's embeddings directory). The trainer, the verifier and the in-process stages
    /// read their episodes through here, so they agree on them.
    pub fn load(
        data: &Path,
        sim: SimConfig,
        full_train: bool,
        validation_episodes: usize,
        model_dir: Option<&Path>,
    ) -> Result<Self, LearnError> {
        use openvln_benchmark::store::{DatasetDir, EMBEDDINGS_DIR};
        let store = |e: openvln_benchmark::store::StoreError| LearnError::Data(e.to_string());
        let dataset = DatasetDir::open(data).map_err(store)?;
        let all = dataset
            .read("train", &sim, "the dataset has no training split")
            .map_err(store)?;
        let (train, validation) = if full_train {
            (all, Vec::new())
        } else {
            let hint = format!(
                "generate the dataset with `--fraction 0.25`: `openvln dataset generate --out {} --fraction 0.25`",
                data.display()
            );
            let part = dataset.read("train_25pct", &sim, &hint).map_err(store)?;
            let validation = validation_slice(all, &part, validation_episodes);
            (part, validation)
        };
        let texts: Vec<&str> = train
            .iter()
            .chain(&validation)
            .map(|e| e.instruction.as_str())
            .collect();
        let bank = InstructionBank::encode(&texts, model_dir, &data.join(EMBEDDINGS_DIR))
            .map_err(|e| LearnError::Data(format!("encoding the instructions: {e}")))?;
        Ok(Self {
            sim,
            train,
            validation,
            bank: Arc::new(bank),
        })
    }
}

fn write_summary(out: &Path, summary: &impl Serialize) -> Result<(), LearnError> {
    let p = out.join("summary.json");
    std::fs::create_dir_all(out).map_err(LearnError::io(out))?;
    std::fs::write(
        &p,
        serde_json::to_string_pretty(summary).expect("summaries serialise"),
    )
    .map_err(LearnError::io(&p))
}

/// The expert flights of `data.train` at `level` (what SFT, the value model and the verifier learn from).
pub fn expert_trajectories(
    data: &RunData,
    level: openvln_schemas::AssistanceLevel,
    seed: u64,
    progress: Progress,
) -> Result<Vec<Trajectory>, LearnError> {
    let done = std::sync::atomic::AtomicU64::new(0);
    let total = data.train.len() as u64;
    collect(
        &data.sim,
        &data.train,
        &data.bank,
        level,
        None,
        seed,
        &|| {
            progress(
                "expert flights",
                done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1,
                total,
            )
        },
    )
}

#[derive(Debug, Serialize)]
pub struct SftSummary {
    pub trajectories: usize,
    pub steps: usize,
    pub fits: Vec<crate::sft::FitReport>,
    pub collect_seconds: f64,
    pub train_seconds: f64,
}

/// Stage 1: SFT with optional DAgger rounds; writes the policy checkpoint to `out`.
pub fn run_sft(
    data: &RunData,
    config: &SftConfig,
    out: &Path,
    progress: Progress,
) -> Result<SftSummary, LearnError> {
    check_section("sft", |c| config.check(c))?;
    let t0 = Instant::now();
    let scale = action_scale(&data.sim.episode);
    let trajs = expert_trajectories(data, config.level, config.seed, progress)?;
    let mut collect_seconds = t0.elapsed().as_secs_f64();
    let (mut train, validation) = split_validation(trajs, config.validation_fraction, config.seed);
    let device = default_device();
    let model = PolicyModel::new(config.model, config.seed, &device)?;
    let mut adam = Adam::new(&model.varmap, config.adam)?;
    let mut curves = CurveWriter::create(&out.join("curves.csv"), &SFT_COLUMNS)?;
    let t1 = Instant::now();
    let total = (config.epochs + config.dagger_rounds * config.dagger_epochs) as u64;
    let mut on_epoch = |e: usize, _loss: f64| progress("sft epochs", e as u64, total);
    let mut fits = vec![fit(
        &model,
        &mut adam,
        &train,
        &validation,
        &scale,
        config,
        config.epochs,
        &mut curves,
        0,
        &mut on_epoch,
    )?];
    let mut offset = config.epochs;
    for round in 0..config.dagger_rounds {
        let tc = Instant::now();
        let learner = |obs: &_, ins: &_, _seed: u64| Ok(policy_row(&model, obs, ins)?.0.mode());
        let learner: &Learner = &learner;
        let episodes: Vec<EpisodeSpec> = train.iter().map(|t| t.spec.clone()).collect();
        let extra = collect(
            &data.sim,
            &episodes,
            &data.bank,
            config.level,
            Some((learner, config.dagger_beta)),
            config.seed + 1 + round as u64,
            &|| {},
        )?;
        collect_seconds += tc.elapsed().as_secs_f64();
        train.extend(extra);
        fits.push(fit(
            &model,
            &mut adam,
            &train,
            &validation,
            &scale,
            config,
            config.dagger_epochs,
            &mut curves,
            offset,
            &mut on_epoch,
        )?);
        offset += config.dagger_epochs;
    }
    let train_seconds =
        t1.elapsed().as_secs_f64() - (collect_seconds - (t1 - t0).as_secs_f64()).max(0.0);
    let info = serde_json::json!({
        "stage": "sft", "seed": config.seed, "episodes": data.train.len(), "dagger_rounds": config.dagger_rounds, "action_scale": scale,
    });
    model.save(out, adam.steps(), info, Some(&adam))?;
    let summary = SftSummary {
        trajectories: train.len() + validation.len(),
        steps: train.iter().map(|t| t.steps.len()).sum(),
        fits,
        collect_seconds,
        train_seconds,
    };
    write_summary(out, &summary)?;
    Ok(summary)
}

#[derive(Debug, Serialize)]
pub struct ValueSummary {
    pub trajectories: usize,
    pub quality: crate::value::ValueQuality,
    pub seconds: f64,
}

/// Stage 2: the value model on the frozen features of the policy in `encoder_dir`.
pub fn run_value(
    data: &RunData,
    encoder_dir: &Path,
    config: &ValueTrainConfig,
    level: openvln_schemas::AssistanceLevel,
    out: &Path,
    progress: Progress,
) -> Result<ValueSummary, LearnError> {
    check_section("value", |c| config.check(c))?;
    let t0 = Instant::now();
    let (encoder, _) = PolicyModel::load(encoder_dir, &default_device())?;
    let trajs = expert_trajectories(data, level, config.seed, progress)?;
    let n = trajs.len();
    let (train, validation) = split_validation(trajs, config.validation_fraction, config.seed);
    let mut curves = CurveWriter::create(&out.join("curves.csv"), &VALUE_COLUMNS)?;
    let total = config.epochs as u64;
    let encoder_abs = std::fs::canonicalize(encoder_dir).map_err(LearnError::io(encoder_dir))?;
    let (model, adam, quality) = train_value(
        &encoder,
        &encoder_abs,
        &train,
        &validation,
        config,
        &mut curves,
        &mut |e, _| progress("value epochs", e as u64, total),
    )?;
    model.save(
        out,
        &adam,
        serde_json::json!({"stage": "value", "seed": config.seed}),
    )?;
    let summary = ValueSummary {
        trajectories: n,
        quality,
        seconds: t0.elapsed().as_secs_f64(),
    };
    write_summary(out, &summary)?;
    Ok(summary)
}

#[derive(Debug, Serialize)]
pub struct RlSummary {
    pub iterations: usize,
    /// The checkpoint's iteration this run resumed after, if it resumed.
    pub resumed_from: Option<usize>,
    pub env_steps: usize,
    pub env_steps_per_second: f64,
    pub rollout_seconds: f64,
    pub update_seconds: f64,
    /// Summed over all rollouts (per worker thread, so it can exceed `rollout_seconds`).
    pub rollout_timing: crate::rollout::RolloutTiming,
    /// Asynchronous runs: rollouts (and their steps) flown but dropped as older than
    /// `rl.max_staleness`; not in `env_steps`, which counts what was learned from.
    pub dropped_rollouts: usize,
    pub dropped_steps: usize,
    pub validation_sr: Vec<(usize, f64)>,
    pub seconds: f64,
}

/// Validation SR and SPL of a policy (deterministic) on the validation slice.
pub fn validate(
    data: &RunData,
    policy: &PolicyModel,
    level: openvln_schemas::AssistanceLevel,
) -> Result<(f64, f64), LearnError> {
    if data.validation.is_empty() {
        return Err(LearnError::Data(
            "validation: the validation slice is empty".into(),
        ));
    }
    let factory = LearnedFactory::from_model(
        "validation",
        policy.duplicate()?,
        Arc::clone(&data.bank),
        action_scale(&data.sim.episode),
    );
    let results = evaluate(
        &data.sim,
        &data.validation,
        &factory as &dyn PolicyFactory,
        level,
        0,
        &|_| Ok(()),
    )
    .into_result()
    .map_err(|e| LearnError::Data(format!("validation: {e}")))?;
    // A policy that cannot act is broken, not merely unsuccessful.
    if let Some(r) = results.iter().find(|r| r.error.is_some()) {
        return Err(LearnError::Data(format!(
            "validation episode {}: {}",
            r.episode_id,
            r.error.as_deref().unwrap_or_default()
        )));
    }
    let metrics: Vec<_> = results.iter().map(|r| r.metrics).collect();
    let table = SummaryTable::from_metrics(&metrics);
    // The slice is not empty, so both means exist.
    Ok((
        table.full.success_rate_pct.unwrap_or_default(),
        table.full.spl_pct.unwrap_or_default(),
    ))
}

/// One iteration's episodes, as a [`Collector`] flies them.
pub struct RolloutBatch<'a> {
    /// 1-based: the iteration it is flown for (asynchronous runs that drop batches number
    /// them on, past the iterations).
    pub iteration: usize,
    /// The weights version that flies it (see [`Collector::publish`]): the iteration, or in
    /// asynchronous mode an earlier one (see [`crate::ahead`]).
    pub version: u64,
    pub episodes: &'a [EpisodeSpec],
    pub level: openvln_schemas::AssistanceLevel,
    pub max_steps: usize,
    /// Rollout `k` is seeded `episode_seed(id, seed ^ k)`.
    pub seed: u64,
}

/// Where RL rollouts are flown: in this process ([`LocalCollector`]) or by simulator workers
/// through the policy, value and verifier services (the trainer service). The run's loop, its
/// updates, checkpoints and curves are the same either way. Asynchronous runs publish and
/// collect on a thread of their own ([`crate::ahead`]) while the loop reports curves.
pub trait Collector: Sync {
    /// The policy to fly from now on, as weights version `version` (called before the first
    /// collection with a new version).
    fn publish(&self, _version: u64, _policy: &PolicyModel) -> Result<(), LearnError> {
        Ok(())
    }
    /// Flies `batch` with the published policy (in-process: `policy`, a copy of it); the
    /// rollouts in input order.
    fn collect(
        &self,
        policy: &PolicyModel,
        batch: &RolloutBatch,
    ) -> Result<Vec<crate::rollout::Rollout>, LearnError>;
    /// One row of the curves, as written to `curves.csv` (plus steps/s, which the file leaves
    /// out so that runs compare bit for bit).
    fn curves(&self, _iteration: usize, _row: &[(&str, f64)]) {}
}

/// Flies rollouts in this process: the frozen encoder, value model and expert references live
/// here.
pub struct LocalCollector<'a> {
    pub data: &'a RunData,
    pub reference: &'a PolicyModel,
    pub value: &'a ValueModel,
    pub experts: &'a ExpertReferences,
    pub config: &'a RlConfig,
}

impl Collector for LocalCollector<'_> {
    fn collect(
        &self,
        policy: &PolicyModel,
        batch: &RolloutBatch,
    ) -> Result<Vec<crate::rollout::Rollout>, LearnError> {
        let models = RolloutModels {
            policy,
            reference: self.reference,
            value: self.value,
            experts: self.experts,
            rewards: self.config.rewards,
            scale: action_scale(&self.data.sim.episode),
            gamma: self.config.gamma,
        };
        collect_rollouts(
            &self.data.sim,
            &models,
            batch.episodes,
            &self.data.bank,
            batch.level,
            batch.max_steps,
            batch.seed,
        )
    }
}

/// The start policy of RL (the SFT policy, with the configured exploration noise) and pi_ref.
pub fn rl_start(
    sft_dir: &Path,
    config: &RlConfig,
) -> Result<(PolicyModel, PolicyModel), LearnError> {
    let (policy, _) = PolicyModel::load(sft_dir, &default_device())?;
    if let Some(s) = config.exploration_log_std {
        policy.set_log_std(s)?;
    }
    let reference = policy.duplicate()?;
    Ok((policy, reference))
}

/// Loads the value model of `value_dir` and checks it reads the SFT policy's features.
pub fn rl_value(sft_dir: &Path, value_dir: &Path) -> Result<ValueModel, LearnError> {
    let value = ValueModel::load(value_dir, &default_device())?;
    let sft_abs = std::fs::canonicalize(sft_dir).map_err(LearnError::io(sft_dir))?;
    if value.encoder_dir != sft_abs {
        return Err(LearnError::Data(format!(
            "value model {} was trained on the features of {}, not of {}",
            value_dir.display(),
            value.encoder_dir.display(),
            sft_abs.display()
        )));
    }
    Ok(value)
}

/// The expert references of the RL training episodes (what the verifier compares with).
pub fn rl_experts(
    data: &RunData,
    reference: &PolicyModel,
    config: &RlConfig,
    progress: Progress,
) -> Result<ExpertReferences, LearnError> {
    let trajs = expert_trajectories(data, config.level, config.seed, progress)?;
    expert_references(reference, &trajs)
}

/// Stage 4: PPO + KL fine-tuning of the SFT policy in `sft_dir` with the value model in
/// `value_dir`, flown in this process. With `resume`, continues from the last checkpoint under
/// `out` (see [`crate::resume`]).
pub fn run_rl(
    data: &RunData,
    sft_dir: &Path,
    value_dir: &Path,
    config: &RlConfig,
    out: &Path,
    resume: bool,
    progress: Progress,
) -> Result<RlSummary, LearnError> {
    check_section("rl", |c| config.check(c))?;
    let (_, reference) = rl_start(sft_dir, config)?;
    let value = rl_value(sft_dir, value_dir)?;
    let experts = rl_experts(data, &reference, config, progress)?;
    let collector = LocalCollector {
        data,
        reference: &reference,
        value: &value,
        experts: &experts,
        config,
    };
    let info = serde_json::json!({"value": value_dir.display().to_string()});
    train_rl(
        data, sft_dir, config, out, resume, info, &collector, progress,
    )
}

/// Iteration `it`'s batch of `episodes`, flown with weights `version`.
fn rl_batch<'e>(
    config: &RlConfig,
    it: usize,
    episodes: &'e [EpisodeSpec],
    version: u64,
) -> RolloutBatch<'e> {
    RolloutBatch {
        iteration: it,
        version,
        episodes,
        level: config.level,
        max_steps: config.max_steps,
        seed: config.seed.wrapping_mul(1000).wrapping_add(it as u64),
    }
}

/// The RL loop (CleanRL's shape: sample episodes, collect, update, log), shared by the in-process
/// run and the trainer service; `collector` decides where the episodes fly.
#[allow(clippy::too_many_arguments)]
pub fn train_rl(
    data: &RunData,
    sft_dir: &Path,
    config: &RlConfig,
    out: &Path,
    resume: bool,
    info: serde_json::Value,
    collector: &dyn Collector,
    progress: Progress,
) -> Result<RlSummary, LearnError> {
    check_section("rl", |c| config.check(c))?;
    let t0 = Instant::now();
    let (start, reference) = rl_start(sft_dir, config)?;
    let checkpoints = out.join(crate::resume::CHECKPOINTS);
    if resume && config.asynchronous {
        return Err(LearnError::Data(
            "rl.asynchronous runs write no intermediate checkpoints (the batch in flight at a checkpoint was flown with the weights before its update), so they cannot --resume; run synchronously to resume".into(),
        ));
    }
    let resumed = if resume {
        let r = crate::resume::load_latest(out, &start, config)?;
        if r.is_none() {
            tracing::info!(
                "{}: no checkpoint to resume from; starting from the SFT policy",
                out.display()
            );
        }
        r
    } else {
        // An interrupted run's checkpoints are never thrown away by accident.
        let latest = checkpoints.join(crate::resume::LATEST);
        if latest.exists() {
            return Err(LearnError::Data(format!(
                "{} holds the checkpoints of an unfinished run ({} names {}): pass --resume to continue it, or remove {} to start over",
                out.display(),
                latest.display(),
                std::fs::read_to_string(&latest).unwrap_or_default().trim(),
                checkpoints.display()
            )));
        }
        if checkpoints.exists() {
            std::fs::remove_dir_all(&checkpoints).map_err(LearnError::io(&checkpoints))?;
        }
        None
    };
    let curves_path = out.join("curves.csv");
    let (policy, mut adam, mut rng, first, mut env_steps, mut val, mut curves, mut returns) =
        match resumed {
            Some(r) => {
                tracing::info!(
                    "resuming from {} (iteration {} done)",
                    r.dir.display(),
                    r.state.iteration
                );
                let rng = r.state.rng().map_err(LearnError::Data)?;
                let curves = CurveWriter::restore(&curves_path, &rl_columns(), &r.state.curves)?;
                (
                    r.policy,
                    r.adam,
                    rng,
                    r.state.iteration + 1,
                    r.state.env_steps,
                    r.state.validation_sr,
                    curves,
                    r.state.returns,
                )
            }
            None => {
                let adam = Adam::new(&start.varmap, config.adam)?;
                let curves = CurveWriter::create(&curves_path, &rl_columns())?;
                (
                    start,
                    adam,
                    rand_chacha::ChaCha8Rng::seed_from_u64(config.seed),
                    1,
                    0,
                    Vec::new(),
                    curves,
                    crate::ppo::ReturnMoments::default(),
                )
            }
        };
    let resumed_from = (first > 1).then_some(first - 1);
    let scale = action_scale(&data.sim.episode);
    let (mut rollout_s, mut update_s) = (0.0, 0.0);
    let (mut dropped_rollouts, mut dropped_steps) = (0, 0);
    // Where each training episode's target is, for the STOP rate by distance in the curves.
    let targets: std::collections::HashMap<&str, [f64; 3]> = data
        .train
        .iter()
        .map(|e| (e.id.as_str(), e.target.position))
        .collect();
    let mut timing = crate::rollout::RolloutTiming::default();
    // Without validation episodes nothing is measured (no empty or NaN rows).
    let validating = config.eval_every > 0 && !data.validation.is_empty();
    if validating && first == 1 {
        let (sr0, spl0) = validate(data, &policy, config.level)?;
        let row = [("val_sr", sr0), ("val_spl", spl0)];
        curves.row(0, &row)?;
        collector.curves(0, &row);
        val.push((0, sr0));
    }
    let ckpt_info = |it: usize| {
        let mut i = info.clone();
        i["stage"] = "rl".into();
        i["seed"] = config.seed.into();
        i["sft"] = sft_dir.display().to_string().into();
        i["r_level"] = config.rewards.r_level.into();
        i["objective"] = serde_json::to_value(config.objective).expect("serialises");
        i["action_scale"] = serde_json::to_value(scale).expect("serialises");
        i["iteration"] = it.into();
        i
    };
    let choose = |rng: &mut rand_chacha::ChaCha8Rng| -> Vec<EpisodeSpec> {
        data.train
            .choose_multiple(rng, config.episodes_per_iteration)
            .cloned()
            .collect()
    };
    std::thread::scope(|scope| -> Result<(), LearnError> {
        // Asynchronous: batches fly on a thread of their own, drawing the episodes in the same
        // order as the synchronous loop (the run is not resumable, so `rng` is not saved).
        let mut ahead = if config.asynchronous {
            let mut draw_rng = rng.clone();
            Some(crate::ahead::Ahead::start(
                scope,
                collector,
                config.async_depth,
                config.max_staleness,
                first as u64,
                &policy,
                move || choose(&mut draw_rng),
                move |b, episodes, version| rl_batch(config, first + b, episodes, version),
            )?)
        } else {
            None
        };
        for it in first..=config.iterations {
            let tr = Instant::now();
            let (rollouts, async_stats) = match &mut ahead {
                Some(a) => {
                    let next = a.next(it as u64, it == config.iterations)?;
                    dropped_rollouts += next.dropped_rollouts;
                    dropped_steps += next.dropped_steps;
                    (
                        next.flown.rollouts,
                        Some((next.staleness, next.dropped_rollouts)),
                    )
                }
                None => {
                    let episodes = choose(&mut rng);
                    collector.publish(it as u64, &policy)?;
                    let batch = rl_batch(config, it, &episodes, it as u64);
                    (collector.collect(&policy, &batch)?, None)
                }
            };
            let rollout_it = tr.elapsed().as_secs_f64();
            rollout_s += rollout_it;
            for r in &rollouts {
                timing.simulation += r.timing.simulation;
                timing.features += r.timing.features;
                timing.inference += r.timing.inference;
                timing.total += r.timing.total;
            }
            let tu = Instant::now();
            let reward_scale = if config.scale_returns {
                returns.observe(&rollouts, config.gamma);
                returns.scale()
            } else {
                1.0
            };
            let step = UpdateStep {
                critic_only: it <= config.critic_warmup_iterations,
                seed: config.seed + it as u64,
                reward_scale,
            };
            let stats = update(&policy, &reference, &mut adam, &rollouts, config, step)
                .map_err(|e| e.within("iteration", it))?;
            if let (Some(a), true) = (&ahead, it < config.iterations) {
                a.updated(it as u64 + 1, &policy)?;
            }
            update_s += tu.elapsed().as_secs_f64();
            let steps: usize = rollouts.iter().map(|r| r.steps.len()).sum();
            env_steps += steps;
            let per_episode = |f: &dyn Fn(&crate::rollout::RolloutStep) -> f64| {
                rollouts
                    .iter()
                    .map(|r| r.steps.iter().map(f).sum::<f64>())
                    .sum::<f64>()
                    / rollouts.len() as f64
            };
            let sr = 100.0 * rollouts.iter().filter(|r| r.result.metrics.success).count() as f64
                / rollouts.len() as f64;
            let mut row = vec![
                ("reward", per_episode(&|s| s.reward)),
                ("reward_verifier", per_episode(&|s| s.terms.verifier)),
                ("reward_value", per_episode(&|s| s.terms.value)),
                ("reward_success", per_episode(&|s| s.terms.success)),
                ("reward_collision", per_episode(&|s| s.terms.collision)),
                ("reward_miss", per_episode(&|s| s.terms.miss)),
                ("reward_progress", per_episode(&|s| s.terms.progress)),
                ("episode_length", steps as f64 / rollouts.len() as f64),
                ("train_sr", sr),
            ];
            let views: Vec<RolloutView> = rollouts
                .iter()
                .map(|r| RolloutView {
                    result: &r.result,
                    target: targets
                        .get(r.result.episode_id.as_str())
                        .copied()
                        .unwrap_or_default(),
                    steps: r.steps.iter().map(|s| (s.reward, s.sample.stop)).collect(),
                })
                .collect();
            row.extend(rollout_diagnostics(
                &views,
                data.sim.measures.success_radius_m,
            ));
            row.extend([
                ("policy_loss", stats.policy_loss),
                ("kl", stats.kl_ref),
                ("approx_kl", stats.approx_kl),
                ("clip_fraction", stats.clip_fraction),
                ("entropy", stats.entropy),
                ("value_loss", stats.value_loss),
                ("grad_norm", stats.grad_norm),
                ("actor_grad_norm", stats.actor_grad_norm),
                ("critic_grad_norm", stats.critic_grad_norm),
                ("advantage_std", stats.advantage_std),
                ("return_scale", reward_scale),
            ]);
            if validating && (it % config.eval_every == 0 || it == config.iterations) {
                let (sr, spl) = validate(data, &policy, config.level)?;
                row.extend([("val_sr", sr), ("val_spl", spl)]);
                val.push((it, sr));
            }
            let wall = match async_stats {
                // Collection overlaps the update: the iteration's whole time.
                Some((staleness, dropped)) => {
                    row.extend([
                        ("staleness", staleness as f64),
                        ("dropped_rollouts", dropped as f64),
                    ]);
                    tr.elapsed().as_secs_f64()
                }
                None => rollout_it,
            };
            curves.row(it as u64, &row)?;
            row.push(("steps_per_second", steps as f64 / wall.max(1e-9)));
            collector.curves(it, &row);
            if !config.asynchronous && it % config.checkpoint_every == 0 && it < config.iterations {
                let (rng_seed, rng_stream, rng_word_pos) =
                    crate::resume::TrainerState::rng_fields(&rng);
                let state = crate::resume::TrainerState {
                    version: crate::resume::STATE_VERSION,
                    iteration: it,
                    rng_seed,
                    rng_stream,
                    rng_word_pos,
                    env_steps,
                    validation_sr: val.clone(),
                    curves: curves.text().to_string(),
                    returns,
                    config: serde_json::to_value(config).expect("configs serialise"),
                };
                crate::resume::save(out, &policy, &adam, ckpt_info(it), &state)?;
            }
            progress("rl iterations", it as u64, config.iterations as u64);
        }
        Ok(())
    })?;
    policy.save(out, adam.steps(), ckpt_info(config.iterations), Some(&adam))?;
    // The finished run's checkpoint is OUT itself; the intermediate ones have served.
    if checkpoints.exists() {
        std::fs::remove_dir_all(&checkpoints).map_err(LearnError::io(&checkpoints))?;
    }
    let summary = RlSummary {
        iterations: config.iterations,
        resumed_from,
        env_steps,
        env_steps_per_second: env_steps as f64 / (rollout_s + update_s),
        rollout_seconds: rollout_s,
        update_seconds: update_s,
        rollout_timing: timing,
        dropped_rollouts,
        dropped_steps,
        validation_sr: val,
        seconds: t0.elapsed().as_secs_f64(),
    };
    write_summary(out, &summary)?;
    Ok(summary)
}

/// The CMA baseline: imitation on every training episode given in `data.train`.
pub fn run_cma(
    data: &RunData,
    config: &CmaTrainConfig,
    out: &Path,
    progress: Progress,
) -> Result<serde_json::Value, LearnError> {
    check_section("cma", |c| config.check(c))?;
    let t0 = Instant::now();
    let trajs = expert_trajectories(
        data,
        openvln_schemas::AssistanceLevel::L1,
        config.seed,
        progress,
    )?;
    let collect_seconds = t0.elapsed().as_secs_f64();
    let total = config.epochs as u64;
    let report = train_cma(
        &trajs,
        &action_scale(&data.sim.episode),
        config,
        out,
        &mut |e, _| progress("cma epochs", e as u64, total),
    )?;
    let summary = serde_json::json!({"trajectories": trajs.len(), "collect_seconds": collect_seconds, "report": report, "seconds": t0.elapsed().as_secs_f64()});
    write_summary(out, &summary)?;
    Ok(summary)
}
