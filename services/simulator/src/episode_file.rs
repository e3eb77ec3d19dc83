//! Episode files: JSON Lines, one [`EpisodeSpec`] per line.

use std::io::{BufRead, BufReader, Write};
use std::path::Path;

use openvln_schemas::EpisodeSpec;

#[derive(Debug, thiserror::Error)]
pub enum EpisodeFileError {
    #[error("cannot open episode file {path}: {source}")]
    Open { path: String, source: std::io::Error },
    #[error("{path}:{line}: cannot read line: {source}")]
    Read { path: String, line: usize, source: std::io::Error },
    #[error("{path}:{line}: malformed episode: {message}")]
    Malformed { path: String, line: usize, message: String },
    #[error("episode file {0} contains no episodes")]
    Empty(String),
}

/// Reads every episode; blank lines are skipped, anything else must be a complete episode.
pub fn read_episodes(path: &Path) -> Result<Vec<EpisodeSpec>, EpisodeFileError> {
    let name = path.display().to_string();
    let file = std::fs::File::open(path).map_err(|source| EpisodeFileError::Open { path: name.clone(), source })?;
    let mut episodes = Vec::new();
    for (k, line) in BufReader::new(file).lines().enumerate() {
        let line = line.map_err(|source| EpisodeFileError::Read { path: name.clone(), line: k + 1, source })?;
        if line.trim().is_empty() {
            continue;
        }
        let spec = serde_json::from_str(&line)
            .map_err(|e| EpisodeFileError::Malformed { path: name.clone(), line: k + 1, message: e.to_string() })?;
        episodes.push(spec);
    }
    if episodes.is_empty() {
        return Err(EpisodeFileError::Empty(name));
    }
    Ok(episodes)
}

pub fn write_episodes(path: &Path, episodes: &[EpisodeSpec]) -> std::io::Result<()> {
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    for e in episodes {
        serde_json::to_writer(&mut out, e)?;
        out.write_all(b"\n")?;
    }
    out.flush()
}

#[cfg(test)]
mod tests {
    use super::*;
    use openvln_schemas::{Pose, TargetObject};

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
        write_episodes(&good, &[spec(), spec()]).unwrap();
        assert_eq!(read_episodes(&good).unwrap(), vec![spec(), spec()]);

        let bad = dir.join("bad.jsonl");
        let text = std::fs::read_to_string(&good).unwrap();
        let truncated = &text[..text.len() - 20];
        std::fs::write(&bad, truncated).unwrap();
        let e = read_episodes(&bad).unwrap_err().to_string();
        assert!(e.contains("bad.jsonl:2") && e.contains("malformed"), "{e}");

        std::fs::write(&bad, "\n\n").unwrap();
        assert!(matches!(read_episodes(&bad), Err(EpisodeFileError::Empty(_))));
        assert!(read_episodes(&dir.join("missing.jsonl")).unwrap_err().to_string().contains("missing.jsonl"));
    }
}
