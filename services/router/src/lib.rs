//! `openvln-router`: our Zenoh router. It is zenoh 1.10.2 in router mode with the REST plugin
//! (`zenoh-plugin-rest` 1.10.2) linked statically, so one `cargo build` gives a router that
//! answers `curl http://HOST:8000/openvln/metrics/**`: no `zenohd`, no plugin `.so` to match
//! against the router's rustc and zenoh version.
//!
//! Configuration (everything else is zenoh's router default):
//! - `mode: router`; `listen/endpoints` from [`RouterOptions::listen`] (default
//!   [`DEFAULT_LISTEN`], loopback only; pass `tcp/0.0.0.0:7447` to serve other hosts);
//! - multicast scouting off: services find the router through `--connect`, never by multicast;
//! - timestamping on (the router default), so storages and late joiners see ordered samples;
//! - the admin space on, read only (`curl http://HOST:PORT/@/local/router`);
//! - REST on [`RouterOptions::rest_port`] (`None` = no HTTP server). The HTTP server binds to the
//!   IP of the first listen endpoint (so the loopback default keeps REST on loopback too, and
//!   `tcp/0.0.0.0:7447` opens it on every interface); a host name or no listen endpoint binds it
//!   to every interface. REST has no authentication: keep it on loopback unless the network is
//!   trusted.
//! - Off by default, for a deployment across hosts: user/password log-in against
//!   [`RouterOptions::credentials`], access control from [`RouterOptions::acl`] (the table in
//!   `deploy/acl.toml`, see [`acl`]; its refusals are logged by [`refusals`]), and TLS on
//!   `tls/HOST:PORT` endpoints with the files of [`RouterOptions::tls`] (mutual TLS optional).
//!
//! ```no_run
//! let router = openvln_router::start(openvln_router::RouterOptions::default())?;
//! // ... sessions connect to tcp/127.0.0.1:7447, curl http://127.0.0.1:8000/openvln/** ...
//! router.close()?; // or drop it
//! # Ok::<(), openvln_router::RouterError>(())
//! ```
//!
//! Logging: the REST plugin installs a global `tracing` subscriber (on stdout, level from
//! `RUST_LOG`, else `error`) when the process has none yet. A program that logs should install
//! its own subscriber before [`start`], as the `openvln-router` binary does.
//!
//! [`start`] and [`Router::close`] are blocking calls; they run their async work on a thread of
//! their own, so they may also be called from inside an async runtime.

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use std::path::PathBuf;

pub use openvln_bus::TlsFiles;
use zenoh::internal::plugins::PluginsManager;
use zenoh::internal::runtime::{Runtime, RuntimeBuilder};

pub mod acl;
mod args;
pub mod refusals;

pub use acl::AclTable;
pub use args::RouterArgs;

/// Where the router listens when [`RouterOptions::listen`] is empty: loopback, zenoh's port.
pub const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";
/// The REST port the binary and [`RouterOptions::default`] use (zenohd's documented port).
pub const DEFAULT_REST_PORT: u16 = 8000;
/// The id the REST plugin has in the router's config (`plugins/rest/...`) and admin space.
const REST_PLUGIN: &str = "rest";
/// How long [`start`] waits for the HTTP server to accept connections.
const REST_READY_TIMEOUT: Duration = Duration::from_secs(10);
/// How long [`Router::close`] gives zenoh to close its links, and Tokio to stop the HTTP server.
const CLOSE_TIMEOUT: Duration = Duration::from_secs(5);

/// What the router listens on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RouterOptions {
    /// Zenoh endpoints to listen on, e.g. `tcp/127.0.0.1:7447` or `tcp/0.0.0.0:7447`; empty
    /// means [`DEFAULT_LISTEN`].
    pub listen: Vec<String>,
    /// The REST plugin's HTTP port (1..=65535); `None` runs no HTTP server.
    pub rest_port: Option<u16>,
    /// The IP the REST server binds to; `None` (the default): the first listen endpoint's (see
    /// the crate docs). `127.0.0.1` keeps REST for a reverse proxy on the same host.
    pub rest_ip: Option<IpAddr>,
    /// Who may say what; `None` (the default) lets every session say anything.
    pub acl: Option<AclTable>,
    /// Zenoh's user/password dictionary (`user:password` lines, `scripts/make-credentials`);
    /// with it, a session that does not log in with one of them cannot connect. Needed by `acl`,
    /// whose identities are these user names. Default: none.
    pub credentials: Option<PathBuf>,
    /// Certificate, key and CA for `tls/` listen endpoints. Default: none.
    pub tls: TlsFiles,
}

