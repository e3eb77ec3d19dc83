//! `openvln eval` and `openvln metrics`.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use anyhow::{Context, Result, bail};
use clap::Args;
use openvln_benchmark::eval::evaluate;
use openvln_benchmark::policy::Builtin;
use openvln_benchmark::report::{TableRow, markdown, split_name};
use openvln_benchmark::results::{Existing, ResultLog, read_results};
use openvln_benchmark::splits::{file_stem, parse_split};
use openvln_benchmark::store::{DatasetDir, EMBEDDINGS_DIR};
use openvln_learning::learned::StopRule;
use openvln_learning::policy_spec::{PolicyInputs, PolicySpec, make_factory};
use openvln_schemas::{
    AssistanceLevel, EpisodeResult, EpisodeSpec, Protocol, Split, check_name, jsonl,
};
use openvln_world::config::SimConfig;

use crate::paths::refuse_overlap;

#[derive(Args)]
pub struct EvalArgs {
    /// random, fixed, oracle, or checkpoint:PATH (a policy or CMA checkpoint directory).
    #[arg(long)]
    pub policy: String,
    /// Method name in the table and in result file names (default: the policy's name; for a
    /// checkpoint, its directory name). ASCII letters, digits, '-' and '.'; no '_' (result file
    /// names are split on it).
    #[arg(long)]
    pub name: Option<String>,
    /// Value-model checkpoint: turns on value-guided waypoint selection for a policy checkpoint.
    #[arg(long)]
    pub value: Option<PathBuf>,
    /// Candidates per step for value-guided selection (1 to 256).
    #[arg(long, default_value_t = 8, value_parser = candidates)]
    pub candidates: usize,
    /// How a policy checkpoint decides STOP: `mode` (p > 0.5) or `sample` (with probability p,
    /// drawn with the episode's seed: the rule RL rollouts fly by). In-process evaluations only.
    #[arg(long, default_value = "mode", value_parser = |s: &str| s.parse::<StopRule>())]
    pub stop_rule: StopRule,
    /// MiniLM model directory for checkpoint policies (default: $OPENVLN_MINILM_DIR or the wheel).
    #[arg(long)]
    pub model_dir: Option<PathBuf>,
    /// test-seen, test-unseen-map, test-unseen-object, train, or all (the three test splits).
    #[arg(long, default_value = "test-seen")]
    pub split: String,
    /// L1, L2, L3 or all.
    #[arg(long, default_value = "L1")]
    pub level: String,
    /// Evaluate only the first N episodes of each split (N >= 1).
    #[arg(long, value_parser = at_least_one)]
    pub episodes: Option<usize>,
    /// Directory written by `openvln dataset generate`.
    #[arg(long, default_value = "data/openvln-city")]
    pub data: PathBuf,
    /// Where per-episode lines and the summary go. Result lines are appended as episodes finish.
    #[arg(long, default_value = "out/eval")]
    pub out: PathBuf,
    /// Keep the results already in the output files and fly only the episodes they lack.
    #[arg(long, conflicts_with = "overwrite")]
    pub resume: bool,
    /// Replace result files that already hold results (without this or --resume, they are refused).
    #[arg(long)]
    pub overwrite: bool,
    /// Seed for stochastic policies.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The rules episodes are flown and scored under: `openvln` (ours) or `traveluav`
    /// (TravelUAV's: a STOP beyond the success radius ends the episode only once the UAV has come
    /// within it, no success then; the episode ends after 10 decision steps without getting
    /// closer; SPL over the dense flight log). Default: the config's `episode.protocol`
    /// (`openvln`).
    #[arg(long, value_parser = str::parse::<Protocol>)]
    pub protocol: Option<Protocol>,
    /// Run the evaluation through the services on this Zenoh network (simulator workers, a
    /// policy service serving --policy, optionally metrics) instead of in-process; the files
    /// written are the same.
    #[command(flatten)]
    pub bus: openvln_bus::BusArgs,
    /// Name of the run in the keys (openvln/results/RUN/..., openvln/metrics/RUN/...). Default:
    /// the method name and the process id.
    #[arg(long)]
    pub run: Option<String>,
    /// With --connect: a worker's lease on an episode ends if it is not renewed for this many ms
    /// (100 to 3600000).
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(100..=3_600_000))]
    pub lease_ms: u64,
    /// With --connect: give up after this many seconds without a result and without a live
    /// simulator worker (1 to 86400).
    #[arg(long, default_value_t = 60, value_parser = clap::value_parser!(u64).range(1..=86_400))]
    pub idle_timeout_s: u64,
}

