//! Adam with global gradient-norm clipping and a saveable state.
//!
//! candle-nn's `AdamW` keeps its moments private (so training could not resume exactly) and has
//! no clipping; this is the textbook update (Kingma & Ba, bias-corrected), about thirty lines.

use std::collections::HashMap;
use std::path::Path;

use candle_core::backprop::GradStore;
use candle_core::{Device, Tensor, Var};
use candle_nn::VarMap;
use serde::{Deserialize, Serialize};

use crate::NnError;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdamConfig {
    /// Learning rate (default 1e-4, the paper's).
    pub lr: f64,
    /// First-moment decay (default 0.9).
    pub beta1: f64,
    /// Second-moment decay (default 0.999).
    pub beta2: f64,
    /// Denominator epsilon (default 1e-8).
    pub eps: f64,
    /// Clip the global gradient norm to this (default 0.5, CleanRL's PPO; 0 disables).
    pub max_grad_norm: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self { lr: 1e-4, beta1: 0.9, beta2: 0.999, eps: 1e-8, max_grad_norm: 0.5 }
    }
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
    pub fn new(varmap: &VarMap, config: AdamConfig) -> Result<Self, NnError> {
        let mut vars: Vec<(String, Var)> = varmap.data().lock().expect("varmap lock").iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        let m = vars.iter().map(|(_, v)| v.as_tensor().zeros_like()).collect::<Result<Vec<_>, _>>()?;
        let v = m.clone();
        Ok(Self { config, vars, m, v, step: 0 })
    }

    pub fn steps(&self) -> u64 {
        self.step
    }

    /// One update from `grads`. Returns the global gradient norm before clipping.
    pub fn step(&mut self, grads: &GradStore) -> Result<f64, NnError> {
        let c = self.config;
        let gs: Vec<Option<&Tensor>> = self.vars.iter().map(|(_, v)| grads.get(v.as_tensor())).collect();
        let mut sq = 0f64;
        for g in gs.iter().flatten() {
            sq += g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
        }
        let norm = sq.sqrt();
        let scale = if c.max_grad_norm > 0.0 && norm > c.max_grad_norm { c.max_grad_norm / (norm + 1e-6) } else { 1.0 };
        self.step += 1;
        let t = self.step as i32;
        let (bc1, bc2) = (1.0 - c.beta1.powi(t), 1.0 - c.beta2.powi(t));
        for (i, g) in gs.into_iter().enumerate() {
            let Some(g) = g else { continue };
            let g = (g * scale)?;
            self.m[i] = ((&self.m[i] * c.beta1)? + (&g * (1.0 - c.beta1))?)?;
            self.v[i] = ((&self.v[i] * c.beta2)? + (g.sqr()? * (1.0 - c.beta2))?)?;
            let update = (&self.m[i] / bc1)?.div(&((&self.v[i] / bc2)?.sqrt()? + c.eps)?)?;
            let var = &self.vars[i].1;
            var.set(&(var.as_tensor() - (update * c.lr)?)?)?;
        }
        Ok(norm)
    }

    /// Saves the moments (and the step count under the key `step`).
    pub fn save(&self, path: &Path) -> Result<(), NnError> {
        let mut map: HashMap<String, Tensor> = HashMap::new();
        for (i, (name, _)) in self.vars.iter().enumerate() {
            map.insert(format!("m.{name}"), self.m[i].clone());
            map.insert(format!("v.{name}"), self.v[i].clone());
        }
        map.insert("step".into(), Tensor::new(&[self.step as f64], &Device::Cpu)?);
        candle_core::safetensors::save(&map, path)?;
        Ok(())
    }

    pub fn load(&mut self, path: &Path) -> Result<(), NnError> {
        let device = self.vars.first().map(|(_, v)| v.device().clone()).unwrap_or(Device::Cpu);
        let map = candle_core::safetensors::load(path, &device)?;
        let get = |k: &str| {
            map.get(k).cloned().ok_or_else(|| NnError::Sidecar { path: path.display().to_string(), message: format!("optimizer state lacks {k}") })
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
    fn first_step_moves_by_lr_and_clipping_bounds_the_gradient() {
        let (vm, w) = quadratic();
        let mut adam = Adam::new(&vm, AdamConfig { lr: 0.1, max_grad_norm: 1.0, ..Default::default() }).unwrap();
        let grads = w.sqr().unwrap().sum_all().unwrap().backward().unwrap();
        let norm = adam.step(&grads).unwrap();
        assert!((norm - (2.0f64 * 36.0).sqrt()).abs() < 1e-4, "norm of (6, 6)");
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
            let mut adam = Adam::new(&vm, AdamConfig { lr: 0.05, ..Default::default() }).unwrap();
            for k in 0..6 {
                if resume && k == 3 {
                    adam.save(&dir.join("opt.safetensors")).unwrap();
                    vm.save(dir.join("w.safetensors")).unwrap();
                    let (mut vm2, w2) = quadratic();
                    vm2.load(dir.join("w.safetensors")).unwrap();
                    let mut adam2 = Adam::new(&vm2, AdamConfig { lr: 0.05, ..Default::default() }).unwrap();
                    adam2.load(&dir.join("opt.safetensors")).unwrap();
                    assert_eq!(adam2.steps(), 3);
                    for _ in 3..6 {
                        adam2.step(&w2.sqr().unwrap().sum_all().unwrap().backward().unwrap()).unwrap();
                    }
                    return vm2.all_vars()[0].as_tensor().to_vec1::<f32>().unwrap();
                }
                adam.step(&w.sqr().unwrap().sum_all().unwrap().backward().unwrap()).unwrap();
            }
            vm.all_vars()[0].as_tensor().to_vec1::<f32>().unwrap()
        };
        assert_eq!(run(false), run(true));
    }
}
