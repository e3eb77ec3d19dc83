//! The training stages end to end on real simulated flights (a few scripted episodes on scene 0,
//! hashed instruction features instead of MiniLM): SFT -> value model -> RL -> evaluation of the
//! saved checkpoints through the benchmark harness.

use std::sync::Arc;

use openvln_benchmark::eval::evaluate;
use openvln_benchmark::policy::PolicyFactory;
use openvln_learning::instructions::InstructionBank;
use openvln_learning::learned::{GuidanceConfig, LearnedFactory};
use openvln_learning::pipeline::{
    Collector, LocalCollector, RolloutBatch, RunData, rl_experts, rl_start, rl_value, run_rl,
    run_sft, run_value, train_rl,
};
use openvln_learning::ppo::RlConfig;
use openvln_learning::rollout::Rollout;
use openvln_learning::samples::action_scale;
use openvln_learning::sft::SftConfig;
use openvln_learning::synthetic::scripted_specs;
use openvln_learning::value::ValueTrainConfig;
use openvln_nn::policy::PolicyModel;
use openvln_schemas::{AssistanceLevel, EpisodeStart};
use openvln_world::config::SimConfig;
use openvln_world::env::Env;

#[test]
fn sft_value_rl_and_evaluation_run_on_real_flights() {
    let sim = SimConfig::default();
    let specs = scripted_specs(&sim, 6).unwrap();
    assert_eq!(specs.len(), 6);
    let texts: Vec<&str> = specs.iter().map(|e| e.instruction.as_str()).collect();
    let bank = Arc::new(InstructionBank::hashed(&texts));
    let data = RunData {
        sim: sim.clone(),
        train: specs[..4].to_vec(),
        validation: specs[4..].to_vec(),
        bank: Arc::clone(&bank),
    };
    let dir = std::env::temp_dir().join(format!("openvln-pipeline-{}", std::process::id()));
    let none = |_: &str, _: u64, _: u64| {};

    let sft = SftConfig {
        epochs: 3,
        dagger_rounds: 1,
        dagger_epochs: 1,
        batch_size: 32,
        validation_fraction: 0.25,
        ..Default::default()
    };
    let s = run_sft(&data, &sft, &dir.join("sft"), &none).unwrap();
    assert!(s.steps > 20, "{s:?}");
    assert!(s.fits[0].final_loss < s.fits[0].first_loss, "{s:?}");

    let value = ValueTrainConfig {
        epochs: 5,
        ..Default::default()
    };
    let v = run_value(
        &data,
        &dir.join("sft"),
        &value,
        AssistanceLevel::L1,
        &dir.join("value"),
        &none,
    )
    .unwrap();
    assert_eq!(v.trajectories, 4);

    let rl = RlConfig {
        iterations: 2,
        episodes_per_iteration: 2,
        max_steps: 8,
        eval_every: 1,
        minibatch: 16,
        critic_warmup_iterations: 1,
        exploration_log_std: Some(-2.0),
        ..Default::default()
    };
    let r = run_rl(
        &data,
        &dir.join("sft"),
        &dir.join("value"),
        &rl,
        &dir.join("rl"),
        false,
        &none,
    )
    .unwrap();
    assert!(r.env_steps > 0 && r.validation_sr.len() == 3, "{r:?}");
    let curves = std::fs::read_to_string(dir.join("rl/curves.csv")).unwrap();
    assert_eq!(
        curves.lines().count(),
        1 + 3,
        "header, validation before training, two iterations"
    );

    // Both checkpoints fly through the harness, with and without value guidance.
    let scale = action_scale(&sim.episode);
    let other = openvln_nn::action::ActionScale {
        horizontal_m: 20.0,
        ..scale
    };
    let refused = LearnedFactory::load(&dir.join("sft"), Arc::clone(&bank), other)
        .err()
        .expect("other bounds are refused");
    assert!(refused.to_string().contains("action bounds"), "{refused}");
    for factory in [
        LearnedFactory::load(&dir.join("rl"), Arc::clone(&bank), scale).unwrap(),
        LearnedFactory::load(&dir.join("sft"), Arc::clone(&bank), scale)
            .unwrap()
            .with_guidance(
                &dir.join("value"),
                GuidanceConfig {
                    candidates: 4,
                    ..Default::default()
                },
            )
            .unwrap(),
    ] {
        let results = evaluate(&sim, &specs[4..], &factory, AssistanceLevel::L2, 0, &|_| {
            Ok(())
        })
        .into_result()
        .unwrap();
        assert_eq!(results.len(), 2);
        assert!(results.iter().all(|r| r.steps >= 1));
        // A guided decision reports what it weighed (dashboards draw it): the flown waypoint
        // is the candidate of highest value; an unguided one reports nothing.
        let mut policy = factory.make();
        let spec = specs[4].clone();
        policy.reset(&EpisodeStart::of(&spec, AssistanceLevel::L2, 0));
        let obs = Env::new(sim.clone())
            .unwrap()
            .reset(spec, AssistanceLevel::L2)
            .unwrap();
        let action = policy.act(&obs).unwrap();
        let weighed = policy.candidates();
        if !factory.name().ends_with("+value") {
            assert!(weighed.is_empty(), "{weighed:?}");
        } else if !action.stop {
            // (Empty only when the depth images ruled every candidate out.)
            assert!(weighed.len() <= 4, "{weighed:?}");
        }
        if !weighed.is_empty() {
            let best = weighed
                .iter()
                .max_by(|a, b| a.value.total_cmp(&b.value))
                .unwrap();
            let flown = action.target_from(&obs.state.pose);
            assert!(
                (0..3).all(|i| (best.waypoint.position[i] - flown.position[i]).abs() < 1e-6),
                "flown {flown:?}, best {best:?}"
            );
        }
    }
}

