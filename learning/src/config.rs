//! The training config: one TOML file with a section per stage (every field optional; defaults
//! and valid ranges documented on each field), with environment overrides named
//! `OPENVLN_TRAIN__SECTION__FIELD` (for example `OPENVLN_TRAIN__RL__ITERATIONS=5` or
//! `OPENVLN_TRAIN__RL__REWARDS__R_LEVEL=inf`). `configs/` at the repository root holds the presets.
//!
//! Loading layers, lowest first: the documented defaults of each section, the file, the
//! environment. A key set in the file or the environment always wins; a key left out keeps the
//! default of *its section*, also inside a partial table (a `[cma.adam]` table with only `beta1`
//! keeps CMA's lr 1e-3 and clip 1, not [`AdamConfig`]'s own 1e-4 and 0.5).
//!
//! Every setting is checked against its range before any work starts; each rejection names the
//! key path, the value, the range and where the value came from (file, environment variable or
//! default), and all rejections are reported at once. The stages
//! ([`crate::pipeline`]) check their section again, for configs built in code.

use std::path::Path;

use openvln_nn::optim::AdamConfig;
use openvln_nn::policy::PolicyConfig;
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::cma::CmaTrainConfig;
use crate::imitation::ImitationConfig;
use crate::learned::GuidanceConfig;
use crate::ppo::RlConfig;
use crate::sft::SftConfig;
use crate::value::ValueTrainConfig;

pub const ENV_PREFIX: &str = "OPENVLN_TRAIN__";

/// Upper bounds of the counts, so that no setting runs (or allocates) practically forever.
pub const MAX_EPOCHS: usize = 100_000;
pub const MAX_BATCH: usize = 65_536;
pub const MAX_EPISODES: usize = 100_000;
pub const MAX_STEPS: usize = 10_000;
pub const MAX_WIDTH: usize = 4096;

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    pub sft: SftConfig,
    pub value: ValueTrainConfig,
    pub rl: RlConfig,
    pub cma: CmaTrainConfig,
    /// Value-guided waypoint selection (`learned::GuidanceConfig`): `candidates` in
    /// [1, 1024] (default 8), `clearance_m` finite and >= 0 (default 3).
    pub guidance: GuidanceConfig,
}

impl TrainConfig {
    /// Sets the seed of every stage (`--seed`).
    pub fn set_seed(&mut self, seed: u64) {
        self.sft.seed = seed;
        self.value.seed = seed;
        self.rl.seed = seed;
        self.cma.seed = seed;
    }
}

/// One setting outside its range.
#[derive(Debug, Clone, PartialEq)]
pub struct InvalidSetting {
    /// The key path, e.g. `sft.adam.lr`.
    pub key: String,
    pub value: String,
    /// What the value must be, e.g. `in (0, 1]`.
    pub range: String,
    /// `file PATH`, `environment variable VAR` or `default` (or `the caller` for a config
    /// built in code).
    pub origin: String,
}

impl std::fmt::Display for InvalidSetting {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} = {} (from {}) must be {}",
            self.key, self.value, self.origin, self.range
        )
    }
}

/// A range of real settings: its text in errors and its test.
#[derive(Clone, Copy)]
pub struct Range {
    pub text: &'static str,
    pub ok: fn(f64) -> bool,
}

/// Finite and > 0.
pub const POSITIVE: Range = Range {
    text: "finite and > 0",
    ok: |v| v.is_finite() && v > 0.0,
};
/// Finite and >= 0 (weights, coefficients).
pub const NON_NEGATIVE: Range = Range {
    text: "finite and >= 0",
    ok: |v| v.is_finite() && v >= 0.0,
};
/// A probability or discount, [0, 1].
pub const UNIT: Range = Range {
    text: "in [0, 1]",
    ok: |v| (0.0..=1.0).contains(&v),
};
/// A held-out share, [0, 1) (some data must remain to train on).
pub const HELD_OUT: Range = Range {
    text: "in [0, 1)",
    ok: |v| (0.0..1.0).contains(&v),
};
/// PPO's clip range, (0, 1].
pub const CLIP: Range = Range {
    text: "in (0, 1]",
    ok: |v| v > 0.0 && v <= 1.0,
};
/// The verifier cap: > 0, infinity allowed (the uncapped ablation).
pub const CAP: Range = Range {
    text: "> 0 (inf allowed: no cap)",
    ok: |v| v > 0.0,
};
/// A log standard deviation in normalised action units, [-10, 2].
pub const LOG_STD: Range = Range {
    text: "in [-10, 2]",
    ok: |v| (-10.0..=2.0).contains(&v),
};

