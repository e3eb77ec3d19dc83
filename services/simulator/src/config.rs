//! Simulator configuration: one TOML file (every section and field optional, defaults documented
//! on each field) with environment overrides.
//!
//! An override names a field path with `__` between levels under the prefix `OPENVLN_SIM__`,
//! for example `OPENVLN_SIM__CAMERA__WIDTH=128` or `OPENVLN_SIM__EPISODE__MAX_STEPS=100`. Its value
//! is read as a TOML value (numbers, booleans, arrays), falling back to a string.

use std::path::Path;

use openvln_measures::MeasureConfig;
use serde::{Deserialize, Serialize};

use crate::assistance::AssistanceConfig;
use crate::camera::CameraConfig;
use crate::city::CityConfig;
use crate::flight::{AirframeConfig, ControllerGains};
use crate::planner::PlannerConfig;

pub const ENV_PREFIX: &str = "OPENVLN_SIM__";

/// Episode rules (defaults documented per field).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct EpisodeConfig {
    /// Decision-step limit (default 200, TravelUAV's).
    pub max_steps: u32,
    /// Largest horizontal offset an action may command, metres (default 10).
    pub max_horizontal_m: f64,
    /// Largest vertical offset an action may command, metres (default 5).
    pub max_vertical_m: f64,
    /// Largest yaw change an action may command, degrees (default 180).
    pub max_yaw_change_deg: f64,
    /// Stuck detection: the window of decision steps (default 10) ...
    pub stuck_window_steps: u32,
    /// ... over which the UAV must move at least this far, metres (default 1).
    pub stuck_min_progress_m: f64,
    /// How far outside the scene's horizontal bounds the UAV may fly, metres (default 50).
    pub bounds_margin_m: f64,
    /// Ceiling of the flight volume, metres (default 300).
    pub max_altitude_m: f64,
    /// Extra time allowed after a trajectory ends for the UAV to settle, seconds (default 1).
    pub settle_time_s: f64,
    /// Distance to the goal that counts as settled, metres (default 0.3).
    pub settle_tolerance_m: f64,
    /// A start this close above the surface (metres, below the UAV's centre) gets a take-off pad
    /// and starts resting on it (default 1.5).
    pub ground_start_m: f64,
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        Self {
            max_steps: 200,
            max_horizontal_m: 10.0,
            max_vertical_m: 5.0,
            max_yaw_change_deg: 180.0,
            stuck_window_steps: 10,
            stuck_min_progress_m: 1.0,
            bounds_margin_m: 50.0,
            max_altitude_m: 300.0,
            settle_time_s: 1.0,
            settle_tolerance_m: 0.3,
            ground_start_m: 1.5,
        }
    }
}

/// Everything the simulator can be configured with.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    pub city: CityConfig,
    pub airframe: AirframeConfig,
    pub controller: ControllerGains,
    pub planner: PlannerConfig,
    pub camera: CameraConfig,
    pub episode: EpisodeConfig,
    pub assistance: AssistanceConfig,
    pub measures: MeasureConfig,
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config file {path}: {source}")]
    Read { path: String, source: std::io::Error },
    #[error("config file {path} is not valid TOML: {message}")]
    Parse { path: String, message: String },
    #[error("invalid configuration ({origin}): {message}")]
    Invalid { origin: String, message: String },
}

impl SimConfig {
    /// Reads `path` (or starts from the defaults) and applies `OPENVLN_SIM__*` overrides from the
    /// process environment.
    pub fn load(path: Option<&Path>) -> Result<Self, ConfigError> {
        Self::load_with_env(path, std::env::vars())
    }

    pub fn load_with_env(
        path: Option<&Path>,
        env: impl IntoIterator<Item = (String, String)>,
    ) -> Result<Self, ConfigError> {
        let (config, origin): (SimConfig, String) = load_toml_with_env(path, ENV_PREFIX, env)?;
        config.camera.validate().map_err(|e| ConfigError::Invalid { origin: origin.clone(), message: e.to_string() })?;
        config.airframe.validate().map_err(|message| ConfigError::Invalid { origin: origin.clone(), message })?;
        config.city.validate().map_err(|e| ConfigError::Invalid { origin, message: e.to_string() })?;
        Ok(config)
    }
}

