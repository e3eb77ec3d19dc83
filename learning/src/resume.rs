//! Exact checkpoint-resume of RL fine-tuning. Every `rl.checkpoint_every` iterations the run
//! writes `OUT/checkpoints/it-NNNNNN/`: the policy (`model.safetensors`, `model.json`), the Adam
//! moments and step (`optimizer.safetensors`) and `trainer.json` (iteration, the episode sampler's
//! RNG state, environment steps, validation SR so far, the curves so far and the RL config).
//!
//! A checkpoint is written into `it-NNNNNN.tmp`, every file and the directory fsynced, renamed into
//! place, and only then named in `LATEST` (itself written, fsynced and renamed): a crash at any
//! moment leaves the previous checkpoint whole and named. Resuming refuses, with an error that
//! names the file, a checkpoint that is truncated, of another format version, of another
//! architecture, or of another config; nothing is overwritten then.

use std::fs::File;
use std::path::{Path, PathBuf};

use openvln_nn::checkpoint::{OPTIMIZER, SIDECAR, WEIGHTS, read_sidecar};
use openvln_nn::optim::Adam;
use openvln_nn::policy::{POLICY_KIND, PolicyConfig, PolicyModel};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::ppo::RlConfig;

pub const CHECKPOINTS: &str = "checkpoints";
pub const LATEST: &str = "LATEST";
pub const STATE: &str = "trainer.json";
pub const STATE_VERSION: u32 = 1;
/// Checkpoints kept besides the newest (so one bad write can never leave none).
const KEEP: usize = 1;

/// `trainer.json`: everything of a run's state that is not a tensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainerState {
    pub version: u32,
    /// Iterations done (the next one is `iteration + 1`).
    pub iteration: usize,
    /// The episode sampler: ChaCha8 seed (hex), stream and word position (decimal; a u128).
    pub rng_seed: String,
    pub rng_stream: u64,
    pub rng_word_pos: String,
    pub env_steps: usize,
    pub validation_sr: Vec<(usize, f64)>,
    /// `curves.csv` as written so far (header included).
    pub curves: String,
    /// The return scaling's running moments (zero without `rl.scale_returns`; absent in the
    /// checkpoints written before it existed).
    #[serde(default)]
    pub returns: crate::ppo::ReturnMoments,
    /// The run's `[rl]` config; resuming under another one is refused.
    pub config: serde_json::Value,
}

impl TrainerState {
    pub fn rng(&self) -> Result<ChaCha8Rng, String> {
        let bytes = (0..self.rng_seed.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(self.rng_seed.get(i..i + 2).unwrap_or("x"), 16))
            .collect::<Result<Vec<u8>, _>>()
            .map_err(|_| "rng_seed is not hex".to_string())?;
        let seed: [u8; 32] = bytes
            .try_into()
            .map_err(|_| "rng_seed is not 32 bytes".to_string())?;
        let pos: u128 = self
            .rng_word_pos
            .parse()
            .map_err(|_| "rng_word_pos is not a number".to_string())?;
        let mut rng = ChaCha8Rng::from_seed(seed);
        rng.set_stream(self.rng_stream);
        rng.set_word_pos(pos);
        Ok(rng)
    }

    pub fn rng_fields(rng: &ChaCha8Rng) -> (String, u64, String) {
        let seed = rng.get_seed().iter().map(|b| format!("{b:02x}")).collect();
        (seed, rng.get_stream(), rng.get_word_pos().to_string())
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> LearnError + '_ {
    move |source| LearnError::Io {
        path: path.display().to_string(),
        source,
    }
}

fn sync_file(path: &Path) -> Result<(), LearnError> {
    File::open(path)
        .and_then(|f| f.sync_all())
        .map_err(io(path))
}

/// Directories are fsynced so a rename inside them is durable.
fn sync_dir(path: &Path) -> Result<(), LearnError> {
    File::open(path)
        .and_then(|f| f.sync_all())
        .map_err(io(path))
}

/// Writes the checkpoint of iteration `state.iteration` atomically (see the module docs) and
/// returns its directory.
pub fn save(
    out: &Path,
    policy: &PolicyModel,
    adam: &Adam,
    info: serde_json::Value,
    state: &TrainerState,
) -> Result<PathBuf, LearnError> {
    let root = out.join(CHECKPOINTS);
    std::fs::create_dir_all(&root).map_err(io(&root))?;
    let name = format!("it-{:06}", state.iteration);
    let (tmp, dir) = (root.join(format!("{name}.tmp")), root.join(&name));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    policy.save(&tmp, adam.steps(), info, Some(adam))?;
    let state_path = tmp.join(STATE);
    std::fs::write(
        &state_path,
        serde_json::to_string_pretty(state).expect("state serialises"),
    )
    .map_err(io(&state_path))?;
    for f in [WEIGHTS, SIDECAR, OPTIMIZER, STATE] {
        sync_file(&tmp.join(f))?;
    }
    sync_dir(&tmp)?;
    if dir.exists() {
        std::fs::remove_dir_all(&dir).map_err(io(&dir))?;
    }
    std::fs::rename(&tmp, &dir).map_err(io(&dir))?;
    sync_dir(&root)?;
    let (latest_tmp, latest) = (root.join(format!("{LATEST}.tmp")), root.join(LATEST));
    std::fs::write(&latest_tmp, format!("{name}\n")).map_err(io(&latest_tmp))?;
    sync_file(&latest_tmp)?;
    std::fs::rename(&latest_tmp, &latest).map_err(io(&latest))?;
    sync_dir(&root)?;
    // Older checkpoints beyond the kept ones go only once LATEST names the new one.
    let mut older: Vec<PathBuf> = std::fs::read_dir(&root)
        .map_err(io(&root))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_dir()
                && p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("it-") && *n < *name.as_str())
        })
        .collect();
    older.sort();
    let n = older.len().saturating_sub(KEEP);
    for p in older.into_iter().take(n) {
        let _ = std::fs::remove_dir_all(p);
    }
    Ok(dir)
}

