//! The trainer hands out the checkpoints it trains from (`openvln/train/{run}/checkpoint/{stage}`),
//! so policy and value services on other hosts can start before those exist and load them when
//! they do (`openvln serve policy|value --from-run RUN`, used by `openvln train all --connect`).

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use anyhow::{Context, Result};
use openvln_bus::{Bus, Served};
use openvln_schemas::{CheckpointFiles, CheckpointRequest, WireEncoding, keys};
use serde_bytes::ByteBuf;

/// Answers for each `(stage, checkpoint dir)` of `run` until the returned handles drop. The
/// files are read once, here: a checkpoint handed out is the one training started from.
pub fn serve_checkpoints(bus: &Bus, run: &str, stages: &[(&str, &Path)]) -> Result<Vec<Served>> {
    stages
        .iter()
        .map(|(stage, dir)| {
            let files: BTreeMap<String, ByteBuf> = openvln_nn::checkpoint::files(dir)
                .with_context(|| format!("reading the {stage} checkpoint to hand out"))?
                .into_iter()
                .map(|(name, bytes)| (name, ByteBuf::from(bytes)))
                .collect();
            let answer = Arc::new(CheckpointFiles {
                run: run.to_string(),
                stage: stage.to_string(),
                files,
            });
            Ok(bus.serve(
                &keys::train_checkpoint(run, stage),
                WireEncoding::Cbor,
                WireEncoding::Cbor,
                move |_: CheckpointRequest| Ok(answer.as_ref().clone()),
            )?)
        })
        .collect()
}
