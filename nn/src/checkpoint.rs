//! Checkpoints: a directory with `model.safetensors` (the weights), `model.json` (the sidecar:
//! kind, format version, training step, architecture config, free-form training info) and, when
//! training can resume, `optimizer.safetensors`.

use std::collections::BTreeMap;
use std::path::Path;

use candle_nn::VarMap;
use serde::{Deserialize, Serialize};

use crate::optim::{Adam, check_finite, sorted_vars};
use crate::{NnError, NonFiniteKind};

pub const FORMAT_VERSION: u32 = 1;
pub const WEIGHTS: &str = "model.safetensors";
pub const SIDECAR: &str = "model.json";
pub const OPTIMIZER: &str = "optimizer.safetensors";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sidecar {
    /// "policy", "value" or "cma".
    pub kind: String,
    pub version: u32,
    /// Optimiser steps taken so far.
    pub step: u64,
    /// The model's architecture config.
    pub config: serde_json::Value,
    /// Anything else worth keeping (training stage, seed, data, reference checkpoint).
    #[serde(default)]
    pub info: serde_json::Value,
}

impl Sidecar {
    pub fn new(kind: &str, step: u64, config: &impl Serialize, info: serde_json::Value) -> Self {
        Self {
            kind: kind.into(),
            version: FORMAT_VERSION,
            step,
            config: serde_json::to_value(config).expect("configs serialise"),
            info,
        }
    }

    pub fn config<T: serde::de::DeserializeOwned>(&self, dir: &Path) -> Result<T, NnError> {
        serde_json::from_value(self.config.clone()).map_err(|e| NnError::Sidecar {
            path: dir.join(SIDECAR).display().to_string(),
            message: e.to_string(),
        })
    }
}

/// Writes weights, sidecar and (optionally) optimizer state into `dir`, creating it. Refuses,
/// before writing anything, when a weight or an optimizer moment is not finite (the error names
/// the tensor).
pub fn save(
    dir: &Path,
    varmap: &VarMap,
    sidecar: &Sidecar,
    optimizer: Option<&Adam>,
) -> Result<(), NnError> {
    for (name, var) in sorted_vars(varmap) {
        check_finite(NonFiniteKind::Parameter, &name, var.as_tensor())?;
    }
    if let Some(opt) = optimizer {
        opt.check_state()?;
    }
    std::fs::create_dir_all(dir).map_err(NnError::io(dir))?;
    varmap.save(dir.join(WEIGHTS))?;
    if let Some(opt) = optimizer {
        opt.save(&dir.join(OPTIMIZER))?;
    }
    let path = dir.join(SIDECAR);
    std::fs::write(
        &path,
        serde_json::to_string_pretty(sidecar).expect("sidecar serialises"),
    )
    .map_err(NnError::io(&path))?;
    Ok(())
}

