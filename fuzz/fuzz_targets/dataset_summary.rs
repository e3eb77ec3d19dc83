//! `DatasetDir::open` on a folder whose `summary.json` holds arbitrary bytes (and no episode
//! files): never panics; an opened dataset lists at least one file, and reading any listed file
//! (all missing here) is an error, not a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use openvln_benchmark::store::{DatasetDir, SUMMARY_FILE};
use openvln_fuzz::{report, scratch_file};
use openvln_world::config::SimConfig;

fuzz_target!(|data: &[u8]| {
    let summary = scratch_file("dataset_summary", SUMMARY_FILE, data);
    let dir = summary.parent().expect("the scratch file has a folder");
    match DatasetDir::open(dir) {
        Ok(dataset) => {
            let files = &dataset.summary().files;
            assert!(
                !files.is_empty(),
                "DatasetDir::open accepted a summary that lists no file"
            );
            let config = SimConfig::default();
            // Stems with a separator would read outside the scratch folder: left out.
            for stem in files
                .keys()
                .filter_map(|f| f.strip_suffix(".jsonl"))
                .filter(|s| !s.contains(['/', '\\']))
            {
                assert!(dataset.has(stem));
                assert!(
                    dataset.read(stem, &config, "fuzz").is_err(),
                    "read {stem:?}, which does not exist"
                );
            }
            report(|| format!("opened, {} file(s) listed", files.len()));
        }
        Err(e) => report(|| format!("refused: {e}")),
    }
});
