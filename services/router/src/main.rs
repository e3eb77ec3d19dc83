//! `openvln-router`: runs our Zenoh router (REST plugin linked in) until SIGINT/SIGTERM.
//! The logic lives in the library (`openvln_router::run`).

use std::process::ExitCode;

use clap::Parser;
use openvln_router::RouterArgs;

#[derive(Parser)]
#[command(
    name = "openvln-router",
    version,
    about = "The openvln Zenoh router, with the REST plugin built in (multicast scouting off)"
)]
struct Args {
    #[command(flatten)]
    router: RouterArgs,
}

fn main() -> ExitCode {
    // Installed before the router starts, so the REST plugin does not install its own
    // (on stdout). RUST_LOG overrides the default.
    openvln_router::init_logging("warn,openvln_router=info");
    let args = match Args::try_parse() {
        Ok(args) => args,
        Err(e) if e.use_stderr() => {
            let _ = e.print();
            return ExitCode::FAILURE;
        }
        Err(e) => e.exit(),
    };
    match args.router.options().and_then(openvln_router::run) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // Every RouterError message already names its cause.
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