impl Default for RouterOptions {
    fn default() -> Self {
        Self {
            listen: vec![DEFAULT_LISTEN.to_string()],
            rest_port: Some(DEFAULT_REST_PORT),
            rest_ip: None,
            acl: None,
            credentials: None,
            tls: TlsFiles::default(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RouterError {
    #[error("bad router option: {0}")]
    Options(String),
    #[error("access control table {path}: {message}")]
    Acl { path: String, message: String },
    #[error("REST port {addr} is not free: {source}")]
    RestPort {
        addr: SocketAddr,
        #[source]
        source: std::io::Error,
    },
    #[error("the REST plugin did not start on {0} (see the log for why)")]
    RestNotStarted(SocketAddr),
    #[error("the REST server on {0} did not accept connections within {1:?}")]
    RestNotReady(SocketAddr, Duration),
    #[error("zenoh router: {0}")]
    Zenoh(String),
    #[error("cannot start the router's threads: {0}")]
    Threads(#[source] std::io::Error),
    #[error("cannot install the SIGINT/SIGTERM handlers: {0}")]
    Signals(#[source] std::io::Error),
}

fn zerr(e: impl std::fmt::Display) -> RouterError {
    RouterError::Zenoh(without_source_locations(&e.to_string()))
}

/// Zenoh's error messages end each cause with ` at /path/to/file.rs:LINE.`; a user needs the
/// cause, not our dependencies' source paths.
fn without_source_locations(msg: &str) -> String {
    let mut out = String::with_capacity(msg.len());
    let mut rest = msg;
    while let Some(i) = rest.find(" at ") {
        let tail = &rest[i + 4..];
        let end = tail
            .find(|c: char| c.is_whitespace() || c == ']')
            .unwrap_or(tail.len());
        let location = tail[..end].trim_end_matches('.');
        let is_location = location.rsplit_once(':').is_some_and(|(file, line)| {
            file.ends_with(".rs") && !line.is_empty() && line.chars().all(|c| c.is_ascii_digit())
        });
        out.push_str(&rest[..i]);
        if !is_location {
            out.push_str(" at ");
            out.push_str(&tail[..end]);
        }
        rest = &tail[end..];
    }
    out.push_str(rest);
    out.trim_end().to_string()
}

/// The listen endpoints the router will use: [`RouterOptions::listen`], or [`DEFAULT_LISTEN`].
pub fn listen_endpoints(options: &RouterOptions) -> Vec<String> {
    if options.listen.is_empty() {
        vec![DEFAULT_LISTEN.to_string()]
    } else {
        options.listen.clone()
    }
}

/// The socket address the REST server binds to, or `None` when REST is off (see the crate docs
/// for the rule).
pub fn rest_addr(options: &RouterOptions) -> Result<Option<SocketAddr>, RouterError> {
    let Some(port) = options.rest_port else {
        return Ok(None);
    };
    if port == 0 {
        return Err(RouterError::Options(
            "REST port 0: give a port, or no port to run without REST".into(),
        ));
    }
    let ip = options.rest_ip.unwrap_or_else(|| {
        listen_endpoints(options)
            .first()
            .and_then(|e| endpoint_ip(e))
            .unwrap_or(IpAddr::V6(Ipv6Addr::UNSPECIFIED))
    });
    Ok(Some(SocketAddr::new(ip, port)))
}

/// The IP of an endpoint such as `tcp/127.0.0.1:7447`, `tcp/[::1]:7447#iface=lo` or
/// `tcp/localhost:7447`; `None` for any other host name.
fn endpoint_ip(endpoint: &str) -> Option<IpAddr> {
    let address = endpoint.split_once('/').map_or(endpoint, |(_, a)| a);
    let address = address.split(['?', '#']).next().unwrap_or(address);
    let (host, _port) = address.rsplit_once(':')?;
    let host = host.trim_start_matches('[').trim_end_matches(']');
    if host.eq_ignore_ascii_case("localhost") {
        return Some(IpAddr::V4(Ipv4Addr::LOCALHOST));
    }
    host.parse().ok()
}

/// The zenoh config [`start`] runs (for inspection and tests).
pub fn config(options: &RouterOptions) -> Result<zenoh::Config, RouterError> {
    let bad = |what: &str, e: zenoh::Error| RouterError::Options(format!("{what}: {e}"));
    let mut config = zenoh::Config::default();
    config
        .insert_json5("mode", r#""router""#)
        .map_err(|e| bad("mode", e))?;
    let listen = listen_endpoints(options);
    let listen_json = openvln_bus::json5_text(&listen);
    config
        .insert_json5("listen/endpoints", &listen_json)
        .map_err(|e| bad(&format!("listen endpoints {listen:?}"), e))?;
    config
        .insert_json5("scouting/multicast/enabled", "false")
        .map_err(|e| bad("scouting", e))?;
    config
        .insert_json5("adminspace/enabled", "true")
        .map_err(|e| bad("adminspace", e))?;
    if let Some(addr) = rest_addr(options)? {
        config
            .insert_json5(
                &format!("plugins/{REST_PLUGIN}/http_port"),
                &format!(r#""{addr}""#),
            )
            .map_err(|e| bad("REST port", e))?;
    }
    if let Some(file) = &options.credentials {
        if !file.is_file() {
            return Err(RouterError::Options(format!(
                "credentials: no such file {} (make one with scripts/make-credentials)",
                file.display()
            )));
        }
        let path = openvln_bus::json5_text(&file.to_string_lossy());
        config
            .insert_json5("transport/auth/usrpwd/dictionary_file", &path)
            .map_err(|e| bad("credentials", e))?;
    }
    if let Some(acl) = &options.acl {
        // The REST plugin speaks for the router itself, past the access control.
        if let Some(addr) = rest_addr(options)?
            && !addr.ip().is_loopback()
        {
            return Err(RouterError::Options(format!(
                "REST on {addr} would bypass the access control (it has none of its own): bind it to loopback (--rest-ip 127.0.0.1, behind the compose file's proxy) or turn it off (--rest-port 0)"
            )));
        }
        if options.credentials.is_none() {
            return Err(RouterError::Options(
                "access control names identities by the user they log in as: give credentials too"
                    .into(),
            ));
        }
        config
            .insert_json5("access_control", &openvln_bus::json5_text(&acl.to_zenoh()))
            .map_err(|e| bad("access control", e))?;
    }
    if options.tls.is_set() || listen.iter().any(|e| e.starts_with("tls/")) {
        options
            .tls
            .validate(&listen, &[])
            .map_err(RouterError::Options)?;
        options
            .tls
            .apply(&mut config)
            .map_err(RouterError::Options)?;
    }
    Ok(config)
}

/// Logs to stderr (`RUST_LOG`, else `default_filter`; colours only on a terminal), with the
/// access control's refusals at `warn` ([`refusals`]). For binaries that may run a router.
pub fn init_logging(default_filter: &str) {
    use std::io::IsTerminal;
    use tracing_subscriber::prelude::*;
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default_filter))
        .add_directive(
            openvln_bus::NO_CONFIG_DUMP
                .parse()
                .expect("a valid directive"),
        );
    let fmt = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_filter(filter);
    let _ = tracing_subscriber::registry()
        .with(fmt)
        .with(refusals::layer())
        .try_init();
}

/// A running router. Dropping it (or [`Router::close`]) stops it: the zenoh runtime closes its
/// links and the HTTP server stops, freeing both ports.
pub struct Router {
    tokio: Option<tokio::runtime::Runtime>,
    runtime: Option<Runtime>,
    rest: Option<SocketAddr>,
    listen: Vec<String>,
}

impl std::fmt::Debug for Router {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Router")
            .field("zid", &self.zid())
            .field("listen", &self.listen)
            .field("rest", &self.rest)
            .finish()
    }
}

/// Starts a router; it runs until the returned [`Router`] is closed or dropped. Returns once the
/// zenoh listeners are bound and (with REST on) the HTTP server accepts connections.
pub fn start(options: RouterOptions) -> Result<Router, RouterError> {
    let config = config(&options)?;
    let rest = rest_addr(&options)?;
    if let Some(addr) = rest {
        // The REST plugin only notices a bind failure that happens within 1 ms of its start,
        // and then only logs it: check the port first to report a busy one as an error.
        drop(TcpListener::bind(addr).map_err(|source| RouterError::RestPort { addr, source })?);
    }
    // The REST plugin spawns its HTTP server on the Tokio runtime it is started from (else on
    // a global one that lives as long as the process). Two workers: one for the server, one
    // spare for the plugin's `block_in_place` at start-up.
    let tokio = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("openvln-router")
        .enable_all()
        .build()
        .map_err(RouterError::Threads)?;
    let runtime = on_own_thread(|| {
        tokio.block_on(async {
            // On a worker thread: the plugin's `block_in_place` needs one.
            tokio::spawn(async move {
                let mut plugins = PluginsManager::static_plugins_only();
                if rest.is_some() {
                    // Not "required": a required plugin that fails to start panics inside
                    // zenoh; we check that it started below and return an error instead.
                    plugins.declare_static_plugin::<zenoh_plugin_rest::RestPlugin, &str>(
                        REST_PLUGIN,
                        false,
                    );
                }
                // build() also starts the plugins.
                RuntimeBuilder::new(config)
                    .plugins_manager(plugins)
                    .build()
                    .await
            })
            .await
        })
    })
    .map_err(|panic| RouterError::Zenoh(format!("router start panicked: {panic}")))?
    .map_err(|join| RouterError::Zenoh(format!("router start task failed: {join}")))?
    .map_err(zerr)?;
    let router = Router {
        tokio: Some(tokio),
        runtime: Some(runtime),
        rest,
        listen: listen_endpoints(&options),
    };
    // From here on every error path drops `router`, which closes what was started.
    if let Some(addr) = rest {
        let started = router
            .runtime()
            .plugins_manager()
            .started_plugin(REST_PLUGIN)
            .is_some();
        if !started {
            return Err(RouterError::RestNotStarted(addr));
        }
    }
    let mut runtime = router.runtime().clone();
    let tokio = router.tokio.as_ref().expect("set above");
    on_own_thread(|| tokio.block_on(async move { runtime.start().await }))
        .map_err(|panic| RouterError::Zenoh(format!("router start panicked: {panic}")))?
        .map_err(zerr)?;
    if let Some(addr) = rest {
        wait_accepting(addr, REST_READY_TIMEOUT)?;
    }
    tracing::info!(
        zid = %router.zid(),
        listen = ?router.listen,
        rest = ?router.rest.map(|a| format!("http://{a}")),
        "router started"
    );
    Ok(router)
}

/// Runs a router until SIGINT or SIGTERM, then closes it (for the `openvln-router` binary and
/// `openvln router`).
pub fn run(options: RouterOptions) -> Result<(), RouterError> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, stop.clone()).map_err(RouterError::Signals)?;
    }
    let router = start(options)?;
    for locator in router.locators() {
        eprintln!("openvln-router: zenoh on {locator}");
    }
    match router.rest_addr() {
        Some(addr) => eprintln!("openvln-router: REST on http://{addr}/"),
        None => eprintln!("openvln-router: REST off"),
    }
    while !stop.load(Ordering::SeqCst) {
        std::thread::sleep(Duration::from_millis(50));
    }
    tracing::info!("signal received, closing the router");
    router.close()
}

impl Router {
    fn runtime(&self) -> &Runtime {
        self.runtime
            .as_ref()
            .expect("the runtime lives until close")
    }

    /// The router's zenoh id.
    pub fn zid(&self) -> String {
        self.runtime
            .as_ref()
            .map(|r| r.zid().to_string())
            .unwrap_or_default()
    }

    /// The listen endpoints it was configured with.
    pub fn listen(&self) -> &[String] {
        &self.listen
    }

    /// The locators it actually listens on (e.g. `tcp/127.0.0.1:7447`).
    pub fn locators(&self) -> Vec<String> {
        self.runtime.as_ref().map_or_else(Vec::new, |r| {
            r.get_locators().iter().map(|l| l.to_string()).collect()
        })
    }

    /// Where the REST server listens, if it runs.
    pub fn rest_addr(&self) -> Option<SocketAddr> {
        self.rest
    }

    /// Stops the router: closes the zenoh runtime (its sessions' links and listeners), then the
    /// HTTP server. Dropping the router does the same and logs instead of returning an error.
    pub fn close(mut self) -> Result<(), RouterError> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> Result<(), RouterError> {
        let mut result = Ok(());
        if let (Some(runtime), Some(tokio)) = (self.runtime.take(), self.tokio.as_ref()) {
            result = on_own_thread(|| {
                tokio.block_on(async move { runtime.close().timeout(CLOSE_TIMEOUT).await })
            })
            .map_err(|panic| RouterError::Zenoh(format!("router close panicked: {panic}")))
            .and_then(|r| r.map_err(zerr));
        }
        if let Some(tokio) = self.tokio.take() {
            // Dropping the HTTP server's task closes its listening socket. Shut down on a
            // thread of our own: Tokio refuses to block inside an async context.
            let _ = on_own_thread(move || tokio.shutdown_timeout(CLOSE_TIMEOUT));
        }
        result
    }
}

impl Drop for Router {
    fn drop(&mut self) {
        if let Err(e) = self.shutdown() {
            tracing::warn!("closing the router: {e}");
        }
    }
}

/// Runs `f` on a fresh thread and waits for it: Tokio's `block_on` and `shutdown_timeout` panic
/// on a thread that is already inside an async runtime (the caller's may be). A panic in `f`
/// comes back as its message.
fn on_own_thread<T: Send>(f: impl FnOnce() -> T + Send) -> Result<T, String> {
    std::thread::scope(|s| {
        std::thread::Builder::new()
            .name("openvln-router-ctl".into())
            .spawn_scoped(s, f)
            .map_err(|e| e.to_string())?
            .join()
            .map_err(|p| {
                p.downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| p.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "unknown panic".into())
            })
    })
}

/// Waits until something accepts TCP connections on `addr` (its loopback twin for an
/// unspecified address).
fn wait_accepting(addr: SocketAddr, timeout: Duration) -> Result<(), RouterError> {
    let target = match addr.ip() {
        IpAddr::V4(ip) if ip.is_unspecified() => {
            SocketAddr::new(Ipv4Addr::LOCALHOST.into(), addr.port())
        }
        IpAddr::V6(ip) if ip.is_unspecified() => {
            SocketAddr::new(Ipv6Addr::LOCALHOST.into(), addr.port())
        }
        _ => addr,
    };
    let deadline = Instant::now() + timeout;
    loop {
        if TcpStream::connect_timeout(&target, Duration::from_millis(200)).is_ok() {
            return Ok(());
        }
        if Instant::now() >= deadline {
            return Err(RouterError::RestNotReady(addr, timeout));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rest_binds_to_the_first_listen_ip() {
        let opts = |listen: &[&str], port| RouterOptions {
            listen: listen.iter().map(|s| s.to_string()).collect(),
            rest_port: port,
            ..Default::default()
        };
        assert_eq!(
            rest_addr(&RouterOptions::default()).unwrap(),
            Some("127.0.0.1:8000".parse().unwrap())
        );
        assert_eq!(
            rest_addr(&opts(&["tcp/0.0.0.0:7447"], Some(9000))).unwrap(),
            Some("0.0.0.0:9000".parse().unwrap())
        );
        assert_eq!(
            rest_addr(&opts(&["tcp/[::1]:7447#iface=lo"], Some(1))).unwrap(),
            Some("[::1]:1".parse().unwrap())
        );
        assert_eq!(
            rest_addr(&opts(&["tcp/localhost:7447"], Some(1))).unwrap(),
            Some("127.0.0.1:1".parse().unwrap())
        );
        assert_eq!(
            rest_addr(&opts(&["tcp/router.lan:7447"], Some(1))).unwrap(),
            Some("[::]:1".parse().unwrap())
        );
        assert_eq!(
            rest_addr(&opts(&[], Some(2))).unwrap(),
            Some("127.0.0.1:2".parse().unwrap())
        );
        assert_eq!(
            rest_addr(&opts(&["tcp/127.0.0.1:7447"], None)).unwrap(),
            None
        );
        assert!(matches!(
            rest_addr(&opts(&[], Some(0))),
            Err(RouterError::Options(_))
        ));
        // Zenoh on every interface, REST on loopback only (for a reverse proxy).
        let proxied = RouterOptions {
            rest_ip: Some(Ipv4Addr::LOCALHOST.into()),
            ..opts(&["tcp/0.0.0.0:7447"], Some(8000))
        };
        assert_eq!(
            rest_addr(&proxied).unwrap(),
            Some("127.0.0.1:8000".parse().unwrap())
        );
    }

    #[test]
    fn config_is_a_router_without_multicast() {
        let c = config(&RouterOptions::default()).unwrap();
        let json = |k: &str| c.get_json(k).unwrap();
        assert_eq!(json("mode"), r#""router""#);
        assert_eq!(json("listen/endpoints"), r#"["tcp/127.0.0.1:7447"]"#);
        assert_eq!(json("scouting/multicast/enabled"), "false");
        assert_eq!(json("plugins/rest/http_port"), r#""127.0.0.1:8000""#);
    }

    #[test]
    fn zenoh_source_locations_are_dropped() {
        let msg = "Can not create a new TCP listener bound to tcp/127.0.0.1:1: [127.0.0.1:1: \
                   Address already in use (os error 98) at /r/zenoh-link-commons-1.10.2/src/tcp.rs:61.] \
                   at /r/zenoh-link-tcp-1.10.2/src/unicast.rs:338.";
        assert_eq!(
            without_source_locations(msg),
            "Can not create a new TCP listener bound to tcp/127.0.0.1:1: [127.0.0.1:1: \
             Address already in use (os error 98)]"
        );
        assert_eq!(without_source_locations("meet at noon"), "meet at noon");
    }

    #[test]
    fn security_options_become_zenoh_settings_or_clear_errors() {
        let dir = std::env::temp_dir().join(format!("openvln-router-sec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let dict = dir.join("router.credentials");
        std::fs::write(&dict, "dashboard:pw\n").unwrap();
        let acl = AclTable::parse("[identity.dashboard]\nsubscribe = [\"openvln/**\"]\n").unwrap();
        let c = config(&RouterOptions {
            acl: Some(acl.clone()),
            credentials: Some(dict.clone()),
            ..Default::default()
        })
        .unwrap();
        assert_eq!(c.get_json("access_control/enabled").unwrap(), "true");
        assert!(
            c.get_json("transport/auth/usrpwd/dictionary_file")
                .unwrap()
                .contains("router.credentials")
        );
        let err = |o: RouterOptions| config(&o).unwrap_err().to_string();
        let e = err(RouterOptions {
            acl: Some(acl.clone()),
            ..Default::default()
        });
        assert!(e.contains("give credentials"), "{e}");
        let e = err(RouterOptions {
            listen: vec!["tcp/0.0.0.0:7447".into()],
            acl: Some(acl),
            credentials: Some(dict.clone()),
            ..Default::default()
        });
        assert!(e.contains("bypass the access control"), "{e}");
        let e = err(RouterOptions {
            credentials: Some(dir.join("missing")),
            ..Default::default()
        });
        assert!(
            e.contains("no such file") && e.contains("make-credentials"),
            "{e}"
        );
        let e = err(RouterOptions {
            listen: vec!["tls/0.0.0.0:7447".into()],
            rest_port: None,
            ..Default::default()
        });
        assert!(e.contains("tls.certificate"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_bad_endpoint_is_an_option_error() {
        let opts = RouterOptions {
            listen: vec!["nonsense".into()],
            rest_port: None,
            ..Default::default()
        };
        assert!(
            matches!(config(&opts), Err(RouterError::Options(_))),
            "{:?}",
            config(&opts).err()
        );
    }
}
