//! `openvln_schemas::jsonl::read::<EpisodeSpec>` on arbitrary bytes: never panics, and what it
//! accepts is non-empty and at most one value per non-blank line.
#![no_main]

use libfuzzer_sys::fuzz_target;
use openvln_fuzz::{report, scratch_file};
use openvln_schemas::{EpisodeSpec, jsonl};

fuzz_target!(|data: &[u8]| {
    let path = scratch_file("jsonl_lines", "lines.jsonl", data);
    match jsonl::read::<EpisodeSpec>(&path, "episode") {
        Ok(values) => {
            assert!(
                !values.is_empty(),
                "jsonl::read accepted a file with no value"
            );
            let lines = data
                .split(|&b| b == b'\n')
                .filter(|l| !l.is_empty())
                .count();
            assert!(
                values.len() <= lines,
                "{} values from {lines} non-empty lines",
                values.len()
            );
            report(|| format!("accepted {} value(s)", values.len()));
        }
        Err(e) => report(|| format!("refused: {e}")),
    }
});
