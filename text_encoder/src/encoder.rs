//! The frozen BERT encoder: tokenize, run all-MiniLM-L6-v2, mean-pool, L2-normalise.

use std::path::Path;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use candle_transformers::models::bert::{BertModel, Config};
use sha2::{Digest, Sha256};
use tokenizers::{PaddingParams, PaddingStrategy, Tokenizer, TruncationParams};

use crate::error::EncoderError;
use crate::location::check_model_dir;

/// Tokens kept per text. all-MiniLM-L6-v2 was trained on 128-token inputs; longer ones are cut.
pub const DEFAULT_MAX_SEQ_LEN: usize = 128;

/// Anything that turns texts into [`Embeddings`]; lets [`crate::EmbeddingCache`] be tested
/// (and reused) without caring which encoder sits behind it.
pub trait Encode {
    fn encode(&self, texts: &[&str]) -> Result<Embeddings, EncoderError>;
    /// Identifies the weights, tokenizer and settings, so a cache never serves embeddings
    /// computed by a different encoder.
    fn fingerprint(&self) -> &str;
}

/// Output of one [`TextEncoder::encode`] call over a padded batch of `batch` texts.
/// `seq` is the longest tokenized text in the batch (at most the max sequence length) and
/// `dim` is 384. All tensors are `f32` except `mask`, and live on the encoder's device.
#[derive(Debug, Clone)]
pub struct Embeddings {
    /// `[batch, seq, dim]` last hidden state, one row per token including `[CLS]` and `[SEP]`;
    /// rows of padding positions are zero.
    pub tokens: Tensor,
    /// `[batch, seq]` `u32`, 1 for a real token and 0 for padding.
    pub mask: Tensor,
    /// Real tokens per text (the number of ones in each `mask` row).
    pub lengths: Vec<usize>,
    /// `[batch, dim]` mask-aware mean of `tokens`, L2-normalised (unit length), as
    /// sentence-transformers computes it; cosine similarity is then a dot product.
    pub sentences: Tensor,
}

impl Embeddings {
    pub fn len(&self) -> usize {
        self.lengths.len()
    }

    pub fn is_empty(&self) -> bool {
        self.lengths.is_empty()
    }

    /// Sentence embeddings as plain vectors: `batch` vectors of `dim` floats.
    pub fn sentence_vecs(&self) -> Result<Vec<Vec<f32>>, EncoderError> {
        Ok(self.sentences.to_vec2()?)
    }

    /// Token embeddings of text `i` without padding: `lengths[i]` vectors of `dim` floats.
    pub fn token_vecs(&self, i: usize) -> Result<Vec<Vec<f32>>, EncoderError> {
        Ok(self.tokens.get(i)?.narrow(0, 0, self.lengths[i])?.to_vec2()?)
    }
}

/// all-MiniLM-L6-v2 loaded for inference only.
///
/// Frozen on purpose: candle's fused LayerNorm, RmsNorm and `softmax_last_dim` have no backward
/// pass (gradients silently stop at them), and BERT here uses that LayerNorm. Inference is
/// unaffected, but nothing that is trained may be built on these ops or on this model.
///
/// CPU matmuls use `RAYON_NUM_THREADS` threads; on a shared machine 1 gives stable timings.
pub struct TextEncoder {
    model: BertModel,
    tokenizer: Tokenizer,
    device: Device,
    dim: usize,
    max_seq_len: usize,
    fingerprint: String,
}

impl TextEncoder {
    /// Loads the model from `dir` (see [`crate::resolve_model_dir`]) onto the CPU with the
    /// default max sequence length.
    pub fn load(dir: impl AsRef<Path>) -> Result<Self, EncoderError> {
        Self::load_with(dir, &Device::Cpu, DEFAULT_MAX_SEQ_LEN)
    }

