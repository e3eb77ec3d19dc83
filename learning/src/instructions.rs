//! Frozen MiniLM features per instruction text, computed once (and cached on disk by the text
//! encoder's cache) before training or evaluation starts.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use openvln_nn::features::{InstructionFeatures, TEXT_DIM};
use openvln_text_encoder::{EmbeddingCache, TextEncoder, resolve_model_dir};
use sha2::{Digest, Sha256};

use crate::LearnError;

/// Instruction text -> its embeddings.
#[derive(Debug, Clone, Default)]
pub struct InstructionBank {
    map: HashMap<String, Arc<InstructionFeatures>>,
}

impl InstructionBank {
    /// Encodes `texts` with MiniLM (model from `model_dir` or the usual lookup), reusing the
    /// on-disk cache in `cache_dir`.
    pub fn encode(texts: &[&str], model_dir: Option<&Path>, cache_dir: &Path) -> Result<Self, LearnError> {
        let dir = resolve_model_dir(model_dir)?;
        let encoder = TextEncoder::load(&dir)?;
        let mut cache = EmbeddingCache::open(cache_dir)?;
        let mut unique: Vec<&str> = texts.to_vec();
        unique.sort_unstable();
        unique.dedup();
        let mut map = HashMap::new();
        for chunk in unique.chunks(64) {
            for e in cache.get_or_compute(&encoder, chunk)? {
                map.insert(e.text.clone(), Arc::new(InstructionFeatures { tokens: e.tokens.clone(), sentence: e.sentence.clone() }));
            }
        }
        Ok(Self { map })
    }

    /// Deterministic pseudo-embeddings from a hash of each word, for tests that must not load
    /// MiniLM. Not a language model: only identical words share features.
    pub fn hashed(texts: &[&str]) -> Self {
        let map = texts.iter().map(|t| (t.to_string(), Arc::new(hashed_features(t)))).collect();
        Self { map }
    }

    pub fn get(&self, text: &str) -> Result<Arc<InstructionFeatures>, LearnError> {
        self.map.get(text).cloned().ok_or_else(|| LearnError::Data(format!("no embedding for instruction '{text}'")))
    }

    pub fn len(&self) -> usize {
        self.map.len()
    }

    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }
}

fn hashed_features(text: &str) -> InstructionFeatures {
    let word = |w: &str| -> Vec<f32> {
        let mut out = Vec::with_capacity(TEXT_DIM);
        let mut k = 0u32;
        while out.len() < TEXT_DIM {
            let h = Sha256::digest(format!("{w}/{k}").as_bytes());
            out.extend(h.iter().map(|b| (*b as f32 / 255.0 - 0.5) * 0.2));
            k += 1;
        }
        out.truncate(TEXT_DIM);
        out
    };
    let tokens: Vec<Vec<f32>> = text.split_whitespace().take(64).map(word).collect();
    let mut sentence = vec![0f32; TEXT_DIM];
    for t in &tokens {
        sentence.iter_mut().zip(t).for_each(|(s, v)| *s += v);
    }
    let norm = sentence.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-6);
    sentence.iter_mut().for_each(|s| *s /= norm);
    InstructionFeatures { tokens, sentence }
}