/// Collects the settings of a config that are outside their ranges, under a key path.
#[derive(Default)]
pub struct Checks {
    path: Vec<&'static str>,
    found: Vec<(String, String, String)>,
}

impl Checks {
    fn key(&self, field: &str) -> String {
        self.path
            .iter()
            .copied()
            .chain([field])
            .collect::<Vec<_>>()
            .join(".")
    }

    /// Checks a nested table `name` with `f`.
    pub fn section(&mut self, name: &'static str, f: impl FnOnce(&mut Self)) {
        self.path.push(name);
        f(self);
        self.path.pop();
    }

    /// Records `field = value` as outside `range` (a phrase after "must be").
    pub fn fail(&mut self, field: &str, value: impl std::fmt::Debug, range: impl Into<String>) {
        self.found
            .push((self.key(field), format!("{value:?}"), range.into()));
    }

    pub fn real(&mut self, field: &str, value: f64, range: Range) {
        if !(range.ok)(value) {
            self.fail(field, value, range.text);
        }
    }

    /// An integer setting in `[min, max]`.
    pub fn count(&mut self, field: &str, value: usize, min: usize, max: usize) {
        if !(min..=max).contains(&value) {
            self.fail(field, value, format!("an integer in [{min}, {max}]"));
        }
    }

    /// An Adam table: the ranges documented on [`AdamConfig`], with lr in (0, 1].
    pub fn adam(&mut self, field: &'static str, adam: &AdamConfig) {
        self.section(field, |c| {
            for (name, value, range) in adam.problems(true) {
                c.fail(name, value, range);
            }
        });
    }

    /// A policy architecture table: `backbone.dim` in [1, 4096], `init_log_std` in [-10, 2].
    pub fn policy_model(&mut self, field: &'static str, m: &PolicyConfig) {
        self.section(field, |c| {
            c.section("backbone", |c| c.count("dim", m.backbone.dim, 1, MAX_WIDTH));
            c.real("init_log_std", m.init_log_std, LOG_STD);
        });
    }

    /// An imitation-loss table: every weight finite and >= 0.
    pub fn imitation(&mut self, field: &'static str, i: &ImitationConfig) {
        self.section(field, |c| {
            for (name, v) in [
                ("distance_weight", i.distance_weight),
                ("direction_weight", i.direction_weight),
                ("yaw_weight", i.yaw_weight),
                ("stop_weight", i.stop_weight),
                ("stop_positive_weight", i.stop_positive_weight),
                ("log_std_weight", i.log_std_weight),
                ("grounding_weight", i.grounding_weight),
                ("grounding_positive_weight", i.grounding_positive_weight),
            ] {
                c.real(name, v, NON_NEGATIVE);
            }
        });
    }

    /// The problems found, each with its origin.
    pub fn into_invalid(self, origin: impl Fn(&str) -> String) -> Vec<InvalidSetting> {
        self.found
            .into_iter()
            .map(|(key, value, range)| InvalidSetting {
                origin: origin(&key),
                key,
                value,
                range,
            })
            .collect()
    }
}

/// Runs `check` on a section built in code (origin `the caller`): the stages call this so that a
/// config that never went through the loader is held to the same ranges.
pub fn check_section(
    name: &'static str,
    check: impl FnOnce(&mut Checks),
) -> Result<(), LearnError> {
    let mut c = Checks::default();
    c.section(name, check);
    let invalid = c.into_invalid(|_| "the caller".into());
    if invalid.is_empty() {
        Ok(())
    } else {
        Err(LearnError::Settings(invalid))
    }
}

impl TrainConfig {
    pub fn load(path: Option<&Path>) -> Result<Self, LearnError> {
        Self::load_with_env(path, std::env::vars())
    }

    pub fn load_with_env(
        path: Option<&Path>,
        env: impl IntoIterator<Item = (String, String)>,
    ) -> Result<Self, LearnError> {
        use openvln_world::config::{ConfigError, Source, load_over_defaults};
        let (config, origin) = load_over_defaults(&TrainConfig::default(), path, ENV_PREFIX, env)
            .map_err(|e| match e {
            ConfigError::Invalid { origin, message } => LearnError::Config { origin, message },
            e => LearnError::Config {
                origin: path.map_or("defaults".into(), |p| p.display().to_string()),
                message: e.to_string(),
            },
        })?;
        let mut c = Checks::default();
        config.check(&mut c);
        let invalid = c.into_invalid(|key| match origin.source(key) {
            Source::Environment { var, .. } => format!("environment variable {var}"),
            Source::File(path) => format!("file {path}"),
            Source::Default => "default".into(),
        });
        if invalid.is_empty() {
            Ok(config)
        } else {
            Err(LearnError::Settings(invalid))
        }
    }

