//! The policy service reloads its weights when a newer version is published: episodes that start
//! afterwards fly the new weights and say so in every reply; an episode already flying keeps the
//! weights it started on; a stale or unloadable announcement changes nothing.

use std::sync::Arc;
use std::time::{Duration, Instant};

use openvln_benchmark::policy::PolicyFactory;
use openvln_bus::{Bus, BusConfig};
use openvln_learning::instructions::InstructionBank;
use openvln_learning::learned::LearnedFactory;
use openvln_learning::samples::action_scale;
use openvln_nn::policy::PolicyModel;
use openvln_policy::{PolicyService, PolicyServiceConfig};
use openvln_schemas::*;
use openvln_world::config::SimConfig;

const TEXT: &str = "fly to the red car next to the tall tower";

fn observation() -> Observation {
    let n = 64 * 64;
    Observation {
        step: 0,
        state: UavState::default(),
        frames: CameraView::ALL
            .iter()
            .enumerate()
            .map(|(k, &view)| CameraFrame {
                view,
                width: 64,
                height: 64,
                rgb: (0..3 * n).map(|i| ((i * (k + 3)) % 251) as u8).collect(),
                depth: (0..n).map(|i| 5.0 + (i % 90) as f32).collect(),
            })
            .collect(),
        instruction: TEXT.into(),
        hint: None,
    }
}

fn start_of(worker: &str) -> EpisodeStart {
    EpisodeStart {
        episode_id: format!("{worker}-ep"),
        scene: 0,
        instruction: TEXT.into(),
        start: Pose::default(),
        level: AssistanceLevel::L3,
        seed: 3,
    }
}

fn ask(bus: &Bus, worker: &str, first: bool) -> ActReply {
    let start = start_of(worker);
    let req = ActRequest {
        worker: worker.into(),
        episode_id: start.episode_id.clone(),
        start: first.then_some(start),
        observation: observation(),
    };
    bus.query(
        keys::POLICY_ACT,
        &req,
        WireEncoding::Cbor,
        WireEncoding::Cbor,
    )
    .unwrap()
}

fn status(bus: &Bus) -> ServiceStatus {
    let r = bus
        .query_all(&keys::status("policy", "p"), Some(Duration::from_secs(3)))
        .unwrap();
    serde_json::from_slice(&r.into_iter().find_map(|r| r.payload.ok()).expect("status")).unwrap()
}

