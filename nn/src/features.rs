//! Observations to network inputs.
//!
//! Each of the five RGB-D views is area-averaged to a 32x32 grid and cut into 4x4 patches of 8x8
//! cells, giving [`PATCHES`] patches of [`PATCH_DIM`] values (r, g, b, depth per cell). Patches are
//! stored as bytes (a sample is 20 KB) and scaled to about [-0.5, 0.5] when batched.
//!
//! The state vector holds what a pilot knows without a map: odometry since the start in the start
//! heading frame, altitude, heading change, the step count, the assistant's hint and the
//! previous waypoint. The instruction enters as MiniLM token and sentence embeddings.

use candle_core::{Device, Tensor};
use openvln_schemas::{CameraFrame, Hint, InstanceFrame, Observation, Pose, wrap_angle};

use crate::NnError;
use crate::action::ACTION_DIM;

pub const VIEWS: usize = 5;
/// Patches per view side.
pub const GRID: usize = 4;
/// Cells per patch side after pooling.
pub const CELL: usize = 8;
pub const CHANNELS: usize = 4;
pub const PATCHES: usize = VIEWS * GRID * GRID;
pub const PATCH_DIM: usize = CELL * CELL * CHANNELS;
/// Depth that maps to 255 (the camera's default range), metres.
pub const DEPTH_RANGE_M: f32 = 100.0;
/// Length scale of odometry and altitude in the state vector, metres.
pub const DISTANCE_SCALE_M: f64 = 50.0;
/// Step count scale (the episode step limit).
pub const STEP_SCALE: f64 = 200.0;
const HINTS: [Hint; 7] = [
    Hint::TakeOff,
    Hint::Cruise,
    Hint::TurnLeft,
    Hint::TurnRight,
    Hint::Ascend,
    Hint::Descend,
    Hint::Land,
];
/// The first slot of the hint one-hot in the state vector (this slot: no hint).
const HINT_SLOT: usize = STEP_SLOT + 1;
/// odometry (3) + altitude + sin/cos heading change + step + hint one-hot (none + 7) + previous waypoint.
pub const STATE_DIM: usize = 3 + 1 + 2 + 1 + 1 + HINTS.len() + ACTION_DIM;
/// Where the step count sits in the state vector.
pub const STEP_SLOT: usize = 6;
/// MiniLM embedding width.
pub const TEXT_DIM: usize = 384;

/// What the feature extractor needs besides the observation.
#[derive(Debug, Clone, Copy)]
pub struct EpisodeContext {
    pub start: Pose,
    /// The previous normalised waypoint (zeros at the first step).
    pub previous: [f32; ACTION_DIM],
}

/// One observation as network inputs (without the instruction, which is shared per episode).
#[derive(Debug, Clone, PartialEq)]
pub struct ObsFeatures {
    /// `PATCHES * PATCH_DIM` bytes.
    pub patches: Vec<u8>,
    pub state: [f32; STATE_DIM],
}

/// The instruction's frozen MiniLM embeddings.
#[derive(Debug, Clone, PartialEq)]
pub struct InstructionFeatures {
    /// One `TEXT_DIM` vector per token.
    pub tokens: Vec<Vec<f32>>,
    /// Unit-length sentence embedding.
    pub sentence: Vec<f32>,
}

/// The image size of `count` views whose first is `first` (width, height): there must be
/// [`VIEWS`] of them, of a size that pools evenly.
fn check_views(count: usize, first: Option<(u32, u32)>) -> Result<(usize, usize), NnError> {
    if count != VIEWS {
        return Err(NnError::Input(format!(
            "expected {VIEWS} camera frames, got {count}"
        )));
    }
    let (w, h) = first.map_or((0, 0), |(w, h)| (w as usize, h as usize));
    let side = GRID * CELL;
    if w % side != 0 || h % side != 0 || w == 0 || h == 0 {
        return Err(NnError::Input(format!(
            "camera size {w}x{h} is not a multiple of {side}"
        )));
    }
    Ok((w, h))
}

