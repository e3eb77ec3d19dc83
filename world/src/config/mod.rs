//! Simulator configuration: one TOML file (every section and field optional; each field's doc
//! gives its default and valid range) with environment overrides.
//!
//! An override names a field path with `__` between levels under the prefix `OPENVLN_SIM__`,
//! for example `OPENVLN_SIM__CAMERA__WIDTH=128` or `OPENVLN_SIM__EPISODE__MAX_STEPS=100`. Its value
//! is read as one TOML value (numbers, booleans, arrays, inline tables, `nan`, `inf`), falling
//! back to a string.
//!
//! Precedence: an environment override beats the file, and a value given explicitly (file or
//! environment) always beats a default. Defaults only fill fields nobody gave; they never
//! overwrite a given one, also inside a nested table such as `[planner.limits]`. An override of
//! a whole section with an inline table (`OPENVLN_SIM__CAMERA='{ width = 128 }'`) is merged into
//! that section, so the file's other fields there are kept.
//!
//! Loading ([`SimConfig::load_with_env`]) rejects, with an error naming the field or the
//! environment variable:
//! - a malformed value (wrong type, a section set to a plain value, an unknown field); the
//!   error names the override that breaks the config, or the file;
//! - any numeric setting outside its documented range ([`SimConfig::validate`]), naming the
//!   field, its range, and where the value came from (the file or the environment variable).
//!
//! The ranges are physical (a 1.5 kg drone, not a 50 t one) and keep every run bounded in time
//! and memory: no setting can make scene generation, planning or one decision step loop for ever.

#[cfg(test)]
mod tests;

use std::path::Path;

use openvln_measures::{MeasureConfig, MeasureError};
use openvln_schemas::Protocol;
use serde::{Deserialize, Serialize};

pub use openvln_settings::{ConfigError, Origin, Source, load_over_defaults, load_toml_with_env};

use crate::assistance::AssistanceConfig;
use crate::camera::{CameraConfig, CameraError};
use crate::city::{CityConfig, CityError};
use crate::flight::{AirframeConfig, ControllerGains};
use crate::planner::PlannerConfig;
use crate::settings::{Interval, SettingError, check, check_int};

pub const ENV_PREFIX: &str = "OPENVLN_SIM__";

/// Episode rules (defaults and ranges documented per field).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct EpisodeConfig {
    /// Decision-step limit. Default 200 (TravelUAV's); range 1..=10000.
    pub max_steps: u32,
    /// Largest horizontal offset an action may command, metres. Default 10; range (0, 50].
    pub max_horizontal_m: f64,
    /// Largest vertical offset an action may command, metres. Default 5; range (0, 50].
    pub max_vertical_m: f64,
    /// Largest yaw change an action may command, degrees. Default 180; range (0, 180].
    pub max_yaw_change_deg: f64,
    /// Stuck detection: the window of decision steps (0 turns it off). Default 10; range
    /// 0..=10000 ...
    pub stuck_window_steps: u32,
    /// ... over which the UAV must move at least this far, metres. Default 1; range [0, 100].
    pub stuck_min_progress_m: f64,
    /// How far outside the scene's horizontal bounds the UAV may fly, metres. Default 50; range
    /// [0, 1000].
    pub bounds_margin_m: f64,
    /// Ceiling of the flight volume, metres. Default 300; range (0, 5000].
    pub max_altitude_m: f64,
    /// Extra time allowed after a trajectory ends for the UAV to settle, seconds. Default 1;
    /// range [0, 60].
    pub settle_time_s: f64,
    /// Distance to the goal that counts as settled, metres. Default 0.3; range (0, 10].
    pub settle_tolerance_m: f64,
    /// A start this close above the surface (metres, below the UAV's centre) gets a take-off pad
    /// and starts resting on it. Default 1.5; range [0, 100].
    pub ground_start_m: f64,
    /// Build the scene's physics world afresh for every episode. Default false. Needed only with
    /// `camera.backend = "rapier"`: rapier's query BVH is optimised incrementally as the take-off
    /// pad and the UAV come and go, and it decides which of two surfaces at exactly the same
    /// distance a camera ray reports, so an episode flown after others can see a few pixels in
    /// another colour (2 of 32 scripted episodes on scene 0). On, every episode's observations are
    /// independent of what the `Env` flew before, at up to 30% fewer decision steps/s on short
    /// episodes. The fast tracer (the default backend) breaks such ties by primitive index, so
    /// its observations are independent of history either way (`learning/tests/env_history.rs`).
    pub fresh_world: bool,
    /// The rules episodes are flown and scored under: `openvln` (default, ours) or `traveluav`
    /// (TravelUAV's closed loop; see [`Protocol`]). `openvln eval --protocol` sets it.
    pub protocol: Protocol,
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
            fresh_world: false,
            protocol: Protocol::Openvln,
        }
    }
}

