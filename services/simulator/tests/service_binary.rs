//! The service binary flies episode specs from stdin, skips bad lines (malformed JSON, non-UTF-8,
//! over-long) with their line numbers, keeps serving, and reports fatal errors once.

use std::io::Write;
use std::process::{Command, Output, Stdio};

use openvln_schemas::lines::MAX_LINE_BYTES;
use openvln_simulator::city::{CityConfig, generate_scene};
use openvln_simulator::route::scripted_episode;
use openvln_simulator::world::World;

fn binary() -> Command {
    Command::new(env!("CARGO_BIN_EXE_openvln-simulator"))
}

/// Runs the binary on `input` (written from a thread, so a child that stops reading cannot
/// deadlock the test) and collects its output.
fn serve(input: Vec<u8>) -> Output {
    let mut child = binary()
        .env("RUST_BACKTRACE", "1")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || {
        // A child that exits early closes the pipe; the assertions below report that.
        let _ = stdin.write_all(&input);
    });
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap();
    out
}

#[test]
fn binary_serves_episodes_and_survives_bad_lines() {
    let world = World::new(generate_scene(0, &CityConfig::default()).unwrap());
    let spec = world
        .scene()
        .objects()
        .find_map(|o| scripted_episode(&world, o, 60.0, 1))
        .unwrap();
    let line = serde_json::to_string(&spec).unwrap();
    let mut input = Vec::new();
    // Line 1: truncated JSON; 3: not UTF-8; 5: three times the length cap, no newline until its
    // end; 7: not JSON at all. Every even line is a valid episode and must still be flown.
    input.extend_from_slice(b"{\"id\": \"truncated\n");
    input.extend_from_slice(format!("{line}\n").as_bytes());
    input.extend_from_slice(b"\xff\xfe\n");
    input.extend_from_slice(format!("{line}\n").as_bytes());
    input.extend(std::iter::repeat_n(b'a', 3 * MAX_LINE_BYTES));
    input.push(b'\n');
    input.extend_from_slice(format!("{line}\n").as_bytes());
    input.extend_from_slice(b"not json\n");
    input.extend_from_slice(line.as_bytes()); // the last line needs no newline
    let out = serve(input);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{:?}\n{stderr}", out.status);
    let stdout = String::from_utf8(out.stdout).unwrap();
    let results: Vec<openvln_schemas::EpisodeResult> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(results.len(), 4, "{stderr}");
    for r in &results {
        assert_eq!(r.episode_id, spec.id);
        assert!(r.metrics.success);
    }
    for expected in [
        "stdin:1: malformed episode",
        "stdin:3: not valid UTF-8",
        "stdin:5: line longer than",
        "stdin:7: malformed episode",
    ] {
        assert!(
            stderr.contains(expected),
            "missing {expected:?} in\n{stderr}"
        );
    }
    for good in [2, 4, 6, 8] {
        assert!(
            !stderr.contains(&format!("stdin:{good}:")),
            "line {good} is valid:\n{stderr}"
        );
    }
    assert!(
        !stderr.contains('\u{1b}'),
        "no colour codes when stderr is not a terminal:\n{stderr}"
    );
}

#[test]
fn fatal_errors_print_once_without_a_backtrace() {
    let out = binary()
        .args(["--config", "/nonexistent/sim.toml"])
        .env("RUST_BACKTRACE", "1")
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert_eq!(stderr.matches("error:").count(), 1, "{stderr}");
    assert!(
        stderr.starts_with("error: ") && stderr.contains("/nonexistent/sim.toml"),
        "{stderr}"
    );
    assert!(
        !stderr.contains("backtrace") && !stderr.contains("Caused by"),
        "{stderr}"
    );

    // A bad setting names its field and where it came from.
    let out = binary()
        .env("OPENVLN_SIM__CITY__OBJECT_COUNT", "100000000")
        .env("RUST_BACKTRACE", "1")
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("city.object_count") && stderr.contains("OPENVLN_SIM__CITY__OBJECT_COUNT"),
        "{stderr}"
    );
}

#[test]
fn a_negative_value_is_reported_as_a_bad_value() {
    let out = binary()
        .args(["--level", "-1"])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.starts_with("error: invalid value '-1'"), "{stderr}");
}
