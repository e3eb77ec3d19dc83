//! `TrainConfig::load_with_env` on arbitrary UTF-8 TOML (leading `#! OPENVLN_TRAIN__...=value`
//! lines are also passed as environment overrides, see `openvln_fuzz::env_header`): never panics,
//! and a config it returns has every setting in its range (`TrainConfig::check` finds nothing).
#![no_main]

use libfuzzer_sys::fuzz_target;
use openvln_fuzz::{env_header, report, scratch_file};
use openvln_learning::config::{Checks, TrainConfig};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let env = env_header(text);
    let path = scratch_file("train_config", "train.toml", data);
    match TrainConfig::load_with_env(Some(&path), env) {
        Ok(config) => {
            let mut checks = Checks::default();
            config.check(&mut checks);
            let invalid = checks.into_invalid(|_| "fuzz input".into());
            assert!(
                invalid.is_empty(),
                "TrainConfig::load_with_env returned a config with settings out of range: {invalid:?}"
            );
            report(|| "accepted".into());
        }
        Err(e) => report(|| format!("refused: {e}")),
    }
});
