//! Reading a TOML config and applying `<PREFIX>SECTION__FIELD=value` environment overrides
//! (see the parent module for the rules), keeping track of where each value came from so that
//! errors can name the file or the environment variable.

use std::fmt;
use std::path::Path;

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::ConfigError;

/// Longest override value quoted in an error; the rest is elided.
const QUOTE_CHARS: usize = 60;

/// One environment override.
#[derive(Debug, Clone)]
struct Override {
    key: String,
    /// The field path, lower-cased, e.g. `["airframe", "physics_dt"]`.
    path: Vec<String>,
    raw: String,
}

impl Override {
    fn describe(&self) -> String {
        describe(&self.key, &self.raw)
    }
}

fn describe(var: &str, raw: &str) -> String {
    let mut quoted: String = raw.chars().take(QUOTE_CHARS).collect();
    if quoted.len() < raw.len() {
        quoted.push_str("...");
    }
    format!("environment variable {var}={quoted:?}")
}

/// Where a loaded config came from: the file (or the defaults) and the overrides applied to it.
#[derive(Debug, Clone)]
pub struct Origin {
    base: String,
    /// The file's own table, to tell a value from the file from a default.
    file: toml::Table,
    overrides: Vec<Override>,
}

/// Where one field's value came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source<'a> {
    /// The last environment override that set the field (or a section above it).
    Environment { var: &'a str, value: &'a str },
    /// The config file (its path).
    File(&'a str),
    /// Neither: a default.
    Default,
}

impl Origin {
    /// Where the value of `field` (a dotted path such as `airframe.physics_dt` or
    /// `planner.climb_m[2]`) came from.
    pub fn source(&self, field: &str) -> Source<'_> {
        let field: Vec<&str> = field
            .split('[')
            .next()
            .unwrap_or(field)
            .split('.')
            .collect();
        let sets = |o: &&Override| {
            o.path.len() <= field.len() && o.path.iter().zip(&field).all(|(a, b)| a == b)
        };
        if let Some(o) = self.overrides.iter().rfind(sets) {
            return Source::Environment {
                var: &o.key,
                value: &o.raw,
            };
        }
        let mut table = Some(&self.file);
        for (i, key) in field.iter().enumerate() {
            match table.and_then(|t| t.get(*key)) {
                Some(toml::Value::Table(inner)) => table = Some(inner),
                Some(_) if i + 1 == field.len() => return Source::File(&self.base),
                _ => break,
            }
        }
        Source::Default
    }

    /// [`Origin::source`] for an error message: the override that set `field`, else the file if
    /// it has the field, else the whole description (a check across fields).
    pub fn of(&self, field: &str) -> String {
        match self.source(field) {
            Source::Environment { var, value } => describe(var, value),
            Source::File(path) => path.to_string(),
            Source::Default => self.to_string(),
        }
    }
}

impl fmt::Display for Origin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.base)?;
        if !self.overrides.is_empty() {
            let keys: Vec<&str> = self.overrides.iter().map(|o| o.key.as_str()).collect();
            write!(f, " with {}", keys.join(", "))?;
        }
        Ok(())
    }
}

/// Reads a TOML config of type `T` from `path` (or the defaults) and applies overrides from `env`
/// named `<prefix>SECTION__FIELD` (see the module docs). Returns the config and a description of
/// where it came from, for error messages.
pub fn load_toml_with_env<T: DeserializeOwned>(
    path: Option<&Path>,
    prefix: &str,
    env: impl IntoIterator<Item = (String, String)>,
) -> Result<(T, String), ConfigError> {
    load(path, prefix, env, toml::Table::new()).map(|(config, origin)| (config, origin.to_string()))
}

/// Like [`load_toml_with_env`], with `defaults` beneath the file: a key the file and the
/// environment leave out keeps its value in `defaults`, also inside a partial table (where serde's
/// own defaults would take the nested type's `Default`, not the section's). Returns the
/// [`Origin`] to say where each field came from.
pub fn load_over_defaults<T: Serialize + DeserializeOwned>(
    defaults: &T,
    path: Option<&Path>,
    prefix: &str,
    env: impl IntoIterator<Item = (String, String)>,
) -> Result<(T, Origin), ConfigError> {
    let toml::Value::Table(defaults) =
        toml::Value::try_from(defaults).map_err(|e| ConfigError::Invalid {
            origin: "defaults".into(),
            message: e.to_string(),
        })?
    else {
        return Err(ConfigError::Invalid {
            origin: "defaults".into(),
            message: "do not serialise to a table".into(),
        });
    };
    load(path, prefix, env, defaults)
}

