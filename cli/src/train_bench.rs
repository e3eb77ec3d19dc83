//! `openvln bench bus --part training`: what the services cost RL. Rollout steps/s of the same
//! iteration in-process and through our router with 1, 2 and 4 simulator processes (the
//! policy, value and verifier services in the bench process), in rounds of one in-process run
//! and one through Zenoh so that each ratio compares runs a few seconds apart, the share of the
//! cores left idle, the time to get new weights onto the policy and value services, and each
//! service's latency per step.

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use openvln_benchmark::policy::{Builtin, BuiltinFactory};
use openvln_bus::{Bus, BusConfig};
use openvln_learning::curves::CurveWriter;
use openvln_learning::instructions::InstructionBank;
use openvln_learning::pipeline::{Collector, LocalCollector, RolloutBatch, RunData};
use openvln_learning::ppo::RlConfig;
use openvln_learning::rollout::Rollout;
use openvln_learning::samples::{action_scale, collect};
use openvln_learning::sft::{SFT_COLUMNS, SftConfig, fit};
use openvln_learning::synthetic::scripted_specs;
use openvln_learning::value::ValueModel;
use openvln_learning::verifier::{ExpertReferences, Flown, StepEnd, expert_references};
use openvln_learning::wire::{instruction_to_wire, obs_to_wire, reward_request};
use openvln_nn::features::ObsFeatures;
use openvln_nn::policy::PolicyModel;
use openvln_schemas::{
    AssistanceLevel, FeaturesReply, FeaturesRequest, RewardReply, SampleReply, SampleRequest,
    ServiceStatus, WeightsUpdate, WireEncoding, codec, keys,
};
use openvln_trainer::{RemoteCollector, TrainerOptions};
use openvln_world::bench::BenchRow;
use openvln_world::config::SimConfig;

use crate::bus_bench::{Workers, loopback_router, spawn_workers};

/// A temporary file, removed when this goes out of scope.
struct RemovedOnDrop(std::path::PathBuf);

impl Drop for RemovedOnDrop {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

fn steps(r: &[Rollout]) -> usize {
    r.iter().map(|r| r.steps.len()).sum()
}

/// Rollouts of `got` the same as in `expected`, bit for bit. A worker's Env flies other
/// episodes before a given one than the in-process threads' Envs do; with the rapier camera
/// backend and without `episode.fresh_world` a camera may then break a tie between two surfaces
/// differently (see the setting).
fn identical(got: &[Rollout], expected: &[Rollout]) -> usize {
    got.iter()
        .zip(expected)
        .filter(|(a, b)| {
            a.steps.len() == b.steps.len()
                && a.steps.iter().zip(&b.steps).all(|(x, y)| {
                    x.reward == y.reward && x.sample == y.sample && x.log_prob == y.log_prob
                })
        })
        .count()
}

/// The machine's CPU time so far, idle and in all, in clock ticks (`/proc/stat`; None where
/// there is none).
fn cpu_ticks() -> Option<(u64, u64)> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let ticks: Vec<u64> = stat
        .lines()
        .next()?
        .split_whitespace()
        .skip(1)
        .filter_map(|v| v.parse().ok())
        .collect();
    // user nice system idle iowait irq softirq steal ...
    let idle = ticks.get(3)? + ticks.get(4).copied().unwrap_or(0);
    Some((idle, ticks.iter().sum()))
}

/// The share of the machine's CPU time that was idle since `since`.
fn idle_since(since: Option<(u64, u64)>) -> Option<f64> {
    let ((i0, t0), (i1, t1)) = (since?, cpu_ticks()?);
    (t1 > t0).then(|| (i1 - i0) as f64 / (t1 - t0) as f64)
}

/// The median (the upper of the two middle values; NaN for none).
fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

fn median_ms(v: Vec<f64>) -> f64 {
    median(&v) * 1e3
}

