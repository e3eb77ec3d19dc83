//! `openvln-router`: runs our Zenoh router (REST plugin linked in) until SIGINT/SIGTERM.
//! The logic lives in the library (`openvln_router::run`).

use std::io::IsTerminal;
use std::process::ExitCode;

use clap::Parser;
use openvln_router::{DEFAULT_LISTEN, DEFAULT_REST_PORT, RouterOptions};
use tracing_subscriber::EnvFilter;

#[derive(Parser)]
#[command(
    name = "openvln-router",
    version,
    about = "The openvln Zenoh router, with the REST plugin built in (multicast scouting off)"
)]
struct Args {
    /// Zenoh endpoint to listen on; repeat for several. `tcp/0.0.0.0:7447` serves other hosts
    /// (and opens REST on every interface too).
    #[arg(long, value_name = "ENDPOINT", default_value = DEFAULT_LISTEN)]
    listen: Vec<String>,
    /// HTTP port of the REST API, bound to the first listen endpoint's IP; 0 turns REST off.
    #[arg(long, value_name = "PORT", default_value_t = DEFAULT_REST_PORT)]
    rest_port: u16,
}

fn main() -> ExitCode {
    // Installed before the router starts, so the REST plugin does not install its own
    // (on stdout). RUST_LOG overrides the default.
    let filter = EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| EnvFilter::new("warn,openvln_router=info"));
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_env_filter(filter)
        .init();
    let args = match Args::try_parse() {
        Ok(args) => args,
        Err(e) if e.use_stderr() => {
            let _ = e.print();
            return ExitCode::FAILURE;
        }
        Err(e) => e.exit(),
    };
    let options = RouterOptions {
        listen: args.listen,
        rest_port: (args.rest_port != 0).then_some(args.rest_port),
    };
    match openvln_router::run(options) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // Every RouterError message already names its cause.
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
