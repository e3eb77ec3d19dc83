//! `SimConfig::load_with_env` on arbitrary UTF-8 TOML (leading `#! OPENVLN_SIM__...=value` lines
//! are also passed as environment overrides, see `openvln_fuzz::env_header`): never panics, and a
//! config it returns passes `SimConfig::validate`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use openvln_fuzz::{env_header, report, scratch_file};
use openvln_world::config::SimConfig;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let env = env_header(text);
    let path = scratch_file("sim_config", "sim.toml", data);
    match SimConfig::load_with_env(Some(&path), env) {
        Ok(config) => {
            if let Err(e) = config.validate() {
                panic!("SimConfig::load_with_env returned a config that fails validate: {e}");
            }
            report(|| "accepted".into());
        }
        Err(e) => report(|| format!("refused: {e}")),
    }
});
