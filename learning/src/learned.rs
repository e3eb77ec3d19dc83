//! Saved policies as harness policies: `openvln eval --policy checkpoint:PATH`.
//!
//! A policy checkpoint acts with its distribution's mode (mean waypoint; STOP when p > 0.5, or
//! with [`StopRule::Sample`] a STOP drawn with probability p, as training rollouts draw it). With
//! value guidance, it instead samples `candidates` waypoints, drops those the depth images show
//! as blocked (the planner's feasibility check, done on what the UAV sees), scores the rest with
//! the value model at the candidate's pose and flies the best; STOP still follows the STOP head.

use std::path::Path;
use std::sync::Arc;

use openvln_benchmark::eval::clamp_action;
use openvln_benchmark::policy::{Policy, PolicyError, PolicyFactory};
use openvln_nn::action::{ACTION_DIM, ActionScale};
use openvln_nn::checkpoint::read_sidecar;
use openvln_nn::distribution::{ActionSample, DistRow};
use openvln_nn::features::{
    Batch, EpisodeContext, InstructionFeatures, ObsFeatures, observation_features,
};
use openvln_nn::policy::{POLICY_KIND, PolicyModel};
use openvln_schemas::{
    Action, CameraFrame, CameraView, EpisodeStart, Observation, Pose, ScoredWaypoint,
};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::instructions::InstructionBank;
use crate::samples::action_bounds;
use crate::value::ValueModel;

/// Value-guided waypoint selection at inference (defaults documented per field).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GuidanceConfig {
    /// Candidates sampled per step (default 8).
    pub candidates: usize,
    /// Free space required beyond a candidate along its ray, metres (default 3).
    pub clearance_m: f64,
}

impl Default for GuidanceConfig {
    fn default() -> Self {
        Self {
            candidates: 8,
            clearance_m: 3.0,
        }
    }
}

/// How an evaluated policy decides to STOP. Training rollouts draw STOP from Bernoulli(p) at
/// every step; evaluation takes the mode by default. `Sample` evaluates under the rollouts' rule
/// (seeded per episode, so a run is reproducible), which tells apart what RL optimised from what
/// the mode rule makes of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StopRule {
    /// STOP when p(STOP) > 0.5 (the default).
    #[default]
    Mode,
    /// STOP with probability p(STOP), drawn with the episode's seed.
    Sample,
}

impl std::str::FromStr for StopRule {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "mode" => Ok(Self::Mode),
            "sample" => Ok(Self::Sample),
            _ => Err(format!("unknown STOP rule '{s}' (expected mode or sample)")),
        }
    }
}

/// The distribution of one observation under `model`, with its backbone features.
pub fn policy_row(
    model: &PolicyModel,
    obs: &ObsFeatures,
    ins: &InstructionFeatures,
) -> Result<(DistRow, f32), LearnError> {
    let out = model
        .net
        .forward(&Batch::new(&[(obs, ins)], &model.device())?)?;
    let row = out.dist.rows()?[0];
    if !row
        .mean
        .iter()
        .chain(&row.log_std)
        .chain([&row.stop_logit])
        .all(|v| v.is_finite())
    {
        return Err(LearnError::Data(format!(
            "the policy produced a non-finite distribution {row:?}"
        )));
    }
    Ok((row, out.critic.to_vec1::<f32>()?[0]))
}

struct Guide {
    value: ValueModel,
    encoder: PolicyModel,
    config: GuidanceConfig,
}

/// Loads checkpoints once; makes one [`LearnedPolicy`] per harness worker.
pub struct LearnedFactory {
    name: String,
    model: Arc<PolicyModel>,
    guide: Option<Arc<Guide>>,
    stop_rule: StopRule,
    bank: Arc<InstructionBank>,
    scale: ActionScale,
}

impl LearnedFactory {
    /// Loads a policy checkpoint. A checkpoint trained with other action bounds than `scale` is
    /// refused: its normalised outputs would mean other distances.
    pub fn load(
        dir: &Path,
        bank: Arc<InstructionBank>,
        scale: ActionScale,
    ) -> Result<Self, LearnError> {
        let (model, sidecar) = PolicyModel::load(dir, &openvln_nn::default_device())?;
        if let Some(trained) = sidecar.info.get("action_scale") {
            let trained: ActionScale = serde_json::from_value(trained.clone()).map_err(|e| {
                LearnError::Data(format!(
                    "{}: bad action_scale in the sidecar: {e}",
                    dir.display()
                ))
            })?;
            if trained != scale {
                return Err(LearnError::Data(format!(
                    "{} was trained with action bounds {trained:?}, but the simulator config has {scale:?}",
                    dir.display()
                )));
            }
        }
        Ok(Self {
            name: format!("checkpoint:{}", dir.display()),
            model: Arc::new(model),
            guide: None,
            stop_rule: StopRule::Mode,
            bank,
            scale,
        })
    }

