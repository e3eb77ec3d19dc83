//! A policy named on a command line (`random`, `fixed`, `oracle` or `checkpoint:PATH`) turned into
//! a [`PolicyFactory`]: the one place that does it, for `openvln eval` and the policy service.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use openvln_benchmark::policy::{Builtin, BuiltinFactory, PolicyFactory};
use openvln_schemas::EpisodeSpec;
use openvln_world::config::EpisodeConfig;

use crate::LearnError;
use crate::cma::CmaFactory;
use crate::instructions::InstructionBank;
use crate::learned::{GuidanceConfig, LearnedFactory, StopRule, checkpoint_kind};
use crate::samples::action_scale;

/// What `--policy` names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PolicySpec {
    Builtin(Builtin),
    /// A policy or CMA checkpoint directory.
    Checkpoint(PathBuf),
}

impl std::str::FromStr for PolicySpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.strip_prefix("checkpoint:") {
            Some("") => Err("checkpoint: needs a directory (checkpoint:PATH)".into()),
            Some(dir) => Ok(Self::Checkpoint(PathBuf::from(dir))),
            None => s
                .parse()
                .map(Self::Builtin)
                .map_err(|e| format!("{e}, or checkpoint:PATH")),
        }
    }
}

impl std::fmt::Display for PolicySpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Builtin(b) => write!(f, "{}", format!("{b:?}").to_lowercase()),
            Self::Checkpoint(p) => write!(f, "checkpoint:{}", p.display()),
        }
    }
}

/// Everything a checkpoint policy needs besides its directory.
pub struct PolicyInputs<'a> {
    /// Value-model checkpoint for value-guided waypoint selection (policy checkpoints only).
    pub value: Option<&'a Path>,
    pub candidates: usize,
    /// How a policy checkpoint decides STOP.
    pub stop_rule: StopRule,
    /// MiniLM directory (default: `$OPENVLN_MINILM_DIR` or the wheel).
    pub model_dir: Option<&'a Path>,
    /// The on-disk embedding cache.
    pub embeddings: &'a Path,
    /// The episodes it will fly: their instructions are encoded up front, and the oracle follows
    /// their reference paths.
    pub episodes: &'a [EpisodeSpec],
    pub bounds: &'a EpisodeConfig,
}

pub fn make_factory(
    spec: &PolicySpec,
    inputs: &PolicyInputs,
) -> Result<Box<dyn PolicyFactory>, LearnError> {
    let dir = match spec {
        PolicySpec::Builtin(kind) => {
            if inputs.value.is_some() {
                return Err(LearnError::Data(format!(
                    "--value guides checkpoint policies only, not '{spec}'"
                )));
            }
            return Ok(Box::new(BuiltinFactory::new(
                *kind,
                inputs.bounds.clone(),
                inputs.episodes,
            )));
        }
        PolicySpec::Checkpoint(dir) => dir,
    };
    let texts: Vec<&str> = inputs
        .episodes
        .iter()
        .map(|e| e.instruction.as_str())
        .collect();
    let bank = Arc::new(InstructionBank::encode(
        &texts,
        inputs.model_dir,
        inputs.embeddings,
    )?);
    let scale = action_scale(inputs.bounds);
    let reading =
        |e: LearnError| LearnError::Data(format!("reading checkpoint {}: {e}", dir.display()));
    Ok(match checkpoint_kind(dir).map_err(reading)?.as_str() {
        "policy" => {
            let f = LearnedFactory::load(dir, bank, scale)?.with_stop_rule(inputs.stop_rule);
            match inputs.value {
                Some(v) => Box::new(f.with_guidance(
                    v,
                    GuidanceConfig {
                        candidates: inputs.candidates,
                        ..Default::default()
                    },
                )?),
                None => Box::new(f),
            }
        }
        "cma" => {
            if inputs.stop_rule != StopRule::Mode {
                return Err(LearnError::Data(format!(
                    "--stop-rule applies to policy checkpoints only; {} is a CMA checkpoint",
                    dir.display()
                )));
            }
            if inputs.value.is_some() {
                return Err(LearnError::Data(format!(
                    "--value guides policy checkpoints only; {} is a CMA checkpoint",
                    dir.display()
                )));
            }
            Box::new(CmaFactory::load(dir, bank, scale)?)
        }
        other => {
            return Err(LearnError::Data(format!(
                "checkpoint {} holds a {other} model, not a policy",
                dir.display()
            )));
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_and_print() {
        assert_eq!("random".parse(), Ok(PolicySpec::Builtin(Builtin::Random)));
        assert_eq!(
            "checkpoint:out/p".parse(),
            Ok(PolicySpec::Checkpoint("out/p".into()))
        );
        assert!("checkpoint:".parse::<PolicySpec>().is_err());
        let e = "cma".parse::<PolicySpec>().unwrap_err();
        assert!(e.contains("checkpoint:PATH"), "{e}");
        assert_eq!(PolicySpec::Builtin(Builtin::Fixed).to_string(), "fixed");
    }
}
