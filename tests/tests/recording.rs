//! The recorder writes what an evaluation published into MCAP: every result exactly once, the
//! poses and camera frames with their Foxglove views, the scene; the Python `mcap` reader validates every JSON
//! message against its schema; a SIGKILLed recorder's file reads up to its last chunk; and
//! `openvln replay` puts the recorded bytes back on the bus.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use openvln_e2e::*;
use openvln_recording::read_recording;

#[test]
fn a_recorded_evaluation_validates_survives_a_kill_and_replays() {
    let dir = scratch("recording");
    let data = small_dataset(&dir, 8);
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    let mut stack = Stack::start(&logs, 2, &["--policy", "random", "--data", &s(&data)]);
    let e = stack.endpoint.clone();
    let (kept, killed) = (dir.join("kept.mcap"), dir.join("killed.mcap"));
    for (name, file) in [("recorder", &kept), ("recorder-killed", &killed)] {
        stack.procs.spawn(
            name,
            &logs,
            &[
                "serve",
                "recorder",
                "--connect",
                &e,
                "--id",
                name,
                "--out",
                &s(file),
            ],
        );
    }
    let bus = client(&e);
    wait_for("the recorders", Duration::from_secs(30), || {
        ["recorder", "recorder-killed"]
            .iter()
            .all(|id| status_of(&bus, "recorder", id).is_some())
    });
    let out = dir.join("eval");
    stack.eval(&[
        "eval",
        "--policy",
        "random",
        "--data",
        &s(&data),
        "--out",
        &s(&out),
        "--name",
        "m",
        "--seed",
        "7",
        "--run",
        "rec",
    ]);
    let expected = results_by_id(&out.join("m_test_seen_l1.jsonl"));
    assert_eq!(expected.len(), 8);
    // Past the recorders' flush period, one dies and one stops as asked.
    std::thread::sleep(Duration::from_millis(2500));
    stack.procs.kill("recorder-killed");
    assert!(
        stack.procs.terminate("recorder").success(),
        "{}",
        stack.logs()
    );

    let rec = read_recording(&kept).unwrap();
    assert!(rec.truncated.is_none(), "{:?}", rec.truncated);
    let results: Vec<&openvln_recording::Recorded> = rec
        .puts
        .iter()
        .filter(|p| p.key.starts_with("openvln/results/rec/"))
        .collect();
    let mut ids: Vec<String> = results
        .iter()
        .map(|p| {
            let v: serde_json::Value = serde_json::from_slice(&p.payload).unwrap();
            v["result"]["episode_id"].as_str().unwrap().to_string()
        })
        .collect();
    ids.sort();
    let mut want: Vec<String> = expected.iter().map(|(id, _)| id.clone()).collect();
    want.sort();
    assert_eq!(ids, want, "every result exactly once");
    let poses = rec
        .puts
        .iter()
        .filter(|p| p.key.starts_with("openvln/poses/"))
        .count() as u64;
    assert!(poses > 0, "no live poses recorded");
    let announced: Vec<serde_json::Value> = rec
        .puts
        .iter()
        .filter(|p| p.key.starts_with("openvln/episodes/"))
        .map(|p| serde_json::from_slice(&p.payload).unwrap())
        .collect();
    assert_eq!(
        announced.len(),
        2 * expected.len(),
        "each episode announced at its start and its end"
    );
    assert_eq!(
        announced.iter().filter(|e| e["end"].is_string()).count(),
        expected.len(),
        "an end reason per episode"
    );
    // Messages on the per-UAV topics `/uav/{worker}...{suffix}`.
    let uav_topics = |suffix: &str| -> u64 {
        rec.by_topic
            .iter()
            .filter(|(t, _)| t.starts_with("/uav/") && t.ends_with(suffix))
            .map(|(_, n)| n)
            .sum()
    };
    assert_eq!(
        uav_topics("/reference"),
        expected.len() as u64,
        "a reference path per episode"
    );
    assert_eq!(uav_topics("/pose"), poses, "a Foxglove pose per live pose");
    assert_eq!(rec.by_topic.get("/tf"), Some(&poses));
    let frames = rec
        .puts
        .iter()
        .filter(|p| p.key.starts_with("openvln/cameras/"))
        .count() as u64;
    assert!(frames > 0, "no camera frames recorded");
    for kind in ["/rgb", "/depth"] {
        assert_eq!(
            uav_topics(kind),
            5 * frames,
            "an image of each view per frame put ({kind})"
        );
    }
    assert!(
        rec.by_topic.get("/scene").is_some_and(|n| *n >= 1),
        "{:?}",
        rec.by_topic
    );
    assert!(
        rec.by_topic
            .keys()
            .any(|t| t.starts_with("openvln/metrics/rec/")),
        "the metrics were polled: {:?}",
        rec.by_topic
    );

    // Python reads the same messages and every JSON one fits its schema.
    let report = validate_mcap(&kept, false);
    let by_topic: BTreeMap<String, u64> =
        serde_json::from_value(report["by_topic"].clone()).unwrap();
    assert_eq!(by_topic, rec.by_topic, "{report}");
    for name in [
        "foxglove.PoseInFrame",
        "foxglove.FrameTransform",
        "foxglove.PosesInFrame",
        "foxglove.SceneUpdate",
        "foxglove.RawImage",
        "openvln.AcceptedResult",
        "openvln.LiveEpisode",
        "openvln.LivePose",
    ] {
        assert!(
            report["schemas"]
                .as_array()
                .unwrap()
                .iter()
                .any(|n| n == name),
            "{name}: {report}"
        );
        // Foxglove's own definitions (its published schema package) accept them too.
        if name.starts_with("foxglove.") {
            assert!(
                report["official"][name].as_u64().unwrap_or(0) > 0,
                "{name} not checked against Foxglove's schema: {report}"
            );
        }
    }

    // The killed recorder's file: no summary, readable to its last chunk, which holds every
    // result (they came more than a flush period before the kill).
    let cut = read_recording(&killed).unwrap();
    let cut_results = cut
        .puts
        .iter()
        .filter(|p| p.key.starts_with("openvln/results/rec/"))
        .count();
    assert_eq!(cut_results, 8, "{:?}", cut.by_topic);
    let report = validate_mcap(&killed, true);
    assert_eq!(
        report["messages"].as_u64().unwrap(),
        cut.by_topic.values().sum::<u64>(),
        "{report}"
    );

    // Replay: the recorded puts come back on their keys, byte for byte.
    type Heard = Vec<(String, Vec<u8>)>;
    let heard: Arc<Mutex<Heard>> = Arc::default();
    let h = heard.clone();
    let _sub = bus
        .subscribe_raw("openvln/results/rec/**", move |k, _, p| {
            h.lock().unwrap().push((k.to_string(), p.to_vec()))
        })
        .unwrap();
    run_ok(&["replay", &s(&kept), "--connect", &e, "--speed", "0"]);
    wait_for("the replayed results", Duration::from_secs(20), || {
        heard.lock().unwrap().len() >= 8
    });
    let mut got = heard.lock().unwrap().clone();
    let mut sent: Vec<(String, Vec<u8>)> = results
        .iter()
        .map(|p| (p.key.clone(), p.payload.clone()))
        .collect();
    got.sort();
    sent.sort();
    assert_eq!(got, sent);
    bus.close();
    let _ = std::fs::remove_dir_all(&dir);
}
