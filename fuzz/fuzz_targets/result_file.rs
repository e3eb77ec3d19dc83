//! `openvln_benchmark::results::read_results` on arbitrary bytes: never panics, and whatever it
//! accepts is non-empty, every result passes `check_result`, and no (episode, level, split)
//! appears twice.
#![no_main]

use std::collections::HashSet;

use libfuzzer_sys::fuzz_target;
use openvln_benchmark::results::{check_result, read_results};
use openvln_fuzz::{report, scratch_file};

fuzz_target!(|data: &[u8]| {
    let path = scratch_file("result_file", "results.jsonl", data);
    match read_results(&path) {
        Ok(results) => {
            assert!(
                !results.is_empty(),
                "read_results accepted a file with no result"
            );
            let mut groups = HashSet::new();
            for r in &results {
                if let Err(reason) = check_result(r) {
                    panic!(
                        "read_results accepted the result of {:?}, which check_result refuses: {reason}",
                        r.episode_id
                    );
                }
                assert!(
                    groups.insert((r.episode_id.as_str(), r.level, r.split)),
                    "read_results accepted two results of {:?} at {:?} {:?}",
                    r.episode_id,
                    r.level,
                    r.split
                );
            }
            report(|| format!("accepted {} result(s)", results.len()));
        }
        Err(e) => report(|| format!("refused: {e}")),
    }
});
