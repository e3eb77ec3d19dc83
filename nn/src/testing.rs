//! Synthetic inputs for the tests of this crate.

use candle_core::{Device, Tensor, Var};
use openvln_schemas::{CameraFrame, CameraView, InstanceFrame};
use rand::{Rng, SeedableRng};

use crate::features::{
    Batch, InstructionFeatures, ObsFeatures, PATCH_DIM, PATCHES, STATE_DIM, TEXT_DIM,
};

pub fn frames(w: u32, h: u32) -> Vec<CameraFrame> {
    let n = (w * h) as usize;
    CameraView::ALL
        .iter()
        .map(|&view| CameraFrame {
            view,
            width: w,
            height: h,
            rgb: vec![0; 3 * n],
            depth: vec![100.0; n],
        })
        .collect()
}

/// Instance ids to go with [`frames`]: all sky.
pub fn instance_frames(w: u32, h: u32) -> Vec<InstanceFrame> {
    let n = (w * h) as usize;
    CameraView::ALL
        .iter()
        .map(|&view| InstanceFrame {
            view,
            width: w,
            height: h,
            ids: vec![0; n],
        })
        .collect()
}

pub fn instruction(tokens: usize, seed: u64) -> InstructionFeatures {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut v = || {
        (0..TEXT_DIM)
            .map(|_| rng.random_range(-0.1f32..0.1))
            .collect::<Vec<_>>()
    };
    InstructionFeatures {
        tokens: (0..tokens).map(|_| v()).collect(),
        sentence: v(),
    }
}

pub fn observation(seed: u64) -> ObsFeatures {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut state = [0f32; STATE_DIM];
    state
        .iter_mut()
        .for_each(|s| *s = rng.random_range(-1.0..1.0));
    ObsFeatures {
        patches: (0..PATCHES * PATCH_DIM).map(|_| rng.random()).collect(),
        state,
    }
}

/// A random batch of `b` samples with instructions of different lengths.
pub fn batch(b: usize, seed: u64) -> Batch {
    let obs: Vec<ObsFeatures> = (0..b as u64).map(|k| observation(seed + k)).collect();
    let ins: Vec<InstructionFeatures> = (0..b as u64)
        .map(|k| instruction(3 + k as usize % 4, seed + 100 + k))
        .collect();
    let items: Vec<_> = obs.iter().zip(&ins).collect();
    Batch::new(&items, &Device::Cpu).unwrap()
}

/// Every variable of `varmap` with its name, for [`params_without_gradient`].
pub fn named_vars(varmap: &candle_nn::VarMap) -> Vec<(String, Var)> {
    varmap
        .data()
        .lock()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect()
}

/// Names of variables whose gradient in `grads` is missing or all zero.
pub fn params_without_gradient(vars: &[(String, Var)], loss: &Tensor) -> Vec<String> {
    let grads = loss.backward().unwrap();
    vars.iter()
        .filter(|(_, v)| {
            grads.get(v.as_tensor()).is_none_or(|g| {
                g.abs()
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap()
                    == 0.0
            })
        })
        .map(|(n, _)| n.clone())
        .collect()
}
