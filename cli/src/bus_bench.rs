//! `openvln bench bus`: what Zenoh costs an evaluation. Decision steps/s of the same evaluation
//! in-process and through our router with 1, 2 and 4 simulator processes, the policy service's
//! latency per request (batch 1) and its throughput with and without batching, and the bytes of
//! one observation on the wire.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use openvln_benchmark::dataset::{DatasetConfig, generate_plans};
use openvln_benchmark::eval::evaluate;
use openvln_benchmark::policy::{Builtin, BuiltinFactory};
use openvln_benchmark::splits::SplitPlan;
use openvln_bus::{Bus, BusConfig};
use openvln_schemas::{
    ActReply, ActRequest, AssistanceLevel, EpisodeSpec, EpisodeStart, Split, WireEncoding, codec,
    keys,
};
use openvln_world::bench::BenchRow;
use openvln_world::config::SimConfig;
use openvln_world::env::Env;

use crate::remote::{Coordination, evaluate_remote};

pub struct BusBenchOptions {
    pub episodes: usize,
    pub workers: Vec<u32>,
    pub requests: usize,
}

/// Our router on a free loopback port (closed when dropped, on every path), and its endpoint.
pub fn loopback_router() -> Result<(openvln_router::Router, String)> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let router = openvln_router::start(openvln_router::RouterOptions {
        listen: vec![endpoint.clone()],
        rest_port: None,
        ..Default::default()
    })?;
    Ok((router, endpoint))
}

/// Simulator processes, killed on drop.
pub struct Workers(Vec<Child>);

/// Starts `k` `openvln serve simulator` processes as clients of `endpoint` (or, given a bus
/// config file, with that session) and waits until `bus` sees them alive.
pub fn spawn_workers(
    exe: &std::path::Path,
    endpoint: &str,
    session: Option<&std::path::Path>,
    k: u32,
    bus: &Bus,
) -> Result<Workers> {
    let link = match session {
        Some(file) => ["--bus-config".to_string(), file.display().to_string()],
        None => ["--connect".to_string(), endpoint.to_string()],
    };
    let workers = Workers(
        (0..k)
            .map(|i| {
                Command::new(exe)
                    .args(["serve", "simulator"])
                    .args(&link)
                    .args(["--id", &format!("bench-sim-{i}")])
                    .env("RUST_LOG", "warn")
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .spawn()
                    .context("starting a simulator process")
            })
            .collect::<Result<_>>()?,
    );
    let deadline = Instant::now() + Duration::from_secs(30);
    while bus
        .alive(&keys::alive_all("simulator"), Duration::from_secs(1))?
        .len()
        < k as usize
    {
        anyhow::ensure!(
            Instant::now() < deadline,
            "the simulator processes did not come up"
        );
    }
    Ok(workers)
}

