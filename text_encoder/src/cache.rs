//! On-disk cache of instruction embeddings, so each episode's instruction is encoded once
//! across runs. One safetensors file per text, named by a SHA-256 of encoder fingerprint + text.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use candle_core::{Device, Tensor};
use sha2::{Digest, Sha256};

use crate::encoder::Encode;
use crate::error::EncoderError;

/// The embeddings of one text, as plain vectors (CPU, f32).
#[derive(Debug, Clone, PartialEq)]
pub struct CachedEmbedding {
    pub text: String,
    /// Unit-length sentence embedding, `dim` floats.
    pub sentence: Vec<f32>,
    /// One `dim`-vector per real token (including `[CLS]` and `[SEP]`), no padding.
    pub tokens: Vec<Vec<f32>>,
}

/// Memory + directory cache keyed by (encoder fingerprint, text).
///
/// Files are written to a temporary name and renamed, so concurrent processes sharing the
/// directory never read a half-written entry. The text itself is stored in each file and
/// checked on load.
pub struct EmbeddingCache {
    dir: PathBuf,
    memory: HashMap<String, Arc<CachedEmbedding>>,
    computed: usize,
}

impl EmbeddingCache {
    /// Opens (creating if needed) a cache in `dir`.
    pub fn open(dir: impl Into<PathBuf>) -> Result<Self, EncoderError> {
        let dir = dir.into();
        std::fs::create_dir_all(&dir).map_err(EncoderError::io(&dir))?;
        Ok(Self { dir, memory: HashMap::new(), computed: 0 })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// How many texts this cache has had the encoder compute (misses in memory and on disk).
    pub fn computed(&self) -> usize {
        self.computed
    }

    /// Embeddings of `texts` in order. Texts found in memory or on disk are not recomputed; the
    /// rest are encoded in one batch (duplicates once) and written to disk.
    pub fn get_or_compute<E: Encode + ?Sized>(
        &mut self,
        encoder: &E,
        texts: &[&str],
    ) -> Result<Vec<Arc<CachedEmbedding>>, EncoderError> {
        let keys: Vec<String> = texts.iter().map(|t| key(encoder.fingerprint(), t)).collect();
        let mut missing: Vec<(&str, &str)> = Vec::new();
        for (text, k) in texts.iter().zip(&keys) {
            if self.memory.contains_key(k) || missing.iter().any(|(_, m)| m == k) {
                continue;
            }
            match self.read(k, text)? {
                Some(entry) => {
                    self.memory.insert(k.clone(), Arc::new(entry));
                }
                None => missing.push((text, k)),
            }
        }
        if !missing.is_empty() {
            let batch: Vec<&str> = missing.iter().map(|(t, _)| *t).collect();
            let out = encoder.encode(&batch)?;
            let sentences = out.sentence_vecs()?;
            for (i, ((text, k), sentence)) in missing.iter().zip(sentences).enumerate() {
                let entry = CachedEmbedding { text: text.to_string(), sentence, tokens: out.token_vecs(i)? };
                self.write(k, &entry)?;
                self.memory.insert(k.to_string(), Arc::new(entry));
            }
            self.computed += missing.len();
        }
        Ok(keys.iter().map(|k| Arc::clone(&self.memory[k])).collect())
    }

    fn path(&self, key: &str) -> PathBuf {
        self.dir.join(format!("{key}.safetensors"))
    }

    fn read(&self, key: &str, text: &str) -> Result<Option<CachedEmbedding>, EncoderError> {
        let path = self.path(key);
        if !path.is_file() {
            return Ok(None);
        }
        let corrupt = |reason: String| EncoderError::CorruptCache { path: path.clone(), reason };
        let mut tensors = candle_core::safetensors::load(&path, &Device::Cpu)
            .map_err(|e| corrupt(e.to_string()))?;
        let mut take = |name: &str| tensors.remove(name).ok_or_else(|| corrupt(format!("no `{name}` tensor")));
        let stored = take("text")?.to_vec1::<u8>()?;
        let (sentence, tokens) = (take("sentence")?.to_vec1()?, take("tokens")?.to_vec2()?);
        if stored != text.as_bytes() {
            return Err(corrupt(format!("holds another text ({:?})", String::from_utf8_lossy(&stored))));
        }
        Ok(Some(CachedEmbedding { text: text.to_string(), sentence, tokens }))
    }

    fn write(&self, key: &str, entry: &CachedEmbedding) -> Result<(), EncoderError> {
        let dim = entry.sentence.len();
        let text = entry.text.as_bytes().to_vec();
        let tokens: Vec<f32> = entry.tokens.concat();
        let tensors = HashMap::from([
            ("text", Tensor::from_vec(text.clone(), text.len(), &Device::Cpu)?),
            ("sentence", Tensor::from_vec(entry.sentence.clone(), dim, &Device::Cpu)?),
            ("tokens", Tensor::from_vec(tokens, (entry.tokens.len(), dim), &Device::Cpu)?),
        ]);
        let path = self.path(key);
        let tmp = self.dir.join(format!("{key}.tmp{}", std::process::id()));
        candle_core::safetensors::save(&tensors, &tmp)?;
        std::fs::rename(&tmp, &path).map_err(EncoderError::io(path))
    }
}

fn key(fingerprint: &str, text: &str) -> String {
    let digest = Sha256::new()
        .chain_update(fingerprint)
        .chain_update([0])
        .chain_update(text)
        .finalize();
    digest.iter().map(|b| format!("{b:02x}")).collect()
}
