//! Adam with global gradient-norm clipping and a saveable state, and the finiteness checks every
//! training stage relies on.
//!
//! candle-nn's `AdamW` keeps its moments private (so training could not resume exactly) and has
//! no clipping; this is the textbook update (Kingma & Ba, bias-corrected), about thirty lines.
//! Every step refuses to write a non-finite value: a NaN or infinite gradient stops it before
//! anything changes, and so does a parameter or second moment the update would overflow.

use std::collections::HashMap;
use std::path::Path;

use candle_core::backprop::GradStore;
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::VarMap;
use serde::{Deserialize, Serialize};

use crate::{NnError, NonFiniteKind};

/// Adam's settings. `Adam::new` refuses values outside the ranges below; the training config
/// loader is stricter where noted (it requires `lr > 0`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdamConfig {
    /// Learning rate (default 1e-4, the paper's). Range (0, 1] in training configs; `Adam::new`
    /// accepts any finite lr >= 0 (0 is a frozen step, used by tests).
    pub lr: f64,
    /// First-moment decay (default 0.9). Range [0, 1).
    pub beta1: f64,
    /// Second-moment decay (default 0.999). Range [0, 1).
    pub beta2: f64,
    /// Denominator epsilon (default 1e-8). Range (0, 1].
    pub eps: f64,
    /// Clip the global gradient norm to this (default 0.5, CleanRL's PPO; 0 disables). Finite
    /// and >= 0.
    pub max_grad_norm: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            lr: 1e-4,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            max_grad_norm: 0.5,
        }
    }
}

impl AdamConfig {
    /// The settings outside their range, as `(field, value, what it must be)`. `strict` applies the
    /// training config's lr range (0, 1]; without it any finite lr >= 0 passes.
    pub fn problems(&self, strict: bool) -> Vec<(&'static str, f64, &'static str)> {
        let mut out = Vec::new();
        let lr_ok = if strict {
            self.lr > 0.0 && self.lr <= 1.0
        } else {
            self.lr.is_finite() && self.lr >= 0.0
        };
        if !lr_ok {
            out.push((
                "lr",
                self.lr,
                if strict {
                    "in (0, 1]"
                } else {
                    "finite and >= 0"
                },
            ));
        }
        for (name, v) in [("beta1", self.beta1), ("beta2", self.beta2)] {
            if !(0.0..1.0).contains(&v) {
                out.push((name, v, "in [0, 1)"));
            }
        }
        if !(self.eps > 0.0 && self.eps <= 1.0) {
            out.push(("eps", self.eps, "in (0, 1]"));
        }
        if !(self.max_grad_norm.is_finite() && self.max_grad_norm >= 0.0) {
            out.push((
                "max_grad_norm",
                self.max_grad_norm,
                "finite and >= 0 (0 disables clipping)",
            ));
        }
        out
    }
}

/// Whether every element of `t` is finite, by one reduction: `0 * x` is 0 for a finite `x` and
/// NaN for NaN and the infinities, so the sum is 0 exactly when all are finite.
pub fn all_finite(t: &Tensor) -> Result<bool, NnError> {
    Ok((t * 0.0)?
        .sum_all()?
        .to_dtype(DType::F64)?
        .to_scalar::<f64>()?
        == 0.0)
}

/// Fails with [`NnError::NonFinite`] naming `kind` and `name` unless `t` is all finite.
pub fn check_finite(kind: NonFiniteKind, name: &str, t: &Tensor) -> Result<(), NnError> {
    if all_finite(t)? {
        return Ok(());
    }
    let values = t.flatten_all()?.to_dtype(DType::F64)?.to_vec1::<f64>()?;
    let nan = values.iter().filter(|v| v.is_nan()).count();
    let inf = values.iter().filter(|v| v.is_infinite()).count();
    Err(NnError::NonFinite {
        kind,
        tensor: name.into(),
        detail: format!("{nan} NaN and {inf} infinite of {} values", values.len()),
    })
}

/// Fails with [`NnError::NonFinite`] unless the scalar `loss` is finite; returns its value.
pub fn check_loss(name: &str, loss: &Tensor) -> Result<f64, NnError> {
    let value = loss.to_dtype(DType::F64)?.to_scalar::<f64>()?;
    if value.is_finite() {
        Ok(value)
    } else {
        Err(NnError::NonFinite {
            kind: NonFiniteKind::Loss,
            tensor: name.into(),
            detail: format!("{value}"),
        })
    }
}