impl Drop for Workers {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn steps(results: &[openvln_schemas::EpisodeResult]) -> f64 {
    results.iter().map(|r| r.steps as f64).sum()
}

pub fn run(o: &BusBenchOptions, progress: impl Fn(&str)) -> Result<Vec<BenchRow>> {
    let config = SimConfig::default();
    progress("generating episodes");
    let plans = [SplitPlan {
        split: Split::TestSeen,
        episodes: o.episodes,
        scenes: vec![2, 3],
        held_out_targets: false,
    }];
    let episodes: Vec<EpisodeSpec> =
        generate_plans(&DatasetConfig::default(), &config, &plans, &|| ())?
            .splits
            .remove(0)
            .1;
    let factory = BuiltinFactory::new(Builtin::Random, config.episode.clone(), &episodes);
    let cores = rayon::current_num_threads();
    let mut rows = Vec::new();

    progress("in-process evaluation");
    let t = Instant::now();
    let local = evaluate(
        &config,
        &episodes,
        &factory,
        AssistanceLevel::L1,
        0,
        &|_| Ok(()),
    )
    .into_result()?;
    let local_rate = steps(&local) / t.elapsed().as_secs_f64();
    rows.push(BenchRow {
        what: "decision steps/s, in-process (random policy)".into(),
        threads: cores,
        value: local_rate,
        unit: "steps/s",
    });

    progress("starting the router and the policy service");
    let (router, endpoint) = loopback_router()?;
    let client = || Bus::open(&BusConfig::default().client_of(&endpoint));
    let policy_bus = client()?;
    let policy_config = |w: f64| openvln_policy::PolicyServiceConfig {
        batch_window_ms: w,
        ..Default::default()
    };
    let mut policy = Some(openvln_policy::PolicyService::start(
        &policy_bus,
        "bench-policy",
        "random",
        Box::new(BuiltinFactory::new(
            Builtin::Random,
            config.episode.clone(),
            &[],
        )),
        None,
        policy_config(0.0),
    )?);
    let coordinator = client()?;
    let exe = std::env::current_exe()?;
    for &k in &o.workers {
        progress(&format!(
            "evaluation through Zenoh, {k} simulator process(es)"
        ));
        let workers = spawn_workers(&exe, &endpoint, None, k, &coordinator)?;
        let c = Coordination {
            run: format!("bench-{k}"),
            method: "bench".into(),
            lease: Duration::from_secs(30),
            idle_timeout: Duration::from_secs(60),
        };
        let t = Instant::now();
        let remote = evaluate_remote(
            &coordinator,
            &c,
            &config,
            &episodes,
            Some(Split::TestSeen),
            AssistanceLevel::L1,
            0,
            &episodes,
            &|_| Ok(()),
        )?
        .into_result()?;
        let rate = steps(&remote) / t.elapsed().as_secs_f64();
        anyhow::ensure!(
            steps(&remote) == steps(&local),
            "the Zenoh run flew other episodes than the in-process one"
        );
        rows.push(BenchRow {
            what: format!("decision steps/s, Zenoh, {k} simulator process(es)"),
            threads: k as usize,
            value: rate,
            unit: "steps/s",
        });
        rows.push(BenchRow {
            what: format!("Zenoh / in-process, {k} simulator process(es)"),
            threads: k as usize,
            value: rate / local_rate,
            unit: "ratio",
        });
        drop(workers);
    }

    // One real observation (five default views) as a worker sends it.
    let mut env = Env::new(config.clone())?;
    let observation = env.reset(episodes[0].clone(), AssistanceLevel::L1)?;
    let start = EpisodeStart::of(&episodes[0], AssistanceLevel::L1, 0);
    let request = |worker: &str, first: bool| ActRequest {
        worker: worker.into(),
        episode_id: start.episode_id.clone(),
        start: first.then(|| start.clone()),
        observation: observation.clone(),
    };
    let cbor = codec::encode(&request("w", false), WireEncoding::Cbor).len();
    let json = codec::encode(&request("w", false), WireEncoding::Json).len();
    rows.push(BenchRow {
        what: "bytes per observation on the wire (CBOR, 5 views)".into(),
        threads: 1,
        value: cbor as f64,
        unit: "bytes",
    });
    rows.push(BenchRow {
        what: "same observation as JSON (for comparison)".into(),
        threads: 1,
        value: json as f64,
        unit: "bytes",
    });

    progress("policy latency");
    let ask = |bus: &Bus, worker: &str, first: bool| -> Result<()> {
        let r: ActReply = bus.query(
            keys::POLICY_ACT,
            &request(worker, first),
            WireEncoding::Cbor,
            WireEncoding::Cbor,
        )?;
        anyhow::ensure!(r.action.is_some(), "no action: {:?}", r.error);
        Ok(())
    };
    ask(&coordinator, "lat", true)?;
    let mut lat: Vec<f64> = (0..o.requests)
        .map(|_| {
            let t = Instant::now();
            ask(&coordinator, "lat", false).map(|_| t.elapsed().as_secs_f64() * 1e3)
        })
        .collect::<Result<_>>()?;
    lat.sort_by(f64::total_cmp);
    rows.push(BenchRow {
        what: "policy request latency, batch 1, median".into(),
        threads: 1,
        value: lat[lat.len() / 2],
        unit: "ms",
    });
    rows.push(BenchRow {
        what: "policy request latency, batch 1, p90".into(),
        threads: 1,
        value: lat[lat.len() * 9 / 10],
        unit: "ms",
    });

    for window in [0.0, 2.0] {
        progress(&format!("policy throughput, window {window} ms"));
        drop(policy.take());
        policy = Some(openvln_policy::PolicyService::start(
            &policy_bus,
            "bench-policy",
            "random",
            Box::new(BuiltinFactory::new(
                Builtin::Random,
                config.episode.clone(),
                &[],
            )),
            None,
            policy_config(window),
        )?);
        let clients = 8usize;
        let per = (o.requests / 2).max(10);
        let buses: Vec<Bus> = (0..clients).map(|_| client()).collect::<Result<_, _>>()?;
        let t = Instant::now();
        std::thread::scope(|s| -> Result<()> {
            let handles: Vec<_> = buses
                .iter()
                .enumerate()
                .map(|(i, bus)| {
                    let ask = &ask;
                    s.spawn(move || -> Result<()> {
                        let w = format!("thr-{i}");
                        ask(bus, &w, true)?;
                        for _ in 0..per {
                            ask(bus, &w, false)?;
                        }
                        Ok(())
                    })
                })
                .collect();
            for h in handles {
                h.join().expect("client thread")?;
            }
            Ok(())
        })?;
        let rate = (clients * (per + 1)) as f64 / t.elapsed().as_secs_f64();
        let served = policy.as_ref().map_or(0, |p| p.counters.get("requests"));
        let batches = policy
            .as_ref()
            .map_or(1, |p| p.counters.get("batches").max(1));
        rows.push(BenchRow {
            what: format!(
                "policy throughput, {clients} clients, window {window} ms (mean batch {:.2})",
                served as f64 / batches as f64
            ),
            threads: clients,
            value: rate,
            unit: "requests/s",
        });
        for b in buses {
            b.close();
        }
    }
    drop(policy);
    policy_bus.close();
    coordinator.close();
    router.close()?;
    Ok(rows)
}