impl EpisodeConfig {
    /// Checks every field against its documented range. The action bounds and settle time cap
    /// how long one decision step can fly (see `env`'s physics-step budget).
    pub fn validate(&self) -> Result<(), SettingError> {
        check_int("episode.max_steps", self.max_steps, 1..=10_000)?;
        check(
            "episode.max_horizontal_m",
            self.max_horizontal_m,
            Interval::above(0.0, 50.0).unit("m"),
        )?;
        check(
            "episode.max_vertical_m",
            self.max_vertical_m,
            Interval::above(0.0, 50.0).unit("m"),
        )?;
        check(
            "episode.max_yaw_change_deg",
            self.max_yaw_change_deg,
            Interval::above(0.0, 180.0).unit("degrees"),
        )?;
        check_int(
            "episode.stuck_window_steps",
            self.stuck_window_steps,
            0..=10_000,
        )?;
        check(
            "episode.stuck_min_progress_m",
            self.stuck_min_progress_m,
            Interval::closed(0.0, 100.0).unit("m"),
        )?;
        check(
            "episode.bounds_margin_m",
            self.bounds_margin_m,
            Interval::closed(0.0, 1000.0).unit("m"),
        )?;
        check(
            "episode.max_altitude_m",
            self.max_altitude_m,
            Interval::above(0.0, 5000.0).unit("m"),
        )?;
        check(
            "episode.settle_time_s",
            self.settle_time_s,
            Interval::closed(0.0, 60.0).unit("s"),
        )?;
        check(
            "episode.settle_tolerance_m",
            self.settle_tolerance_m,
            Interval::above(0.0, 10.0).unit("m"),
        )?;
        check(
            "episode.ground_start_m",
            self.ground_start_m,
            Interval::closed(0.0, 100.0).unit("m"),
        )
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

impl SimConfig {
    /// Reads `path` (or starts from the defaults) and applies `OPENVLN_SIM__*` overrides from the
    /// process environment.
    pub fn load(path: Option<&Path>) -> Result<Self, ConfigError> {
        Self::load_with_env(path, std::env::vars())
    }

    /// [`SimConfig::load`] with the environment given explicitly; the result passes
    /// [`SimConfig::validate`].
    pub fn load_with_env(
        path: Option<&Path>,
        env: impl IntoIterator<Item = (String, String)>,
    ) -> Result<Self, ConfigError> {
        let (config, origin) =
            openvln_settings::load::<SimConfig>(path, ENV_PREFIX, env, toml::Table::new())?;
        config.validate().map_err(|e| ConfigError::Invalid {
            origin: origin.of(&e.field),
            message: e.to_string(),
        })?;
        Ok(config)
    }

    /// The config as TOML: what a coordinator sends its workers so that every host flies the
    /// same world. Floats print in their shortest exact form, so the text reads back bit-equal.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a simulator config serialises to TOML")
    }

    /// Parses a whole config from TOML text (no environment overrides) and validates it.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let invalid = |message: String| ConfigError::Invalid {
            origin: "TOML text".into(),
            message,
        };
        let config: SimConfig = toml::from_str(text).map_err(|e| invalid(e.to_string()))?;
        config.validate().map_err(|e| invalid(e.to_string()))?;
        Ok(config)
    }

    /// Checks every section against the ranges documented on its fields; the error names the
    /// first offending field by its dotted path (e.g. `airframe.physics_dt`).
    pub fn validate(&self) -> Result<(), SettingError> {
        self.city.validate().map_err(|e| match e {
            CityError::InvalidConfig { field, reason } => {
                SettingError::new(format!("city.{field}"), reason)
            }
            other => SettingError::new("city", other.to_string()),
        })?;
        self.airframe.validate()?;
        self.controller.validate()?;
        self.planner.validate()?;
        self.camera
            .validate()
            .map_err(|CameraError::Setting(e)| e)?;
        self.episode.validate()?;
        self.assistance.validate()?;
        self.measures.validate().map_err(|e| match e {
            MeasureError::InvalidConfig { field, reason } => {
                SettingError::new(format!("measures.{field}"), reason)
            }
            other => SettingError::new("measures", other.to_string()),
        })
    }
}
