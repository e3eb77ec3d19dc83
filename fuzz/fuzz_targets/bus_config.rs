//! `openvln_bus::BusConfig::load_with_env` on an arbitrary session config (leading `#! NAME=value`
//! lines are environment overrides, e.g. `OPENVLN_BUS__USER`, `OPENVLN_BUS_PASSWORD`): never
//! panics, and whatever it accepts Zenoh accepts too.
#![no_main]

use libfuzzer_sys::fuzz_target;
use openvln_bus::BusConfig;
use openvln_fuzz::{env_header, report, scratch_file};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = scratch_file("bus_config", "bus.toml", data);
    match BusConfig::load_with_env(Some(&path), env_header(text)) {
        Ok(c) => {
            if let Err(e) = c.to_zenoh() {
                panic!("an accepted session config that Zenoh refuses: {e}\n{c:?}");
            }
            report(|| format!("accepted {c:?}"));
        }
        Err(e) => report(|| format!("refused: {e}")),
    }
});