#[derive(Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct MetricsArgs {
    #[command(subcommand)]
    get: Option<MetricsCommand>,
    /// Per-episode result files (JSON Lines) written by `openvln eval`.
    #[arg(long, required = true, num_args = 1..)]
    episodes: Vec<PathBuf>,
    /// Also write the summary rows as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

fn at_least_one(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if n >= 1 => Ok(n),
        _ => Err(format!("must be at least 1, got {s}")),
    }
}

fn candidates(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if (1..=256).contains(&n) => Ok(n),
        _ => Err(format!("must be in 1..=256, got {s}")),
    }
}

fn parse_splits(s: &str) -> Result<Vec<Split>> {
    if s.eq_ignore_ascii_case("all") {
        return Ok(vec![
            Split::TestSeen,
            Split::TestUnseenMap,
            Split::TestUnseenObject,
        ]);
    }
    s.split(',')
        .map(|p| parse_split(p.trim()).map_err(anyhow::Error::msg))
        .collect()
}

fn parse_levels(s: &str) -> Result<Vec<AssistanceLevel>> {
    if s.eq_ignore_ascii_case("all") {
        return Ok(vec![
            AssistanceLevel::L1,
            AssistanceLevel::L2,
            AssistanceLevel::L3,
        ]);
    }
    s.split(',')
        .map(|p| p.trim().parse().map_err(anyhow::Error::msg))
        .collect()
}

fn level_name(l: AssistanceLevel) -> &'static str {
    match l {
        AssistanceLevel::L1 => "l1",
        AssistanceLevel::L2 => "l2",
        AssistanceLevel::L3 => "l3",
    }
}

/// The method name: `--name`, else the policy's (a checkpoint's directory name). It names files.
fn method_name(args: &EvalArgs) -> Result<String> {
    let name = match (&args.name, args.policy.strip_prefix("checkpoint:")) {
        (Some(n), _) => n.clone(),
        (None, Some(dir)) => Path::new(dir).file_name().map_or("checkpoint".into(), |n| {
            n.to_string_lossy().replace('_', "-")
        }),
        (None, None) => {
            let kind: Builtin = args.policy.parse().map_err(anyhow::Error::msg)?;
            format!("{kind:?}")
        }
    };
    check_name("method name (--name)", &name).map_err(anyhow::Error::msg)?;
    if name.contains('_') {
        bail!("method name '{name}' must not contain '_' (result file names are split on it)");
    }
    Ok(name)
}

pub fn run_eval(args: EvalArgs) -> Result<()> {
    match &args.bus.connect {
        Some(_) => {
            let bus = openvln_bus::Bus::open(&args.bus.config()?)?;
            let out = run_eval_on(args, Some(&bus));
            bus.close();
            out
        }
        None => run_eval_on(args, None),
    }
}

