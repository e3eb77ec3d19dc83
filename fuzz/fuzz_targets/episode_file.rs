//! `openvln_benchmark::episodes::read_episodes` on arbitrary bytes: never panics, and whatever it
//! accepts is non-empty, has unique ids, and every episode passes `check_episode` against the
//! default simulator's flight volume.
#![no_main]

use std::collections::HashSet;
use std::sync::LazyLock;

use libfuzzer_sys::fuzz_target;
use openvln_benchmark::episodes::{Volume, check_episode, read_episodes};
use openvln_fuzz::{report, scratch_file};
use openvln_world::config::SimConfig;

static CONFIG: LazyLock<SimConfig> = LazyLock::new(SimConfig::default);

fuzz_target!(|data: &[u8]| {
    let path = scratch_file("episode_file", "episodes.jsonl", data);
    match read_episodes(&path, &CONFIG) {
        Ok(episodes) => {
            assert!(
                !episodes.is_empty(),
                "read_episodes accepted a file with no episode"
            );
            let volume = Volume::of(&CONFIG);
            let mut ids = HashSet::new();
            for ep in &episodes {
                if let Err(reason) = check_episode(ep, &volume) {
                    panic!(
                        "read_episodes accepted episode {:?}, which check_episode refuses: {reason}",
                        ep.id
                    );
                }
                assert!(
                    ids.insert(ep.id.as_str()),
                    "read_episodes accepted episode id {:?} twice",
                    ep.id
                );
            }
            report(|| format!("accepted {} episode(s)", episodes.len()));
        }
        Err(e) => report(|| format!("refused: {e}")),
    }
});