/// A policy briefly imitating scripted expert flights on scene 0 (an untrained one stops after
/// a step or two, and the bench would measure episode set-up, not steps), pi_ref, an untrained
/// value head, and the experts' references.
struct Setup {
    data: RunData,
    policy: PolicyModel,
    reference: PolicyModel,
    value: ValueModel,
    experts: ExpertReferences,
    config: RlConfig,
}

fn setup(episodes: usize, fresh_world: bool) -> Result<Setup> {
    let mut sim = SimConfig::default();
    sim.episode.fresh_world = fresh_world;
    let specs = scripted_specs(&sim, episodes)?;
    let texts: Vec<&str> = specs.iter().map(|e| e.instruction.as_str()).collect();
    let bank = Arc::new(InstructionBank::hashed(&texts));
    let device = openvln_nn::default_device();
    let trajs = collect(&sim, &specs, &bank, AssistanceLevel::L1, None, 0, &|| {})?;
    let sft = SftConfig::default();
    let policy = PolicyModel::new(sft.model, 0, &device)?;
    let mut adam = openvln_nn::optim::Adam::new(&policy.varmap, sft.adam)?;
    let dir = std::env::temp_dir().join(format!("openvln-train-bench-{}", std::process::id()));
    let mut curves = CurveWriter::create(&dir.join("curves.csv"), &SFT_COLUMNS)?;
    let scale = action_scale(&sim.episode);
    fit(
        &policy,
        &mut adam,
        &trajs,
        &[],
        &scale,
        &sft,
        8,
        &mut curves,
        0,
        &mut |_, _| {},
    )?;
    let _ = std::fs::remove_dir_all(&dir);
    let reference = policy.duplicate()?;
    let experts = expert_references(&reference, &trajs)?;
    let value = ValueModel::new(Default::default(), std::path::PathBuf::new(), 0, &device)?;
    Ok(Setup {
        data: RunData {
            sim,
            train: specs,
            validation: Vec::new(),
            bank,
        },
        policy,
        reference,
        value,
        experts,
        config: RlConfig {
            max_steps: 30,
            ..RlConfig::default()
        },
    })
}