    /// Loads onto `device` (e.g. a CUDA device with the `cuda` feature), keeping at most
    /// `max_seq_len` tokens per text.
    pub fn load_with(
        dir: impl AsRef<Path>,
        device: &Device,
        max_seq_len: usize,
    ) -> Result<Self, EncoderError> {
        let dir = dir.as_ref();
        check_model_dir(dir)?;
        let read = |name: &str| {
            let path = dir.join(name);
            std::fs::read(&path).map_err(EncoderError::io(path))
        };
        let config_bytes = read("config.json")?;
        let config: Config = serde_json::from_slice(&config_bytes)
            .map_err(|source| EncoderError::Config { path: dir.join("config.json"), source })?;
        // Buffered rather than mmapped: no `unsafe`, and the weights are copied into
        // tensors either way.
        let vb = VarBuilder::from_buffered_safetensors(read("model.safetensors")?, DType::F32, device)?;
        let model = BertModel::load(vb, &config)?;

        let tokenizer_bytes = read("tokenizer.json")?;
        let mut tokenizer = Tokenizer::from_bytes(&tokenizer_bytes).map_err(tok_err)?;
        // The shipped tokenizer.json pads every text to a fixed 128; pad to the batch's longest.
        tokenizer.with_padding(Some(PaddingParams {
            strategy: PaddingStrategy::BatchLongest,
            ..PaddingParams::default()
        }));
        tokenizer
            .with_truncation(Some(TruncationParams { max_length: max_seq_len, ..Default::default() }))
            .map_err(tok_err)?;

        let digest = Sha256::new()
            .chain_update(&config_bytes)
            .chain_update(&tokenizer_bytes)
            .chain_update(max_seq_len.to_le_bytes())
            .finalize();
        let hex: String = digest.iter().take(8).map(|b| format!("{b:02x}")).collect();
        Ok(Self {
            model,
            tokenizer,
            device: device.clone(),
            dim: config.hidden_size,
            max_seq_len,
            fingerprint: format!("bert-{}-{hex}", config.hidden_size),
        })
    }

    /// Embedding width (384 for all-MiniLM-L6-v2).
    pub fn dim(&self) -> usize {
        self.dim
    }

    pub fn max_seq_len(&self) -> usize {
        self.max_seq_len
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Encodes `texts` as one padded batch. The same text always gives the same vectors
    /// when batched the same way; padding to a longer batch can change them by float rounding.
    pub fn encode(&self, texts: &[&str]) -> Result<Embeddings, EncoderError> {
        let batch = texts.len();
        if batch == 0 {
            let empty = Tensor::zeros((0, self.dim), DType::F32, &self.device)?;
            return Ok(Embeddings {
                tokens: Tensor::zeros((0, 0, self.dim), DType::F32, &self.device)?,
                mask: Tensor::zeros((0, 0), DType::U32, &self.device)?,
                lengths: Vec::new(),
                sentences: empty,
            });
        }
        let encodings = self.tokenizer.encode_batch(texts.to_vec(), true).map_err(tok_err)?;
        let seq = encodings[0].len();
        let flat = |f: fn(&tokenizers::Encoding) -> &[u32]| -> Vec<u32> {
            encodings.iter().flat_map(|e| f(e).iter().copied()).collect()
        };
        let ids = Tensor::from_vec(flat(|e| e.get_ids()), (batch, seq), &self.device)?;
        let mask = Tensor::from_vec(flat(|e| e.get_attention_mask()), (batch, seq), &self.device)?;
        let lengths = encodings
            .iter()
            .map(|e| e.get_attention_mask().iter().filter(|&&m| m == 1).count())
            .collect();

        let hidden = self.model.forward(&ids, &ids.zeros_like()?, Some(&mask))?;
        let weights = mask.to_dtype(DType::F32)?.unsqueeze(2)?; // [batch, seq, 1]
        let tokens = hidden.broadcast_mul(&weights)?;
        let counts = weights.sum(1)?.maximum(1e-9)?; // [batch, 1]
        let mean = tokens.sum(1)?.broadcast_div(&counts)?;
        let norm = mean.sqr()?.sum_keepdim(1)?.sqrt()?.maximum(1e-12)?;
        let sentences = mean.broadcast_div(&norm)?;
        Ok(Embeddings { tokens, mask, lengths, sentences })
    }

    /// Unit-length sentence embeddings, one `dim`-vector per text.
    pub fn sentence_embeddings(&self, texts: &[&str]) -> Result<Vec<Vec<f32>>, EncoderError> {
        self.encode(texts)?.sentence_vecs()
    }
}

impl Encode for TextEncoder {
    fn encode(&self, texts: &[&str]) -> Result<Embeddings, EncoderError> {
        TextEncoder::encode(self, texts)
    }

    fn fingerprint(&self) -> &str {
        &self.fingerprint
    }
}

/// Cosine similarity of two vectors (a dot product for unit-length sentence embeddings).
pub fn cosine(a: &[f32], b: &[f32]) -> f32 {
    let dot: f32 = a.iter().zip(b).map(|(x, y)| x * y).sum();
    let norm = |v: &[f32]| v.iter().map(|x| x * x).sum::<f32>().sqrt();
    dot / (norm(a) * norm(b)).max(f32::MIN_POSITIVE)
}

fn tok_err(e: tokenizers::Error) -> EncoderError {
    EncoderError::Tokenizer(e.to_string())
}
