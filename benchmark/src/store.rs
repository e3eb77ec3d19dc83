//! A dataset on disk: one JSON Lines file per split (and per partition) and `summary.json`, which
//! is written last and names every file with its episode count and SHA-256.
//!
//! A dataset is written whole or not at all: into a temporary sibling folder that is renamed into
//! place once complete, so a killed generation leaves the previous dataset untouched and never a
//! mix of old and new files. Readers go through [`DatasetDir`], which refuses a file that
//! `summary.json` does not list, or whose count or hash differ from it.

use std::path::{Path, PathBuf};

use openvln_schemas::{EpisodeSpec, jsonl};
use openvln_world::config::SimConfig;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::dataset::DatasetSummary;
use crate::episodes::{EpisodeFileError, parse_episodes};

pub const SUMMARY_FILE: &str = "summary.json";
/// The instruction-embedding cache inside a dataset folder; carried over when it is regenerated.
pub const EMBEDDINGS_DIR: &str = "embeddings";

/// One episode file as `summary.json` records it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileRecord {
    pub episodes: usize,
    pub sha256: String,
}

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error(transparent)]
    Episodes(#[from] EpisodeFileError),
    #[error("{0} exists and is not a dataset folder (no summary.json); refusing to replace it")]
    NotADataset(String),
    #[error(
        "{dir} holds no complete dataset: {SUMMARY_FILE} is missing (run `openvln dataset generate --out {dir}`)"
    )]
    NoSummary { dir: String },
    #[error("{path} is not a valid dataset summary: {message}")]
    BadSummary { path: String, message: String },
    #[error("{dir}/{SUMMARY_FILE} lists no {file} ({hint})")]
    Unlisted {
        dir: String,
        file: String,
        hint: String,
    },
    #[error(
        "{path} does not match {SUMMARY_FILE}: {what} (the dataset was changed or mixed after generation; regenerate it)"
    )]
    Mismatch { path: String, what: String },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> StoreError + '_ {
    move |source| StoreError::Io {
        path: path.display().to_string(),
        source,
    }
}

pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Writes `files` (stem, episodes) and `summary` as the dataset at `out`, replacing any dataset
/// there whole. The summary's `files` are filled in here.
pub fn write_dataset(
    out: &Path,
    files: &[(String, Vec<EpisodeSpec>)],
    mut summary: DatasetSummary,
) -> Result<(), StoreError> {
    if out.exists() && !(out.is_dir() && (out.join(SUMMARY_FILE).is_file() || is_empty_dir(out)?)) {
        return Err(StoreError::NotADataset(out.display().to_string()));
    }
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "dataset".into());
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).map_err(io(&parent))?;
    let tmp = parent.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| {
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
        }
        std::fs::create_dir(&tmp).map_err(io(&tmp))?;
        summary.files.clear();
        for (stem, episodes) in files {
            let file = format!("{stem}.jsonl");
            let path = tmp.join(&file);
            let bytes = jsonl::encode(episodes).map_err(|e| io(&path)(e.into()))?;
            jsonl::write_atomic(&path, &bytes).map_err(io(&path))?;
            summary.files.insert(
                file,
                FileRecord {
                    episodes: episodes.len(),
                    sha256: sha256_hex(&bytes),
                },
            );
        }
        let text = serde_json::to_string_pretty(&summary).expect("a summary serialises");
        let path = tmp.join(SUMMARY_FILE);
        jsonl::write_atomic(&path, text.as_bytes()).map_err(io(&path))?;
        swap_into_place(&tmp, out, &parent, &name)
    })();
    if result.is_err() && tmp.exists() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    result
}

fn is_empty_dir(dir: &Path) -> Result<bool, StoreError> {
    Ok(std::fs::read_dir(dir).map_err(io(dir))?.next().is_none())
}

/// Renames the finished `tmp` to `out`, moving an old dataset aside first (and its embedding
/// cache over, since cached embeddings depend only on the instruction text).
fn swap_into_place(tmp: &Path, out: &Path, parent: &Path, name: &str) -> Result<(), StoreError> {
    if !out.exists() {
        return std::fs::rename(tmp, out).map_err(io(out));
    }
    let old_cache = out.join(EMBEDDINGS_DIR);
    if old_cache.is_dir() {
        let new_cache = tmp.join(EMBEDDINGS_DIR);
        std::fs::rename(&old_cache, &new_cache).map_err(io(&old_cache))?;
    }
    let old = parent.join(format!(".{name}.old-{}", std::process::id()));
    std::fs::rename(out, &old).map_err(io(out))?;
    std::fs::rename(tmp, out).map_err(io(out))?;
    std::fs::remove_dir_all(&old).map_err(io(&old))
}

/// A generated dataset, opened for reading through its summary.
pub struct DatasetDir {
    dir: PathBuf,
    summary: DatasetSummary,
}

