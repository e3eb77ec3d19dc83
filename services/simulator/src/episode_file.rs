//! Episode files: JSON Lines, one [`EpisodeSpec`] per line.

use std::path::Path;

use openvln_schemas::EpisodeSpec;
use openvln_schemas::jsonl::{self, JsonlError};

pub type EpisodeFileError = JsonlError;

/// Reads every episode; blank lines are skipped, anything else must be a complete episode.
pub fn read_episodes(path: &Path) -> Result<Vec<EpisodeSpec>, JsonlError> {
    jsonl::read(path, "episode")
}

pub fn write_episodes(path: &Path, episodes: &[EpisodeSpec]) -> Result<(), JsonlError> {
    jsonl::write(path, episodes)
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
        assert!(matches!(read_episodes(&bad), Err(EpisodeFileError::Empty { .. })));
        assert!(read_episodes(&dir.join("missing.jsonl")).unwrap_err().to_string().contains("missing.jsonl"));
    }
}
