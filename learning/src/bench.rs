//! `openvln bench learn`: SFT samples per second, RL environment steps per second (simulation +
//! inference + update) and policy inference latency at batch 1 and 32, on 1 thread and on all
//! cores, plus where an RL step's time goes.

use std::time::Instant;

use candle_core::Device;
use openvln_nn::features::Batch;
use openvln_nn::optim::Adam;
use openvln_nn::policy::PolicyModel;
use openvln_schemas::AssistanceLevel;
use openvln_world::bench::{BenchRow, pool};
use openvln_world::camera::CameraBackend;
use openvln_world::config::SimConfig;

use crate::LearnError;
use crate::curves::CurveWriter;
use crate::instructions::InstructionBank;
use crate::ppo::{RlConfig, UpdateStep, update};
use crate::rollout::{RolloutModels, collect_rollouts};
use crate::samples::{action_scale, collect};
use crate::sft::{SFT_COLUMNS, SftConfig, fit};
use crate::synthetic::{scripted_specs, synthetic_trajectories};
use crate::value::ValueModel;
use crate::verifier::expert_references;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

pub fn run(mut progress: impl FnMut(&str)) -> Result<Vec<BenchRow>, LearnError> {
    let device = Device::Cpu;
    let sim = SimConfig::default();
    let all = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads: Vec<usize> = if all > 1 { vec![1, all] } else { vec![1] };
    let mut rows = Vec::new();
    let policy = PolicyModel::new(Default::default(), 0, &device)?;

    // Inference latency.
    let trajs = synthetic_trajectories(4, 8, 0);
    for &t in &threads {
        for b in [1usize, 32] {
            progress(&format!("inference, batch {b}, {t} thread(s)"));
            let items: Vec<_> = trajs
                .iter()
                .flat_map(|tr| {
                    tr.steps
                        .iter()
                        .map(move |s| (&s.obs, tr.instruction.as_ref()))
                })
                .take(b)
                .collect();
            let batch = Batch::new(&items, &device)?;
            let times = pool(t).install(|| -> Result<Vec<f64>, LearnError> {
                (0..40)
                    .map(|_| {
                        let s = Instant::now();
                        policy.net.forward(&batch)?.dist.rows()?;
                        Ok(s.elapsed().as_secs_f64() * 1e3)
                    })
                    .collect()
            })?;
            rows.push(BenchRow {
                what: format!("policy inference latency, batch {b}"),
                threads: t,
                value: median(times),
                unit: "ms",
            });
        }
    }

    // SFT training throughput on synthetic steps (same shapes as real ones).
    let trajs = synthetic_trajectories(16, 16, 1);
    for &t in &threads {
        progress(&format!("SFT, {t} thread(s)"));
        let config = SftConfig::default();
        let model = PolicyModel::new(config.model, 0, &device)?;
        let mut adam = Adam::new(&model.varmap, config.adam)?;
        let dir = std::env::temp_dir().join(format!("openvln-bench-{}", std::process::id()));
        let mut curves = CurveWriter::create(&dir.join("curves.csv"), &SFT_COLUMNS)?;
        let scale = action_scale(&sim.episode);
        let r = pool(t).install(|| {
            fit(
                &model,
                &mut adam,
                &trajs,
                &[],
                &scale,
                &config,
                2,
                &mut curves,
                0,
                &mut |_, _| {},
            )
        })?;
        rows.push(BenchRow {
            what: "SFT samples (batch 64, forward + backward + Adam)".into(),
            threads: t,
            value: r.samples_per_second,
            unit: "samples/s",
        });
    }

    // RL: rollouts (simulation + inference) and the PPO update, then the split of a step's time.
    let specs = scripted_specs(&sim, 8)?;
    let texts: Vec<&str> = specs.iter().map(|e| e.instruction.as_str()).collect();
    let bank = InstructionBank::hashed(&texts);
    progress("expert flights for the verifier");
    let experts_t = collect(&sim, &specs, &bank, AssistanceLevel::L1, None, 0, &|| {})?;
    let reference = policy.duplicate()?;
    let experts = expert_references(&reference, &experts_t)?;
    let value = ValueModel::new(Default::default(), std::path::PathBuf::new(), 0, &device)?;
    let config = RlConfig {
        max_steps: 30,
        ..RlConfig::default()
    };
    let scale = action_scale(&sim.episode);
    for &t in &threads {
        progress(&format!("RL iteration, {t} thread(s)"));
        let models = RolloutModels {
            policy: &policy,
            reference: &reference,
            value: &value,
            experts: &experts,
            rewards: config.rewards,
            scale,
            gamma: config.gamma,
        };
        // Rollouts on `sim` timed on this pool: the rollouts and the seconds they took.
        let timed = |sim: &SimConfig| {
            pool(t).install(|| -> Result<_, LearnError> {
                let s = Instant::now();
                let r = collect_rollouts(
                    sim,
                    &models,
                    &specs,
                    &bank,
                    AssistanceLevel::L1,
                    config.max_steps,
                    0,
                )?;
                Ok((r, s.elapsed().as_secs_f64()))
            })
        };
        let (rollouts, secs) = timed(&sim)?;
        let steps: usize = rollouts.iter().map(|r| r.steps.len()).sum();
        // The same rollouts with rapier's query pipeline behind the cameras, side by side.
        let mut rapier_sim = sim.clone();
        rapier_sim.camera.backend = CameraBackend::Rapier;
        let (rapier_rollouts, rapier_secs) = timed(&rapier_sim)?;
        let rapier_steps: usize = rapier_rollouts.iter().map(|r| r.steps.len()).sum();
        let trainee = policy.duplicate()?;
        let mut adam = Adam::new(&trainee.varmap, config.adam)?;
        let s = Instant::now();
        pool(t).install(|| {
            update(
                &trainee,
                &reference,
                &mut adam,
                &rollouts,
                &config,
                UpdateStep::new(0),
            )
        })?;
        let upd = s.elapsed().as_secs_f64();
        rows.push(BenchRow {
            what: "RL rollout steps (simulation + inference)".into(),
            threads: t,
            value: steps as f64 / secs,
            unit: "steps/s",
        });
        rows.push(BenchRow {
            what: "RL rollout steps, rapier camera backend".into(),
            threads: t,
            value: rapier_steps as f64 / rapier_secs,
            unit: "steps/s",
        });
        rows.push(BenchRow {
            what: "RL env steps incl. PPO update (4 epochs)".into(),
            threads: t,
            value: steps as f64 / (secs + upd),
            unit: "steps/s",
        });
        // Where a rollout step's time goes (summed over the rollouts' own clocks, per step).
        let sum = |f: &dyn Fn(&crate::rollout::RolloutTiming) -> f64| {
            rollouts.iter().map(|r| f(&r.timing)).sum::<f64>() * 1e3 / steps as f64
        };
        let (sim_ms, feat_ms, inf_ms, total_ms) = (
            sum(&|x| x.simulation),
            sum(&|x| x.features),
            sum(&|x| x.inference),
            sum(&|x| x.total),
        );
        rows.push(BenchRow {
            what: "  per rollout step: simulation + rendering".into(),
            threads: t,
            value: sim_ms,
            unit: "ms",
        });
        rows.push(BenchRow {
            what: "  per rollout step: feature pooling".into(),
            threads: t,
            value: feat_ms,
            unit: "ms",
        });
        rows.push(BenchRow {
            what: "  per rollout step: policy + frozen encoder + value".into(),
            threads: t,
            value: inf_ms,
            unit: "ms",
        });
        rows.push(BenchRow {
            what: "  per rollout step: everything else".into(),
            threads: t,
            value: total_ms - sim_ms - feat_ms - inf_ms,
            unit: "ms",
        });
        rows.push(BenchRow {
            what: "  per env step: PPO update".into(),
            threads: t,
            value: upd * 1e3 / steps as f64,
            unit: "ms",
        });
    }

    Ok(rows)
}