/// The evaluation in-process (`via` None) or through the services on `via`: the same checks, the
/// same result files, the same tables.
pub fn run_eval_on(args: EvalArgs, via: Option<&openvln_bus::Bus>) -> Result<()> {
    // Everything is checked before anything flies: config, names, paths, every episode, every
    // output file.
    let mut config = SimConfig::load(args.config.as_deref())?;
    if let Some(p) = args.protocol {
        config.episode.protocol = p;
    }
    if via.is_some() && args.stop_rule != StopRule::Mode {
        bail!(
            "--stop-rule applies to in-process evaluations; the policy service decides by the mode"
        );
    }
    let splits = parse_splits(&args.split)?;
    let levels = parse_levels(&args.level)?;
    let name = method_name(&args)?;
    let checkpoint = args.policy.strip_prefix("checkpoint:").map(PathBuf::from);
    let mut inputs: Vec<(&str, &Path)> = vec![("--data", &args.data)];
    if let Some(c) = &checkpoint {
        inputs.push(("the checkpoint", c));
    }
    if let Some(v) = &args.value {
        inputs.push(("--value", v));
    }
    if let Some(c) = &args.config {
        inputs.push(("--config", c));
    }
    refuse_overlap("--out", &args.out, &inputs)?;
    let dataset = DatasetDir::open(&args.data)?;
    let mut per_split = Vec::new();
    for &split in &splits {
        let hint = format!("the dataset has no {} split", split_name(Some(split)));
        let mut specs = dataset.read(file_stem(split), &config, &hint)?;
        if let Some(n) = args.episodes {
            specs.truncate(n);
        }
        per_split.push((split, specs));
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let existing = match (args.resume, args.overwrite) {
        (true, _) => Existing::Resume,
        (_, true) => Existing::Overwrite,
        _ => Existing::Refuse,
    };
    let mut jobs = Vec::new();
    for (split, specs) in &per_split {
        let ids: Vec<&str> = specs.iter().map(|e| e.id.as_str()).collect();
        for &level in &levels {
            let file = args.out.join(format!(
                "{}_{}_{}.jsonl",
                name.to_lowercase(),
                file_stem(*split),
                level_name(level)
            ));
            let log = ResultLog::open(
                &file,
                existing,
                &ids,
                level,
                Some(*split),
                config.episode.protocol,
            )?;
            jobs.push((*split, specs, level, log));
        }
    }
    let all: Vec<EpisodeSpec> = per_split
        .iter()
        .flat_map(|(_, s)| s.iter().cloned())
        .collect();
    let spec: PolicySpec = args.policy.parse().map_err(anyhow::Error::msg)?;
    let engine = match via {
        Some(bus) => {
            crate::remote::check_policy_service(
                bus,
                &args.policy,
                std::time::Duration::from_secs(args.idle_timeout_s),
            )?;
            let run = args
                .run
                .clone()
                .unwrap_or_else(|| format!("{}-{}", name.to_lowercase(), std::process::id()));
            check_name("run name (--run)", &run).map_err(anyhow::Error::msg)?;
            println!(
                "run {run}: query its metrics with `openvln metrics get 'openvln/metrics/{run}/**'` (plus --connect as given here)"
            );
            Engine::Remote(
                bus,
                crate::remote::Coordination {
                    run,
                    method: name.clone(),
                    lease: std::time::Duration::from_millis(args.lease_ms),
                    idle_timeout: std::time::Duration::from_secs(args.idle_timeout_s),
                },
            )
        }
        None => Engine::Local(make_factory(
            &spec,
            &PolicyInputs {
                value: args.value.as_deref(),
                candidates: args.candidates,
                stop_rule: args.stop_rule,
                model_dir: args.model_dir.as_deref(),
                embeddings: &args.data.join(EMBEDDINGS_DIR),
                episodes: &all,
                bounds: &config.episode,
            },
        )?),
    };
    let mut rows = Vec::new();
    let mut failures = Vec::new();
    for (split, specs, level, log) in jobs {
        let done: HashSet<String> = log.done().iter().map(|r| r.episode_id.clone()).collect();
        let todo: Vec<EpisodeSpec> = specs
            .iter()
            .filter(|e| !done.contains(&e.id))
            .cloned()
            .collect();
        let label = format!("{name} {} {level:?}", split_name(Some(split)));
        if !done.is_empty() {
            tracing::info!(
                "{label}: resuming, {} of {} episodes already done",
                done.len(),
                specs.len()
            );
        }
        let bar = indicatif::ProgressBar::new(specs.len() as u64).with_message(label.clone());
        bar.set_style(indicatif::ProgressStyle::with_template(
            "{msg} [{bar:30}] {pos}/{len} episodes, {per_sec}, eta {eta}",
        )?);
        bar.set_position(done.len() as u64);
        let start = std::time::Instant::now();
        let log = Mutex::new(log);
        let on_done = |r: &EpisodeResult| {
            bar.inc(1);
            log.lock()
                .expect("log lock")
                .append(r)
                .map_err(|e| e.to_string())
        };
        let evaluation = match &engine {
            Engine::Local(factory) => {
                evaluate(&config, &todo, factory.as_ref(), level, args.seed, &on_done)
            }
            Engine::Remote(bus, c) => crate::remote::evaluate_remote(
                bus,
                c,
                &config,
                &todo,
                Some(split),
                level,
                args.seed,
                specs,
                &on_done,
            )?,
        };
        bar.finish_and_clear();
        let log = log.into_inner().expect("log lock");
        let secs = start.elapsed().as_secs_f64();
        tracing::info!(
            "{label}: {} episodes in {secs:.1} s ({:.1} episodes/min)",
            evaluation.results.len(),
            evaluation.results.len() as f64 * 60.0 / secs
        );
        // Results in episode order, old and new together.
        let mut by_id: HashMap<String, EpisodeResult> = log
            .done()
            .iter()
            .cloned()
            .chain(evaluation.results)
            .map(|r| (r.episode_id.clone(), r))
            .collect();
        let results: Vec<EpisodeResult> =
            specs.iter().filter_map(|e| by_id.remove(&e.id)).collect();
        if evaluation.failures.is_empty() {
            log.finish(&results)?;
        }
        failures.extend(
            evaluation
                .failures
                .into_iter()
                .map(|e| format!("{label}: {e}")),
        );
        rows.push(TableRow::from_results(&name, level, Some(split), &results));
    }
    let table = markdown(&rows);
    println!("{table}");
    let write = |file: &str, text: &str| {
        let path = args.out.join(file);
        jsonl::write_atomic(&path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))
    };
    write("summary.md", &table)?;
    write("summary.json", &serde_json::to_string_pretty(&rows)?)?;
    println!("per-episode lines and summary in {}", args.out.display());
    if !failures.is_empty() {
        bail!(
            "{} episode(s) could not be flown; the others are recorded (rerun with --resume to retry them):\n  {}",
            failures.len(),
            failures.join("\n  ")
        );
    }
    let policy_errors: usize = rows.iter().map(|r| r.policy_errors).sum();
    if policy_errors > 0 {
        bail!(
            "the policy failed in {policy_errors} episode(s) (end reason policy_error, the error is in each result line); \
             the table counts them as failures but does not score a working policy"
        );
    }
    Ok(())
}