    pub fn from_model(
        name: &str,
        model: PolicyModel,
        bank: Arc<InstructionBank>,
        scale: ActionScale,
    ) -> Self {
        Self {
            name: name.into(),
            model: Arc::new(model),
            guide: None,
            stop_rule: StopRule::Mode,
            bank,
            scale,
        }
    }

    /// Decides STOP by `rule` (the name says so unless it is the default).
    pub fn with_stop_rule(mut self, rule: StopRule) -> Self {
        if rule == StopRule::Sample {
            self.name = format!("{}+sampled-stop", self.name);
        }
        self.stop_rule = rule;
        self
    }

    /// Turns on value-guided selection with the value model in `value_dir` (its encoder is loaded
    /// from the path recorded in its sidecar).
    pub fn with_guidance(
        mut self,
        value_dir: &Path,
        config: GuidanceConfig,
    ) -> Result<Self, LearnError> {
        let device = self.model.device();
        let value = ValueModel::load(value_dir, &device)?;
        let (encoder, _) = PolicyModel::load(&value.encoder_dir, &device)?;
        self.name = format!("{}+value", self.name);
        self.guide = Some(Arc::new(Guide {
            value,
            encoder,
            config,
        }));
        Ok(self)
    }
}

impl PolicyFactory for LearnedFactory {
    fn name(&self) -> String {
        self.name.clone()
    }
    fn make(&self) -> Box<dyn Policy> {
        Box::new(LearnedPolicy {
            model: Arc::clone(&self.model),
            guide: self.guide.clone(),
            stop_rule: self.stop_rule,
            bank: Arc::clone(&self.bank),
            scale: self.scale,
            instruction: None,
            context: None,
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(0),
            weighed: Vec::new(),
        })
    }
    fn with_weights(
        &self,
        safetensors: &[u8],
        what: &str,
    ) -> Option<Result<Box<dyn PolicyFactory>, PolicyError>> {
        let load = || -> Result<Box<dyn PolicyFactory>, LearnError> {
            let model = self.model.duplicate()?;
            openvln_nn::checkpoint::load_weights_bytes(safetensors, &model.varmap, what)?;
            Ok(Box::new(Self {
                name: self.name.clone(),
                model: Arc::new(model),
                guide: self.guide.clone(),
                stop_rule: self.stop_rule,
                bank: Arc::clone(&self.bank),
                scale: self.scale,
            }))
        };
        Some(load().map_err(PolicyError::new))
    }
}

/// The kind of model a checkpoint directory holds ("policy", "value", "cma").
pub fn checkpoint_kind(dir: &Path) -> Result<String, LearnError> {
    match read_sidecar(dir, POLICY_KIND) {
        Ok(_) => Ok(POLICY_KIND.into()),
        Err(openvln_nn::NnError::WrongKind { found, .. }) => Ok(found),
        Err(e) => Err(e.into()),
    }
}

pub struct LearnedPolicy {
    model: Arc<PolicyModel>,
    guide: Option<Arc<Guide>>,
    stop_rule: StopRule,
    bank: Arc<InstructionBank>,
    scale: ActionScale,
    instruction: Option<Arc<InstructionFeatures>>,
    context: Option<EpisodeContext>,
    rng: rand_chacha::ChaCha8Rng,
    /// The last guided decision's candidates and their values.
    weighed: Vec<ScoredWaypoint>,
}

impl LearnedPolicy {
    fn try_act(&mut self, obs: &Observation) -> Result<Action, LearnError> {
        let ins = match &self.instruction {
            Some(i) => Arc::clone(i),
            None => {
                let i = self.bank.get(&obs.instruction)?;
                self.instruction = Some(Arc::clone(&i));
                i
            }
        };
        let context = *self.context.get_or_insert(EpisodeContext {
            start: obs.state.pose,
            previous: [0.0; ACTION_DIM],
        });
        let features = observation_features(obs, &context)?;
        self.weighed.clear();
        let (row, _) = policy_row(&self.model, &features, &ins)?;
        let mut mode = row.mode();
        if self.stop_rule == StopRule::Sample {
            mode.stop = self.rng.random_bool(row.stop_probability().clamp(0.0, 1.0));
        }
        let chosen = match (&self.guide, mode.stop) {
            (Some(g), false) => self
                .guided(g.clone(), &row, obs, &features, &ins, &context)?
                .unwrap_or(mode),
            _ => mode,
        };
        // The harness clamps the action; the state vector records the clamped one, as in training.
        let action = clamp_action(
            self.scale.action(&chosen.u, chosen.stop),
            &action_bounds(&self.scale),
        )?;
        if let (Some(c), false) = (self.context.as_mut(), action.stop) {
            c.previous = self.scale.normalise(&action);
        }
        Ok(action)
    }