pub fn run(
    episodes: usize,
    workers: &[u32],
    repeats: usize,
    fresh_world: bool,
    peers: bool,
    progress: impl Fn(&str),
) -> Result<Vec<BenchRow>> {
    anyhow::ensure!(repeats >= 1, "--repeats must be at least 1");
    progress("expert flights and a short imitation");
    let s = setup(episodes, fresh_world)?;
    let cores = rayon::current_num_threads();
    let mut rows = Vec::new();
    let batch = RolloutBatch {
        iteration: 1,
        version: 1,
        episodes: &s.data.train,
        level: AssistanceLevel::L1,
        max_steps: s.config.max_steps,
        seed: 0,
    };

    progress("in-process rollouts (the reference, and a warm-up)");
    let local = LocalCollector {
        data: &s.data,
        reference: &s.reference,
        value: &s.value,
        experts: &s.experts,
        config: &s.config,
    };
    let t = Instant::now();
    let expected = local.collect(&s.policy, &batch)?;
    let local_rate = steps(&expected) as f64 / t.elapsed().as_secs_f64();
    let sim_s: f64 = expected.iter().map(|r| r.timing.simulation).sum();
    rows.push(BenchRow {
        what: "RL rollout steps/s, in-process, first run (the reference rollouts)".into(),
        threads: cores,
        value: local_rate,
        unit: "steps/s",
    });
    rows.push(BenchRow {
        what: "simulation per rollout step, in-process (planning, physics, cameras)".into(),
        threads: 1,
        value: 1e3 * sim_s / steps(&expected) as f64,
        unit: "ms",
    });

    progress("starting the router and the policy, value and verifier services");
    let (router, endpoint) = loopback_router()?;
    let session = if peers {
        BusConfig::peer(vec!["tcp/127.0.0.1:0".into()], vec![endpoint.clone()])
    } else {
        BusConfig::default().client_of(&endpoint)
    };
    let buses: Vec<Bus> = (0..4)
        .map(|_| Bus::open(&session))
        .collect::<Result<_, _>>()?;
    // The simulator processes open the same kind of session (the file goes on every path).
    let session_file = RemovedOnDrop(std::env::temp_dir().join(format!(
        "openvln-train-bench-bus-{}.toml",
        std::process::id()
    )));
    std::fs::write(&session_file.0, toml::to_string(&session)?)?;
    rows.push(BenchRow {
        what: format!(
            "sessions: {} (--peers: direct links between the services and simulators)",
            if peers {
                "peers of the router"
            } else {
                "clients of the router"
            }
        ),
        threads: 1,
        value: f64::from(u8::from(peers)),
        unit: "peers",
    });
    let scale = action_scale(&s.data.sim.episode);
    // The services' settings as `openvln serve` reads them (OPENVLN_POLICY__THREADS, ...).
    let policy_config = openvln_policy::cli::service_config(None, None)?;
    let value_config = openvln_value::cli::service_config(None, None)?;
    let policy = openvln_policy::PolicyService::start_sampling(
        &buses[0],
        "bench-policy",
        "checkpoint:bench",
        Box::new(BuiltinFactory::new(
            Builtin::Random,
            s.data.sim.episode.clone(),
            &[],
        )),
        None,
        policy_config.clone(),
        Some(openvln_policy::Sampler::new(s.policy.duplicate()?, scale)),
    )?;
    let value = openvln_value::ValueService::start(
        &buses[1],
        "bench-value",
        s.reference.duplicate()?,
        ValueModel::new(
            Default::default(),
            std::path::PathBuf::new(),
            0,
            &openvln_nn::default_device(),
        )?,
        value_config.clone(),
    )?;
    let verifier = openvln_verifier::VerifierService::start(
        &buses[2],
        "bench-verifier",
        openvln_verifier::Verifier {
            experts: s.experts.clone(),
            rewards: s.config.rewards,
            gamma: s.config.gamma,
        },
        4,
    )?;
    for (service, threads) in [
        ("policy", policy_config.threads),
        ("value", value_config.threads),
    ] {
        rows.push(BenchRow {
            what: format!(
                "{service} service's own pool (0 = the global one; OPENVLN_{}__THREADS)",
                service.to_uppercase()
            ),
            threads,
            value: threads as f64,
            unit: "threads",
        });
    }
    // The simulator processes read their `[worker]` settings from the environment, as here.
    let at_once = openvln_simulator::WorkerConfig::load(None)?.episodes_at_once;
    rows.push(BenchRow {
        what: "episodes a simulator process flies at once (OPENVLN_WORKER__EPISODES_AT_ONCE)"
            .into(),
        threads: 1,
        value: at_once as f64,
        unit: "episodes",
    });
    let trainer = &buses[3];
    let exe = std::env::current_exe()?;
    let mut version = 0;
    let mut broadcast = Vec::new();
    for &k in workers {
        progress(&format!("{k} simulator process(es) starting"));
        let procs: Workers = spawn_workers(&exe, &endpoint, Some(&session_file.0), k, trainer)?;
        let remote = RemoteCollector::new(
            trainer,
            TrainerOptions {
                run: format!("bench-{k}"),
                lease: Duration::from_secs(30),
                idle_timeout: Duration::from_secs(60),
                weights_timeout: Duration::from_secs(60),
            },
            &s.data,
        )?;
        // This VM's speed drifts by up to 1.5x within minutes: each round measures in-process
        // right before through Zenoh, and the ratio is taken within the round.
        let (mut local_rates, mut rates, mut ratios) = (Vec::new(), Vec::new(), Vec::new());
        let (mut same, mut flown) = (usize::MAX, Vec::new());
        // The share of the cores left idle, in-process and through Zenoh.
        let (mut local_idle, mut idle) = (Vec::new(), Vec::new());
        for round in 1..=repeats {
            progress(&format!(
                "{k} simulator process(es), round {round} of {repeats}: in-process"
            ));
            let (t, ticks) = (Instant::now(), cpu_ticks());
            let again = local.collect(&s.policy, &batch)?;
            let local_rate = steps(&again) as f64 / t.elapsed().as_secs_f64();
            local_idle.extend(idle_since(ticks));
            progress(&format!(
                "{k} simulator process(es), round {round} of {repeats}: through Zenoh"
            ));
            version += 1;
            remote.publish(version, &s.policy)?;
            let (t, ticks) = (Instant::now(), cpu_ticks());
            let got = remote.collect(
                &s.policy,
                &RolloutBatch {
                    iteration: version as usize,
                    version,
                    ..batch
                },
            )?;
            let rate = steps(&got) as f64 / t.elapsed().as_secs_f64();
            idle.extend(idle_since(ticks));
            same = same.min(identical(&got, &expected));
            local_rates.push(local_rate);
            rates.push(rate);
            ratios.push(rate / local_rate);
            flown.extend(got);
        }
        broadcast.extend(remote.broadcast_seconds());
        rows.push(BenchRow {
            what: format!(
                "rollouts bit-identical to in-process, {k} simulator process(es) (of {}, fewest in a round)",
                expected.len()
            ),
            threads: k as usize,
            value: same as f64,
            unit: "rollouts",
        });
        let n = steps(&flown) as f64;
        let per = |f: &dyn Fn(&Rollout) -> f64| 1e3 * flown.iter().map(f).sum::<f64>() / n;
        for (what, v) in [
            ("simulation", per(&|r| r.timing.simulation)),
            ("network inputs", per(&|r| r.timing.features)),
            (
                "waiting for the policy, value and verifier services",
                per(&|r| r.timing.inference),
            ),
            ("total", per(&|r| r.timing.total)),
        ] {
            rows.push(BenchRow {
                what: format!("a worker's rollout step, {k} simulator process(es): {what}"),
                threads: k as usize,
                value: v,
                unit: "ms",
            });
        }
        let lowest = ratios.iter().copied().fold(f64::INFINITY, f64::min);
        let highest = ratios.iter().copied().fold(0.0, f64::max);
        for (what, value, unit) in [
            (
                "RL rollout steps/s, in-process, median",
                median(&local_rates),
                "steps/s",
            ),
            (
                "RL rollout steps/s, Zenoh, median",
                median(&rates),
                "steps/s",
            ),
            (
                "Zenoh / in-process, median of the rounds",
                median(&ratios),
                "ratio",
            ),
            ("Zenoh / in-process, lowest round", lowest, "ratio"),
            ("Zenoh / in-process, highest round", highest, "ratio"),
            (
                "idle CPU, in-process, median",
                100.0 * median(&local_idle),
                "%",
            ),
            ("idle CPU, Zenoh, median", 100.0 * median(&idle), "%"),
        ] {
            rows.push(BenchRow {
                what: format!("{what}, {k} simulator process(es), {repeats} rounds"),
                threads: k as usize,
                value,
                unit,
            });
        }
        drop(procs);
    }
    rows.push(BenchRow {
        what: "policy weights broadcast (put until every policy service holds them), mean".into(),
        threads: 1,
        value: 1e3 * broadcast.iter().sum::<f64>() / broadcast.len().max(1) as f64,
        unit: "ms",
    });

    progress("value weights broadcast");
    let mut value_times = Vec::new();
    let head = openvln_nn::checkpoint::weights_bytes(&s.value.varmap)?;
    for v in 1..=5u64 {
        let update = WeightsUpdate {
            run: "bench".into(),
            version: v,
            architecture: serde_json::to_value(s.value.config)?,
            action_scale: None,
            safetensors: head.clone(),
        };
        let t = Instant::now();
        trainer.put(keys::VALUE_WEIGHTS_UPDATE, &update, WireEncoding::Cbor)?;
        let want = format!("version {v} of run bench");
        loop {
            let held = trainer
                .query_all(
                    &keys::status("value", "bench-value"),
                    Some(Duration::from_secs(2)),
                )?
                .into_iter()
                .filter_map(|r| r.payload.ok())
                .filter_map(|p| serde_json::from_slice::<ServiceStatus>(&p).ok())
                .any(|st| st.detail.get("weights") == Some(&want));
            if held {
                break;
            }
            anyhow::ensure!(
                t.elapsed() < Duration::from_secs(30),
                "the value service did not load the weights"
            );
            std::thread::sleep(Duration::from_millis(2));
        }
        value_times.push(t.elapsed().as_secs_f64());
    }
    rows.push(BenchRow {
        what: format!(
            "value weights broadcast ({} kB head), median",
            head.len() / 1000
        ),
        threads: 1,
        value: median_ms(value_times),
        unit: "ms",
    });

    progress("per-service latency");
    let first = &expected[0];
    let (obs, ins) = (
        obs_to_wire(&first.steps[0].obs),
        instruction_to_wire(&first.instruction),
    );
    let n = 200;
    let time = |f: &dyn Fn() -> Result<()>| -> Result<f64> {
        f()?;
        let v = (0..n)
            .map(|_| {
                let t = Instant::now();
                f().map(|_| t.elapsed().as_secs_f64())
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(median_ms(v))
    };
    let sample = SampleRequest {
        version,
        obs: obs.clone(),
        instruction: ins.clone(),
    };
    let sample_ms = time(&|| {
        let r: SampleReply = trainer.query(
            keys::POLICY_SAMPLE,
            &sample,
            WireEncoding::Cbor,
            WireEncoding::Cbor,
        )?;
        anyhow::ensure!(matches!(r, SampleReply::Row { .. }), "{r:?}");
        Ok(())
    })?;
    let features = FeaturesRequest {
        observations: vec![obs],
        instruction: ins,
    };
    let value_ms = time(&|| {
        let _: FeaturesReply = trainer.query(
            keys::VALUE_FEATURES,
            &features,
            WireEncoding::Cbor,
            WireEncoding::Cbor,
        )?;
        Ok(())
    })?;
    // A whole rollout's rewards, as a worker asks for them once it has ended (its states, its
    // last one twice; the positions are made up: the verifier's time does not depend on them).
    let states: Vec<&ObsFeatures> = first
        .steps
        .iter()
        .map(|s| &s.obs)
        .chain(first.steps.last().map(|s| &s.obs))
        .collect();
    let ends: Vec<StepEnd> = (0..first.steps.len())
        .map(|t| StepEnd {
            reached: [11.0 + t as f64, 10.0, 5.0],
            distance: 50.0,
            terminal: false,
            time_limit: t + 1 == first.steps.len(),
            success: false,
            collided: false,
        })
        .collect();
    let reward = reward_request(&Flown {
        episode: &first.result.episode_id,
        start: [10.0, 10.0, 5.0],
        observations: &states,
        instruction: &first.instruction,
        steps: &ends,
    });
    let rollout_ms = time(&|| {
        let _: RewardReply = trainer.query(
            keys::VERIFIER_REWARD,
            &reward,
            WireEncoding::Cbor,
            WireEncoding::Cbor,
        )?;
        Ok(())
    })?;
    for (what, v) in [
        (
            "policy service: distribution + critic (openvln/policy/sample), median",
            sample_ms,
        ),
        (
            "value service: features + V (openvln/value/features), median",
            value_ms,
        ),
        (
            "verifier: a rollout's rewards, incl. its value query (openvln/verifier/reward), per step, median",
            rollout_ms / ends.len().max(1) as f64,
        ),
    ] {
        rows.push(BenchRow {
            what: what.into(),
            threads: 1,
            value: v,
            unit: "ms",
        });
    }
    rows.push(BenchRow {
        what: "bytes per policy sample request (CBOR: 20 kB inputs + instruction)".into(),
        threads: 1,
        value: codec::encode(&sample, WireEncoding::Cbor).len() as f64,
        unit: "bytes",
    });
    verifier.stop();
    value.stop();
    policy.stop();
    for b in buses {
        b.close();
    }
    router.close().context("closing the router")?;
    Ok(rows)
}
