//! The training stages end to end on real simulated flights (a few scripted episodes on scene 0,
//! hashed instruction features instead of MiniLM): SFT -> value model -> RL -> evaluation of the
//! saved checkpoints through the benchmark harness.

use std::sync::Arc;

use openvln_benchmark::eval::evaluate;
use openvln_learning::instructions::InstructionBank;
use openvln_learning::learned::{GuidanceConfig, LearnedFactory};
use openvln_learning::pipeline::{RunData, run_rl, run_sft, run_value};
use openvln_learning::ppo::RlConfig;
use openvln_learning::samples::action_scale;
use openvln_learning::sft::SftConfig;
use openvln_learning::synthetic::scripted_specs;
use openvln_learning::value::ValueTrainConfig;
use openvln_schemas::AssistanceLevel;
use openvln_world::config::SimConfig;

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
    }
}
