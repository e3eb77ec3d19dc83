//! Output locations checked against the inputs of the same command, before any work: an output
//! that is an input, or a folder holding one, would overwrite or delete it (`eval --out` onto the
//! dataset replaces its summary; `dataset generate --out` over a folder holding its config
//! deletes the config).

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};

/// `path` made absolute and resolved as far as it exists (an output need not exist yet).
fn resolved(path: &Path) -> PathBuf {
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let mut existing = absolute.as_path();
    let mut rest = Vec::new();
    loop {
        if let Ok(c) = existing.canonicalize() {
            return rest
                .iter()
                .rev()
                .fold(c, |p, r: &&std::ffi::OsStr| p.join(r));
        }
        match (existing.parent(), existing.file_name()) {
            (Some(parent), Some(name)) => {
                rest.push(name);
                existing = parent;
            }
            _ => return absolute,
        }
    }
}

/// Refuses `output` (`what` names its flag) when it equals one of `inputs` or contains one.
pub fn refuse_overlap(what: &str, output: &Path, inputs: &[(&str, &Path)]) -> Result<()> {
    let out = resolved(output);
    for (name, input) in inputs {
        let input_path = resolved(input);
        if input_path == out {
            bail!(
                "{what} {} is the same path as {name} {}; choose another output",
                output.display(),
                input.display()
            );
        }
        if input_path.starts_with(&out) {
            bail!(
                "{what} {} contains {name} {}, which writing it would overwrite; choose another output",
                output.display(),
                input.display()
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_output_onto_or_around_an_input_is_refused() {
        let d = std::env::temp_dir().join(format!("openvln-paths-{}", std::process::id()));
        std::fs::create_dir_all(d.join("data")).unwrap();
        let data = d.join("data");
        assert!(refuse_overlap("--out", &data, &[("--data", &data)]).is_err());
        assert!(refuse_overlap("--out", &d.join("data/../data"), &[("--data", &data)]).is_err());
        assert!(
            refuse_overlap("--out", &d, &[("--data", &data)])
                .unwrap_err()
                .to_string()
                .contains("contains")
        );
        assert!(
            refuse_overlap(
                "--json",
                &data.join("a.jsonl"),
                &[("--episodes", &data.join("./a.jsonl"))]
            )
            .is_err()
        );
        refuse_overlap("--out", &d.join("eval"), &[("--data", &data)]).unwrap();
        refuse_overlap(
            "--out",
            &data.join("new/deeper"),
            &[("--data", &data.join("x.jsonl"))],
        )
        .unwrap();
    }
}
