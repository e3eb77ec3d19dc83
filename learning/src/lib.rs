//! Training of openvln's models, as plain libraries that run in-process. Each stage reads and
//! writes checkpoints and data through files or plain values, never shared memory, so the next
//! step can wrap it as a Zenoh service (policy inference, value model, reward verifier, trainer).
//!
//! - [`instructions`]: frozen MiniLM features per instruction text.
//! - [`samples`]: expert (and DAgger-mixed) trajectories as network inputs with labels.
//! - [`imitation`]: the behaviour-cloning loss (TravelUAV's L1 distance + 1 - cos direction).
//! - [`sft`]: supervised pre-training, the "supervised waypoint predictor" and pi_ref.
//! - [`value`]: the value model (the paper's Eq. 1, made well-posed).
//! - [`verifier`]: the reward verifier and the other reward terms.
//! - [`ppo`], [`rollout`]: RL fine-tuning, PPO's clipped surrogate plus beta KL(pi || pi_ref);
//!   [`resume`]: its atomic, exactly resumable checkpoints; [`ahead`]: asynchronous collection.
//! - [`cma`]: the CMA baseline's training.
//! - [`learned`]: saved policies as harness policies (`checkpoint:PATH`), with optional
//!   value-guided waypoint selection.
//! - [`pipeline`]: the stages as runs (what `openvln train ...` calls).
//! - [`config`]: the TOML config of all stages, checked at load; [`curves`]: training curves as CSV.
//! - [`guard`]: the non-finite guard of every optimiser step.
//! - [`wire`]: network inputs, rollouts and reward terms to and from their wire forms.
//! - [`bench`]: `openvln bench learn`; [`synthetic`]: generated data for tests and the bench.
//! - [`threads`]: the rayon pool a service's forward passes run on.
//! - [`malloc`]: glibc malloc's mmap threshold, fixed at start so that large blocks go back.

pub mod ahead;
pub mod bench;
pub mod cma;
pub mod config;
pub mod curves;
pub mod diagnostics;
mod error;
pub mod guard;
pub mod imitation;
pub mod instructions;
pub mod learned;
pub mod malloc;
pub mod pipeline;
pub mod policy_spec;
pub mod probe;
pub mod ppo;
pub mod resume;
pub mod rollout;
pub mod samples;
pub mod sft;
pub mod synthetic;
pub mod threads;
pub mod value;
pub mod verifier;
pub mod wire;

pub use error::LearnError;
