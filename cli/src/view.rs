//! What people see of an embedded stack (`openvln up`): the live dashboard (the Python
//! `openvln-dashboard`, started when installed), the recording, and how long the stack stays up
//! after its job so the results can be looked at.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Args;
use openvln_bus::Shutdown;

#[derive(Args, Clone)]
pub struct ViewArgs {
    /// Record everything the stack puts into this MCAP file (as `openvln serve recorder`).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Port of the live dashboard on 127.0.0.1. The dashboard (`openvln-dashboard`) is started
    /// when it is installed: on PATH, at $OPENVLN_DASHBOARD, or in the project's venv
    /// (scripts/install-python).
    #[arg(long, default_value_t = 8080)]
    pub dashboard_port: u16,
    /// Start no dashboard.
    #[arg(long)]
    pub no_dashboard: bool,
    /// Run the stack's hub as a router with Zenoh's REST API on this loopback port (curl
    /// http://127.0.0.1:PORT/openvln/metrics/**).
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..))]
    pub rest_port: Option<u16>,
    /// After the job, keep the stack and the dashboard up this many seconds (Ctrl-C ends sooner).
    #[arg(long, default_value_t = 0)]
    pub linger_s: u64,
}

/// The dashboard process: it stops when this guard drops, and on its own when this process
/// dies however it dies (its stdin, our pipe, closes).
pub struct Dashboard(Option<Child>);

/// Where `openvln-dashboard` is installed, if it is.
fn dashboard_program() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("OPENVLN_DASHBOARD") {
        return Some(p.into());
    }
    let on_path = std::env::var_os("PATH").and_then(|path| {
        std::env::split_paths(&path)
            .map(|d| d.join("openvln-dashboard"))
            .find(|c| c.is_file())
    });
    on_path.or_else(|| {
        let venv = std::env::var_os("OPENVLN_VENV")
            .map(PathBuf::from)
            .or_else(|| {
                std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache/openvln/venv"))
            })?;
        Some(venv.join("bin/openvln-dashboard")).filter(|c| c.is_file())
    })
}

impl Dashboard {
    /// Starts the dashboard against `endpoint`, unless told not to or not installed.
    pub fn start(a: &ViewArgs, endpoint: &str) -> Result<Self> {
        if a.no_dashboard {
            return Ok(Self(None));
        }
        let Some(program) = dashboard_program() else {
            println!(
                "no dashboard: openvln-dashboard is not installed (scripts/install-python installs it)"
            );
            return Ok(Self(None));
        };
        let child = Command::new(&program)
            .args([
                "--connect",
                endpoint,
                "--port",
                &a.dashboard_port.to_string(),
            ])
            .arg("--exit-on-stdin-eof")
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .spawn()
            .with_context(|| format!("starting the dashboard {}", program.display()))?;
        println!(
            "dashboard: http://127.0.0.1:{}/ (read-only; remote: ssh -L {0}:127.0.0.1:{0} THIS-HOST)",
            a.dashboard_port
        );
        Ok(Self(Some(child)))
    }
}

impl Drop for Dashboard {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            drop(c.stdin.take());
            let deadline = std::time::Instant::now() + Duration::from_secs(5);
            while std::time::Instant::now() < deadline {
                if matches!(c.try_wait(), Ok(Some(_))) {
                    return;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Keeps the stack up `linger_s` seconds after its job, or until Ctrl-C.
pub fn linger(a: &ViewArgs) -> Result<()> {
    if a.linger_s == 0 {
        return Ok(());
    }
    println!(
        "the job is done; the stack stays up {} s for a look (Ctrl-C ends it now)",
        a.linger_s
    );
    Shutdown::on_signals()?.sleep(Duration::from_secs(a.linger_s));
    Ok(())
}