fn check_frames(frames: &[CameraFrame]) -> Result<(usize, usize), NnError> {
    let (w, h) = check_views(frames.len(), frames.first().map(|f| (f.width, f.height)))?;
    for f in frames {
        if f.width as usize != w
            || f.height as usize != h
            || f.rgb.len() != w * h * 3
            || f.depth.len() != w * h
        {
            return Err(NnError::Input(format!(
                "frame {:?} has inconsistent size",
                f.view
            )));
        }
    }
    Ok((w, h))
}

/// Pooled patch bytes of five frames, patch-major: view, patch row, patch column, then cell row,
/// cell column, channel.
pub fn patch_bytes(frames: &[CameraFrame]) -> Result<Vec<u8>, NnError> {
    let (w, h) = check_frames(frames)?;
    let side = GRID * CELL;
    let (bx, by) = (w / side, h / side);
    let n = (bx * by) as f32;
    let mut out = vec![0u8; PATCHES * PATCH_DIM];
    for (v, f) in frames.iter().enumerate() {
        for cy in 0..side {
            for cx in 0..side {
                let mut acc = [0f32; CHANNELS];
                for y in cy * by..(cy + 1) * by {
                    for x in cx * bx..(cx + 1) * bx {
                        let i = y * w + x;
                        acc[0] += f.rgb[3 * i] as f32;
                        acc[1] += f.rgb[3 * i + 1] as f32;
                        acc[2] += f.rgb[3 * i + 2] as f32;
                        acc[3] += (f.depth[i].clamp(0.0, DEPTH_RANGE_M) / DEPTH_RANGE_M) * 255.0;
                    }
                }
                let patch = v * GRID * GRID + (cy / CELL) * GRID + cx / CELL;
                let cell = (cy % CELL) * CELL + cx % CELL;
                for (c, a) in acc.iter().enumerate() {
                    out[patch * PATCH_DIM + cell * CHANNELS + c] =
                        (a / n).round().clamp(0.0, 255.0) as u8;
                }
            }
        }
    }
    Ok(out)
}

/// Fraction of each patch's pixels that show instance `target`, from the privileged instance
/// ids of one step ([`openvln_schemas::Privileged::frames`]): ground truth for the grounding
/// module's auxiliary loss, never a policy input.
pub fn target_mask(frames: &[InstanceFrame], target: u32) -> Result<Vec<f32>, NnError> {
    let (w, h) = check_views(frames.len(), frames.first().map(|f| (f.width, f.height)))?;
    let (pw, ph) = (w / GRID, h / GRID);
    let mut out = vec![0f32; PATCHES];
    for (v, f) in frames.iter().enumerate() {
        if f.width as usize != w || f.height as usize != h || f.ids.len() != w * h {
            return Err(NnError::Input(format!(
                "instance frame {:?} has inconsistent size",
                f.view
            )));
        }
        for (i, &id) in f.ids.iter().enumerate() {
            if id == target {
                let (x, y) = (i % w, i / w);
                out[v * GRID * GRID + (y / ph) * GRID + x / pw] += 1.0;
            }
        }
    }
    let n = (pw * ph) as f32;
    out.iter_mut().for_each(|m| *m /= n);
    Ok(out)
}

/// The state vector of a UAV state, hint and step.
pub fn state_vector(
    pose: &Pose,
    step: u32,
    hint: Option<Hint>,
    context: &EpisodeContext,
) -> [f32; STATE_DIM] {
    let s = &context.start;
    let d = [
        pose.position[0] - s.position[0],
        pose.position[1] - s.position[1],
        pose.position[2] - s.position[2],
    ];
    let (sn, cs) = s.yaw.sin_cos();
    let forward = cs * d[0] + sn * d[1];
    let left = -sn * d[0] + cs * d[1];
    let heading = wrap_angle(pose.yaw - s.yaw);
    let mut v = [0f32; STATE_DIM];
    v[0] = (forward / DISTANCE_SCALE_M) as f32;
    v[1] = (left / DISTANCE_SCALE_M) as f32;
    v[2] = (d[2] / DISTANCE_SCALE_M) as f32;
    v[3] = (pose.position[2] / DISTANCE_SCALE_M) as f32;
    v[4] = heading.sin() as f32;
    v[5] = heading.cos() as f32;
    v[STEP_SLOT] = (step as f64 / STEP_SCALE) as f32;
    let hint_slot = hint
        .and_then(|h| HINTS.iter().position(|x| *x == h))
        .map_or(0, |k| k + 1);
    v[HINT_SLOT + hint_slot] = 1.0;
    v[STATE_DIM - ACTION_DIM..].copy_from_slice(&context.previous);
    v
}

