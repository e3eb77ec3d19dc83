//! Result files as every reader takes them, and the log `openvln eval` writes as episodes finish.
//!
//! A result is checked for the invariants the simulator's metrics always satisfy: a trajectory of
//! `steps + 1` finite positions whose length is `path_length_m` (or none, in an outcome-only
//! record: a kept result file stripped to its metrics), SPL in [0, 1] and non-zero only on
//! success, success only with oracle success and only after a STOP, non-negative finite
//! distances, a positive reference length, and an `error` exactly when the policy failed. A file is refused
//! at the first result that breaks one, or that repeats an episode of its group (same episode,
//! level and split), so a file given twice cannot double a table's `n`.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use openvln_measures::PathLength;
use openvln_schemas::{
    AssistanceLevel, EndReason, EpisodeResult, Protocol, Split, check_name, jsonl,
};

#[derive(Debug, thiserror::Error)]
pub enum ResultFileError {
    #[error(transparent)]
    Jsonl(#[from] jsonl::JsonlError),
    #[error("{path}:{line}: result of episode {id:?}: {reason}")]
    Invalid {
        path: String,
        line: usize,
        id: String,
        reason: String,
    },
    #[error(
        "{path}:{line}: episode {id:?} ({level:?}, {split:?}) already has a result on line {first}"
    )]
    Duplicate {
        path: String,
        line: usize,
        id: String,
        level: AssistanceLevel,
        split: Option<Split>,
        first: usize,
    },
}

/// How much longer the decision-step polyline may be than TravelUAV's dense flight log: the
/// f64 start against the f32 body position the log starts from (a millimetre, ten times f32's
/// spacing at 1 km).
const START_ROUNDING_M: f64 = 1e-3;

/// Checks one result (see the module docs); the error is the broken invariant.
pub fn check_result(r: &EpisodeResult) -> Result<(), String> {
    check_name("episode id", &r.episode_id)?;
    let m = &r.metrics;
    // An outcome-only record (a kept result file stripped to its metrics) has no trajectory and
    // no hints; what the trajectory would confirm is then taken as written.
    let outcome_only = r.trajectory.is_empty();
    if outcome_only && !r.hints.is_empty() {
        return Err(format!(
            "{} hints but no trajectory (an outcome-only record has neither)",
            r.hints.len()
        ));
    }
    if let Some(k) = r
        .trajectory
        .iter()
        .position(|p| !p.iter().all(|v| v.is_finite()))
    {
        return Err(format!(
            "trajectory point {k} {:?} is not finite",
            r.trajectory[k]
        ));
    }
    if !outcome_only && r.trajectory.len() != r.steps as usize + 1 {
        return Err(format!(
            "{} steps but {} trajectory points (one per step plus the start)",
            r.steps,
            r.trajectory.len()
        ));
    }
    if !r.hints.is_empty() && r.hints.len() != r.trajectory.len() {
        return Err(format!(
            "{} hints for {} observations",
            r.hints.len(),
            r.trajectory.len()
        ));
    }
    for (name, v) in [
        ("navigation_error_m", m.navigation_error_m),
        ("path_length_m", m.path_length_m),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(format!("{name} is {v}; it is a finite distance >= 0"));
        }
    }
    if !(m.reference_length_m.is_finite() && m.reference_length_m > 0.0) {
        return Err(format!(
            "reference_length_m is {}; it is a finite length > 0",
            m.reference_length_m
        ));
    }
    let flown = PathLength::compute(&r.trajectory);
    let tolerance = 1e-6 * flown.max(1.0);
    match &r.traveluav {
        _ if outcome_only => {}
        None if (flown - m.path_length_m).abs() > tolerance => {
            return Err(format!(
                "path_length_m is {} but the trajectory is {flown} m long",
                m.path_length_m
            ));
        }
        // TravelUAV's SPL takes the dense flight log, which passes through every decision-step
        // position, so it is never shorter than their polyline; but for the start. The
        // trajectory starts at the episode's start (f64) and the log at the body placed there,
        // in f32: up to about 1e-4 m apart at city coordinates (a hovering UAV's dense log is
        // 0 m long and its polyline 4e-6 m).
        Some(t)
            if m.path_length_m != t.dense_path_length_m
                || t.dense_path_length_m < flown - tolerance - START_ROUNDING_M =>
        {
            return Err(format!(
                "path_length_m is {} but TravelUAV's dense flight log is {} m long and the decision-step positions {flown} m",
                m.path_length_m, t.dense_path_length_m
            ));
        }
        _ => {}
    }
    if m.success && r.traveluav.is_some_and(|t| t.early_stop_step.is_some()) {
        return Err("success after a STOP beyond the success radius (TravelUAV's rules)".into());
    }
    if !(0.0..=1.0).contains(&m.spl) {
        return Err(format!("spl is {}; it lies in [0, 1]", m.spl));
    }
    if m.spl > 0.0 && !m.success {
        return Err(format!("spl is {} without success", m.spl));
    }
    if m.success && !m.oracle_success {
        return Err(
            "success without oracle success (the final position is on the trajectory)".into(),
        );
    }
    if m.success && r.end_reason != EndReason::Stop {
        return Err(format!(
            "success although the episode ended by {:?}, not STOP",
            r.end_reason
        ));
    }
    match (r.end_reason == EndReason::PolicyError, &r.error) {
        (true, None) => return Err("ended by a policy error but gives no error".into()),
        (false, Some(e)) => {
            return Err(format!(
                "has an error ({e}) but ended by {:?}",
                r.end_reason
            ));
        }
        _ => {}
    }
    Ok(())
}