fn until(what: &str, mut f: impl FnMut() -> bool) {
    let t = Instant::now();
    while !f() {
        assert!(
            t.elapsed() < Duration::from_secs(20),
            "timed out waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn newer_weights_are_loaded_and_named_in_replies() {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let server = Bus::open(&BusConfig::peer(vec![endpoint.clone()], vec![])).unwrap();
    let client = Bus::open(&BusConfig::peer(
        vec!["tcp/127.0.0.1:0".into()],
        vec![endpoint],
    ))
    .unwrap();
    let scale = action_scale(&SimConfig::default().episode);
    let bank = Arc::new(InstructionBank::hashed(&[TEXT]));
    let device = openvln_nn::default_device();
    let first = LearnedFactory::from_model(
        "a",
        PolicyModel::new(Default::default(), 0, &device).unwrap(),
        bank.clone(),
        scale,
    );
    let dir = std::env::temp_dir().join(format!("openvln-policy-reload-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    PolicyModel::new(Default::default(), 1, &device)
        .unwrap()
        .save(&dir, 0, serde_json::json!({ "action_scale": scale }), None)
        .unwrap();
    let reload = Box::new(
        move |d: &std::path::Path| -> anyhow::Result<Box<dyn PolicyFactory>> {
            Ok(Box::new(LearnedFactory::load(d, bank.clone(), scale)?))
        },
    );
    let service = PolicyService::start(
        &server,
        "p",
        "checkpoint:a",
        Box::new(first),
        Some(reload),
        PolicyServiceConfig::default(),
    )
    .unwrap();
    until("the policy service", || {
        client
            .query_all(&keys::status("policy", "p"), Some(Duration::from_secs(1)))
            .is_ok_and(|r| !r.is_empty())
    });

    let old = ask(&client, "w0", true);
    assert_eq!(old.version, 0);
    assert!(old.action.is_some() && old.error.is_none(), "{old:?}");

    client
        .put(
            keys::POLICY_WEIGHTS,
            &WeightsAnnouncement {
                version: 1,
                checkpoint: dir.display().to_string(),
            },
            WireEncoding::Json,
        )
        .unwrap();
    until("version 1", || {
        status(&client)
            .detail
            .get("weights_version")
            .map(String::as_str)
            == Some("1")
    });
    let new = ask(&client, "w1", true);
    assert_eq!(new.version, 1);
    assert!(new.action.is_some(), "{new:?}");
    // w0's episode started on version 0 and keeps it.
    assert_eq!(ask(&client, "w0", false).version, 0);

    // Stale and unloadable announcements leave version 1 in place.
    client
        .put(
            keys::POLICY_WEIGHTS,
            &WeightsAnnouncement {
                version: 1,
                checkpoint: "/elsewhere".into(),
            },
            WireEncoding::Json,
        )
        .unwrap();
    client
        .put(
            keys::POLICY_WEIGHTS,
            &WeightsAnnouncement {
                version: 2,
                checkpoint: "/no/such/checkpoint".into(),
            },
            WireEncoding::Json,
        )
        .unwrap();
    until("the failed reload", || {
        status(&client).counters.get("reload_failures") == Some(&1)
    });
    let s = status(&client);
    assert_eq!(
        s.detail.get("weights_version").map(String::as_str),
        Some("1")
    );
    assert_eq!(s.counters.get("reloads"), Some(&1));
    assert_eq!(ask(&client, "w2", true).version, 1);
    // A step of an episode the service never saw start is refused, not guessed.
    let req = ActRequest {
        worker: "stranger".into(),
        episode_id: "x".into(),
        start: None,
        observation: observation(),
    };
    let e = client
        .query::<_, ActReply>(
            keys::POLICY_ACT,
            &req,
            WireEncoding::Cbor,
            WireEncoding::Cbor,
        )
        .unwrap_err();
    assert!(e.to_string().contains("no state for episode x"), "{e}");

    service.stop();
    client.close();
    server.close();
    let _ = std::fs::remove_dir_all(&dir);
}

/// A trainer's weights (bytes) replace the sampler's, and those of episodes that start on `act`,
/// unless their architecture or action bounds differ; a refused update keeps the old weights
/// serving, named in the status.
#[test]
fn weight_updates_of_another_architecture_or_bounds_are_refused() {
    use openvln_learning::wire::{instruction_to_wire, obs_to_wire};
    use openvln_nn::features::{EpisodeContext, observation_features};
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let server = Bus::open(&BusConfig::peer(vec![endpoint.clone()], vec![])).unwrap();
    let client = Bus::open(&BusConfig::peer(
        vec!["tcp/127.0.0.1:0".into()],
        vec![endpoint],
    ))
    .unwrap();
    let scale = action_scale(&SimConfig::default().episode);
    let bank = Arc::new(InstructionBank::hashed(&[TEXT]));
    let device = openvln_nn::default_device();
    let model = PolicyModel::new(Default::default(), 0, &device).unwrap();
    let factory = LearnedFactory::from_model("a", model.duplicate().unwrap(), bank.clone(), scale);
    let service = PolicyService::start_sampling(
        &server,
        "p",
        "checkpoint:a",
        Box::new(factory),
        None,
        PolicyServiceConfig::default(),
        Some(openvln_policy::Sampler::new(model, scale)),
    )
    .unwrap();
    until("the policy service", || {
        client
            .query_all(&keys::status("policy", "p"), Some(Duration::from_secs(1)))
            .is_ok_and(|r| !r.is_empty())
    });
    let obs = observation_features(
        &observation(),
        &EpisodeContext {
            start: Pose::default(),
            previous: [0.0; 4],
        },
    )
    .unwrap();
    let sample = |version: u64| -> SampleReply {
        client
            .query(
                keys::POLICY_SAMPLE,
                &SampleRequest {
                    version,
                    obs: obs_to_wire(&obs),
                    instruction: instruction_to_wire(&bank.get(TEXT).unwrap()),
                },
                WireEncoding::Cbor,
                WireEncoding::Cbor,
            )
            .unwrap()
    };
    let SampleReply::Row { mean: before, .. } = sample(0) else {
        panic!("version 0 answers")
    };
    let act_before = ask(&client, "w0", true);
    assert_eq!(act_before.version, 0);
    assert_eq!(sample(1), SampleReply::Stale { version: 0 });
    let update =
        |version: u64, m: &PolicyModel, scale: &openvln_nn::action::ActionScale| WeightsUpdate {
            run: "r".into(),
            version,
            architecture: serde_json::to_value(m.config).unwrap(),
            action_scale: Some(serde_json::to_value(scale).unwrap()),
            safetensors: openvln_nn::checkpoint::weights_bytes(&m.varmap).unwrap(),
        };
    let weights = |s: &ServiceStatus| s.detail.get("weights").cloned().unwrap_or_default();
    // Another architecture.
    let small = PolicyModel::new(
        openvln_nn::policy::PolicyConfig {
            backbone: openvln_nn::backbone::BackboneConfig {
                dim: 32,
                text_layer: false,
            },
            ..Default::default()
        },
        1,
        &device,
    )
    .unwrap();
    client
        .put(
            keys::POLICY_WEIGHTS_UPDATE,
            &update(1, &small, &scale),
            WireEncoding::Cbor,
        )
        .unwrap();
    until("the refusal", || {
        weights(&status(&client)).starts_with("refused version 1")
    });
    assert!(
        weights(&status(&client)).contains("architecture"),
        "{}",
        weights(&status(&client))
    );
    // Other action bounds.
    let other = PolicyModel::new(Default::default(), 2, &device).unwrap();
    // Untrained policies STOP at once; this one flies, so its actions tell its weights apart.
    {
        let vars = other.varmap.data().lock().unwrap();
        let bias = vars["stop.bias"].as_tensor();
        vars["stop.bias"]
            .set(&bias.ones_like().unwrap().affine(-100.0, 0.0).unwrap())
            .unwrap();
    }
    let wide = openvln_nn::action::ActionScale {
        horizontal_m: scale.horizontal_m * 2.0,
        ..scale
    };
    client
        .put(
            keys::POLICY_WEIGHTS_UPDATE,
            &update(2, &other, &wide),
            WireEncoding::Cbor,
        )
        .unwrap();
    until("the second refusal", || {
        weights(&status(&client)).starts_with("refused version 2")
    });
    assert!(weights(&status(&client)).contains("action bounds"));
    assert_eq!(status(&client).counters.get("weights_rejected"), Some(&2));
    // Still version 0, the same answer.
    let SampleReply::Row { mean, version, .. } = sample(0) else {
        panic!("still serving")
    };
    assert_eq!((version, &mean), (0, &before));
    // Good weights load and change the answer.
    client
        .put(
            keys::POLICY_WEIGHTS_UPDATE,
            &update(3, &other, &scale),
            WireEncoding::Cbor,
        )
        .unwrap();
    until("version 3", || {
        weights(&status(&client)) == "version 3 of run r"
    });
    let SampleReply::Row { mean, version, .. } = sample(3) else {
        panic!("version 3 answers")
    };
    assert_eq!(version, 3);
    assert_ne!(mean, before);
    // An episode that starts now flies them on `act` too, exactly as a policy of those weights
    // would; the one already flying keeps the weights it started on.
    let expected = {
        let f = LearnedFactory::from_model("b", other.duplicate().unwrap(), bank.clone(), scale);
        let mut p = f.make();
        p.reset(&start_of("w1"));
        p.act(&observation()).unwrap()
    };
    let act = ask(&client, "w1", true);
    assert_eq!((act.version, act.action.as_ref()), (3, Some(&expected)));
    assert_ne!(act.action, act_before.action);
    assert_eq!(ask(&client, "w0", false).version, 0);
    assert_eq!(
        status(&client)
            .detail
            .get("weights_version")
            .map(String::as_str),
        Some("3")
    );
    service.stop();
    client.close();
    server.close();
}
