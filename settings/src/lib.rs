//! `openvln-settings`: the one config loader of the project (a TOML file with
//! `<PREFIX>SECTION__FIELD=value` environment overrides, every value traced to where it came from)
//! and the ranges that settings are checked against. Every config of every crate and service loads
//! through it; it has no other dependency than serde and toml, so a service that reads a config
//! links nothing else.
//!
//! An override names a field path with `__` between levels under a prefix such as
//! `OPENVLN_SIM__`, for example `OPENVLN_SIM__CAMERA__WIDTH=128`. Its value is read as one TOML
//! value (numbers, booleans, arrays, inline tables, `nan`, `inf`), falling back to a string.
//!
//! Precedence: an environment override beats the file, and a value given explicitly (file or
//! environment) always beats a default. Defaults only fill fields nobody gave; they never
//! overwrite a given one, also inside a nested table. An override of a whole section with an
//! inline table is merged into that section, so the file's other fields there are kept.

mod overrides;
mod ranges;

pub use overrides::{Origin, Source, load, load_checked, load_over_defaults, load_toml_with_env};
pub use ranges::*;

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config file {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("config file {path} is not valid TOML: {message}")]
    Parse { path: String, message: String },
    #[error("invalid configuration ({origin}): {message}")]
    Invalid { origin: String, message: String },
}