/// Reads a result file, checking every result and refusing repeats within a group.
pub fn read_results(path: &Path) -> Result<Vec<EpisodeResult>, ResultFileError> {
    Ok(read_numbered(path)?.into_iter().map(|(_, r)| r).collect())
}

fn read_numbered(path: &Path) -> Result<Vec<(usize, EpisodeResult)>, ResultFileError> {
    let lines: Vec<(usize, EpisodeResult)> = jsonl::read_numbered(path, "episode result")?;
    let name = || path.display().to_string();
    let mut seen: HashMap<(&str, AssistanceLevel, Option<Split>), usize> = HashMap::new();
    for (line, r) in &lines {
        check_result(r).map_err(|reason| ResultFileError::Invalid {
            path: name(),
            line: *line,
            id: r.episode_id.clone(),
            reason,
        })?;
        if let Some(&first) = seen.get(&(r.episode_id.as_str(), r.level, r.split)) {
            return Err(ResultFileError::Duplicate {
                path: name(),
                line: *line,
                id: r.episode_id.clone(),
                level: r.level,
                split: r.split,
                first,
            });
        }
        seen.insert((&r.episode_id, r.level, r.split), *line);
    }
    Ok(lines)
}

/// How an evaluation treats a result file that already holds results.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Existing {
    /// Refuse to touch it (the default: results are never silently replaced).
    Refuse,
    /// Keep its results and fly only the episodes it lacks.
    Resume,
    /// Start it again from empty.
    Overwrite,
}

#[derive(Debug, thiserror::Error)]
pub enum ResultLogError {
    #[error(transparent)]
    File(#[from] ResultFileError),
    #[error(transparent)]
    Jsonl(#[from] jsonl::JsonlError),
    #[error(
        "{path} already holds {n} results; pass --resume to continue it or --overwrite to start again"
    )]
    Exists { path: String, n: usize },
    #[error("{path}: result of episode {id:?} is for {found:?}, not this evaluation's {want:?}")]
    Mismatch {
        path: String,
        id: String,
        found: (AssistanceLevel, Option<Split>),
        want: (AssistanceLevel, Option<Split>),
    },
    #[error(
        "{path}: episode {id} was flown under the {} protocol, this evaluation uses {} (--protocol); resume with the same protocol or write to another --out",
        found.name(), want.name()
    )]
    ProtocolMismatch {
        path: String,
        id: String,
        found: Protocol,
        want: Protocol,
    },
    #[error(
        "{path}: holds a result for episode {id:?}, which is not among the episodes being evaluated"
    )]
    Unknown { path: String, id: String },
}

/// The per-episode result file of one (method, split, level) evaluation: results are appended and
/// flushed as episodes finish, and on completion the file is rewritten in episode order.
pub struct ResultLog {
    path: std::path::PathBuf,
    appender: jsonl::Appender,
    done: Vec<EpisodeResult>,
}