    /// Checks every section (see [`Checks`]).
    pub fn check(&self, c: &mut Checks) {
        c.section("sft", |c| self.sft.check(c));
        c.section("value", |c| self.value.check(c));
        c.section("rl", |c| self.rl.check(c));
        c.section("cma", |c| self.cma.check(c));
        c.section("guidance", |c| {
            c.count("candidates", self.guidance.candidates, 1, 1024);
            c.real("clearance_m", self.guidance.clearance_m, NON_NEGATIVE);
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use openvln_nn::optim::AdamConfig;

    #[test]
    fn file_and_env_overrides_combine_and_inf_parses() {
        let dir = std::env::temp_dir().join(format!("openvln-train-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("t.toml");
        std::fs::write(&p, "[sft]\nepochs = 3\n[rl.rewards]\nr_level = 3.0\n").unwrap();
        let c = TrainConfig::load_with_env(
            Some(&p),
            [(
                "OPENVLN_TRAIN__RL__REWARDS__R_LEVEL".to_string(),
                "inf".to_string(),
            )],
        )
        .unwrap();
        assert_eq!(c.sft.epochs, 3);
        assert_eq!(c.rl.rewards.r_level, f64::INFINITY);
        assert_eq!(c.rl.beta, 0.1);
        std::fs::write(&p, "[rl]\nbeta_kl = 3\n").unwrap();
        let e = TrainConfig::load_with_env(Some(&p), [])
            .unwrap_err()
            .to_string();
        assert!(e.contains("beta_kl"), "{e}");
    }

    fn file(name: &str, text: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("openvln-train-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    /// (key, value as TOML, value as shown in the error, range as shown in the error).
    const REFUSED: [(&str, &str, &str, &str); 37] = [
        ("sft.adam.lr", "inf", "inf", "(0, 1]"),
        ("sft.adam.lr", "nan", "NaN", "(0, 1]"),
        ("rl.adam.lr", "-1.0", "-1.0", "(0, 1]"),
        ("cma.adam.lr", "0.0", "0.0", "(0, 1]"),
        ("value.adam.lr", "1e30", "1e30", "(0, 1]"),
        ("sft.adam.beta1", "1.0", "1.0", "[0, 1)"),
        ("rl.adam.beta2", "-0.5", "-0.5", "[0, 1)"),
        ("value.adam.eps", "0.0", "0.0", "(0, 1]"),
        ("cma.adam.max_grad_norm", "-1.0", "-1.0", ">= 0"),
        ("sft.batch_size", "0", "0", "[1, 65536]"),
        ("sft.epochs", "0", "0", "[1, 100000]"),
        ("sft.epochs", "1000000000", "1000000000", "[1, 100000]"),
        ("sft.dagger_beta", "1.5", "1.5", "[0, 1]"),
        ("sft.dagger_beta", "nan", "NaN", "[0, 1]"),
        ("sft.validation_fraction", "1.0", "1.0", "[0, 1)"),
        ("sft.imitation.distance_weight", "-1.0", "-1.0", ">= 0"),
        ("sft.model.backbone.dim", "0", "0", "[1, 4096]"),
        ("value.epochs", "0", "0", "[1, 100000]"),
        ("value.episodes_per_batch", "0", "0", "[1, 65536]"),
        ("value.gamma", "1.5", "1.5", "[0, 1]"),
        ("value.validation_fraction", "-0.1", "-0.1", "[0, 1)"),
        ("rl.iterations", "0", "0", "[1, 100000]"),
        ("rl.update_epochs", "0", "0", "[1, 1000]"),
        ("rl.minibatch", "1", "1", "[2, 65536]"),
        ("rl.max_steps", "0", "0", "[1, 10000]"),
        ("rl.gamma", "1.01", "1.01", "[0, 1]"),
        ("rl.gae_lambda", "-0.5", "-0.5", "[0, 1]"),
        ("rl.clip", "0.0", "0.0", "(0, 1]"),
        ("rl.beta", "-0.1", "-0.1", ">= 0"),
        ("rl.beta", "inf", "inf", ">= 0"),
        ("rl.rewards.r_level", "0.0", "0.0", "> 0"),
        ("rl.rewards.r_level", "nan", "NaN", "> 0"),
        ("rl.rewards.miss_penalty", "-1.0", "-1.0", ">= 0"),
        ("rl.rewards.progress_weight", "inf", "inf", ">= 0"),
        ("sft.hint_dropout", "1.5", "1.5", "[0, 1]"),
        ("cma.truncate", "0", "0", "[1, 10000]"),
        ("cma.model.dim", "33", "33", "even"),
    ];

    #[test]
    fn out_of_range_settings_are_refused_from_a_file_and_from_the_environment() {
        for (k, (key, toml, shown, range)) in REFUSED.into_iter().enumerate() {
            let (table, field) = key.rsplit_once('.').unwrap();
            let p = file(
                &format!("bad{k}.toml"),
                &format!("[{table}]\n{field} = {toml}\n"),
            );
            let e = TrainConfig::load_with_env(Some(&p), [])
                .expect_err(key)
                .to_string();
            let origin = format!("file {}", p.display());
            assert!(
                e.contains(&format!("{key} = {shown}")) && e.contains(range) && e.contains(&origin),
                "{key}: {e}"
            );
            let var = format!("{ENV_PREFIX}{}", key.replace('.', "__").to_uppercase());
            let e = TrainConfig::load_with_env(None, [(var.clone(), toml.to_string())])
                .expect_err(key)
                .to_string();
            assert!(
                e.contains(&format!("{key} = {shown}"))
                    && e.contains(range)
                    && e.contains(&format!("environment variable {var}")),
                "{key}: {e}"
            );
        }
        // Every problem is reported at once; the ablation's uncapped verifier is allowed.
        let env = [
            ("OPENVLN_TRAIN__SFT__EPOCHS".to_string(), "0".to_string()),
            ("OPENVLN_TRAIN__RL__CLIP".into(), "-1".into()),
        ];
        let e = TrainConfig::load_with_env(None, env)
            .unwrap_err()
            .to_string();
        assert!(e.contains("sft.epochs") && e.contains("rl.clip"), "{e}");
        let env = [(
            "OPENVLN_TRAIN__RL__REWARDS__R_LEVEL".to_string(),
            "inf".to_string(),
        )];
        assert_eq!(
            TrainConfig::load_with_env(None, env)
                .unwrap()
                .rl
                .rewards
                .r_level,
            f64::INFINITY
        );
        // The warm-up cannot outlast the run.
        let p = file(
            "warmup.toml",
            "[rl]\niterations = 3\ncritic_warmup_iterations = 4\n",
        );
        let e = TrainConfig::load_with_env(Some(&p), [])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("rl.critic_warmup_iterations = 4") && e.contains("rl.iterations"),
            "{e}"
        );
    }

    #[test]
    fn an_explicit_setting_wins_and_a_partial_table_keeps_its_sections_defaults() {
        let p = file(
            "partial.toml",
            "[sft.adam]\nlr = 3e-4\n[cma.adam]\nbeta1 = 0.8\n[rl.adam]\nlr = 2e-4\n",
        );
        let env = [
            (
                "OPENVLN_TRAIN__VALUE__ADAM__LR".to_string(),
                "5e-4".to_string(),
            ),
            ("OPENVLN_TRAIN__RL__ADAM__LR".into(), "3e-5".into()),
        ];
        let c = TrainConfig::load_with_env(Some(&p), env).unwrap();
        let d = TrainConfig::default();
        assert_eq!(
            c.sft.adam,
            AdamConfig {
                lr: 3e-4,
                ..d.sft.adam
            },
            "SFT's clip 1, not Adam's 0.5"
        );
        assert_eq!(
            c.cma.adam,
            AdamConfig {
                beta1: 0.8,
                ..d.cma.adam
            },
            "CMA's lr 1e-3 and clip 1"
        );
        assert_eq!(
            c.value.adam,
            AdamConfig {
                lr: 5e-4,
                ..d.value.adam
            }
        );
        assert_eq!(
            c.rl.adam,
            AdamConfig {
                lr: 3e-5,
                ..d.rl.adam
            },
            "the environment over the file"
        );
        assert_eq!((c.sft.epochs, c.rl.rewards), (d.sft.epochs, d.rl.rewards));
    }

    #[test]
    fn the_defaults_and_the_presets_are_valid() {
        assert_eq!(
            TrainConfig::load_with_env(None, []).unwrap(),
            TrainConfig::default()
        );
        let presets = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
        for entry in std::fs::read_dir(presets).unwrap() {
            let p = entry.unwrap().path();
            TrainConfig::load_with_env(Some(&p), [])
                .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        }
    }
}
