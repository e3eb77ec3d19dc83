//! `openvln bench learn`: SFT samples per second, RL environment steps per second (simulation +
//! inference + update) and policy inference latency at batch 1 and 32, on 1 thread and on all
//! cores, plus where an RL step's time goes.

use std::time::Instant;

use candle_core::Device;
use openvln_nn::features::{Batch, EpisodeContext, observation_features};
use openvln_nn::optim::Adam;
use openvln_nn::policy::PolicyModel;
use openvln_schemas::{Action, AssistanceLevel};
use openvln_simulator::bench::BenchRow;
use openvln_simulator::config::SimConfig;
use openvln_simulator::env::Env;

use crate::LearnError;
use crate::curves::CurveWriter;
use crate::instructions::InstructionBank;
use crate::learned::policy_row;
use crate::ppo::{RlConfig, update};
use crate::rollout::{RolloutModels, collect_rollouts, expert_references};
use crate::samples::{action_scale, collect};
use crate::sft::{SFT_COLUMNS, SftConfig, fit};
use crate::synthetic::{scripted_specs, synthetic_trajectories};
use crate::value::ValueModel;

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("thread pool")
}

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
            let items: Vec<_> = trajs.iter().flat_map(|tr| tr.steps.iter().map(move |s| (&s.obs, tr.instruction.as_ref()))).take(b).collect();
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
            rows.push(BenchRow { what: format!("policy inference latency, batch {b}"), threads: t, value: median(times), unit: "ms" });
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
        let r = pool(t).install(|| fit(&model, &mut adam, &trajs, &[], &scale, &config, 2, &mut curves, 0, &mut |_, _| {}))?;
        rows.push(BenchRow { what: "SFT samples (batch 64, forward + backward + Adam)".into(), threads: t, value: r.samples_per_second, unit: "samples/s" });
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
    let config = RlConfig { max_steps: 30, ..RlConfig::default() };
    let scale = action_scale(&sim.episode);
    for &t in &threads {
        progress(&format!("RL iteration, {t} thread(s)"));
        let models = RolloutModels { policy: &policy, reference: &reference, value: &value, experts: &experts, rewards: config.rewards, scale, gamma: config.gamma };
        let (rollouts, secs) = pool(t).install(|| -> Result<_, LearnError> {
            let s = Instant::now();
            let r = collect_rollouts(&sim, &models, &specs, &bank, AssistanceLevel::L1, config.max_steps, 0)?;
            Ok((r, s.elapsed().as_secs_f64()))
        })?;
        let steps: usize = rollouts.iter().map(|r| r.steps.len()).sum();
        let trainee = policy.duplicate()?;
        let mut adam = Adam::new(&trainee.varmap, config.adam)?;
        let s = Instant::now();
        pool(t).install(|| update(&trainee, &reference, &mut adam, &rollouts, &config, 0))?;
        let upd = s.elapsed().as_secs_f64();
        rows.push(BenchRow { what: "RL rollout steps (simulation + inference)".into(), threads: t, value: steps as f64 / secs, unit: "steps/s" });
        rows.push(BenchRow { what: "RL env steps incl. PPO update (4 epochs)".into(), threads: t, value: steps as f64 / (secs + upd), unit: "steps/s" });
    }

    // Where one rollout step's time goes (1 thread): simulation + rendering, feature pooling,
    // the two forward passes (policy, frozen reference + value), and the rest.
    progress("RL step breakdown");
    let (sim_s, feat_s, infer_s, n) = pool(1).install(|| -> Result<_, LearnError> {
        let mut env = Env::new(sim.clone())?;
        let (mut sim_s, mut feat_s, mut infer_s, mut n) = (0.0, 0.0, 0.0, 0usize);
        for spec in &specs {
            let ins = bank.get(&spec.instruction)?;
            let mut obs = env.reset(spec.clone(), AssistanceLevel::L1)?;
            let ctx = EpisodeContext { start: obs.state.pose, previous: [0.0; 4] };
            for _ in 0..10 {
                let s = Instant::now();
                let f = observation_features(&obs, &ctx)?;
                feat_s += s.elapsed().as_secs_f64();
                let s = Instant::now();
                policy_row(&policy, &f, &ins)?;
                let out = reference.net.forward(&Batch::new(&[(&f, ins.as_ref())], &device)?)?;
                value.values(&out.backbone.features)?;
                infer_s += s.elapsed().as_secs_f64();
                let s = Instant::now();
                let step = env.step(Action::fly(4.0, 0.0, 1.0, 0.0))?;
                sim_s += s.elapsed().as_secs_f64();
                n += 1;
                if step.done {
                    break;
                }
                obs = step.observation;
            }
        }
        Ok((sim_s, feat_s, infer_s, n))
    })?;
    let per = |s: f64| s * 1e3 / n as f64;
    rows.push(BenchRow { what: "RL step: simulation + rendering".into(), threads: 1, value: per(sim_s), unit: "ms" });
    rows.push(BenchRow { what: "RL step: feature pooling".into(), threads: 1, value: per(feat_s), unit: "ms" });
    rows.push(BenchRow { what: "RL step: policy + reference + value inference".into(), threads: 1, value: per(infer_s), unit: "ms" });
    Ok(rows)
}
