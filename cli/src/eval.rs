//! `openvln eval` and `openvln metrics`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use openvln_benchmark::eval::evaluate;
use openvln_benchmark::policy::{Builtin, BuiltinFactory, PolicyFactory};
use openvln_benchmark::report::{TableRow, markdown, split_name};
use openvln_benchmark::splits::{file_stem, parse_split};
use openvln_schemas::{AssistanceLevel, EpisodeResult, EpisodeSpec, Split, jsonl};
use openvln_learning::cma::CmaFactory;
use openvln_learning::instructions::InstructionBank;
use openvln_learning::learned::{GuidanceConfig, LearnedFactory, checkpoint_kind};
use openvln_learning::samples::action_scale;
use openvln_simulator::config::SimConfig;
use std::sync::Arc;

#[derive(Args)]
pub struct EvalArgs {
    /// random, fixed, oracle, or checkpoint:PATH (a policy or CMA checkpoint directory).
    #[arg(long)]
    policy: String,
    /// Method name in the table and in result file names (default: the policy's name; for a
    /// checkpoint, its directory name). No underscores.
    #[arg(long)]
    name: Option<String>,
    /// Value-model checkpoint: turns on value-guided waypoint selection for a policy checkpoint.
    #[arg(long)]
    value: Option<PathBuf>,
    /// Candidates per step for value-guided selection.
    #[arg(long, default_value_t = 8)]
    candidates: usize,
    /// MiniLM model directory for checkpoint policies (default: $OPENVLN_MINILM_DIR or the wheel).
    #[arg(long)]
    model_dir: Option<PathBuf>,
    /// test-seen, test-unseen-map, test-unseen-object, train, or all (the three test splits).
    #[arg(long, default_value = "test-seen")]
    split: String,
    /// L1, L2, L3 or all.
    #[arg(long, default_value = "L1")]
    level: String,
    /// Evaluate only the first N episodes of each split.
    #[arg(long)]
    episodes: Option<usize>,
    /// Directory written by `openvln dataset generate`.
    #[arg(long, default_value = "data/openvln-city")]
    data: PathBuf,
    /// Where per-episode lines and the summary go.
    #[arg(long, default_value = "out/eval")]
    out: PathBuf,
    /// Seed for stochastic policies.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long)]
    config: Option<PathBuf>,
}

#[derive(Args)]
pub struct MetricsArgs {
    /// Per-episode result files (JSON Lines) written by `openvln eval`.
    #[arg(long, required = true, num_args = 1..)]
    episodes: Vec<PathBuf>,
    /// Also write the summary rows as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

fn parse_splits(s: &str) -> Result<Vec<Split>> {
    if s.eq_ignore_ascii_case("all") {
        return Ok(vec![Split::TestSeen, Split::TestUnseenMap, Split::TestUnseenObject]);
    }
    s.split(',').map(|p| parse_split(p.trim()).map_err(anyhow::Error::msg)).collect()
}

fn parse_levels(s: &str) -> Result<Vec<AssistanceLevel>> {
    if s.eq_ignore_ascii_case("all") {
        return Ok(vec![AssistanceLevel::L1, AssistanceLevel::L2, AssistanceLevel::L3]);
    }
    s.split(',').map(|p| p.trim().parse().map_err(anyhow::Error::msg)).collect()
}

fn level_name(l: AssistanceLevel) -> &'static str {
    match l {
        AssistanceLevel::L1 => "l1",
        AssistanceLevel::L2 => "l2",
        AssistanceLevel::L3 => "l3",
    }
}

fn checkpoint_factory(dir: &Path, args: &EvalArgs, config: &SimConfig, specs: &[EpisodeSpec]) -> Result<Box<dyn PolicyFactory>> {
    let texts: Vec<&str> = specs.iter().map(|e| e.instruction.as_str()).collect();
    let bank = Arc::new(InstructionBank::encode(&texts, args.model_dir.as_deref(), &args.data.join("embeddings"))?);
    let scale = action_scale(&config.episode);
    let kind = checkpoint_kind(dir).with_context(|| format!("reading checkpoint {}", dir.display()))?;
    Ok(match kind.as_str() {
        "policy" => {
            let f = LearnedFactory::load(dir, bank, scale)?;
            match &args.value {
                Some(v) => Box::new(f.with_guidance(v, GuidanceConfig { candidates: args.candidates, ..Default::default() })?),
                None => Box::new(f),
            }
        }
        "cma" => {
            if args.value.is_some() {
                bail!("--value guides policy checkpoints only; {} is a CMA checkpoint", dir.display());
            }
            Box::new(CmaFactory::load(dir, bank, scale)?)
        }
        other => bail!("checkpoint {} holds a {other} model, not a policy", dir.display()),
    })
}