/// Reads the sidecar of the checkpoint in `dir` and checks its kind and version.
pub fn read_sidecar(dir: &Path, expected_kind: &str) -> Result<Sidecar, NnError> {
    let path = dir.join(SIDECAR);
    let text = std::fs::read_to_string(&path).map_err(NnError::io(&path))?;
    let s: Sidecar = serde_json::from_str(&text).map_err(|e| NnError::Sidecar {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    if s.version != FORMAT_VERSION {
        return Err(NnError::Sidecar {
            path: path.display().to_string(),
            message: format!(
                "format version {} (this build reads {FORMAT_VERSION})",
                s.version
            ),
        });
    }
    if s.kind != expected_kind {
        return Err(NnError::WrongKind {
            path: dir.display().to_string(),
            found: s.kind,
            expected: expected_kind.into(),
        });
    }
    Ok(s)
}

/// The weights of `varmap` as safetensors bytes, what a trainer publishes on the bus. Refuses a
/// non-finite weight (naming it).
pub fn weights_bytes(varmap: &VarMap) -> Result<Vec<u8>, NnError> {
    let vars = sorted_vars(varmap);
    for (name, var) in &vars {
        check_finite(NonFiniteKind::Parameter, name, var.as_tensor())?;
    }
    let tensors: Vec<(String, candle_core::Tensor)> = vars
        .iter()
        .map(|(n, v)| (n.clone(), v.as_tensor().clone()))
        .collect();
    safetensors::serialize(tensors.iter().map(|(n, t)| (n.as_str(), t)), None)
        .map_err(|e| NnError::Input(format!("serialising weights: {e}")))
}

/// Sets every variable of `varmap` from safetensors `bytes` (from [`weights_bytes`]). The bytes
/// must hold exactly the varmap's variables with their shapes and only finite values; otherwise
/// nothing is changed and the error says what differs (`what` names the source in it).
pub fn load_weights_bytes(bytes: &[u8], varmap: &VarMap, what: &str) -> Result<(), NnError> {
    let bad = |message: String| NnError::Weights {
        what: what.to_string(),
        message,
    };
    let vars = sorted_vars(varmap);
    let device = vars
        .first()
        .map(|(_, v)| v.device().clone())
        .unwrap_or(candle_core::Device::Cpu);
    let map = candle_core::safetensors::load_buffer(bytes, &device)
        .map_err(|e| bad(format!("not safetensors: {e}")))?;
    if map.len() != vars.len() {
        return Err(bad(format!(
            "{} tensors, this model has {}",
            map.len(),
            vars.len()
        )));
    }
    for (name, var) in &vars {
        let t = map
            .get(name)
            .ok_or_else(|| bad(format!("no tensor {name}")))?;
        if t.dims() != var.as_tensor().dims() || t.dtype() != var.as_tensor().dtype() {
            return Err(bad(format!(
                "tensor {name} is {:?} {:?}, this model's is {:?} {:?}",
                t.dtype(),
                t.dims(),
                var.as_tensor().dtype(),
                var.as_tensor().dims()
            )));
        }
        check_finite(NonFiniteKind::Parameter, name, t)?;
    }
    for (name, var) in &vars {
        var.set(&map[name])?;
    }
    Ok(())
}

/// Loads weights into a varmap whose variables were created by building the model from the
/// sidecar's config.
pub fn load_weights(dir: &Path, varmap: &mut VarMap) -> Result<(), NnError> {
    let path = dir.join(WEIGHTS);
    if !path.exists() {
        return Err(NnError::Io {
            path: path.display().to_string(),
            source: std::io::ErrorKind::NotFound.into(),
        });
    }
    varmap.load(&path)?;
    Ok(())
}

/// The files a model is loaded from (weights and sidecar, not the optimizer state), by name: a
/// checkpoint as it travels to a service on another host.
pub fn files(dir: &Path) -> Result<BTreeMap<String, Vec<u8>>, NnError> {
    [WEIGHTS, SIDECAR]
        .into_iter()
        .map(|name| {
            let path = dir.join(name);
            Ok((
                name.to_string(),
                std::fs::read(&path).map_err(NnError::io(&path))?,
            ))
        })
        .collect()
}

/// Writes checkpoint `files` (as [`files`] gives them; `what` names their source in errors) into
/// `dir`, replacing what it held. Only the weights and the sidecar are admitted, so a name from
/// the network never reaches outside `dir`, and the sidecar must parse; the files go into
/// `dir.tmp` first and are renamed into place, so `dir` never holds half a checkpoint.
pub fn write_files<B: AsRef<[u8]>>(
    dir: &Path,
    files: &BTreeMap<String, B>,
    what: &str,
) -> Result<(), NnError> {
    let bad = |message: String| NnError::Weights {
        what: what.to_string(),
        message,
    };
    if let Some(other) = files
        .keys()
        .find(|n| ![WEIGHTS, SIDECAR].contains(&n.as_str()))
    {
        return Err(bad(format!(
            "a file named {other:?} (a checkpoint holds {WEIGHTS} and {SIDECAR})"
        )));
    }
    for name in [WEIGHTS, SIDECAR] {
        if !files.contains_key(name) {
            return Err(bad(format!("no {name}")));
        }
    }
    serde_json::from_slice::<Sidecar>(files[SIDECAR].as_ref())
        .map_err(|e| bad(format!("{SIDECAR} does not parse: {e}")))?;
    let mut tmp = dir.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(NnError::io(&tmp))?;
    for (name, bytes) in files {
        let path = tmp.join(name);
        std::fs::write(&path, bytes).map_err(NnError::io(&path))?;
    }
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(NnError::io(dir))?;
    }
    std::fs::rename(&tmp, dir).map_err(NnError::io(dir))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::Batch;
    use crate::policy::{PolicyConfig, PolicyNet};
    use crate::testing::batch;
    use candle_core::{DType, Device, Tensor};
    use candle_nn::VarBuilder;

    fn policy() -> (VarMap, PolicyNet) {
        let vm = VarMap::new();
        let net = PolicyNet::new(
            &PolicyConfig::default(),
            VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu),
        )
        .unwrap();
        (vm, net)
    }

    #[test]
    fn weights_round_trip_through_bytes_and_other_shapes_are_refused() {
        let (vm, _) = policy();
        let bytes = weights_bytes(&vm).unwrap();
        let (other, _) = policy();
        load_weights_bytes(&bytes, &other, "test").unwrap();
        for ((_, a), (_, b)) in sorted_vars(&vm).iter().zip(sorted_vars(&other).iter()) {
            let (a, b) = (
                a.as_tensor().flatten_all().unwrap(),
                b.as_tensor().flatten_all().unwrap(),
            );
            assert_eq!(a.to_vec1::<f32>().unwrap(), b.to_vec1::<f32>().unwrap());
        }
        let small = VarMap::new();
        let _ = PolicyNet::new(
            &PolicyConfig {
                backbone: crate::backbone::BackboneConfig {
                    dim: 32,
                    text_layer: false,
                },
                ..Default::default()
            },
            VarBuilder::from_varmap(&small, DType::F32, &Device::Cpu),
        )
        .unwrap();
        let e = load_weights_bytes(&bytes, &small, "weights v3")
            .unwrap_err()
            .to_string();
        assert!(e.contains("weights v3") && e.contains("this model"), "{e}");
        assert!(load_weights_bytes(&bytes[..bytes.len() / 2], &small, "cut").is_err());
    }

    fn out(net: &PolicyNet, b: &Batch) -> Vec<f32> {
        net.forward(b)
            .unwrap()
            .dist
            .mean
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap()
    }

    #[test]
    fn policy_round_trips() {
        let dir = std::env::temp_dir().join(format!("openvln-ckpt-{}", std::process::id()));
        let (vm, net) = policy();
        let side = Sidecar::new(
            "policy",
            7,
            &PolicyConfig::default(),
            serde_json::json!({"stage": "sft"}),
        );
        save(&dir, &vm, &side, None).unwrap();
        let read = read_sidecar(&dir, "policy").unwrap();
        assert_eq!(read, side);
        let config: PolicyConfig = read.config(&dir).unwrap();
        let (mut vm2, net2) = policy();
        let b = batch(3, 9);
        assert_ne!(out(&net, &b), out(&net2, &b), "fresh weights differ");
        load_weights(&dir, &mut vm2).unwrap();
        assert_eq!(config, PolicyConfig::default());
        assert_eq!(out(&net, &b), out(&net2, &b));
        let err = read_sidecar(&dir, "value").unwrap_err().to_string();
        assert!(
            err.contains("holds a policy model, expected value"),
            "{err}"
        );
        let missing = read_sidecar(&dir.join("nope"), "policy")
            .unwrap_err()
            .to_string();
        assert!(missing.contains("model.json"), "{missing}");
    }

    #[test]
    fn checkpoint_files_travel_whole_and_bad_ones_are_refused() {
        let root = std::env::temp_dir().join(format!("openvln-ckpt-files-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let (src, dst) = (root.join("src"), root.join("dst"));
        let (vm, net) = policy();
        let side = Sidecar::new("policy", 3, &PolicyConfig::default(), serde_json::json!({}));
        save(&src, &vm, &side, None).unwrap();
        let files = files(&src).unwrap();
        assert_eq!(files.keys().collect::<Vec<_>>(), [SIDECAR, WEIGHTS]);
        std::fs::create_dir_all(&dst).unwrap();
        std::fs::write(dst.join("stale"), b"x").unwrap();
        write_files(&dst, &files, "run r").unwrap();
        assert!(!dst.join("stale").exists(), "the old directory is replaced");
        assert_eq!(read_sidecar(&dst, "policy").unwrap(), side);
        let (mut vm2, net2) = policy();
        load_weights(&dst, &mut vm2).unwrap();
        let b = batch(2, 5);
        assert_eq!(out(&net, &b), out(&net2, &b));

        let mut escape = files.clone();
        escape.insert("../evil".into(), b"x".to_vec());
        let mut no_weights = files.clone();
        no_weights.remove(WEIGHTS);
        let mut garbled = files.clone();
        garbled.insert(SIDECAR.into(), b"{not json".to_vec());
        for (bad, says) in [
            (escape, "\"../evil\""),
            (no_weights, "no model.safetensors"),
            (garbled, "does not parse"),
        ] {
            let e = write_files(&dst, &bad, "run r").unwrap_err().to_string();
            assert!(e.contains("run r") && e.contains(says), "{e}");
        }
        assert!(!root.join("evil").exists());
        assert_eq!(
            read_sidecar(&dst, "policy").unwrap(),
            side,
            "still the good one"
        );
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn save_refuses_non_finite_weights_and_writes_nothing() {
        let dir = std::env::temp_dir().join(format!("openvln-ckpt-nan-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let (vm, _net) = policy();
        let bad = vm.data().lock().unwrap()["log_std"].clone();
        bad.set(&Tensor::new(&[0f32, f32::NAN, 0.0, 0.0], &Device::Cpu).unwrap())
            .unwrap();
        let side = Sidecar::new("policy", 1, &PolicyConfig::default(), serde_json::json!({}));
        let err = save(&dir, &vm, &side, None).unwrap_err().to_string();
        assert!(
            err.contains("log_std") && err.contains("not finite"),
            "{err}"
        );
        assert!(
            !dir.join(WEIGHTS).exists() && !dir.join(SIDECAR).exists(),
            "nothing written"
        );
    }
}