/// Every variable of `varmap` in name order.
pub fn sorted_vars(varmap: &VarMap) -> Vec<(String, Var)> {
    let mut vars: Vec<(String, Var)> = varmap
        .data()
        .lock()
        .expect("varmap lock")
        .iter()
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    vars
}

pub struct Adam {
    pub config: AdamConfig,
    vars: Vec<(String, Var)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    step: u64,
}

impl Adam {
    /// Optimises every variable of `varmap` (in name order, so the state file is stable).
    /// Refuses a config outside the ranges documented on [`AdamConfig`].
    pub fn new(varmap: &VarMap, config: AdamConfig) -> Result<Self, NnError> {
        if let Some((name, value, range)) = config.problems(false).first() {
            return Err(NnError::Input(format!(
                "Adam {name} = {value:?} must be {range}"
            )));
        }
        let vars = sorted_vars(varmap);
        let m = vars
            .iter()
            .map(|(_, v)| v.as_tensor().zeros_like())
            .collect::<Result<Vec<_>, _>>()?;
        let v = m.clone();
        Ok(Self {
            config,
            vars,
            m,
            v,
            step: 0,
        })
    }

    pub fn steps(&self) -> u64 {
        self.step
    }

    /// Backpropagates the scalar `loss` (called `name` in errors) and takes one [`Adam::step`].
    /// A non-finite loss is an error before anything is computed. Returns the loss's value and
    /// the gradient norm before clipping.
    pub fn minimise(&mut self, loss: &Tensor, name: &str) -> Result<(f64, f64), NnError> {
        let value = check_loss(name, loss)?;
        Ok((value, self.step(&loss.backward()?)?))
    }

    /// The global norm of the gradient of the scalar `loss` over the optimised variables,
    /// without a step: a diagnostic (e.g. one loss term's share of a combined loss).
    pub fn grad_norm_of(&self, loss: &Tensor) -> Result<f64, NnError> {
        let grads = loss.backward()?;
        self.grad_norm(&self.grads(&grads))
    }

