//! The OpenVLN-City benchmark: expert reference paths, natural-language instructions, episode
//! generation and splits, and the evaluation harness.

pub mod dataset;
pub mod episodes;
pub mod eval;
pub mod expert;
pub mod instruction;
pub mod leases;
pub mod paired;
pub mod partition;
pub mod policy;
pub mod report;
pub mod results;
pub mod splits;
pub mod stats;
pub mod store;