/// Fails at one iteration, as a killed trainer would stop there.
struct Interrupted<'a> {
    inner: LocalCollector<'a>,
    at: usize,
}

impl Collector for Interrupted<'_> {
    fn collect(
        &self,
        policy: &PolicyModel,
        batch: &RolloutBatch,
    ) -> Result<Vec<Rollout>, openvln_learning::LearnError> {
        if batch.iteration == self.at {
            return Err(openvln_learning::LearnError::Data("interrupted".into()));
        }
        self.inner.collect(policy, batch)
    }
}

#[test]
fn an_interrupted_rl_run_resumes_bit_identically_and_refuses_bad_checkpoints() {
    let sim = SimConfig::default();
    let specs = scripted_specs(&sim, 4).unwrap();
    let texts: Vec<&str> = specs.iter().map(|e| e.instruction.as_str()).collect();
    let data = RunData {
        sim: sim.clone(),
        train: specs[..3].to_vec(),
        validation: specs[3..].to_vec(),
        bank: Arc::new(InstructionBank::hashed(&texts)),
    };
    let dir = std::env::temp_dir().join(format!("openvln-resume-{}", std::process::id()));
    let none = |_: &str, _: u64, _: u64| {};
    let sft = SftConfig {
        epochs: 1,
        dagger_rounds: 0,
        batch_size: 32,
        validation_fraction: 0.25,
        ..Default::default()
    };
    run_sft(&data, &sft, &dir.join("sft"), &none).unwrap();
    let value = ValueTrainConfig {
        epochs: 1,
        ..Default::default()
    };
    run_value(
        &data,
        &dir.join("sft"),
        &value,
        AssistanceLevel::L1,
        &dir.join("value"),
        &none,
    )
    .unwrap();
    let rl = RlConfig {
        iterations: 4,
        episodes_per_iteration: 2,
        max_steps: 5,
        eval_every: 2,
        minibatch: 8,
        checkpoint_every: 2,
        exploration_log_std: Some(-1.0),
        // The running return moments must come back from the checkpoint too.
        scale_returns: true,
        ..Default::default()
    };
    let (sft_dir, value_dir) = (dir.join("sft"), dir.join("value"));
    let (_, reference) = rl_start(&sft_dir, &rl).unwrap();
    let value_model = rl_value(&sft_dir, &value_dir).unwrap();
    let experts = rl_experts(&data, &reference, &rl, &none).unwrap();
    let run = |out: &std::path::Path, resume: bool, at: usize| {
        let c = Interrupted {
            inner: LocalCollector {
                data: &data,
                reference: &reference,
                value: &value_model,
                experts: &experts,
                config: &rl,
            },
            at,
        };
        train_rl(
            &data,
            &sft_dir,
            &rl,
            out,
            resume,
            serde_json::json!({}),
            &c,
            &none,
        )
        .map_err(|e| e.to_string())
    };
    let whole = dir.join("whole");
    run(&whole, false, 0).unwrap();
    let cut = dir.join("cut");
    let e = run(&cut, false, 3).unwrap_err().to_string();
    assert!(e.contains("interrupted"), "{e}");
    let ckpt = cut.join("checkpoints/it-000002");
    assert!(ckpt.join("trainer.json").is_file());
    assert_eq!(
        std::fs::read_to_string(cut.join("checkpoints/LATEST"))
            .unwrap()
            .trim(),
        "it-000002"
    );
    // Without --resume the interrupted run's checkpoints are not thrown away.
    let e = run(&cut, false, 0).unwrap_err();
    assert!(e.contains("--resume") && e.contains("it-000002"), "{e}");
    let s = run(&cut, true, 0).unwrap();
    assert_eq!(s.resumed_from, Some(2));
    assert!(
        !cut.join("checkpoints").exists(),
        "a finished run keeps no intermediate checkpoints"
    );
    for f in ["curves.csv", "model.safetensors", "optimizer.safetensors"] {
        assert!(
            std::fs::read(whole.join(f)).unwrap() == std::fs::read(cut.join(f)).unwrap(),
            "{f} differs between the resumed and the uninterrupted run"
        );
    }

    // Bad checkpoints are refused, naming the file, and left as they were.
    let bad = |name: &str, damage: &dyn Fn(&std::path::Path), want: &str| {
        let out = dir.join(name);
        let _ = run(&out, false, 3);
        let c = out.join("checkpoints/it-000002");
        damage(&c);
        let before = std::fs::read_dir(out.join("checkpoints")).unwrap().count();
        let e = run(&out, true, 0).unwrap_err().to_string();
        assert!(e.contains("it-000002") && e.contains(want), "{name}: {e}");
        assert_eq!(
            std::fs::read_dir(out.join("checkpoints")).unwrap().count(),
            before
        );
    };
    bad(
        "truncated",
        &|c| {
            let w = c.join("model.safetensors");
            let bytes = std::fs::read(&w).unwrap();
            std::fs::write(&w, &bytes[..bytes.len() / 3]).unwrap();
        },
        "model.safetensors",
    );
    bad(
        "version",
        &|c| {
            let p = c.join("trainer.json");
            let t = std::fs::read_to_string(&p).unwrap();
            std::fs::write(&p, t.replace("\"version\": 1", "\"version\": 99")).unwrap();
        },
        "format version 99",
    );
    bad(
        "architecture",
        &|c| {
            let p = c.join("model.json");
            let mut side: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
            side["config"]["backbone"]["dim"] = 32.into();
            std::fs::write(&p, side.to_string()).unwrap();
        },
        "another architecture",
    );
    let _ = std::fs::remove_dir_all(&dir);
}