impl ResultLog {
    /// Opens the log for an evaluation of `episode_ids` at (`level`, `split`) under `protocol`.
    /// With [`Existing::Resume`], the results already there are checked against this evaluation
    /// and kept ([`ResultLog::done`]).
    pub fn open(
        path: &Path,
        existing: Existing,
        episode_ids: &[&str],
        level: AssistanceLevel,
        split: Option<Split>,
        protocol: Protocol,
    ) -> Result<Self, ResultLogError> {
        let name = || path.display().to_string();
        if existing == Existing::Overwrite {
            jsonl::write_atomic(path, b"").map_err(|source| jsonl::JsonlError::Write {
                path: name(),
                source,
            })?;
        }
        // Opening drops a cut last line (a crash mid-write); what remains is complete results.
        let appender = jsonl::Appender::open(path)?;
        let done = match read_results(path) {
            Ok(d) => d,
            Err(ResultFileError::Jsonl(jsonl::JsonlError::Empty { .. })) => Vec::new(),
            Err(e) => return Err(e.into()),
        };
        if existing == Existing::Refuse && !done.is_empty() {
            return Err(ResultLogError::Exists {
                path: name(),
                n: done.len(),
            });
        }
        let ids: HashSet<&str> = episode_ids.iter().copied().collect();
        for r in &done {
            if (r.level, r.split) != (level, split) {
                return Err(ResultLogError::Mismatch {
                    path: name(),
                    id: r.episode_id.clone(),
                    found: (r.level, r.split),
                    want: (level, split),
                });
            }
            if r.protocol() != protocol {
                return Err(ResultLogError::ProtocolMismatch {
                    path: name(),
                    id: r.episode_id.clone(),
                    found: r.protocol(),
                    want: protocol,
                });
            }
            if !ids.contains(r.episode_id.as_str()) {
                return Err(ResultLogError::Unknown {
                    path: name(),
                    id: r.episode_id.clone(),
                });
            }
        }
        Ok(Self {
            path: path.to_path_buf(),
            appender,
            done,
        })
    }

    /// Results that were already in the file when it was opened.
    pub fn done(&self) -> &[EpisodeResult] {
        &self.done
    }

    /// Appends one finished episode (flushed).
    pub fn append(&mut self, result: &EpisodeResult) -> Result<(), ResultLogError> {
        Ok(self.appender.append(result)?)
    }

