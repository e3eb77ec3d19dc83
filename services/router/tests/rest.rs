//! The router end to end on loopback: a zenoh session serves JSON on `openvln/metrics/test`, an
//! HTTP GET on the router's REST port reads it back; closing frees both ports; busy ports are
//! errors; the binary stops cleanly on SIGTERM.

mod common;

use std::net::TcpListener;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::*;
use openvln_router::{RouterError, RouterOptions};

const KEY: &str = "openvln/metrics/test";

#[test]
fn rest_get_returns_what_a_queryable_serves() {
    let (router, zenoh_port, rest_port) = start_router();
    assert_eq!(router.rest_addr().map(|a| a.port()), Some(rest_port));
    assert!(
        router
            .locators()
            .iter()
            .any(|l| l.ends_with(&format!(":{zenoh_port}"))),
        "{router:?}"
    );
    let session = client_session(zenoh_port);
    let value = serde_json::json!({"service": "test", "cpu": 0.5, "steps": 42});
    let _queryable = serve_json(&session, KEY, value.to_string());

    // The queryable reaches the router's routing table shortly after it is declared.
    let entries = until(Duration::from_secs(15), || {
        let (status, body) = http_get(rest_port, "/openvln/metrics/**").ok()?;
        assert_eq!(status, 200, "{body}");
        let entries: Vec<serde_json::Value> = serde_json::from_str(&body).expect("a JSON array");
        (!entries.is_empty()).then_some(entries)
    })
    .expect("the REST API answered with the queryable's reply within 15 s");
    let entry = entries
        .iter()
        .find(|e| e["key"] == KEY)
        .unwrap_or_else(|| panic!("{entries:?}"));
    assert_eq!(entry["value"], value, "{entry}");
    assert_eq!(entry["encoding"], "application/json", "{entry}");

    // The admin space is on (read only): `@/local/router` is the router itself.
    let (status, body) = http_get(rest_port, "/@/local/router").unwrap();
    assert_eq!(status, 200, "{body}");
    assert!(body.contains(&router.zid()), "{body}");

    drop(session);
    router.close().expect("router closes");
}

#[test]
fn close_and_drop_free_both_ports() {
    let (router, zenoh_port, rest_port) = start_router();
    router.close().unwrap();
    TcpListener::bind(("127.0.0.1", zenoh_port)).expect("zenoh port free after close");
    TcpListener::bind(("127.0.0.1", rest_port)).expect("REST port free after close");

    let (router, zenoh_port, rest_port) = start_router();
    drop(router);
    TcpListener::bind(("127.0.0.1", zenoh_port)).expect("zenoh port free after drop");
    TcpListener::bind(("127.0.0.1", rest_port)).expect("REST port free after drop");
}

#[test]
fn without_rest_port_there_is_no_http_server() {
    let zenoh_port = free_port();
    let router = openvln_router::start(RouterOptions {
        listen: vec![format!("tcp/127.0.0.1:{zenoh_port}")],
        rest_port: None,
        ..Default::default()
    })
    .unwrap();
    assert_eq!(router.rest_addr(), None);
    // Sessions still route through it.
    let session = client_session(zenoh_port);
    assert!(!session.zid().to_string().is_empty());
}

#[test]
fn a_busy_rest_port_is_an_error() {
    let taken = TcpListener::bind("127.0.0.1:0").unwrap();
    let rest_port = taken.local_addr().unwrap().port();
    let err = openvln_router::start(RouterOptions {
        listen: vec![format!("tcp/127.0.0.1:{}", free_port())],
        rest_port: Some(rest_port),
        ..Default::default()
    })
    .unwrap_err();
    assert!(matches!(err, RouterError::RestPort { .. }), "{err}");
}

#[test]
fn a_busy_zenoh_port_is_an_error_and_frees_the_rest_port() {
    let taken = TcpListener::bind("127.0.0.1:0").unwrap();
    let zenoh_port = taken.local_addr().unwrap().port();
    let rest_port = free_port();
    let err = openvln_router::start(RouterOptions {
        listen: vec![format!("tcp/127.0.0.1:{zenoh_port}")],
        rest_port: Some(rest_port),
        ..Default::default()
    })
    .unwrap_err();
    assert!(matches!(err, RouterError::Zenoh(_)), "{err}");
    TcpListener::bind(("127.0.0.1", rest_port)).expect("REST port freed after the failed start");
}

/// Kills the child on every path (a failed assertion included).
struct Child(std::process::Child);

impl Drop for Child {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn the_binary_serves_rest_and_stops_on_sigterm() {
    let (zenoh_port, rest_port) = (free_port(), free_port());
    let mut child = Child(
        Command::new(env!("CARGO_BIN_EXE_openvln-router"))
            .args(["--listen", &format!("tcp/127.0.0.1:{zenoh_port}")])
            .args(["--rest-port", &rest_port.to_string()])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("openvln-router runs"),
    );
    let answered = until(Duration::from_secs(20), || {
        assert!(
            child.0.try_wait().unwrap().is_none(),
            "openvln-router exited early"
        );
        http_get(rest_port, "/@/local/router")
            .ok()
            .filter(|(s, _)| *s == 200)
    });
    assert!(
        answered.is_some(),
        "the binary's REST API did not answer within 20 s"
    );

    let sigterm = Command::new("kill")
        .args(["-TERM", &child.0.id().to_string()])
        .status()
        .unwrap();
    assert!(sigterm.success());
    let deadline = Instant::now() + Duration::from_secs(15);
    let status = loop {
        if let Some(status) = child.0.try_wait().unwrap() {
            break status;
        }
        assert!(
            Instant::now() < deadline,
            "openvln-router did not stop within 15 s of SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut stderr = String::new();
    std::io::Read::read_to_string(child.0.stderr.as_mut().unwrap(), &mut stderr).unwrap();
    let mut stdout = String::new();
    std::io::Read::read_to_string(child.0.stdout.as_mut().unwrap(), &mut stdout).unwrap();
    assert!(status.success(), "exit {status}; stderr:\n{stderr}");
    assert!(
        stderr.contains(&format!("REST on http://127.0.0.1:{rest_port}/")),
        "{stderr}"
    );
    assert!(
        stdout.is_empty(),
        "the router writes nothing on stdout: {stdout}"
    );
}

#[test]
fn the_binary_reports_a_busy_port_and_exits_1() {
    let taken = TcpListener::bind("127.0.0.1:0").unwrap();
    let rest_port = taken.local_addr().unwrap().port();
    let out = Command::new(env!("CARGO_BIN_EXE_openvln-router"))
        .args(["--listen", &format!("tcp/127.0.0.1:{}", free_port())])
        .args(["--rest-port", &rest_port.to_string()])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "error: REST port 127.0.0.1:{rest_port} is not free"
        )),
        "{stderr}"
    );
}
