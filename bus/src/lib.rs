//! `openvln-bus`: the one place that opens Zenoh. Services and the CLI get a [`Bus`] (a session
//! opened from [`BusConfig`]) and speak the wire contract of `openvln-schemas` through it: typed
//! puts, subscriptions and queryables whose payloads are encoded and checked here, liveliness
//! tokens, the status queryable every service answers ([`Presence`]) and clean shutdown on
//! SIGINT/SIGTERM ([`Shutdown`]).
//!
//! A payload that does not decode (wrong encoding, malformed, too large) is counted per key
//! expression, logged with its key and skipped: a handler only ever sees well-formed messages, so
//! no bad message can crash a service or change its state.

mod args;
mod config;
mod rejects;
mod session;
mod shutdown;
mod status;

pub use args::BusArgs;
pub use config::{BusConfig, ENV_PREFIX, Mode, PASSWORD_ENV, TlsFiles, json5_text};
pub use rejects::Rejects;
pub use session::{Bus, BusError, InFlight, Pending, Reply, Served};
pub use shutdown::Shutdown;
pub use status::{Counters, Presence};

/// A log directive every openvln binary adds whatever `RUST_LOG` says: zenoh 1.10.2 logs its
/// whole config, the log-in password with it, at `debug` when a session opens.
pub const NO_CONFIG_DUMP: &str = "zenoh::api::session=info";

/// Logs to stderr (tracing, `RUST_LOG` filter, default `info`), without colours off a terminal.
pub fn init_logging() {
    use std::io::IsTerminal;
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn"))
        .add_directive(NO_CONFIG_DUMP.parse().expect("a valid directive"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .try_init();
}

/// A service binary's main: logs to stderr, runs `run` until SIGINT/SIGTERM, prints
/// `error: ...` with its causes and exits 1 on failure.
pub fn service_main<E: std::fmt::Display>(
    run: impl FnOnce(&Shutdown) -> Result<(), E>,
) -> std::process::ExitCode {
    init_logging();
    let result = Shutdown::on_signals()
        .map_err(|e| e.to_string())
        .and_then(|s| run(&s).map_err(|e| e.to_string()));
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
