//! The training config: one TOML file with a section per stage (every field optional; defaults
//! documented on each field), with environment overrides named `OPENVLN_TRAIN__SECTION__FIELD`
//! (for example `OPENVLN_TRAIN__RL__ITERATIONS=5` or `OPENVLN_TRAIN__RL__REWARDS__R_LEVEL=inf`).
//! `configs/` at the repository root holds the presets.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::cma::CmaTrainConfig;
use crate::learned::GuidanceConfig;
use crate::ppo::RlConfig;
use crate::sft::SftConfig;
use crate::value::ValueTrainConfig;

pub const ENV_PREFIX: &str = "OPENVLN_TRAIN__";

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    pub sft: SftConfig,
    pub value: ValueTrainConfig,
    pub rl: RlConfig,
    pub cma: CmaTrainConfig,
    pub guidance: GuidanceConfig,
}

impl TrainConfig {
    pub fn load(path: Option<&Path>) -> Result<Self, LearnError> {
        Self::load_with_env(path, std::env::vars())
    }

    pub fn load_with_env(path: Option<&Path>, env: impl IntoIterator<Item = (String, String)>) -> Result<Self, LearnError> {
        let (config, _origin) = openvln_simulator::config::load_toml_with_env(path, ENV_PREFIX, env).map_err(|e| {
            LearnError::Config { origin: path.map_or("defaults".into(), |p| p.display().to_string()), message: e.to_string() }
        })?;
        Ok(config)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_and_env_overrides_combine_and_inf_parses() {
        let dir = std::env::temp_dir().join(format!("openvln-train-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("t.toml");
        std::fs::write(&p, "[sft]\nepochs = 3\n[rl.rewards]\nr_level = 3.0\n").unwrap();
        let c = TrainConfig::load_with_env(Some(&p), [("OPENVLN_TRAIN__RL__REWARDS__R_LEVEL".to_string(), "inf".to_string())]).unwrap();
        assert_eq!(c.sft.epochs, 3);
        assert_eq!(c.rl.rewards.r_level, f64::INFINITY);
        assert_eq!(c.rl.beta, 0.1);
        std::fs::write(&p, "[rl]\nbeta_kl = 3\n").unwrap();
        let e = TrainConfig::load_with_env(Some(&p), []).unwrap_err().to_string();
        assert!(e.contains("beta_kl"), "{e}");
    }
}
