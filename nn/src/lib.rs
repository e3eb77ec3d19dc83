//! The neural networks of openvln, shared by the policy, value, verifier and trainer services.
//!
//! - [`features`]: observations to network inputs (image patches, state vector, instruction).
//! - [`backbone`]: the sensing encoder (patch embedding over the five RGB-D views) and the
//!   grounding module (cross-attention from instruction tokens to patches); [`text`]: the
//!   optional trainable text layer over the instruction tokens.
//! - [`distribution`]: the action distribution (Gaussian waypoint plus STOP), exact log-probs,
//!   entropy and KL.
//! - [`policy`], [`value`], [`cma`]: the trainable models.
//! - [`checkpoint`], [`optim`]: safetensors checkpoints with a JSON sidecar, Adam with saved state.
//!
//! candle's fused LayerNorm, RmsNorm and `softmax_last_dim` have no backward pass; nothing here
//! uses them ([`layers`] holds the autograd-safe forms), and every model has a test that each of
//! its parameters receives a non-zero gradient.

pub mod action;
pub mod backbone;
pub mod checkpoint;
pub mod cma;
pub mod distribution;
mod error;
pub mod features;
pub mod layers;
pub mod optim;
pub mod policy;
pub mod text;
pub mod value;

pub use error::{NnError, NonFiniteKind};

/// The device training and inference run on: CUDA 0 when built with the `cuda` feature and a GPU
/// is present, else the CPU.
pub fn default_device() -> candle_core::Device {
    #[cfg(feature = "cuda")]
    if let Ok(d) = candle_core::Device::new_cuda(0) {
        return d;
    }
    candle_core::Device::Cpu
}

#[cfg(test)]
pub(crate) mod testing;
