//! Episode files as every reader takes them: each episode checked for what is physically and
//! logically possible in the simulator it will fly in, before any of them flies.
//!
//! A spec is checked against the flight volume of `SimConfig` (the scene's extent plus the bounds
//! margin, ground to ceiling): start, every reference-path point and the target must be finite and
//! inside it, the reference path needs two points and a positive length (a one-point path would
//! give SPL 1.0 for any stop), the scene must exist and the id must be a plain name (it becomes a
//! file name). Ids must be unique within a file.

use std::collections::HashMap;
use std::path::Path;

use openvln_schemas::{EpisodeSpec, Vec3, check_name, jsonl};
use openvln_world::city::SCENE_COUNT;
use openvln_world::config::SimConfig;

use openvln_measures::PathLength;

/// Shortest reference path accepted, metres: below this the path is a point.
pub const MIN_REFERENCE_LENGTH_M: f64 = 0.1;

#[derive(Debug, thiserror::Error)]
pub enum EpisodeFileError {
    #[error(transparent)]
    Jsonl(#[from] jsonl::JsonlError),
    #[error("{path}:{line}: episode {id:?}: {reason}")]
    Invalid {
        path: String,
        line: usize,
        id: String,
        reason: String,
    },
    #[error("{path}:{line}: episode id {id:?} already appears on line {first}")]
    Duplicate {
        path: String,
        line: usize,
        id: String,
        first: usize,
    },
}

/// The flight volume episodes must lie in.
#[derive(Debug, Clone, Copy)]
pub struct Volume {
    pub min: Vec3,
    pub max: Vec3,
}

impl Volume {
    pub fn of(config: &SimConfig) -> Self {
        let m = config.episode.bounds_margin_m;
        let [w, h] = config.city.size_m;
        Self {
            min: [-m, -m, 0.0],
            max: [
                f64::from(w) + m,
                f64::from(h) + m,
                config.episode.max_altitude_m,
            ],
        }
    }