    fn guided(
        &mut self,
        g: Arc<Guide>,
        row: &DistRow,
        obs: &Observation,
        features: &ObsFeatures,
        ins: &InstructionFeatures,
        context: &EpisodeContext,
    ) -> Result<Option<ActionSample>, LearnError> {
        let mut candidates = vec![row.mode()];
        candidates.extend((1..g.config.candidates).map(|_| ActionSample {
            stop: false,
            ..row.sample(&mut self.rng)
        }));
        candidates.retain(|c| {
            feasible(
                &self.scale.action(&c.u, false),
                &obs.frames,
                g.config.clearance_m,
            )
        });
        if candidates.is_empty() {
            return Ok(None);
        }
        // Score each candidate by the value of the state it leads to: the current images with the
        // state vector moved to the candidate pose.
        let mut targets = Vec::with_capacity(candidates.len());
        let moved: Vec<ObsFeatures> = candidates
            .iter()
            .map(|c| {
                let a = clamp_action(self.scale.action(&c.u, false), &action_bounds(&self.scale))?;
                let pose = a.target_from(&obs.state.pose);
                targets.push(pose);
                let next = Pose::level(pose.position, pose.yaw);
                let ctx = EpisodeContext {
                    previous: self.scale.normalise(&a),
                    ..*context
                };
                let moved = ObsFeatures {
                    patches: features.patches.clone(),
                    state: openvln_nn::features::state_vector(&next, obs.step + 1, obs.hint, &ctx),
                };
                Ok(moved.without_clock())
            })
            .collect::<Result<_, PolicyError>>()?;
        let items: Vec<_> = moved.iter().map(|m| (m, ins)).collect();
        let f = g
            .encoder
            .net
            .backbone
            .forward(&Batch::new(&items, &g.encoder.device())?)?
            .features;
        let v = g.value.values(&f)?;
        self.weighed = targets
            .into_iter()
            .zip(&v)
            .map(|(waypoint, &value)| ScoredWaypoint { waypoint, value })
            .collect();
        let best = (0..v.len())
            .max_by(|&a, &b| v[a].total_cmp(&v[b]))
            .expect("non-empty");
        Ok(Some(candidates[best]))
    }
}

/// The depth images' check that a waypoint is not behind an obstacle: the ray toward it (in the
/// horizontal view that contains its bearing, or the down view when it descends steeply) must be
/// free for its length plus `clearance_m`.
pub fn feasible(action: &Action, frames: &[CameraFrame], clearance_m: f64) -> bool {
    let (f, l, u) = (action.forward, action.left, action.up);
    let horizontal = f.hypot(l);
    let length = (horizontal * horizontal + u * u).sqrt();
    if length < 0.5 {
        return true;
    }
    let (view, x, y, z) = if u < 0.0 && -u > horizontal {
        // Down camera: image right = body right (-left), image up = forward.
        (CameraView::Down, -l, -f, -u)
    } else {
        let bearing = l.atan2(f).to_degrees();
        match bearing {
            b if (-45.0..=45.0).contains(&b) => (CameraView::Front, -l, -u, f),
            b if (45.0..=135.0).contains(&b) => (CameraView::Left, f, -u, l),
            b if (-135.0..=-45.0).contains(&b) => (CameraView::Right, -f, -u, -l),
            _ => (CameraView::Rear, l, -u, -f),
        }
    };
    let Some(frame) = frames.iter().find(|fr| fr.view == view) else {
        return true;
    };
    if z <= 0.0 {
        return true;
    }
    // 90 degree field of view: normalised image coordinates are x/z, y/z in [-1, 1].
    let (nx, ny) = ((x / z).clamp(-1.0, 1.0), (y / z).clamp(-1.0, 1.0));
    let (w, h) = (frame.width as f64, frame.height as f64);
    let px = (((nx + 1.0) / 2.0 * w) as usize).min(frame.width as usize - 1);
    let py = (((ny + 1.0) / 2.0 * h) as usize).min(frame.height as usize - 1);
    frame.depth[py * frame.width as usize + px] as f64 > length + clearance_m
}

