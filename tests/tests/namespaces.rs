//! The stack across hosts: a router, two simulator hosts, a policy host, a metrics host and the
//! coordinator (and for training a value host, a verifier host and the trainer), each in a
//! network namespace the test makes, linked to the router's by veth pairs. The evaluation and the
//! RL run complete and agree with the in-process ones. Skipped, with a message, where namespaces
//! cannot be made (not root, no `ip`).

use std::process::Command;
use std::time::{Duration, Instant};

use openvln_e2e::*;

/// The namespaces and links of one test; deleted on drop, pass or fail (deleting a namespace
/// deletes its veth ends).
struct Net {
    names: Vec<String>,
}

impl Drop for Net {
    fn drop(&mut self) {
        for n in &self.names {
            let _ = Command::new("ip").args(["netns", "del", n]).status();
        }
    }
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

const HOSTS: [&str; 5] = ["sim0", "sim1", "policy", "metrics", "coord"];

/// Router namespace plus one per host; host `i` is 10.77.i.2 on a link to the router's 10.77.i.1.
fn make_net(tag: &str, hosts: &[&str]) -> Result<Net, String> {
    let router = format!("ovln{tag}r");
    let mut net = Net { names: vec![] };
    for n in std::iter::once(router.clone()).chain(hosts.iter().map(|h| format!("ovln{tag}{h}"))) {
        ip(&["netns", "add", &n])?;
        net.names.push(n.clone());
        ip(&["-n", &n, "link", "set", "lo", "up"])?;
    }
    for (i, h) in hosts.iter().enumerate() {
        let (ns, a, b) = (
            format!("ovln{tag}{h}"),
            format!("ov{tag}h{i}"),
            format!("ov{tag}r{i}"),
        );
        ip(&["link", "add", &a, "type", "veth", "peer", "name", &b])?;
        ip(&["link", "set", &a, "netns", &ns])?;
        ip(&["link", "set", &b, "netns", &router])?;
        ip(&[
            "-n",
            &ns,
            "addr",
            "add",
            &format!("10.77.{}.2/24", i + 1),
            "dev",
            &a,
        ])?;
        ip(&[
            "-n",
            &router,
            "addr",
            "add",
            &format!("10.77.{}.1/24", i + 1),
            "dev",
            &b,
        ])?;
        ip(&["-n", &ns, "link", "set", &a, "up"])?;
        ip(&["-n", &router, "link", "set", &b, "up"])?;
    }
    Ok(net)
}

fn in_ns(ns: &str, args: &[&str]) -> Command {
    let mut c = Command::new("ip");
    c.args(["netns", "exec", ns])
        .arg(openvln_bin())
        .args(args)
        // Zenoh's transport at debug: a link that expires or reconnects is logged.
        .env("RUST_LOG", "warn,zenoh_transport=debug");
    c
}

#[test]
fn the_stack_runs_across_network_namespaces() {
    eval_across_namespaces("e", false);
}

/// The same over TLS links (mutual TLS, a test CA from `scripts/make-certs`), every service
/// logged in as its identity and the router's access control on.
#[test]
fn the_stack_runs_across_network_namespaces_over_tls_with_access_control() {
    // Not "t": the training test below tags its namespaces with it.
    eval_across_namespaces("s", true);
}

fn eval_across_namespaces(suffix: &str, secure: bool) {
    let tag = format!("{}{suffix}", std::process::id() % 10_000);
    let net = match make_net(&tag, &HOSTS) {
        Ok(n) => n,
        Err(e) => {
            eprintln!(
                "SKIPPED eval_across_namespaces: cannot make network namespaces here ({e}); CI runs as root and can"
            );
            return;
        }
    };
    let d = scratch(&format!("netns{suffix}"));
    // The router has one address per host link; its certificate names them all.
    let secrets = secure.then(|| {
        let sans: Vec<String> = (1..=HOSTS.len())
            .map(|i| format!("IP:10.77.{i}.1"))
            .collect();
        Secrets::make(&d.join("secrets")).with_certs(&sans.join(","))
    });
    let env = |identity: &str| {
        secrets
            .as_ref()
            .map(|s| s.env(identity))
            .unwrap_or_default()
    };
    let protocol = if secure { "tls" } else { "tcp" };
    let data = small_dataset(&d, 8);
    let data = data.to_str().unwrap().to_string();
    let local = d.join("local");
    run_ok(&[
        "eval",
        "--policy",
        "random",
        "--data",
        &data,
        "--out",
        local.to_str().unwrap(),
        "--name",
        "m",
    ]);
    let expected = results_by_id(&local.join("m_test_seen_l1.jsonl"));

    let logs = d.join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    let mut procs = Procs::default();
    let router = format!("ovln{tag}r");
    let listen = format!("{protocol}/0.0.0.0:7447");
    let mut router_args = vec!["router", "--listen", &listen, "--rest-port", "8000"];
    if secure {
        // Under access control REST must stay on the router's loopback.
        router_args.extend(["--rest-ip", "127.0.0.1"]);
    }
    let secured_router = secrets
        .as_ref()
        .map(|s| s.router_args())
        .unwrap_or_default();
    router_args.extend(secured_router.iter().map(String::as_str));
    procs.spawn_cmd("router", &logs, &mut in_ns(&router, &router_args));
    let started = Instant::now();
    let endpoint = |i: usize| format!("{protocol}/10.77.{}.1:7447", i + 1);
    let ns = |h: &str| format!("ovln{tag}{h}");
    // Each host reaches the router over its own link.
    wait_for("the router from a host", Duration::from_secs(30), || {
        Command::new("ip")
            .args([
                "netns",
                "exec",
                &ns("sim0"),
                "bash",
                "-c",
                "exec 3<>/dev/tcp/10.77.1.1/7447",
            ])
            .status()
            .is_ok_and(|s| s.success())
    });
    for (i, h) in ["sim0", "sim1"].iter().enumerate() {
        procs.spawn_cmd(
            h,
            &logs,
            in_ns(
                &ns(h),
                &["serve", "simulator", "--connect", &endpoint(i), "--id", h],
            )
            .envs(env("simulator")),
        );
    }
    procs.spawn_cmd(
        "policy",
        &logs,
        in_ns(
            &ns("policy"),
            &[
                "serve",
                "policy",
                "--policy",
                "random",
                "--connect",
                &endpoint(2),
                "--id",
                "policy-0",
            ],
        )
        .envs(env("policy")),
    );
    procs.spawn_cmd(
        "metrics",
        &logs,
        in_ns(
            &ns("metrics"),
            &[
                "serve",
                "metrics",
                "--connect",
                &endpoint(3),
                "--id",
                "metrics-0",
            ],
        )
        .envs(env("metrics")),
    );
    // A GET on the router's REST API, from its namespace.
    let rest = |key: &str| {
        let out = Command::new("ip")
            .args(["netns", "exec", &router, "curl", "-sf"])
            .arg(format!("http://127.0.0.1:8000/{key}"))
            .output()
            .unwrap();
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap_or_default()
    };
    // The metrics service counts only the results published after it subscribed: wait for it
    // (a TLS handshake under load can take it longer than the evaluation's first episodes).
    // Its own reply, not an error reply (a query that timed out answers one).
    let status = "openvln/metrics/metrics-0/status";
    wait_for("the metrics service", Duration::from_secs(60), || {
        rest(status)
            .as_array()
            .is_some_and(|a| a.iter().any(|r| r["key"] == status))
    });
    let status_seen = started.elapsed();
    let dist = d.join("dist");
    let out = in_ns(
        &ns("coord"),
        &[
            "eval",
            "--policy",
            "random",
            "--data",
            &data,
            "--out",
            dist.to_str().unwrap(),
            "--name",
            "m",
            "--run",
            "netns",
            "--connect",
            &endpoint(4),
        ],
    )
    .envs(env("coordinator"))
    .output()
    .unwrap();
    let log = |n: &str| std::fs::read_to_string(logs.join(format!("{n}.log"))).unwrap_or_default();
    assert!(
        out.status.success(),
        "{}\n{}\n{}",
        String::from_utf8_lossy(&out.stderr),
        log("sim0"),
        log("router")
    );
    assert_eq!(
        results_by_id(&dist.join("m_test_seen_l1.jsonl")),
        expected,
        "across namespaces vs in-process"
    );

    let eval_done = started.elapsed();

    // The metrics service (in its own namespace) agrees with the in-process summary, read over
    // the router's REST API.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(local.join("summary.json")).unwrap())
            .unwrap();
    // Generous: on a loaded 2-core machine (after the compose test's image build) the table once
    // took longer than 20 s to appear.
    wait_for_or(
        "the metrics table over REST",
        Duration::from_secs(60),
        || {
            rest("openvln/metrics/netns/table")
                .get(0)
                .map(|r| &r["value"])
                == Some(&summary)
        },
        // What the service holds (were results lost, or do they differ?), whether the router
        // still routes to it, and whether it still reads its link.
        || {
            let timed = |key: &str| {
                let t = Instant::now();
                let v = rest(key);
                format!("{key} ({:.2} s): {v}", t.elapsed().as_secs_f64())
            };
            let metrics = procs.0.iter_mut().find(|(n, _)| n == "metrics").unwrap();
            let exited = metrics.1.try_wait();
            // Its link's queues: a service that stopped reading has a full Recv-Q.
            let sockets = Command::new("ip")
                .args(["netns", "exec", &ns("metrics"), "ss", "-tn"])
                .output()
                .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
                .unwrap_or_default();
            let keys = [
                "openvln/metrics/netns/table",
                "openvln/metrics/netns/counters",
                status,
                "@/*/router/queryable/**",
            ];
            format!(
                "want {summary}\n{}\nthe status wait passed at {status_seen:?}, the evaluation ended at {eval_done:?}, now {:?}\nmetrics process exited: {exited:?}\n{sockets}\nmetrics log:\n{}\nrouter log:\n{}",
                keys.map(timed).join("\n"),
                started.elapsed(),
                notable(&log("metrics")),
                notable(&log("router")),
            )
        },
    );
    // No link dropped on the way (what was in flight on it was lost): each service opened one
    // transport to the router. Under load zenoh-link-tls 1.10.2 dropped TLS links
    // (vendor/zenoh-link-tls/PATCH.md).
    for h in ["sim0", "sim1", "policy", "metrics"] {
        let opened = log(h).matches("New transport opened between").count();
        assert_eq!(
            opened,
            1,
            "{h} opened {opened} transports to the router\n{}",
            notable(&log(h))
        );
    }
    drop(procs);
    drop(net);
    let _ = std::fs::remove_dir_all(&d);
}

/// A log's lines that say something went wrong or a link changed (the last 40 of them), and how
/// many lines it has in all.
fn notable(log: &str) -> String {
    const SAY: [&str; 8] = [
        "WARN",
        "ERROR",
        "panicked",
        "ACL",
        "Closing",
        "failed",
        "expired",
        "New transport",
    ];
    let lines: Vec<&str> = log
        .lines()
        .filter(|l| SAY.iter().any(|s| l.contains(s)))
        .collect();
    format!(
        "({} lines in all)\n{}",
        log.lines().count(),
        lines[lines.len().saturating_sub(40)..].join("\n")
    )
}

const TRAIN_HOSTS: [&str; 7] = [
    "sim0", "sim1", "policy", "metrics", "coord", "value", "verifier",
];

#[test]
fn training_runs_across_network_namespaces() {
    let tag = format!("{}t", std::process::id() % 10_000);
    let net = match make_net(&tag, &TRAIN_HOSTS) {
        Ok(n) => n,
        Err(e) => {
            eprintln!(
                "SKIPPED training_runs_across_network_namespaces: cannot make network namespaces here ({e}); CI runs as root and can"
            );
            return;
        }
    };
    let d = scratch("netns-train");
    let data = training_dataset(&d, 16);
    let (config, sft, value) = sft_and_value(&d, &data);
    let s = |p: &std::path::Path| p.to_str().unwrap().to_string();
    let (data, config, sft, value) = (s(&data), s(&config), s(&sft), s(&value));
    let local = d.join("local");
    let rl = |out: &std::path::Path| {
        vec![
            "train".to_string(),
            "rl".into(),
            "--data".into(),
            data.clone(),
            "--config".into(),
            config.clone(),
            "--policy".into(),
            sft.clone(),
            "--value".into(),
            value.clone(),
            "--out".into(),
            s(out),
        ]
    };
    run_ok(&rl(&local).iter().map(String::as_str).collect::<Vec<_>>());

    let logs = d.join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    let mut procs = Procs::default();
    let router = format!("ovln{tag}r");
    procs.spawn_cmd(
        "router",
        &logs,
        &mut in_ns(
            &router,
            &["router", "--listen", "tcp/0.0.0.0:7447", "--rest-port", "0"],
        ),
    );
    let endpoint = |h: &str| {
        let i = TRAIN_HOSTS.iter().position(|x| *x == h).unwrap();
        format!("tcp/10.77.{}.1:7447", i + 1)
    };
    let ns = |h: &str| format!("ovln{tag}{h}");
    wait_for("the router from a host", Duration::from_secs(30), || {
        Command::new("ip")
            .args([
                "netns",
                "exec",
                &ns("sim0"),
                "bash",
                "-c",
                "exec 3<>/dev/tcp/10.77.1.1/7447",
            ])
            .status()
            .is_ok_and(|s| s.success())
    });
    let policy = format!("checkpoint:{sft}");
    let services: [(&str, Vec<&str>); 6] = [
        ("sim0", vec!["serve", "simulator", "--id", "sim0"]),
        ("sim1", vec!["serve", "simulator", "--id", "sim1"]),
        (
            "policy",
            vec![
                "serve", "policy", "--policy", &policy, "--data", &data, "--id", "policy-0",
            ],
        ),
        ("metrics", vec!["serve", "metrics", "--id", "metrics-0"]),
        (
            "value",
            vec!["serve", "value", "--value", &value, "--id", "value-0"],
        ),
        (
            "verifier",
            vec![
                "serve",
                "verifier",
                "--data",
                &data,
                "--config",
                &config,
                "--id",
                "verifier-0",
            ],
        ),
    ];
    for (host, args) in &services {
        let e = endpoint(host);
        let mut a = args.clone();
        a.extend(["--connect", &e]);
        procs.spawn_cmd(host, &logs, &mut in_ns(&ns(host), &a));
    }
    let dist = d.join("dist");
    let mut args = rl(&dist);
    args.extend([
        "--connect".into(),
        endpoint("coord"),
        "--run".into(),
        "netns".into(),
    ]);
    let out = in_ns(
        &ns("coord"),
        &args.iter().map(String::as_str).collect::<Vec<_>>(),
    )
    .output()
    .unwrap();
    let log = |n: &str| std::fs::read_to_string(logs.join(format!("{n}.log"))).unwrap_or_default();
    assert!(
        out.status.success(),
        "{}\n{}\n{}\n{}",
        String::from_utf8_lossy(&out.stderr),
        log("sim0"),
        log("verifier"),
        log("router")
    );
    for f in ["curves.csv", "model.safetensors", "optimizer.safetensors"] {
        assert!(
            std::fs::read(local.join(f)).unwrap() == std::fs::read(dist.join(f)).unwrap(),
            "{f}: across namespaces vs in-process"
        );
    }
    drop(procs);
    drop(net);
    let _ = std::fs::remove_dir_all(&d);
}
