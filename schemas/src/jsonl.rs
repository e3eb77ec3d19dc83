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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{EpisodeSpec, Pose, TargetObject};

    fn spec() -> EpisodeSpec {
        EpisodeSpec {
            id: "e0".into(),
            scene: 0,
            split: None,
            start: Pose::level([1.0, 2.0, 0.5], 0.0),
            instruction: "fly to the red water tower".into(),
            target: TargetObject { instance_id: 7, category: "water tower".into(), position: [10.0, 10.0, 5.0] },
            reference_path: vec![[1.0, 2.0, 0.5], [10.0, 10.0, 12.0]],
        }
    }

    #[test]
    fn round_trip_and_errors_name_file_and_line() {
        let dir = std::env::temp_dir().join(format!("openvln-episodes-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("good.jsonl");
        write(&good, &[spec(), spec()]).unwrap();
        assert_eq!(read::<EpisodeSpec>(&good, "episode").unwrap(), vec![spec(), spec()]);

        let bad = dir.join("bad.jsonl");
        let text = std::fs::read_to_string(&good).unwrap();
        let truncated = &text[..text.len() - 20];
        std::fs::write(&bad, truncated).unwrap();
        let e = read::<EpisodeSpec>(&bad, "episode").unwrap_err().to_string();
        assert!(e.contains("bad.jsonl:2") && e.contains("malformed"), "{e}");

        std::fs::write(&bad, "\n\n").unwrap();
        assert!(matches!(read::<EpisodeSpec>(&bad, "episode"), Err(JsonlError::Empty { .. })));
        assert!(read::<EpisodeSpec>(&dir.join("missing.jsonl"), "episode").unwrap_err().to_string().contains("missing.jsonl"));
    }
}
