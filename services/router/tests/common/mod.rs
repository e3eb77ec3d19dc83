//! Helpers shared by the router's integration tests: free ports, a router on loopback, a zenoh
//! session that serves JSON on a key, and a tiny HTTP/1.1 GET. Every wait is bounded.

#![allow(dead_code)] // each test binary uses its own subset

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::time::{Duration, Instant};

use openvln_router::{Router, RouterOptions};
use zenoh::Wait;
use zenoh::bytes::Encoding;

/// A port that was free a moment ago (the OS picks it; another process may take it before we
/// bind it again, which fails the test loudly rather than hanging it).
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .expect("bind an ephemeral port")
        .local_addr()
        .unwrap()
        .port()
}

/// A router on loopback with REST on; the [`Router`] closes it when dropped, on every path.
pub fn start_router() -> (Router, u16, u16) {
    let (zenoh_port, rest_port) = (free_port(), free_port());
    let router = openvln_router::start(RouterOptions {
        listen: vec![format!("tcp/127.0.0.1:{zenoh_port}")],
        rest_port: Some(rest_port),
        ..Default::default()
    })
    .expect("router starts");
    (router, zenoh_port, rest_port)
}

/// A client session of the router on `port`, multicast scouting off.
pub fn client_session(port: u16) -> zenoh::Session {
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", r#""client""#).unwrap();
    config
        .insert_json5("connect/endpoints", &format!(r#"["tcp/127.0.0.1:{port}"]"#))
        .unwrap();
    config
        .insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    zenoh::open(config).wait().expect("client session opens")
}

/// Serves `json` (as `application/json`) on `key` until the queryable is dropped.
pub fn serve_json(
    session: &zenoh::Session,
    key: &'static str,
    json: String,
) -> zenoh::query::Queryable<()> {
    session
        .declare_queryable(key)
        .callback(move |query| {
            let _ = query
                .reply(key, json.clone())
                .encoding(Encoding::APPLICATION_JSON)
                .wait();
        })
        .wait()
        .expect("queryable declared")
}

/// An HTTP/1.1 GET of `path` on 127.0.0.1:`port`: (status code, body). Handles a
/// `Content-Length` body, a chunked body and a body that ends with the connection.
pub fn http_get(port: u16, path: &str) -> std::io::Result<(u16, String)> {
    let mut stream = TcpStream::connect_timeout(
        &format!("127.0.0.1:{port}").parse().unwrap(),
        Duration::from_secs(5),
    )?;
    stream.set_read_timeout(Some(Duration::from_secs(15)))?;
    stream.set_write_timeout(Some(Duration::from_secs(5)))?;
    write!(
        stream,
        "GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nAccept: application/json\r\nConnection: close\r\n\r\n"
    )?;
    let mut raw = Vec::new();
    stream.read_to_end(&mut raw)?;
    let bad = |what: &str| std::io::Error::new(std::io::ErrorKind::InvalidData, what.to_string());
    let split = raw
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .ok_or_else(|| bad("no header end"))?;
    let head = String::from_utf8_lossy(&raw[..split]).to_string();
    let mut body = raw[split + 4..].to_vec();
    let status: u16 = head
        .split_whitespace()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| bad("no status code"))?;
    let header = |name: &str| {
        head.lines().skip(1).find_map(|l| {
            let (k, v) = l.split_once(':')?;
            k.trim()
                .eq_ignore_ascii_case(name)
                .then(|| v.trim().to_string())
        })
    };
    if header("transfer-encoding").is_some_and(|v| v.eq_ignore_ascii_case("chunked")) {
        let mut out = Vec::new();
        let mut rest = &body[..];
        loop {
            let eol = rest
                .windows(2)
                .position(|w| w == b"\r\n")
                .ok_or_else(|| bad("chunk size"))?;
            let size_text = String::from_utf8_lossy(&rest[..eol]).to_string();
            let size = usize::from_str_radix(size_text.split(';').next().unwrap().trim(), 16)
                .map_err(|_| bad("chunk size"))?;
            rest = &rest[eol + 2..];
            if size == 0 {
                break;
            }
            if rest.len() < size + 2 {
                return Err(bad("short chunk"));
            }
            out.extend_from_slice(&rest[..size]);
            rest = &rest[size + 2..];
        }
        body = out;
    } else if let Some(len) = header("content-length").and_then(|v| v.parse::<usize>().ok()) {
        body.truncate(len);
    }
    Ok((status, String::from_utf8_lossy(&body).to_string()))
}

/// Retries `f` every 50 ms until it returns `Some` or `timeout` passes.
pub fn until<T>(timeout: Duration, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(v) = f() {
            return Some(v);
        }
        if Instant::now() >= deadline {
            return None;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}