/// What resuming restores.
pub struct Resumed {
    pub dir: PathBuf,
    pub policy: PolicyModel,
    pub adam: Adam,
    pub state: TrainerState,
}

/// The checkpoint `LATEST` names under `out`, or None when the run has none. `start` is the
/// policy the run would start from (its architecture must match) and `config` the run's config.
pub fn load_latest(
    out: &Path,
    start: &PolicyModel,
    config: &RlConfig,
) -> Result<Option<Resumed>, LearnError> {
    let root = out.join(CHECKPOINTS);
    let latest = root.join(LATEST);
    if !latest.exists() {
        return Ok(None);
    }
    let name = std::fs::read_to_string(&latest).map_err(io(&latest))?;
    let name = name.trim();
    if name.is_empty() || name.contains('/') || name.contains("..") {
        return Err(LearnError::Data(format!(
            "{}: names no checkpoint ({name:?})",
            latest.display()
        )));
    }
    let dir = root.join(name);
    let refuse = |what: &Path, why: String| {
        LearnError::Data(format!(
            "checkpoint {} refused: {}: {why} (nothing was overwritten; remove {} to start over)",
            dir.display(),
            what.display(),
            root.display()
        ))
    };
    let state_path = dir.join(STATE);
    let text =
        std::fs::read_to_string(&state_path).map_err(|e| refuse(&state_path, e.to_string()))?;
    let state: TrainerState =
        serde_json::from_str(&text).map_err(|e| refuse(&state_path, e.to_string()))?;
    if state.version != STATE_VERSION {
        return Err(refuse(
            &state_path,
            format!(
                "format version {} (this build reads {STATE_VERSION})",
                state.version
            ),
        ));
    }
    let want = serde_json::to_value(config).expect("configs serialise");
    if state.config != want {
        return Err(refuse(
            &state_path,
            "written under another [rl] config than this run's".into(),
        ));
    }
    let sidecar = dir.join(SIDECAR);
    let side = read_sidecar(&dir, POLICY_KIND).map_err(|e| refuse(&sidecar, e.to_string()))?;
    let arch: PolicyConfig = side
        .config(&dir)
        .map_err(|e| refuse(&sidecar, e.to_string()))?;
    if arch != start.config {
        return Err(refuse(
            &sidecar,
            format!(
                "another architecture ({}) than the run's policy ({})",
                serde_json::to_string(&arch).unwrap_or_default(),
                serde_json::to_string(&start.config).unwrap_or_default()
            ),
        ));
    }
    let (policy, _) = PolicyModel::load(&dir, &start.device())
        .map_err(|e| refuse(&dir.join(WEIGHTS), e.to_string()))?;
    let mut adam = Adam::new(&policy.varmap, config.adam)?;
    let opt = dir.join(OPTIMIZER);
    adam.load(&opt).map_err(|e| refuse(&opt, e.to_string()))?;
    if adam.steps() != side.step {
        return Err(refuse(
            &opt,
            format!(
                "{} optimiser steps, the weights were saved after {}",
                adam.steps(),
                side.step
            ),
        ));
    }
    state.rng().map_err(|e| refuse(&state_path, e))?;
    Ok(Some(Resumed {
        dir,
        policy,
        adam,
        state,
    }))
}