    fn grads<'g>(&self, grads: &'g GradStore) -> Vec<Option<&'g Tensor>> {
        self.vars
            .iter()
            .map(|(_, v)| grads.get(v.as_tensor()))
            .collect()
    }

    /// The global norm of `gs` (one per variable); an error names a non-finite gradient.
    fn grad_norm(&self, gs: &[Option<&Tensor>]) -> Result<f64, NnError> {
        let mut sq = 0f64;
        for ((name, _), g) in self.vars.iter().zip(gs) {
            let Some(g) = g else { continue };
            // In f64, so only a NaN or infinite element (never an overflowing square) is non-finite.
            let s = g
                .to_dtype(DType::F64)?
                .sqr()?
                .sum_all()?
                .to_scalar::<f64>()?;
            if !s.is_finite() {
                check_finite(NonFiniteKind::Gradient, name, g)?;
            }
            sq += s;
        }
        Ok(sq.sqrt())
    }

    /// One update from `grads`. Returns the global gradient norm before clipping.
    ///
    /// Nothing changes (parameters, moments, step count) when a gradient is not finite, or when
    /// the update would make a parameter or a second moment non-finite: the error names it.
    pub fn step(&mut self, grads: &GradStore) -> Result<f64, NnError> {
        let c = self.config;
        let gs = self.grads(grads);
        let norm = self.grad_norm(&gs)?;
        let scale = if c.max_grad_norm > 0.0 && norm > c.max_grad_norm {
            c.max_grad_norm / (norm + 1e-6)
        } else {
            1.0
        };
        let t = (self.step + 1) as i32;
        let (bc1, bc2) = (1.0 - c.beta1.powi(t), 1.0 - c.beta2.powi(t));
        let mut updates = Vec::new();
        for (i, g) in gs.into_iter().enumerate() {
            let Some(g) = g else { continue };
            let (name, var) = &self.vars[i];
            // candle leaves a variable's summed gradient attached to the graph that made it (a
            // product with another variable, a max mask); the moments built from it would then
            // hold every earlier step's tensors, a chain that grows with each step.
            let g = (g.detach() * scale)?;
            let m = ((&self.m[i] * c.beta1)? + (&g * (1.0 - c.beta1))?)?;
            let v = ((&self.v[i] * c.beta2)? + (g.sqr()? * (1.0 - c.beta2))?)?;
            check_finite(NonFiniteKind::OptimizerState, &format!("v.{name}"), &v)?;
            let update = (&m / bc1)?.div(&((&v / bc2)?.sqrt()? + c.eps)?)?;
            let next = (var.as_tensor() - (update * c.lr)?)?;
            check_finite(NonFiniteKind::UpdatedParameter, name, &next)?;
            updates.push((i, m, v, next));
        }
        for (i, m, v, next) in updates {
            self.vars[i].1.set(&next)?;
            self.m[i] = m;
            self.v[i] = v;
        }
        self.step += 1;
        Ok(norm)
    }

    /// Fails unless both moments of every parameter are finite.
    pub fn check_state(&self) -> Result<(), NnError> {
        for (i, (name, _)) in self.vars.iter().enumerate() {
            check_finite(
                NonFiniteKind::OptimizerState,
                &format!("m.{name}"),
                &self.m[i],
            )?;
            check_finite(
                NonFiniteKind::OptimizerState,
                &format!("v.{name}"),
                &self.v[i],
            )?;
        }
        Ok(())
    }

    /// Saves the moments (and the step count under the key `step`); refuses non-finite ones.
    pub fn save(&self, path: &Path) -> Result<(), NnError> {
        self.check_state()?;
        let mut map: HashMap<String, Tensor> = HashMap::new();
        for (i, (name, _)) in self.vars.iter().enumerate() {
            map.insert(format!("m.{name}"), self.m[i].clone());
            map.insert(format!("v.{name}"), self.v[i].clone());
        }
        map.insert(
            "step".into(),
            Tensor::new(&[self.step as f64], &Device::Cpu)?,
        );
        candle_core::safetensors::save(&map, path)?;
        Ok(())
    }

    pub fn load(&mut self, path: &Path) -> Result<(), NnError> {
        let device = self
            .vars
            .first()
            .map(|(_, v)| v.device().clone())
            .unwrap_or(Device::Cpu);
        let map = candle_core::safetensors::load(path, &device)?;
        let get = |k: &str| {
            map.get(k).cloned().ok_or_else(|| NnError::Sidecar {
                path: path.display().to_string(),
                message: format!("optimizer state lacks {k}"),
            })
        };
        for (i, (name, _)) in self.vars.iter().enumerate() {
            self.m[i] = get(&format!("m.{name}"))?;
            self.v[i] = get(&format!("v.{name}"))?;
        }
        self.step = get("step")?.to_vec1::<f64>()?[0] as u64;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::DType;
    use candle_nn::{Init, VarBuilder};

    fn quadratic() -> (VarMap, Tensor) {
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
        let w = vb.get_with_hints(2, "w", Init::Const(3.0)).unwrap();
        (vm, w)
    }

    #[test]
    fn moments_do_not_hold_the_graph_of_earlier_steps() {
        // w * w: the gradient 2w is a product with the variable itself, so candle hands it out
        // attached to a graph.
        let (vm, w) = quadratic();
        let mut adam = Adam::new(&vm, AdamConfig::default()).unwrap();
        for _ in 0..3 {
            let loss = w.mul(&w).unwrap().sum_all().unwrap();
            let grads = loss.backward().unwrap();
            assert!(
                grads.get(&w).unwrap().track_op(),
                "the premise: an attached gradient"
            );
            adam.step(&grads).unwrap();
        }
        assert!(!adam.m[0].track_op() && !adam.v[0].track_op());
    }

    #[test]
    fn first_step_moves_by_lr_and_clipping_bounds_the_gradient() {
        let (vm, w) = quadratic();
        let mut adam = Adam::new(
            &vm,
            AdamConfig {
                lr: 0.1,
                max_grad_norm: 1.0,
                ..Default::default()
            },
        )
        .unwrap();
        let grads = w.sqr().unwrap().sum_all().unwrap().backward().unwrap();
        let norm = adam.step(&grads).unwrap();
        assert!(
            (norm - (2.0f64 * 36.0).sqrt()).abs() < 1e-4,
            "norm of (6, 6)"
        );
        // Bias-corrected Adam's first step is lr * sign(g), whatever the clipping scale.
        let w1 = vm.all_vars()[0].as_tensor().to_vec1::<f32>().unwrap();
        assert!(w1.iter().all(|x| (x - 2.9).abs() < 1e-5), "{w1:?}");
    }

    #[test]
    fn state_round_trips_so_training_resumes_exactly() {
        let dir = std::env::temp_dir().join(format!("openvln-adam-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let run = |resume: bool| {
            let (vm, w) = quadratic();
            let mut adam = Adam::new(
                &vm,
                AdamConfig {
                    lr: 0.05,
                    ..Default::default()
                },
            )
            .unwrap();
            for k in 0..6 {
                if resume && k == 3 {
                    adam.save(&dir.join("opt.safetensors")).unwrap();
                    vm.save(dir.join("w.safetensors")).unwrap();
                    let (mut vm2, w2) = quadratic();
                    vm2.load(dir.join("w.safetensors")).unwrap();
                    let mut adam2 = Adam::new(
                        &vm2,
                        AdamConfig {
                            lr: 0.05,
                            ..Default::default()
                        },
                    )
                    .unwrap();
                    adam2.load(&dir.join("opt.safetensors")).unwrap();
                    assert_eq!(adam2.steps(), 3);
                    for _ in 3..6 {
                        adam2
                            .step(&w2.sqr().unwrap().sum_all().unwrap().backward().unwrap())
                            .unwrap();
                    }
                    return vm2.all_vars()[0].as_tensor().to_vec1::<f32>().unwrap();
                }
                adam.step(&w.sqr().unwrap().sum_all().unwrap().backward().unwrap())
                    .unwrap();
            }
            vm.all_vars()[0].as_tensor().to_vec1::<f32>().unwrap()
        };
        assert_eq!(run(false), run(true));
    }

    #[test]
    fn a_non_finite_gradient_stops_before_the_parameters_change() {
        let (vm, w) = quadratic();
        let mut adam = Adam::new(
            &vm,
            AdamConfig {
                lr: 0.1,
                ..Default::default()
            },
        )
        .unwrap();
        // d/dw sqrt(w - 3) at w = 3 is infinite.
        let grads = (&w - 3.0)
            .unwrap()
            .sqrt()
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let err = adam.step(&grads).unwrap_err().to_string();
        assert!(err.contains("gradient") && err.contains("`w`"), "{err}");
        assert_eq!(
            vm.all_vars()[0].as_tensor().to_vec1::<f32>().unwrap(),
            [3.0, 3.0],
            "untouched"
        );
        assert_eq!(adam.steps(), 0);
    }

    #[test]
    fn a_step_that_overflows_a_parameter_is_refused() {
        let (vm, w) = quadratic();
        // A constant gradient: every step adds about lr, so w overflows f32 after a few steps.
        let mut adam = Adam::new(
            &vm,
            AdamConfig {
                lr: 1e38,
                ..Default::default()
            },
        )
        .unwrap();
        let grads = w.neg().unwrap().sum_all().unwrap().backward().unwrap();
        let mut last = Ok(0.0);
        for _ in 0..20 {
            last = adam.step(&grads);
            if last.is_err() {
                break;
            }
        }
        let err = last.unwrap_err().to_string();
        assert!(
            err.contains("parameter `w`") && err.contains("not finite"),
            "{err}"
        );
        assert!(
            vm.all_vars()[0]
                .as_tensor()
                .to_vec1::<f32>()
                .unwrap()
                .iter()
                .all(|x| x.is_finite()),
            "never set"
        );
    }

    #[test]
    fn minimise_names_a_non_finite_loss() {
        let (vm, w) = quadratic();
        let mut adam = Adam::new(&vm, AdamConfig::default()).unwrap();
        let loss = (w.sum_all().unwrap() * f64::NAN).unwrap();
        let err = adam.minimise(&loss, "toy loss").unwrap_err().to_string();
        assert!(
            err.contains("loss `toy loss`") && err.contains("NaN"),
            "{err}"
        );
        assert!(
            adam.minimise(&w.sqr().unwrap().sum_all().unwrap(), "toy loss")
                .is_ok()
        );
        assert_eq!(adam.steps(), 1);
    }

    #[test]
    fn new_refuses_an_unusable_config() {
        let (vm, _) = quadratic();
        for bad in [
            AdamConfig {
                lr: f64::INFINITY,
                ..Default::default()
            },
            AdamConfig {
                lr: f64::NAN,
                ..Default::default()
            },
            AdamConfig {
                lr: -1.0,
                ..Default::default()
            },
            AdamConfig {
                beta1: 1.0,
                ..Default::default()
            },
            AdamConfig {
                beta2: -0.1,
                ..Default::default()
            },
            AdamConfig {
                eps: 0.0,
                ..Default::default()
            },
            AdamConfig {
                max_grad_norm: f64::NAN,
                ..Default::default()
            },
        ] {
            assert!(Adam::new(&vm, bad).is_err(), "{bad:?}");
        }
    }
}