/// Acts with its distribution's mode (or a value-guided pick among candidates), not a sample, so
/// [`Policy::log_prob`] stays `None`.
impl Policy for LearnedPolicy {
    fn reset(&mut self, start: &EpisodeStart) {
        self.instruction = self.bank.get(&start.instruction).ok();
        // The odometry origin is set at the first observation: the pose the simulator actually
        // placed the UAV at (a take-off pad may lift it above the spec's start).
        self.context = None;
        self.rng = rand_chacha::ChaCha8Rng::seed_from_u64(start.seed);
    }

    fn act(&mut self, obs: &Observation) -> Result<Action, PolicyError> {
        self.try_act(obs)
            .map_err(|e| PolicyError(format!("learned policy at step {}: {e}", obs.step)))
    }

    fn candidates(&self) -> Vec<ScoredWaypoint> {
        self.weighed.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(depth: f32) -> Vec<CameraFrame> {
        CameraView::ALL
            .iter()
            .map(|&view| CameraFrame {
                view,
                width: 8,
                height: 8,
                rgb: vec![0; 192],
                depth: vec![depth; 64],
            })
            .collect()
    }

    #[test]
    fn feasibility_reads_the_depth_along_the_waypoint() {
        let open = frames(100.0);
        let wall = frames(6.0);
        let forward = Action::fly(8.0, 0.0, 0.0, 0.0);
        assert!(feasible(&forward, &open, 3.0));
        assert!(!feasible(&forward, &wall, 3.0));
        assert!(
            feasible(&Action::fly(2.0, 0.0, 0.0, 0.0), &wall, 3.0),
            "short hop before the wall"
        );
        let mut left_wall = open.clone();
        left_wall[1].depth = vec![4.0; 64];
        assert!(!feasible(&Action::fly(0.0, 6.0, 0.0, 0.0), &left_wall, 3.0));
        assert!(feasible(&forward, &left_wall, 3.0));
    }
}

#[cfg(test)]
mod stop_rule_tests {
    use super::*;
    use openvln_schemas::{AssistanceLevel, EpisodeStart};
    use openvln_world::config::SimConfig;
    use openvln_world::env::Env;

    #[test]
    fn a_sampled_stop_is_drawn_with_its_probability_and_the_episode_seed() {
        let sim = SimConfig::default();
        let spec = crate::synthetic::scripted_specs(&sim, 1).unwrap().remove(0);
        let bank = Arc::new(InstructionBank::hashed(&[spec.instruction.as_str()]));
        let scale = crate::samples::action_scale(&sim.episode);
        let model = PolicyModel::new(Default::default(), 3, &candle_core::Device::Cpu).unwrap();
        let obs = Env::new(sim)
            .unwrap()
            .reset(spec.clone(), AssistanceLevel::L1)
            .unwrap();
        let context = EpisodeContext {
            start: obs.state.pose,
            previous: [0.0; ACTION_DIM],
        };
        let features = observation_features(&obs, &context).unwrap();
        let ins = bank.get(&spec.instruction).unwrap();
        let p = policy_row(&model, &features, &ins)
            .unwrap()
            .0
            .stop_probability();
        assert!(
            (0.05..0.95).contains(&p),
            "an untrained head is undecided: {p}"
        );
        let mode = LearnedFactory::from_model("m", model.duplicate().unwrap(), bank.clone(), scale);
        let sample =
            LearnedFactory::from_model("m", model, bank, scale).with_stop_rule(StopRule::Sample);
        assert_eq!(sample.name(), "m+sampled-stop");
        let stops = |factory: &LearnedFactory, seeds: std::ops::Range<u64>| -> Vec<bool> {
            let mut policy = factory.make();
            seeds
                .map(|seed| {
                    policy.reset(&EpisodeStart::of(&spec, AssistanceLevel::L1, seed));
                    policy.act(&obs).unwrap().stop
                })
                .collect()
        };
        assert!(stops(&mode, 0..20).iter().all(|&s| s == (p > 0.5)));
        let drawn = stops(&sample, 0..400);
        let share = drawn.iter().filter(|&&s| s).count() as f64 / drawn.len() as f64;
        let sd = (p * (1.0 - p) / drawn.len() as f64).sqrt();
        assert!((share - p).abs() < 4.0 * sd, "{share} against p = {p}");
        assert_eq!(
            drawn,
            stops(&sample, 0..400),
            "the same seeds, the same draws"
        );
    }
}