    /// Rewrites the file with `results` in the given order (atomically), once all are in.
    pub fn finish(self, results: &[EpisodeResult]) -> Result<(), ResultLogError> {
        Ok(jsonl::write(&self.path, results)?)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use openvln_schemas::{Difficulty, EpisodeMetrics, TravelUavRecord};
    use proptest::prelude::*;

    pub(crate) fn result(id: &str) -> EpisodeResult {
        EpisodeResult {
            episode_id: id.into(),
            scene: 0,
            split: Some(Split::TestSeen),
            level: AssistanceLevel::L1,
            steps: 2,
            end_reason: EndReason::Stop,
            metrics: EpisodeMetrics {
                success: true,
                oracle_success: true,
                navigation_error_m: 3.0,
                spl: 0.5,
                path_length_m: 20.0,
                reference_length_m: 30.0,
                difficulty: Difficulty::Easy,
            },
            trajectory: vec![[0.0, 0.0, 1.0], [10.0, 0.0, 1.0], [20.0, 0.0, 1.0]],
            hints: vec![],
            error: None,
            traveluav: None,
        }
    }

    fn travel(early_stop_step: Option<u32>, dense_path_length_m: f64) -> TravelUavRecord {
        TravelUavRecord {
            early_stop_step,
            dense_path_length_m,
        }
    }

    #[test]
    fn a_travel_uav_result_takes_its_path_length_from_the_dense_log() {
        let mut r = result("e0");
        r.metrics.path_length_m = 25.0;
        r.traveluav = Some(travel(None, 25.0));
        check_result(&r).unwrap();
        r.metrics.success = false;
        r.metrics.spl = 0.0;
        r.traveluav = Some(travel(Some(1), 25.0));
        check_result(&r).unwrap();
        // A UAV that hovered: its dense log is 0 m, its polyline the start's rounding to f32
        // (measured: 4.2e-6 m, a fixed policy at full scale).
        r.trajectory = vec![
            [110.44000267730333, 138.36961782005454, 0.51],
            [110.44000244140625, 138.36961364746094, 0.5099999904632568],
            [110.44000244140625, 138.36961364746094, 0.5099999904632568],
        ];
        r.metrics.path_length_m = 0.0;
        r.traveluav = Some(travel(None, 0.0));
        check_result(&r).unwrap();
    }

    fn dir(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("openvln-results-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn impossible_results_are_refused() {
        check_result(&result("e0")).unwrap();
        type Edit = Box<dyn Fn(&mut EpisodeResult)>;
        let cases: Vec<(&str, Edit)> = vec![
            ("spl is 5", Box::new(|r| r.metrics.spl = 5.0)),
            (
                "navigation_error_m is -1",
                Box::new(|r| r.metrics.navigation_error_m = -1.0),
            ),
            (
                "navigation_error_m is inf",
                Box::new(|r| r.metrics.navigation_error_m = f64::INFINITY),
            ),
            (
                "without oracle success",
                Box::new(|r| r.metrics.oracle_success = false),
            ),
            (
                "hints but no trajectory",
                Box::new(|r| {
                    r.trajectory.clear();
                    r.hints = vec![None; 3];
                }),
            ),
            ("trajectory points", Box::new(|r| r.steps = 7)),
            (
                "path_length_m is 99",
                Box::new(|r| r.metrics.path_length_m = 99.0),
            ),
            (
                "TravelUAV's dense flight log is 19 m",
                Box::new(|r| r.traveluav = Some(travel(None, 19.0))),
            ),
            (
                "the decision-step positions 20 m",
                Box::new(|r| {
                    r.metrics.path_length_m = 19.99;
                    r.traveluav = Some(travel(None, 19.99))
                }),
            ),
            (
                "dense flight log is 25 m",
                Box::new(|r| r.traveluav = Some(travel(None, 25.0))),
            ),
            (
                "success after a STOP beyond the success radius",
                Box::new(|r| {
                    r.metrics.path_length_m = 25.0;
                    r.traveluav = Some(travel(Some(1), 25.0))
                }),
            ),
            (
                "reference_length_m is 0",
                Box::new(|r| r.metrics.reference_length_m = 0.0),
            ),
            (
                "not STOP",
                Box::new(|r| r.end_reason = EndReason::Collision),
            ),
            ("without success", Box::new(|r| r.metrics.success = false)),
            (
                "gives no error",
                Box::new(|r| {
                    r.metrics.success = false;
                    r.metrics.spl = 0.0;
                    r.end_reason = EndReason::PolicyError;
                }),
            ),
            ("has an error", Box::new(|r| r.error = Some("x".into()))),
            ("contains '/'", Box::new(|r| r.episode_id = "../x".into())),
        ];
        for (want, edit) in cases {
            let mut r = result("e0");
            edit(&mut r);
            let err = check_result(&r).unwrap_err();
            assert!(err.contains(want), "want {want:?}, got {err}");
        }
    }

    #[test]
    fn an_outcome_only_record_reads_as_the_full_one_less_its_trajectory() {
        let full = result("e0");
        let path = dir("outcome").join("r.jsonl");
        let mut line = serde_json::to_value(&full).unwrap();
        line.as_object_mut().unwrap().remove("trajectory");
        std::fs::write(&path, format!("{line}\n")).unwrap();
        let read = read_results(&path).unwrap();
        assert_eq!(
            read,
            vec![EpisodeResult {
                trajectory: vec![],
                ..full
            }]
        );
        // Written back, it stays outcome-only.
        assert!(
            !serde_json::to_string(&read[0])
                .unwrap()
                .contains("trajectory")
        );
    }

    #[test]
    fn repeated_episodes_are_refused() {
        let path = dir("dup").join("r.jsonl");
        jsonl::write(&path, &[result("e0"), result("e1"), result("e0")]).unwrap();
        let e = read_results(&path).unwrap_err().to_string();
        assert!(e.contains("r.jsonl:3") && e.contains("line 1"), "{e}");
        let mut other_level = result("e0");
        other_level.level = AssistanceLevel::L2;
        jsonl::write(&path, &[result("e0"), other_level]).unwrap();
        assert_eq!(read_results(&path).unwrap().len(), 2);
    }

    #[test]
    fn a_log_refuses_resumes_or_overwrites_what_is_there() {
        let path = dir("log").join("r.jsonl");
        let _ = std::fs::remove_file(&path);
        let ids = ["e0", "e1", "e2"];
        let open = |mode| {
            ResultLog::open(
                &path,
                mode,
                &ids,
                AssistanceLevel::L1,
                Some(Split::TestSeen),
                Protocol::Openvln,
            )
        };
        let mut log = open(Existing::Refuse).unwrap();
        log.append(&result("e1")).unwrap();
        drop(log);
        // Interrupted mid-line: the cut line goes, the finished result stays.
        let mut text = std::fs::read_to_string(&path).unwrap();
        text.push_str("{\"episode_id\":\"e0\",");
        std::fs::write(&path, text).unwrap();
        assert!(matches!(
            open(Existing::Refuse),
            Err(ResultLogError::Exists { n: 1, .. })
        ));
        let mut log = open(Existing::Resume).unwrap();
        assert_eq!(log.done().len(), 1);
        log.append(&result("e0")).unwrap();
        log.finish(&[result("e0"), result("e1")]).unwrap();
        assert_eq!(
            read_results(&path)
                .unwrap()
                .iter()
                .map(|r| r.episode_id.as_str())
                .collect::<Vec<_>>(),
            ["e0", "e1"]
        );
        let e = ResultLog::open(
            &path,
            Existing::Resume,
            &ids,
            AssistanceLevel::L2,
            Some(Split::TestSeen),
            Protocol::Openvln,
        )
        .err()
        .unwrap();
        assert!(matches!(e, ResultLogError::Mismatch { .. }), "{e}");
        let e = ResultLog::open(
            &path,
            Existing::Resume,
            &["e9"],
            AssistanceLevel::L1,
            Some(Split::TestSeen),
            Protocol::Openvln,
        )
        .err()
        .unwrap();
        assert!(matches!(e, ResultLogError::Unknown { .. }), "{e}");
        let e = ResultLog::open(
            &path,
            Existing::Resume,
            &ids,
            AssistanceLevel::L1,
            Some(Split::TestSeen),
            Protocol::Traveluav,
        )
        .err()
        .unwrap();
        assert!(matches!(e, ResultLogError::ProtocolMismatch { .. }), "{e}");
        assert!(open(Existing::Overwrite).unwrap().done().is_empty());
        assert_eq!(std::fs::metadata(&path).unwrap().len(), 0);
    }

    proptest! {
        /// Random and corrupted result files never panic the reader; whatever it accepts holds
        /// every invariant.
        #[test]
        fn corrupted_result_files_give_an_error_or_valid_results(
            cut in 0usize..800,
            flips in proptest::collection::vec((0usize..800, any::<u8>()), 0..4),
            spl in prop_oneof![Just(f64::NAN), Just(5.0), 0.0..1.0f64],
            ne in prop_oneof![Just(-1.0), Just(f64::INFINITY), 0.0..500.0f64],
            success in any::<bool>(),
        ) {
            let path = dir("prop").join(format!("p{cut}.jsonl"));
            let mut r = result("e0");
            r.metrics.spl = spl;
            r.metrics.navigation_error_m = ne;
            r.metrics.success = success;
            let text = serde_json::to_string(&r).unwrap_or_default();
            let mut bytes = text.into_bytes();
            for (at, b) in flips {
                let n = bytes.len().max(1);
                if let Some(x) = bytes.get_mut(at % n) { *x = b; }
            }
            bytes.truncate(cut.max(1).min(bytes.len()));
            std::fs::write(&path, &bytes).unwrap();
            if let Ok(results) = read_results(&path) {
                for r in &results {
                    prop_assert!(check_result(r).is_ok());
                    prop_assert!(r.metrics.spl <= 1.0 && r.metrics.navigation_error_m >= 0.0);
                }
            }
        }
    }
}