/// Where episodes fly: in this process, or on the services of a Zenoh network.
enum Engine<'a> {
    Local(Box<dyn openvln_benchmark::policy::PolicyFactory>),
    Remote(&'a openvln_bus::Bus, crate::remote::Coordination),
}

/// Method name from a result file name written by `openvln eval` (`oracle_test_seen_l1.jsonl`).
fn method_of(path: &Path) -> String {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    stem.split('_').next().unwrap_or("results").to_string()
}

type GroupKey = (String, AssistanceLevel, Option<Split>);

#[derive(clap::Subcommand)]
enum MetricsCommand {
    /// Query a metrics service on a Zenoh network and print each reply as `KEY JSON`.
    Get(crate::stack::MetricsGetArgs),
}

pub fn run_metrics(args: MetricsArgs) -> Result<()> {
    if let Some(MetricsCommand::Get(a)) = args.get {
        return crate::stack::metrics_get(a);
    }
    if let Some(json) = &args.json {
        let inputs: Vec<(&str, &Path)> = args
            .episodes
            .iter()
            .map(|p| ("--episodes", p.as_path()))
            .collect();
        refuse_overlap("--json", json, &inputs)?;
    }
    let mut seen_files: HashMap<PathBuf, &Path> = HashMap::new();
    let mut groups: Vec<(GroupKey, Vec<EpisodeResult>)> = Vec::new();
    // Where each (group, episode) came from, so a repeat names both files.
    let mut origin: HashMap<(GroupKey, String), &Path> = HashMap::new();
    for path in &args.episodes {
        let canonical = path
            .canonicalize()
            .with_context(|| format!("cannot open {}", path.display()))?;
        if let Some(first) = seen_files.insert(canonical, path) {
            bail!(
                "{} is given twice (also as {}); each result file counts once",
                path.display(),
                first.display()
            );
        }
        let results = read_results(path)?;
        let method = method_of(path);
        for r in results {
            let key = (method.clone(), r.level, r.split);
            if let Some(first) = origin.insert((key.clone(), r.episode_id.clone()), path) {
                bail!(
                    "episode {} ({} {:?} {}) has results in both {} and {}; a group counts each episode once",
                    r.episode_id,
                    method,
                    r.level,
                    split_name(r.split),
                    first.display(),
                    path.display()
                );
            }
            match groups.iter_mut().find(|(k, _)| *k == key) {
                Some((_, v)) => v.push(r),
                None => groups.push((key, vec![r])),
            }
        }
    }
    let rows: Vec<TableRow> = groups
        .iter()
        .map(|((method, level, split), results)| {
            TableRow::from_results(method, *level, *split, results)
        })
        .collect();
    println!("{}", markdown(&rows));
    if let Some(json) = args.json {
        jsonl::write_atomic(&json, serde_json::to_string_pretty(&rows)?.as_bytes())
            .with_context(|| format!("writing {}", json.display()))?;
    }
    Ok(())
}