    fn check(&self, what: &str, p: Vec3) -> Result<(), String> {
        if !p.iter().all(|v| v.is_finite()) {
            return Err(format!("{what} {p:?} is not finite"));
        }
        if (0..3).any(|k| p[k] < self.min[k] || p[k] > self.max[k]) {
            return Err(format!(
                "{what} {p:?} is outside the flight volume {:?}..{:?}",
                self.min, self.max
            ));
        }
        Ok(())
    }
}

/// Checks one spec (see the module docs); the error is the reason, without the file position.
pub fn check_episode(spec: &EpisodeSpec, volume: &Volume) -> Result<(), String> {
    check_name("episode id", &spec.id)?;
    if spec.scene >= SCENE_COUNT {
        return Err(format!(
            "scene {} does not exist (scenes are 0..{SCENE_COUNT})",
            spec.scene
        ));
    }
    if !spec.start.is_finite() {
        return Err(format!("start pose {:?} is not finite", spec.start));
    }
    volume.check("start position", spec.start.position)?;
    volume.check("target position", spec.target.position)?;
    if spec.reference_path.len() < 2 {
        return Err(format!(
            "reference path has {} point(s); it needs at least the start and an end",
            spec.reference_path.len()
        ));
    }
    for (k, &p) in spec.reference_path.iter().enumerate() {
        volume.check(&format!("reference path point {k}"), p)?;
    }
    let length = PathLength::compute(&spec.reference_path);
    // NaN cannot happen (points are finite), but a NaN length must fail too.
    if length.is_nan() || length < MIN_REFERENCE_LENGTH_M {
        return Err(format!(
            "reference path is {length} m long; at least {MIN_REFERENCE_LENGTH_M} m"
        ));
    }
    if spec.instruction.trim().is_empty() {
        return Err("instruction is empty".into());
    }
    Ok(())
}

/// Reads an episode file and checks every episode in it (ids unique), naming the file and line of
/// the first problem. Nothing is returned unless every episode is valid.
pub fn read_episodes(
    path: &Path,
    config: &SimConfig,
) -> Result<Vec<EpisodeSpec>, EpisodeFileError> {
    let lines: Vec<(usize, EpisodeSpec)> = jsonl::read_numbered(path, "episode")?;
    checked(&path.display().to_string(), lines, config)
}

/// [`read_episodes`] over the bytes of a file already read (`name` is its path, for errors).
pub fn parse_episodes(
    bytes: &[u8],
    name: &str,
    config: &SimConfig,
) -> Result<Vec<EpisodeSpec>, EpisodeFileError> {
    checked(name, jsonl::parse_numbered(bytes, name, "episode")?, config)
}

fn checked(
    name: &str,
    lines: Vec<(usize, EpisodeSpec)>,
    config: &SimConfig,
) -> Result<Vec<EpisodeSpec>, EpisodeFileError> {
    check_all(name, &lines, &Volume::of(config))?;
    Ok(lines.into_iter().map(|(_, e)| e).collect())
}

fn check_all(
    name: &str,
    lines: &[(usize, EpisodeSpec)],
    volume: &Volume,
) -> Result<(), EpisodeFileError> {
    let name = || name.to_string();
    let mut seen: HashMap<&str, usize> = HashMap::new();
    for (line, spec) in lines {
        check_episode(spec, volume).map_err(|reason| EpisodeFileError::Invalid {
            path: name(),
            line: *line,
            id: spec.id.clone(),
            reason,
        })?;
        if let Some(&first) = seen.get(spec.id.as_str()) {
            return Err(EpisodeFileError::Duplicate {
                path: name(),
                line: *line,
                id: spec.id.clone(),
                first,
            });
        }
        seen.insert(&spec.id, *line);
    }
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use openvln_schemas::{Pose, TargetObject};
    use proptest::prelude::*;

    fn spec() -> EpisodeSpec {
        spec_with_id("e0")
    }

    /// A valid episode in scene 0 (the fixture other modules' tests share).
    pub(crate) fn spec_with_id(id: &str) -> EpisodeSpec {
        EpisodeSpec {
            id: id.into(),
            scene: 0,
            split: None,
            start: Pose::level([100.0, 100.0, 0.5], 0.0),
            instruction: "fly to the red water tower".into(),
            target: TargetObject {
                instance_id: 7,
                category: "water tower".into(),
                position: [200.0, 150.0, 5.0],
            },
            reference_path: vec![[100.0, 100.0, 0.5], [190.0, 150.0, 12.0]],
        }
    }

    fn dir(name: &str) -> std::path::PathBuf {
        let d =
            std::env::temp_dir().join(format!("openvln-episodes-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn impossible_episodes_are_refused_with_a_reason() {
        let v = Volume::of(&SimConfig::default());
        check_episode(&spec(), &v).unwrap();
        type Edit = Box<dyn Fn(&mut EpisodeSpec)>;
        let cases: Vec<(&str, Edit)> = vec![
            (
                "outside the flight volume",
                Box::new(|e| e.reference_path[1] = [1e300, 0.0, 10.0]),
            ),
            (
                "not finite",
                Box::new(|e| e.reference_path[0][2] = f64::NAN),
            ),
            ("needs at least", Box::new(|e| e.reference_path.truncate(1))),
            ("needs at least", Box::new(|e| e.reference_path.clear())),
            (
                "long; at least",
                Box::new(|e| e.reference_path[1] = e.reference_path[0]),
            ),
            (
                "target position",
                Box::new(|e| e.target.position = [500.0, 500.0, -3.0]),
            ),
            ("start pose", Box::new(|e| e.start.yaw = f64::INFINITY)),
            (
                "start position",
                Box::new(|e| e.start.position = [-400.0, 0.0, 10.0]),
            ),
            ("does not exist", Box::new(|e| e.scene = 99)),
            ("contains '/'", Box::new(|e| e.id = "../../escaped".into())),
            ("contains '/'", Box::new(|e| e.id = "/abs".into())),
            ("is empty", Box::new(|e| e.id = String::new())),
            (
                "instruction is empty",
                Box::new(|e| e.instruction = " ".into()),
            ),
        ];
        for (want, edit) in cases {
            let mut e = spec();
            edit(&mut e);
            let err = check_episode(&e, &v).unwrap_err();
            assert!(err.contains(want), "want {want:?}, got {err}");
        }
    }

    #[test]
    fn a_file_with_one_bad_or_repeated_episode_is_refused_naming_its_line() {
        let d = dir("file");
        let path = d.join("e.jsonl");
        let mut bad = spec();
        bad.id = "e1".into();
        bad.reference_path[1] = [1e300, 0.0, 0.0];
        jsonl::write(&path, &[spec(), bad]).unwrap();
        let e = read_episodes(&path, &SimConfig::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("e.jsonl:2") && e.contains("e1") && e.contains("flight volume"),
            "{e}"
        );
        jsonl::write(&path, &[spec(), spec()]).unwrap();
        let e = read_episodes(&path, &SimConfig::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("e.jsonl:2") && e.contains("already appears on line 1"),
            "{e}"
        );
        jsonl::write(&path, &[spec()]).unwrap();
        assert_eq!(
            read_episodes(&path, &SimConfig::default()).unwrap(),
            vec![spec()]
        );
    }

    proptest! {
        /// Random and corrupted episode files never panic the reader; whatever it accepts is valid.
        #[test]
        fn corrupted_episode_files_give_an_error_or_valid_episodes(
            cut in 0usize..400,
            flips in proptest::collection::vec((0usize..400, any::<u8>()), 0..4),
            coords in proptest::collection::vec(prop_oneof![Just(f64::NAN), Just(1e300), -2e3..2e3f64], 3),
        ) {
            let d = dir("prop");
            let path = d.join(format!("p{cut}.jsonl"));
            let mut e = spec();
            e.reference_path.push([coords[0], coords[1], coords[2]]);
            let text = serde_json::to_string(&e).unwrap();
            let mut bytes = text.into_bytes();
            for (at, b) in flips {
                let n = bytes.len();
                bytes[at % n] = b;
            }
            bytes.truncate(cut.max(1).min(bytes.len()));
            std::fs::write(&path, &bytes).unwrap();
            if let Ok(episodes) = read_episodes(&path, &SimConfig::default()) {
                let v = Volume::of(&SimConfig::default());
                for ep in &episodes {
                    prop_assert!(check_episode(ep, &v).is_ok());
                }
            }
        }
    }
}