/// A service's settings: [`load_over_defaults`] with the process environment, then `set` (what
/// the command line gives, which beats both), then `validate`; an invalid result is refused
/// naming where its values came from.
pub fn load_checked<T: Serialize + DeserializeOwned>(
    defaults: &T,
    path: Option<&Path>,
    prefix: &str,
    set: impl FnOnce(&mut T),
    validate: impl FnOnce(&T) -> Result<(), String>,
) -> Result<T, ConfigError> {
    let (mut config, origin) = load_over_defaults(defaults, path, prefix, std::env::vars())?;
    set(&mut config);
    validate(&config).map_err(|message| ConfigError::Invalid {
        origin: origin.to_string(),
        message,
    })?;
    Ok(config)
}

/// [`load_over_defaults`] with the defaults given as a TOML table (empty: serde's defaults).
pub fn load<T: DeserializeOwned>(
    path: Option<&Path>,
    prefix: &str,
    env: impl IntoIterator<Item = (String, String)>,
    defaults: toml::Table,
) -> Result<(T, Origin), ConfigError> {
    let (base_table, base) = match path {
        Some(p) => {
            let name = p.display().to_string();
            let text = std::fs::read_to_string(p).map_err(|source| ConfigError::Read {
                path: name.clone(),
                source,
            })?;
            let table: toml::Table =
                text.parse()
                    .map_err(|e: toml::de::Error| ConfigError::Parse {
                        path: name.clone(),
                        message: e.to_string(),
                    })?;
            (table, name)
        }
        None => (toml::Table::new(), "defaults".to_string()),
    };
    let mut overrides: Vec<Override> = env
        .into_iter()
        .filter_map(|(key, raw)| {
            let path = key
                .strip_prefix(prefix)?
                .split("__")
                .map(|s| s.to_ascii_lowercase())
                .collect();
            Some(Override { key, path, raw })
        })
        .collect();
    // The environment's order is unspecified; sorting makes "which of two spellings of one
    // field wins" reproducible.
    overrides.sort_by(|a, b| a.key.cmp(&b.key));
    let origin = Origin {
        base,
        file: base_table.clone(),
        overrides,
    };
    let mut beneath = defaults;
    merge(&mut beneath, base_table.clone());
    let with = |overrides: &[Override]| {
        let mut table = beneath.clone();
        for o in overrides {
            apply(&mut table, &o.path, parse_value(&o.raw));
        }
        deserialize::<T>(table)
    };
    let message = match with(&origin.overrides) {
        Ok(config) => return Ok((config, origin)),
        Err(message) => message,
    };
    // Blame precisely: the file alone, else the first override that breaks it on its own.
    if let Err(message) = with(&[]) {
        return Err(ConfigError::Invalid {
            origin: origin.base,
            message,
        });
    }
    for o in &origin.overrides {
        if let Err(message) = with(std::slice::from_ref(o)) {
            return Err(ConfigError::Invalid {
                origin: o.describe(),
                message,
            });
        }
    }
    Err(ConfigError::Invalid {
        origin: origin.to_string(),
        message,
    })
}

fn deserialize<T: DeserializeOwned>(table: toml::Table) -> Result<T, String> {
    // toml puts the field path on a second line; one line reads better after "error: ".
    toml::Value::Table(table)
        .try_into()
        .map_err(|e: toml::de::Error| {
            e.to_string()
                .lines()
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .collect::<Vec<_>>()
                .join(" ")
        })
}

/// An override's value: exactly one TOML value, else the raw text as a string (so
/// `OPENVLN_SIM__X=abc` is the string "abc", and `5\nother = 1` is not silently half-read).
fn parse_value(raw: &str) -> toml::Value {
    match format!("v = {raw}").parse::<toml::Table>() {
        Ok(mut table) if table.len() == 1 => table
            .remove("v")
            .unwrap_or_else(|| toml::Value::String(raw.to_string())),
        _ => toml::Value::String(raw.to_string()),
    }
}

/// Sets `path` in `table` to `value`; a table value is merged into an existing table, so an
/// override of a whole section keeps the section's other fields.
fn apply(table: &mut toml::Table, path: &[String], value: toml::Value) {
    match path {
        [] => {}
        [last] => match (table.get_mut(last), value) {
            (Some(toml::Value::Table(existing)), toml::Value::Table(new)) => merge(existing, new),
            (_, value) => {
                table.insert(last.clone(), value);
            }
        },
        [first, rest @ ..] => {
            let entry = table
                .entry(first.clone())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            if !entry.is_table() {
                // A plain value where the path needs a table: the override wins, and the type
                // error that follows names it.
                *entry = toml::Value::Table(toml::Table::new());
            }
            if let toml::Value::Table(inner) = entry {
                apply(inner, rest, value);
            }
        }
    }
}

fn merge(into: &mut toml::Table, from: toml::Table) {
    for (key, value) in from {
        match (into.get_mut(&key), value) {
            (Some(toml::Value::Table(a)), toml::Value::Table(b)) => merge(a, b),
            (_, value) => {
                into.insert(key, value);
            }
        }
    }
}