/// Network inputs of one observation.
pub fn observation_features(
    obs: &Observation,
    context: &EpisodeContext,
) -> Result<ObsFeatures, NnError> {
    Ok(ObsFeatures {
        patches: patch_bytes(&obs.frames)?,
        state: state_vector(&obs.state.pose, obs.step, obs.hint, context),
    })
}

impl ObsFeatures {
    /// The same inputs with the step count zeroed. The value model and the verifier read these:
    /// along expert paths the step count alone would predict progress, and a value that is a clock
    /// rewards taking steps rather than getting closer.
    pub fn without_clock(&self) -> ObsFeatures {
        let mut state = self.state;
        state[STEP_SLOT] = 0.0;
        ObsFeatures {
            patches: self.patches.clone(),
            state,
        }
    }

    /// The same inputs as if the assistant had given no hint (as at L3): what hint dropout
    /// trains on.
    pub fn without_hint(&self) -> ObsFeatures {
        let mut state = self.state;
        state[HINT_SLOT..HINT_SLOT + 1 + HINTS.len()].fill(0.0);
        state[HINT_SLOT] = 1.0;
        ObsFeatures {
            patches: self.patches.clone(),
            state,
        }
    }
}

/// A batch of inputs as tensors.
#[derive(Debug, Clone)]
pub struct Batch {
    /// `[B, PATCHES, PATCH_DIM]`.
    pub patches: Tensor,
    /// `[B, STATE_DIM]`.
    pub state: Tensor,
    /// `[B, L, TEXT_DIM]`, zero rows past each instruction's length.
    pub tokens: Tensor,
    /// `[B, L]`, 1 for real tokens.
    pub token_mask: Tensor,
    /// `[B, TEXT_DIM]`.
    pub sentence: Tensor,
}