/// Reads a TOML config of type `T` from `path` (or the defaults) and applies overrides from `env`
/// named `<prefix>SECTION__FIELD` (see the module docs). Returns the config and a description of
/// where it came from, for error messages.
pub fn load_toml_with_env<T: serde::de::DeserializeOwned>(
    path: Option<&Path>,
    prefix: &str,
    env: impl IntoIterator<Item = (String, String)>,
) -> Result<(T, String), ConfigError> {
    let (mut table, origin) = match path {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).map_err(|source| ConfigError::Read { path: p.display().to_string(), source })?;
            let table: toml::Table = text
                .parse()
                .map_err(|e: toml::de::Error| ConfigError::Parse { path: p.display().to_string(), message: e.to_string() })?;
            (table, p.display().to_string())
        }
        None => (toml::Table::new(), "defaults".to_string()),
    };
    let mut overridden = Vec::new();
    for (key, value) in env {
        let Some(rest) = key.strip_prefix(prefix) else { continue };
        let parts: Vec<String> = rest.split("__").map(|s| s.to_ascii_lowercase()).collect();
        let parsed = format!("v = {value}")
            .parse::<toml::Table>()
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or(toml::Value::String(value));
        set_path(&mut table, &parts, parsed);
        overridden.push(key);
    }
    let origin = if overridden.is_empty() { origin } else { format!("{origin} with {}", overridden.join(", ")) };
    let config: T = toml::Value::Table(table)
        .try_into()
        .map_err(|e: toml::de::Error| ConfigError::Invalid { origin: origin.clone(), message: e.to_string() })?;
    Ok((config, origin))
}

fn set_path(table: &mut toml::Table, parts: &[String], value: toml::Value) {
    match parts {
        [] => {}
        [last] => {
            table.insert(last.clone(), value);
        }
        [first, rest @ ..] => {
            let entry = table.entry(first.clone()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
            if !entry.is_table() {
                *entry = toml::Value::Table(toml::Table::new());
            }
            set_path(entry.as_table_mut().expect("just made a table"), rest, value);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_and_env_overrides_combine() {
        let dir = std::env::temp_dir().join(format!("openvln-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("sim.toml");
        std::fs::write(&path, "[camera]\nwidth = 128\n[episode]\nmax_steps = 50\n").unwrap();
        let env = [("OPENVLN_SIM__CAMERA__HEIGHT".to_string(), "96".to_string()), ("OTHER".into(), "x".into())];
        let c = SimConfig::load_with_env(Some(&path), env).unwrap();
        assert_eq!((c.camera.width, c.camera.height, c.episode.max_steps), (128, 96, 50));
        assert_eq!(c.planner, PlannerConfig::default());
    }

    #[test]
    fn bad_config_names_the_problem() {
        let env = [("OPENVLN_SIM__CAMERA__WIDHT".to_string(), "96".to_string())];
        let e = SimConfig::load_with_env(None, env).unwrap_err().to_string();
        assert!(e.contains("widht") && e.contains("OPENVLN_SIM__CAMERA__WIDHT"), "{e}");
        let env = [("OPENVLN_SIM__CAMERA__WIDTH".to_string(), "0".to_string())];
        assert!(SimConfig::load_with_env(None, env).unwrap_err().to_string().contains("resolution"));
        let env = [("OPENVLN_SIM__AIRFRAME__PHYSICS_DT".to_string(), "0.1".to_string())];
        assert!(SimConfig::load_with_env(None, env).unwrap_err().to_string().contains("coarser than 1/60"));
        let e = SimConfig::load_with_env(Some(Path::new("/nonexistent/sim.toml")), []).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/sim.toml"));
    }
}
