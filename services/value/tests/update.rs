//! The value service answers features and values as the in-process forward pass does, and takes
//! new value-head weights unless their architecture differs (then it keeps the old ones and says
//! so in its status).

use std::time::{Duration, Instant};

use openvln_bus::{Bus, BusConfig};
use openvln_learning::rollout::frozen_batch;
use openvln_learning::synthetic::synthetic_trajectories;
use openvln_learning::value::ValueModel;
use openvln_learning::wire::{instruction_to_wire, obs_to_wire};
use openvln_nn::policy::PolicyModel;
use openvln_schemas::*;
use openvln_value::{ValueService, ValueServiceConfig};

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
fn features_match_in_process_and_other_architectures_are_refused() {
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
    let device = openvln_nn::default_device();
    let encoder = PolicyModel::new(Default::default(), 0, &device).unwrap();
    let value = || ValueModel::new(Default::default(), "enc".into(), 0, &device).unwrap();
    let service = ValueService::start(
        &server,
        "v",
        encoder.duplicate().unwrap(),
        value(),
        ValueServiceConfig::default(),
    )
    .unwrap();
    let status = || -> ServiceStatus {
        let r = client
            .query_all(&keys::status("value", "v"), Some(Duration::from_secs(2)))
            .unwrap();
        serde_json::from_slice(&r.into_iter().find_map(|r| r.payload.ok()).expect("status"))
            .unwrap()
    };
    until("the value service", || {
        client
            .query_all(&keys::status("value", "v"), Some(Duration::from_secs(1)))
            .is_ok_and(|r| !r.is_empty())
    });
    let t = &synthetic_trajectories(1, 3, 4)[0];
    let ask = || -> FeaturesReply {
        client
            .query(
                keys::VALUE_FEATURES,
                &FeaturesRequest {
                    observations: t.steps.iter().map(|s| obs_to_wire(&s.obs)).collect(),
                    instruction: instruction_to_wire(&t.instruction),
                },
                WireEncoding::Cbor,
                WireEncoding::Cbor,
            )
            .unwrap()
    };
    // Bit for bit the in-process forward pass.
    let items: Vec<_> = t
        .steps
        .iter()
        .map(|s| (&s.obs, t.instruction.as_ref()))
        .collect();
    let (f, v) = frozen_batch(&encoder, &value(), &items).unwrap();
    let got = ask();
    assert_eq!(got.features, f.concat());
    assert_eq!(got.values, v);
    assert_eq!(got.version, 0);

    // A head of another architecture is refused; the old weights keep answering.
    let other = ValueModel::new(
        openvln_nn::value::ValueConfig {
            input: 64,
            hidden: 32,
        },
        "enc".into(),
        1,
        &device,
    )
    .unwrap();
    let update = |version: u64, m: &ValueModel, architecture: serde_json::Value| WeightsUpdate {
        run: "r".into(),
        version,
        architecture,
        action_scale: None,
        safetensors: openvln_nn::checkpoint::weights_bytes(&m.varmap).unwrap(),
    };
    let wrong = serde_json::to_value(other.config).unwrap();
    client
        .put(
            keys::VALUE_WEIGHTS_UPDATE,
            &update(1, &other, wrong),
            WireEncoding::Cbor,
        )
        .unwrap();
    let weights = |s: &ServiceStatus| s.detail.get("weights").cloned().unwrap_or_default();
    until("the refusal", || {
        weights(&status()).starts_with("refused version 1")
    });
    assert!(weights(&status()).contains("architecture"));
    assert_eq!(status().counters.get("weights_rejected"), Some(&1));
    assert_eq!(ask().values, v);

    // A head of this architecture (other weights) is loaded and changes the values.
    let seeded = ValueModel::new(Default::default(), "enc".into(), 9, &device).unwrap();
    let arch = serde_json::to_value(seeded.config).unwrap();
    client
        .put(
            keys::VALUE_WEIGHTS_UPDATE,
            &update(2, &seeded, arch),
            WireEncoding::Cbor,
        )
        .unwrap();
    until("version 2", || weights(&status()) == "version 2 of run r");
    let got = ask();
    assert_eq!(got.version, 2);
    assert_ne!(got.values, v);
    assert_eq!(got.features, f.concat(), "the frozen encoder is unchanged");
    service.stop();
    client.close();
    server.close();
}