impl Batch {
    pub fn len(&self) -> usize {
        self.state.dims()[0]
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Stacks observations with their instructions (`items[i].1` may repeat the same `Arc`).
    pub fn new(
        items: &[(&ObsFeatures, &InstructionFeatures)],
        device: &Device,
    ) -> Result<Self, NnError> {
        let b = items.len();
        if b == 0 {
            return Err(NnError::Input("empty batch".into()));
        }
        let l = items
            .iter()
            .map(|(_, i)| i.tokens.len())
            .max()
            .unwrap_or(0)
            .max(1);
        let mut patches = Vec::with_capacity(b * PATCHES * PATCH_DIM);
        let mut state = Vec::with_capacity(b * STATE_DIM);
        let mut tokens = vec![0f32; b * l * TEXT_DIM];
        let mut mask = vec![0f32; b * l];
        let mut sentence = Vec::with_capacity(b * TEXT_DIM);
        for (k, (o, ins)) in items.iter().enumerate() {
            if o.patches.len() != PATCHES * PATCH_DIM {
                return Err(NnError::Input(format!(
                    "sample {k} has {} patch bytes, expected {}",
                    o.patches.len(),
                    PATCHES * PATCH_DIM
                )));
            }
            if ins.sentence.len() != TEXT_DIM || ins.tokens.iter().any(|t| t.len() != TEXT_DIM) {
                return Err(NnError::Input(format!(
                    "sample {k}: instruction embeddings are not {TEXT_DIM}-dimensional"
                )));
            }
            patches.extend(o.patches.iter().map(|&p| p as f32 / 255.0 - 0.5));
            state.extend_from_slice(&o.state);
            for (j, t) in ins.tokens.iter().enumerate() {
                tokens[(k * l + j) * TEXT_DIM..(k * l + j + 1) * TEXT_DIM].copy_from_slice(t);
                mask[k * l + j] = 1.0;
            }
            if ins.tokens.is_empty() {
                mask[k * l] = 1.0; // attend over one zero token rather than divide by zero
            }
            sentence.extend_from_slice(&ins.sentence);
        }
        Ok(Self {
            patches: Tensor::from_vec(patches, (b, PATCHES, PATCH_DIM), device)?,
            state: Tensor::from_vec(state, (b, STATE_DIM), device)?,
            tokens: Tensor::from_vec(tokens, (b, l, TEXT_DIM), device)?,
            token_mask: Tensor::from_vec(mask, (b, l), device)?,
            sentence: Tensor::from_vec(sentence, (b, TEXT_DIM), device)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{frames, instance_frames, instruction};
    use openvln_schemas::CameraView;

    #[test]
    fn patches_pool_each_view_into_its_own_block() {
        let (mut f, mut ids) = (frames(64, 64), instance_frames(64, 64));
        // Paint the top-left 16x16 pixels of the left view red (one patch: 64/4 = 16 pixels).
        assert_eq!(
            (f[1].view, ids[1].view),
            (CameraView::Left, CameraView::Left)
        );
        for y in 0..16 {
            for x in 0..16 {
                f[1].rgb[3 * (y * 64 + x)] = 255;
                ids[1].ids[y * 64 + x] = 7;
            }
        }
        let p = patch_bytes(&f).unwrap();
        let patch = GRID * GRID; // first patch of view 1
        assert!(
            p[patch * PATCH_DIM..(patch + 1) * PATCH_DIM]
                .chunks(4)
                .all(|c| c[0] == 255)
        );
        assert!(
            p[(patch + 1) * PATCH_DIM..(patch + 2) * PATCH_DIM]
                .chunks(4)
                .all(|c| c[0] == 0)
        );
        let m = target_mask(&ids, 7).unwrap();
        assert_eq!(m[patch], 1.0);
        assert_eq!(m.iter().sum::<f32>(), 1.0);
    }

    #[test]
    fn bad_frames_are_named() {
        let f = frames(64, 48);
        assert!(patch_bytes(&f).unwrap_err().to_string().contains("64x48"));
        assert!(
            patch_bytes(&f[..3])
                .unwrap_err()
                .to_string()
                .contains("expected 5")
        );
        let mut ids = instance_frames(64, 64);
        ids[2].ids.pop();
        assert!(
            target_mask(&ids, 7)
                .unwrap_err()
                .to_string()
                .contains("Right")
        );
    }

    #[test]
    fn odometry_is_in_the_start_heading_frame() {
        let start = Pose::level([10.0, 10.0, 5.0], std::f64::consts::FRAC_PI_2);
        let ctx = EpisodeContext {
            start,
            previous: [0.0; ACTION_DIM],
        };
        // 50 m north of a start facing north is 50 m forward.
        let s = state_vector(
            &Pose::level([10.0, 60.0, 5.0], std::f64::consts::FRAC_PI_2),
            3,
            Some(Hint::Cruise),
            &ctx,
        );
        assert!((s[0] - 1.0).abs() < 1e-6 && s[1].abs() < 1e-6);
        assert_eq!(s[7..15].iter().sum::<f32>(), 1.0);
        assert_eq!(s[9], 1.0, "cruise is the second hint");
        let none = state_vector(
            &Pose::level([10.0, 60.0, 5.0], std::f64::consts::FRAC_PI_2),
            3,
            None,
            &ctx,
        );
        let o = ObsFeatures {
            patches: Vec::new(),
            state: s,
        };
        assert_eq!(o.without_hint().state, none, "as if no hint was given");
    }

    #[test]
    fn batches_pad_instructions() {
        let f = frames(64, 64);
        let o = ObsFeatures {
            patches: patch_bytes(&f).unwrap(),
            state: [0.0; STATE_DIM],
        };
        let (a, b) = (instruction(3, 1), instruction(5, 2));
        let batch = Batch::new(&[(&o, &a), (&o, &b)], &Device::Cpu).unwrap();
        assert_eq!(batch.tokens.dims(), &[2, 5, TEXT_DIM]);
        assert_eq!(
            batch.token_mask.to_vec2::<f32>().unwrap()[0],
            vec![1.0, 1.0, 1.0, 0.0, 0.0]
        );
    }
}
