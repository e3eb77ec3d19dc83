//! The live dashboard in a real browser: `openvln up eval` starts it (installed by
//! scripts/install-python), headless Chromium (Debian's package; scripts/test installs it)
//! renders it with software WebGL, and tests/python/dashboard_check.py checks the pixels: not
//! blank, buildings drawn in their colours, the UAV's marker on screen and moving between two
//! screenshots. With OPENVLN_BLESS=1 the second screenshot becomes the README's (docs/).

use std::process::Command;
use std::time::Duration;

use openvln_e2e::*;

#[test]
fn the_dashboard_draws_the_city_and_a_flying_uav_in_chromium() {
    let chromium = ["chromium", "chromium-browser"]
        .into_iter()
        .find(|c| Command::new(c).arg("--version").output().is_ok())
        .expect("Chromium is not installed: scripts/test installs Debian's chromium (as root)");
    let venv = venv();
    let d = scratch("dashboard");
    let scene = 2;
    let data = small_dataset_in(&d, 24, &[scene]);
    let (hub, page) = (free_port(), free_port());
    let logs = d.join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    let mut procs = Procs::default();
    let mut up = openvln();
    up.args(["up", "eval", "--policy", "fixed", "--data"])
        .arg(&data)
        .arg("--out")
        .arg(d.join("out"))
        .args(["--workers", "1", "--port", &hub.to_string()])
        .args(["--dashboard-port", &page.to_string(), "--linger-s", "600"])
        // A human pace, so that the UAV is seen flying.
        .env("OPENVLN_WORKER__PACE_HZ", "3")
        .env("OPENVLN_VENV", &venv);
    procs.spawn_cmd("up", &logs, &mut up);
    wait_for("the dashboard's page", Duration::from_secs(60), || {
        std::net::TcpStream::connect(("127.0.0.1", page)).is_ok()
    });
    let shots = d.join("shots");
    let out = Command::new(venv.join("bin/python"))
        .arg(repo().join("tests/python/dashboard_check.py"))
        .args(["--url", &format!("http://127.0.0.1:{page}/")])
        .args(["--connect", &format!("tcp/127.0.0.1:{hub}")])
        .args(["--scene", &scene.to_string(), "--chromium", chromium])
        .arg("--out")
        .arg(&shots)
        .output()
        .unwrap();
    let log = std::fs::read_to_string(logs.join("up.log")).unwrap_or_default();
    let report = String::from_utf8_lossy(&out.stdout);
    eprintln!("{}\n{report}", String::from_utf8_lossy(&out.stderr));
    // The dashboard's own account of its update rate under this evaluation.
    for line in log.lines().filter(|l| l.contains("updates/s")) {
        eprintln!("{line}");
    }
    assert!(
        out.status.success(),
        "the dashboard check failed: {report}\nscreenshots in {}\n--- up ---\n{log}",
        shots.display()
    );
    let report: serde_json::Value = serde_json::from_str(report.trim()).unwrap();
    assert_eq!(report["ok"], true, "{report}");
    if std::env::var_os("OPENVLN_BLESS").is_some() {
        let docs = repo().join("docs");
        std::fs::create_dir_all(&docs).unwrap();
        // The later shot: by then the panels have streamed too.
        std::fs::copy(shots.join("shot2.png"), docs.join("dashboard.png")).unwrap();
    }
}

#[test]
fn the_dashboards_python_unit_tests_pass() {
    succeeded(
        Command::new(venv().join("bin/python"))
            .args(["-m", "unittest", "discover", "-s"])
            .arg(repo().join("dashboards/tests")),
        "dashboards/tests",
    );
}
