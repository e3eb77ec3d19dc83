//! JSON Lines, the on-disk encoding of episode specs and results: one value per line.

use std::io::{BufRead, BufReader, Write};
use std::path::Path;

use serde::Serialize;
use serde::de::DeserializeOwned;

#[derive(Debug, thiserror::Error)]
pub enum JsonlError {
    #[error("cannot open {path}: {source}")]
    Open { path: String, source: std::io::Error },
    #[error("{path}:{line}: cannot read line: {source}")]
    Read { path: String, line: usize, source: std::io::Error },
    #[error("{path}:{line}: malformed {what}: {message}")]
    Malformed { path: String, line: usize, what: &'static str, message: String },
    #[error("{path} contains no {what}")]
    Empty { path: String, what: &'static str },
    #[error("cannot write {path}: {source}")]
    Write { path: String, source: std::io::Error },
}

/// Reads every line of `path` as a `T` (`what` names it in errors, e.g. "episode"). Blank lines are
/// skipped; anything else must parse, and the error names the file and line.
pub fn read<T: DeserializeOwned>(path: &Path, what: &'static str) -> Result<Vec<T>, JsonlError> {
    let name = path.display().to_string();
    let file = std::fs::File::open(path).map_err(|source| JsonlError::Open { path: name.clone(), source })?;
    let mut out = Vec::new();
    for (k, line) in BufReader::new(file).lines().enumerate() {
        let line = line.map_err(|source| JsonlError::Read { path: name.clone(), line: k + 1, source })?;
        if line.trim().is_empty() {
            continue;
        }
        let value = serde_json::from_str(&line)
            .map_err(|e| JsonlError::Malformed { path: name.clone(), line: k + 1, what, message: e.to_string() })?;
        out.push(value);
    }
    if out.is_empty() {
        return Err(JsonlError::Empty { path: name, what });
    }
    Ok(out)
}

/// Writes one line per value.
pub fn write<T: Serialize>(path: &Path, values: &[T]) -> Result<(), JsonlError> {
    let err = |source| JsonlError::Write { path: path.display().to_string(), source };
    let mut out = std::io::BufWriter::new(std::fs::File::create(path).map_err(err)?);
    for v in values {
        serde_json::to_writer(&mut out, v).map_err(|e| err(e.into()))?;
        out.write_all(b"\n").map_err(err)?;
    }
    out.flush().map_err(err)
}
