//! The service binary flies episode specs from stdin, skips malformed lines, and keeps serving.

use std::io::Write;
use std::process::{Command, Stdio};

use openvln_simulator::city::{CityConfig, generate_scene};
use openvln_simulator::route::scripted_episode;
use openvln_simulator::world::World;

#[test]
fn binary_serves_episodes_and_survives_bad_lines() {
    let world = World::new(generate_scene(0, &CityConfig::default()).unwrap());
    let spec = world.scene().objects().find_map(|o| scripted_episode(&world, o, 60.0, 1)).unwrap();
    let line = serde_json::to_string(&spec).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_openvln-simulator"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let input = format!("{{\"id\": \"truncated\n{line}\n");
    child.stdin.take().unwrap().write_all(input.as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let stdout = String::from_utf8(out.stdout).unwrap();
    let results: Vec<openvln_schemas::EpisodeResult> = stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(results.len(), 1);
    assert_eq!(results[0].episode_id, spec.id);
    assert!(results[0].metrics.success);
    assert!(String::from_utf8_lossy(&out.stderr).contains("stdin:1: malformed episode"));
}