impl DatasetDir {
    pub fn open(dir: &Path) -> Result<Self, StoreError> {
        let path = dir.join(SUMMARY_FILE);
        if !path.is_file() {
            return Err(StoreError::NoSummary {
                dir: dir.display().to_string(),
            });
        }
        let text = std::fs::read_to_string(&path).map_err(io(&path))?;
        let summary: DatasetSummary =
            serde_json::from_str(&text).map_err(|e| StoreError::BadSummary {
                path: path.display().to_string(),
                message: e.to_string(),
            })?;
        if summary.files.is_empty() {
            return Err(StoreError::BadSummary {
                path: path.display().to_string(),
                message: "it lists no episode files (written by an older openvln; regenerate the dataset)".into(),
            });
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            summary,
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn summary(&self) -> &DatasetSummary {
        &self.summary
    }

    /// Whether the summary lists `stem`.jsonl.
    pub fn has(&self, stem: &str) -> bool {
        self.summary.files.contains_key(&format!("{stem}.jsonl"))
    }

    /// Reads `stem`.jsonl after checking it against the summary, and checks every episode against
    /// `config`'s flight volume. `hint` says how to get the file when it is not listed.
    pub fn read(
        &self,
        stem: &str,
        config: &SimConfig,
        hint: &str,
    ) -> Result<Vec<EpisodeSpec>, StoreError> {
        let file = format!("{stem}.jsonl");
        let record = self
            .summary
            .files
            .get(&file)
            .ok_or_else(|| StoreError::Unlisted {
                dir: self.dir.display().to_string(),
                file: file.clone(),
                hint: hint.to_string(),
            })?;
        let path = self.dir.join(&file);
        let mismatch = |what: String| StoreError::Mismatch {
            path: path.display().to_string(),
            what,
        };
        let bytes = std::fs::read(&path).map_err(io(&path))?;
        let hash = sha256_hex(&bytes);
        if hash != record.sha256 {
            return Err(mismatch(format!(
                "its SHA-256 is {hash}, the summary records {}",
                record.sha256
            )));
        }
        // Parsed from the bytes just hashed: what is checked is what is read.
        let episodes = parse_episodes(&bytes, &path.display().to_string(), config)?;
        if episodes.len() != record.episodes {
            return Err(mismatch(format!(
                "{} episodes, the summary records {}",
                episodes.len(),
                record.episodes
            )));
        }
        Ok(episodes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(id: &str) -> EpisodeSpec {
        crate::episodes::tests::spec_with_id(id)
    }

    fn root(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("openvln-store-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn summary(seed: u64) -> DatasetSummary {
        DatasetSummary {
            seed,
            ..Default::default()
        }
    }

    #[test]
    fn a_regenerated_dataset_replaces_the_old_one_whole() {
        let out = root("swap").join("data");
        let cfg = SimConfig::default();
        write_dataset(
            &out,
            &[
                ("train".into(), vec![spec("a"), spec("b")]),
                ("train_25pct".into(), vec![spec("a")]),
            ],
            summary(1),
        )
        .unwrap();
        std::fs::create_dir_all(out.join(EMBEDDINGS_DIR)).unwrap();
        std::fs::write(out.join(EMBEDDINGS_DIR).join("x"), "cached").unwrap();
        let d = DatasetDir::open(&out).unwrap();
        assert_eq!(d.read("train", &cfg, "").unwrap().len(), 2);
        assert_eq!(d.summary().seed, 1);
        // Regenerated without the partition: the old partition file must not survive.
        write_dataset(&out, &[("train".into(), vec![spec("c")])], summary(2)).unwrap();
        let d = DatasetDir::open(&out).unwrap();
        assert!(!out.join("train_25pct.jsonl").exists());
        let e = d
            .read("train_25pct", &cfg, "generate with --fraction 0.25")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("lists no train_25pct.jsonl") && e.contains("--fraction"),
            "{e}"
        );
        assert_eq!(d.read("train", &cfg, "").unwrap(), vec![spec("c")]);
        assert!(
            out.join(EMBEDDINGS_DIR).join("x").exists(),
            "the embedding cache is kept"
        );
        let leftovers: Vec<_> = std::fs::read_dir(out.parent().unwrap())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(leftovers.len(), 1, "{leftovers:?}");
    }

    #[test]
    fn changed_mixed_or_incomplete_datasets_are_refused() {
        let out = root("mixed").join("data");
        let cfg = SimConfig::default();
        write_dataset(
            &out,
            &[("train".into(), vec![spec("a"), spec("b")])],
            summary(0),
        )
        .unwrap();
        // A file replaced by another generation's (valid JSON, other content).
        jsonl::write(&out.join("train.jsonl"), &[spec("x"), spec("y")]).unwrap();
        let e = DatasetDir::open(&out)
            .unwrap()
            .read("train", &cfg, "")
            .unwrap_err()
            .to_string();
        assert!(e.contains("SHA-256") && e.contains("train.jsonl"), "{e}");
        std::fs::remove_file(out.join(SUMMARY_FILE)).unwrap();
        let e = DatasetDir::open(&out).err().unwrap().to_string();
        assert!(e.contains("summary.json is missing"), "{e}");
        std::fs::write(
            out.join(SUMMARY_FILE),
            "{\"seed\": 0, \"splits\": {}, \"seconds\": 1.0}",
        )
        .unwrap();
        assert!(
            DatasetDir::open(&out)
                .err()
                .unwrap()
                .to_string()
                .contains("lists no episode files")
        );
        // Not a dataset folder: refuse to replace it.
        let other = root("other");
        std::fs::write(other.join("notes.txt"), "mine").unwrap();
        assert!(matches!(
            write_dataset(&other, &[], summary(0)),
            Err(StoreError::NotADataset(_))
        ));
        assert!(other.join("notes.txt").exists());
    }
}
