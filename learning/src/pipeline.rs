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
use crate::instructions::InstructionBank;
use crate::learned::{LearnedFactory, policy_row};
use crate::ppo::{RL_COLUMNS, RlConfig, update};
use crate::rollout::{RolloutModels, collect_rollouts, expert_references};
use crate::samples::{Learner, Trajectory, action_scale, collect};
use crate::sft::{SFT_COLUMNS, SftConfig, fit, split_validation};
use crate::value::{VALUE_COLUMNS, ValueModel, ValueTrainConfig, train_value};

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

fn write_summary(out: &Path, summary: &impl Serialize) -> Result<(), LearnError> {
    let p = out.join("summary.json");
    std::fs::create_dir_all(out).map_err(LearnError::io(out))?;
    std::fs::write(
        &p,
        serde_json::to_string_pretty(summary).expect("summaries serialise"),
    )
    .map_err(LearnError::io(&p))
}

fn expert_trajectories(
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
    pub env_steps: usize,
    pub env_steps_per_second: f64,
    pub rollout_seconds: f64,
    pub update_seconds: f64,
    /// Summed over all rollouts (per worker thread, so it can exceed `rollout_seconds`).
    pub rollout_timing: crate::rollout::RolloutTiming,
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

/// Stage 4: PPO + KL fine-tuning of the SFT policy in `sft_dir` with the value model in `value_dir`.
pub fn run_rl(
    data: &RunData,
    sft_dir: &Path,
    value_dir: &Path,
    config: &RlConfig,
    out: &Path,
    progress: Progress,
) -> Result<RlSummary, LearnError> {
    check_section("rl", |c| config.check(c))?;
    let t0 = Instant::now();
    let device = default_device();
    let (policy, _) = PolicyModel::load(sft_dir, &device)?;
    if let Some(s) = config.exploration_log_std {
        policy.set_log_std(s)?;
    }
    let reference = policy.duplicate()?;
    let value = ValueModel::load(value_dir, &device)?;
    let sft_abs = std::fs::canonicalize(sft_dir).map_err(LearnError::io(sft_dir))?;
    if value.encoder_dir != sft_abs {
        return Err(LearnError::Data(format!(
            "value model {} was trained on the features of {}, not of {}",
            value_dir.display(),
            value.encoder_dir.display(),
            sft_abs.display()
        )));
    }
    let trajs = expert_trajectories(data, config.level, config.seed, progress)?;
    let experts = expert_references(&reference, &trajs)?;
    let mut adam = Adam::new(&policy.varmap, config.adam)?;
    let mut curves = CurveWriter::create(&out.join("curves.csv"), &RL_COLUMNS)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed);
    let scale = action_scale(&data.sim.episode);
    let (mut env_steps, mut rollout_s, mut update_s, mut val) = (0usize, 0.0, 0.0, Vec::new());
    let mut timing = crate::rollout::RolloutTiming::default();
    // Without validation episodes nothing is measured (no empty or NaN rows).
    let validating = config.eval_every > 0 && !data.validation.is_empty();
    if validating {
        let (sr0, spl0) = validate(data, &policy, config.level)?;
        curves.row(0, &[("val_sr", sr0), ("val_spl", spl0)])?;
        val.push((0, sr0));
    }
    for it in 1..=config.iterations {
        let episodes: Vec<EpisodeSpec> = data
            .train
            .choose_multiple(&mut rng, config.episodes_per_iteration)
            .cloned()
            .collect();
        let tr = Instant::now();
        let models = RolloutModels {
            policy: &policy,
            reference: &reference,
            value: &value,
            experts: &experts,
            rewards: config.rewards,
            scale,
            gamma: config.gamma,
        };
        let rollouts = collect_rollouts(
            &data.sim,
            &models,
            &episodes,
            &data.bank,
            config.level,
            config.max_steps,
            config.seed.wrapping_mul(1000).wrapping_add(it as u64),
        )?;
        rollout_s += tr.elapsed().as_secs_f64();
        for r in &rollouts {
            timing.simulation += r.timing.simulation;
            timing.features += r.timing.features;
            timing.inference += r.timing.inference;
            timing.total += r.timing.total;
        }
        let tu = Instant::now();
        let critic_only = it <= config.critic_warmup_iterations;
        let stats = update(
            &policy,
            &reference,
            &mut adam,
            &rollouts,
            config,
            critic_only,
            config.seed + it as u64,
        )
        .map_err(|e| e.within("iteration", it))?;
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
            ("episode_length", steps as f64 / rollouts.len() as f64),
            ("train_sr", sr),
            ("policy_loss", stats.policy_loss),
            ("kl", stats.kl_ref),
            ("approx_kl", stats.approx_kl),
            ("clip_fraction", stats.clip_fraction),
            ("entropy", stats.entropy),
            ("value_loss", stats.value_loss),
            ("grad_norm", stats.grad_norm),
        ];
        if validating && (it % config.eval_every == 0 || it == config.iterations) {
            let (sr, spl) = validate(data, &policy, config.level)?;
            row.extend([("val_sr", sr), ("val_spl", spl)]);
            val.push((it, sr));
        }
        curves.row(it as u64, &row)?;
        progress("rl iterations", it as u64, config.iterations as u64);
    }
    let info = serde_json::json!({
        "stage": "rl", "seed": config.seed, "sft": sft_dir.display().to_string(), "value": value_dir.display().to_string(),
        "r_level": config.rewards.r_level, "objective": config.objective, "action_scale": scale,
    });
    policy.save(out, adam.steps(), info, Some(&adam))?;
    let summary = RlSummary {
        iterations: config.iterations,
        env_steps,
        env_steps_per_second: env_steps as f64 / (rollout_s + update_s),
        rollout_seconds: rollout_s,
        update_seconds: update_s,
        rollout_timing: timing,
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