pub fn run_eval(args: EvalArgs) -> Result<()> {
    let config = SimConfig::load(args.config.as_deref())?;
    let splits = parse_splits(&args.split)?;
    let levels = parse_levels(&args.level)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let mut per_split = Vec::new();
    for &split in &splits {
        let path = args.data.join(format!("{}.jsonl", file_stem(split)));
        if !path.exists() {
            bail!("no episode file for {} at {} (run `openvln dataset generate --out {}` first)", split_name(Some(split)), path.display(), args.data.display());
        }
        let mut specs: Vec<EpisodeSpec> = jsonl::read(&path, "episode")?;
        if let Some(n) = args.episodes {
            specs.truncate(n);
        }
        per_split.push((split, specs));
    }
    let (factory, default_name): (Box<dyn PolicyFactory>, String) = match args.policy.strip_prefix("checkpoint:") {
        Some(dir) => {
            let dir = PathBuf::from(dir);
            let all: Vec<EpisodeSpec> = per_split.iter().flat_map(|(_, s)| s.iter().cloned()).collect();
            let name = dir.file_name().map_or("checkpoint".into(), |n| n.to_string_lossy().replace('_', "-"));
            (checkpoint_factory(&dir, &args, &config, &all)?, name)
        }
        None => {
            if args.value.is_some() {
                bail!("--value guides checkpoint policies only, not '{}'", args.policy);
            }
            let kind: Builtin = args.policy.parse().map_err(anyhow::Error::msg)?;
            let f = BuiltinFactory { kind, bounds: config.episode.clone() };
            let name = f.name();
            (Box::new(f), name)
        }
    };
    let name = args.name.clone().unwrap_or(default_name);
    if name.contains('_') {
        bail!("method name '{name}' must not contain '_' (result file names are split on it)");
    }
    let mut rows = Vec::new();
    for (split, specs) in &per_split {
        let split = *split;
        for &level in &levels {
            let bar = indicatif::ProgressBar::new(specs.len() as u64).with_message(format!("{name} {} {:?}", split_name(Some(split)), level));
            bar.set_style(indicatif::ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} episodes, {per_sec}, eta {eta}")?);
            let start = std::time::Instant::now();
            let results = evaluate(&config, specs, factory.as_ref(), level, args.seed, &|_| bar.inc(1))?;
            bar.finish_and_clear();
            let secs = start.elapsed().as_secs_f64();
            tracing::info!(
                "{name} {} {:?}: {} episodes in {:.1} s ({:.1} episodes/min)",
                split_name(Some(split)), level, results.len(), secs, results.len() as f64 * 60.0 / secs
            );
            let file = args.out.join(format!("{}_{}_{}.jsonl", name.to_lowercase(), file_stem(split), level_name(level)));
            jsonl::write(&file, &results)?;
            rows.push(TableRow::from_results(&name, level, Some(split), &results));
        }
    }
    let table = markdown(&rows);
    println!("{table}");
    std::fs::write(args.out.join("summary.md"), &table)?;
    std::fs::write(args.out.join("summary.json"), serde_json::to_string_pretty(&rows)?)?;
    println!("per-episode lines and summary in {}", args.out.display());
    Ok(())
}

/// Method name from a result file name written by `openvln eval` (`oracle_test_seen_l1.jsonl`).
fn method_of(path: &Path) -> String {
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    stem.split('_').next().unwrap_or("results").to_string()
}

pub fn run_metrics(args: MetricsArgs) -> Result<()> {
    let mut groups: Vec<((String, AssistanceLevel, Option<Split>), Vec<EpisodeResult>)> = Vec::new();
    for path in &args.episodes {
        let results: Vec<EpisodeResult> = jsonl::read(path, "episode result")?;
        let method = method_of(path);
        for r in results {
            let key = (method.clone(), r.level, r.split);
            match groups.iter_mut().find(|(k, _)| *k == key) {
                Some((_, v)) => v.push(r),
                None => groups.push((key, vec![r])),
            }
        }
    }
    let rows: Vec<TableRow> = groups
        .iter()
        .map(|((method, level, split), results)| TableRow::from_results(method, *level, *split, results))
        .collect();
    println!("{}", markdown(&rows));
    if let Some(json) = args.json {
        std::fs::write(&json, serde_json::to_string_pretty(&rows)?)?;
    }
    Ok(())
}
