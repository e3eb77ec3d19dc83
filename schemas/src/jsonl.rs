//! JSON Lines, the on-disk encoding of episode specs and results: one value per line.

use std::io::{BufRead, BufReader, Read, Seek, SeekFrom, Write};
use std::path::Path;

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::lines::{BoundedLines, Line, MAX_FILE_LINE_BYTES};

#[derive(Debug, thiserror::Error)]
pub enum JsonlError {
    #[error("cannot open {path}: {source}")]
    Open {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}:{line}: cannot read line: {source}")]
    Read {
        path: String,
        line: usize,
        source: std::io::Error,
    },
    #[error("{path}:{line}: malformed {what}: {message}")]
    Malformed {
        path: String,
        line: usize,
        what: &'static str,
        message: String,
    },
    #[error("{path} contains no {what}")]
    Empty { path: String, what: &'static str },
    #[error("cannot write {path}: {source}")]
    Write {
        path: String,
        source: std::io::Error,
    },
}

/// Reads every line of `path` as a `T` (`what` names it in errors, e.g. "episode"). Blank lines are
/// skipped; anything else must parse, and the error names the file and line.
pub fn read<T: DeserializeOwned>(path: &Path, what: &'static str) -> Result<Vec<T>, JsonlError> {
    Ok(read_numbered(path, what)?
        .into_iter()
        .map(|(_, v)| v)
        .collect())
}

/// [`read`], keeping each value's 1-based line number for later checks to cite. Lines are read
/// as bytes under [`MAX_FILE_LINE_BYTES`]: a line that is not UTF-8 or too long is an error that
/// names it, and never held in memory whole.
pub fn read_numbered<T: DeserializeOwned>(
    path: &Path,
    what: &'static str,
) -> Result<Vec<(usize, T)>, JsonlError> {
    let name = path.display().to_string();
    let file = std::fs::File::open(path).map_err(|source| JsonlError::Open {
        path: name.clone(),
        source,
    })?;
    parse_numbered(BufReader::new(file), &name, what)
}

/// [`read_numbered`] over bytes already at hand (`name` is the file they came from, for errors).
pub fn parse_numbered<T: DeserializeOwned>(
    input: impl BufRead,
    name: &str,
    what: &'static str,
) -> Result<Vec<(usize, T)>, JsonlError> {
    let name = name.to_string();
    let malformed = |line, message: String| JsonlError::Malformed {
        path: name.clone(),
        line,
        what,
        message,
    };
    let mut out = Vec::new();
    let mut last = 0;
    for item in BoundedLines::new(input, MAX_FILE_LINE_BYTES) {
        let (k, line) = item.map_err(|source| JsonlError::Read {
            path: name.clone(),
            line: last + 1,
            source,
        })?;
        last = k;
        let line = match line {
            Line::Text(text) => text,
            Line::NotUtf8 { valid_up_to } => {
                return Err(malformed(
                    k,
                    format!("not valid UTF-8 (first bad byte at offset {valid_up_to})"),
                ));
            }
            Line::TooLong { bytes } => {
                return Err(malformed(
                    k,
                    format!("line of {bytes} bytes, longer than {MAX_FILE_LINE_BYTES}"),
                ));
            }
        };
        if line.trim().is_empty() {
            continue;
        }
        let value = serde_json::from_str(&line).map_err(|e| malformed(k, e.to_string()))?;
        out.push((k, value));
    }
    if out.is_empty() {
        return Err(JsonlError::Empty { path: name, what });
    }
    Ok(out)
}

/// Writes one line per value, atomically: into a temporary file beside `path`, then renamed over
/// it, so a reader never sees half a file and a failed write leaves the old one.
pub fn write<T: Serialize>(path: &Path, values: &[T]) -> Result<(), JsonlError> {
    let err = |source| JsonlError::Write {
        path: path.display().to_string(),
        source,
    };
    write_atomic(path, &encode(values).map_err(|e| err(e.into()))?).map_err(err)
}

/// The file [`write`] writes, as bytes.
pub fn encode<T: Serialize>(values: &[T]) -> Result<Vec<u8>, serde_json::Error> {
    let mut text = Vec::new();
    for v in values {
        serde_json::to_writer(&mut text, v)?;
        text.push(b'\n');
    }
    Ok(text)
}

/// Writes `bytes` to `path` through a temporary sibling and a rename (synced first).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let name = path
        .file_name()
        .ok_or_else(|| std::io::Error::other("not a file path"))?;
    let tmp = path.with_file_name(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Appends values to a JSON Lines file one at a time, each line flushed as it is written, so an
/// interrupted run keeps every value it reported.
pub struct Appender {
    path: String,
    file: std::fs::File,
}

impl Appender {
    /// Opens (creating) `path` for appending. A file whose last line is cut off (a crash mid-write)
    /// is first truncated to its last complete line.
    pub fn open(path: &Path) -> Result<Self, JsonlError> {
        let name = path.display().to_string();
        let err = |source| JsonlError::Write {
            path: name.clone(),
            source,
        };
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .read(true)
            .append(true)
            .open(path)
            .map_err(err)?;
        let len = file.metadata().map_err(err)?.len();
        // Only the last byte is read unless the last line is cut, which is rare.
        let mut last = [0u8];
        if len > 0 {
            file.seek(SeekFrom::Start(len - 1)).map_err(err)?;
            file.read_exact(&mut last).map_err(err)?;
        }
        if len > 0 && last[0] != b'\n' {
            let bytes = std::fs::read(path).map_err(err)?;
            let keep = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |k| k + 1);
            file.set_len(keep as u64).map_err(err)?;
        }
        Ok(Self { path: name, file })
    }

    pub fn append<T: Serialize>(&mut self, value: &T) -> Result<(), JsonlError> {
        let err = |source| JsonlError::Write {
            path: self.path.clone(),
            source,
        };
        let mut line = serde_json::to_vec(value).map_err(|e| err(e.into()))?;
        line.push(b'\n');
        self.file.write_all(&line).map_err(err)?;
        self.file.flush().map_err(err)
    }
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
            target: TargetObject {
                instance_id: 7,
                category: "water tower".into(),
                position: [10.0, 10.0, 5.0],
            },
            reference_path: vec![[1.0, 2.0, 0.5], [10.0, 10.0, 12.0]],
        }
    }

    #[test]
    fn round_trip_and_errors_name_file_and_line() {
        let dir = std::env::temp_dir().join(format!("openvln-episodes-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("good.jsonl");
        write(&good, &[spec(), spec()]).unwrap();
        assert_eq!(
            read::<EpisodeSpec>(&good, "episode").unwrap(),
            vec![spec(), spec()]
        );

        let bad = dir.join("bad.jsonl");
        let text = std::fs::read_to_string(&good).unwrap();
        let truncated = &text[..text.len() - 20];
        std::fs::write(&bad, truncated).unwrap();
        let e = read::<EpisodeSpec>(&bad, "episode")
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.jsonl:2") && e.contains("malformed"), "{e}");

        std::fs::write(&bad, "\n\n").unwrap();
        assert!(matches!(
            read::<EpisodeSpec>(&bad, "episode"),
            Err(JsonlError::Empty { .. })
        ));
        assert!(
            read::<EpisodeSpec>(&dir.join("missing.jsonl"), "episode")
                .unwrap_err()
                .to_string()
                .contains("missing.jsonl")
        );
        std::fs::write(&bad, b"\n\xff\xfe\n").unwrap();
        let e = read::<EpisodeSpec>(&bad, "episode")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("bad.jsonl:2") && e.contains("not valid UTF-8"),
            "{e}"
        );
    }

    proptest::proptest! {
        /// What is written is read back bit for bit (eval --resume and metrics depend on it).
        #[test]
        fn floats_round_trip_exactly(x in proptest::num::f64::NORMAL | proptest::num::f64::SUBNORMAL | proptest::num::f64::ZERO) {
            let dir = std::env::temp_dir().join(format!("openvln-floats-{}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            let path = dir.join("f.jsonl");
            write(&path, &[x, 19.592741012573242]).unwrap();
            let back: Vec<f64> = read(&path, "number").unwrap();
            proptest::prop_assert_eq!(back[0].to_bits(), x.to_bits());
            proptest::prop_assert_eq!(back[1].to_bits(), 19.592741012573242f64.to_bits());
        }
    }

    #[test]
    fn appender_keeps_complete_lines_and_drops_a_cut_one() {
        let dir = std::env::temp_dir().join(format!("openvln-append-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.jsonl");
        let _ = std::fs::remove_file(&path);
        let mut a = Appender::open(&path).unwrap();
        a.append(&spec()).unwrap();
        drop(a);
        let mut text = std::fs::read_to_string(&path).unwrap();
        text.push_str("{\"id\": \"cut");
        std::fs::write(&path, text).unwrap();
        let mut a = Appender::open(&path).unwrap();
        a.append(&spec()).unwrap();
        assert_eq!(
            read::<EpisodeSpec>(&path, "episode").unwrap(),
            vec![spec(), spec()]
        );
    }
}
