//! `openvln_router::AclTable::parse` on an arbitrary access control table: never panics, and
//! the Zenoh config made of an accepted table is one Zenoh accepts.
#![no_main]

use libfuzzer_sys::fuzz_target;
use openvln_fuzz::report;
use openvln_router::AclTable;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match AclTable::parse(text) {
        Ok(table) => {
            let json = openvln_bus::json5_text(&table.to_zenoh());
            let mut config = zenoh::Config::default();
            if let Err(e) = config.insert_json5("access_control", &json) {
                panic!("an accepted table that Zenoh refuses: {e}\n{json}");
            }
            report(|| format!("accepted {} identities", table.identity.len()));
        }
        Err(e) => report(|| format!("refused: {e}")),
    }
});
