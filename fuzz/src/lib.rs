//! Helpers shared by the fuzz targets in `fuzz_targets/`.
//!
//! Every reader under test takes a path, so each target writes the input to a scratch file first:
//! one folder per target and process under [`std::env::temp_dir`] (`scripts/fuzz` points `TMPDIR`
//! at a folder it removes afterwards), overwritten on every input.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The scratch folder of `target` in this process (created on first use).
pub fn scratch_dir(target: &str) -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir =
            std::env::temp_dir().join(format!("openvln-fuzz-{target}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("the scratch folder can be created");
        dir
    })
}

/// Writes `bytes` to `name` in the scratch folder of `target` and returns its path.
pub fn scratch_file(target: &str, name: &str, bytes: &[u8]) -> PathBuf {
    let path = scratch_dir(target).join(name);
    std::fs::write(&path, bytes).expect("the scratch file can be written");
    path
}

/// Splits a config input into TOML text and environment overrides: leading lines of the form
/// `#! NAME=value` (TOML comments, so the text stays the same file) become `(NAME, value)`.
/// This lets one input exercise the file and the override path together.
pub fn env_header(text: &str) -> Vec<(String, String)> {
    text.lines()
        .map_while(|l| l.strip_prefix("#! "))
        .filter_map(|l| l.split_once('='))
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
}

/// With `OPENVLN_FUZZ_VERBOSE=1`, prints what the reader made of an input (to check seeds:
/// `OPENVLN_FUZZ_VERBOSE=1 fuzz/target/<triple>/release/<target> fuzz/seeds/<target>/*`).
pub fn report(what: impl FnOnce() -> String) {
    static VERBOSE: OnceLock<bool> = OnceLock::new();
    if *VERBOSE.get_or_init(|| std::env::var_os("OPENVLN_FUZZ_VERBOSE").is_some_and(|v| v == "1")) {
        eprintln!("openvln-fuzz: {}", what());
    }
}
