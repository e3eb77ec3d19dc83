//! The benchmark's splits and their sizes, mirroring TravelUAV / OpenVLN.

use openvln_schemas::Split;
use openvln_world::city::{SCENE_COUNT, TRAINING_SCENE_COUNT};
use serde::{Deserialize, Serialize};

/// Full scale mirrors the paper's counts; small is about a twentieth, for tests and quick runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scale {
    Full,
    Small,
}

impl std::str::FromStr for Scale {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "full" => Ok(Self::Full),
            "small" => Ok(Self::Small),
            _ => Err(format!("unknown scale '{s}' (expected full or small)")),
        }
    }
}

/// What one split holds.
#[derive(Debug, Clone, PartialEq)]
pub struct SplitPlan {
    pub split: Split,
    pub episodes: usize,
    /// Scenes the episodes are spread over, round-robin.
    pub scenes: Vec<u32>,
    /// Targets come from the held-out categories (Test-Unseen-Object) or from the others.
    pub held_out_targets: bool,
}

/// Full-scale episode counts: train 9,152; Test-Seen 1,410; Test-Unseen-Map 958; Test-Unseen-Object 629.
pub const FULL_COUNTS: [(Split, usize); 4] =
    [(Split::Train, 9152), (Split::TestSeen, 1410), (Split::TestUnseenMap, 958), (Split::TestUnseenObject, 629)];

pub fn split_plans(scale: Scale) -> Vec<SplitPlan> {
    let training: Vec<u32> = (0..TRAINING_SCENE_COUNT).collect();
    let unseen: Vec<u32> = (TRAINING_SCENE_COUNT..SCENE_COUNT).collect();
    FULL_COUNTS
        .iter()
        .map(|&(split, full)| SplitPlan {
            split,
            episodes: match scale {
                Scale::Full => full,
                Scale::Small => full.div_ceil(20),
            },
            scenes: if split == Split::TestUnseenMap { unseen.clone() } else { training.clone() },
            held_out_targets: split == Split::TestUnseenObject,
        })
        .collect()
}

/// File stem of a split's episode file.
pub fn file_stem(split: Split) -> &'static str {
    match split {
        Split::Train => "train",
        Split::TestSeen => "test_seen",
        Split::TestUnseenMap => "test_unseen_map",
        Split::TestUnseenObject => "test_unseen_object",
    }
}

/// Parses a split name as the CLI accepts it (`train`, `test-seen`, `test_unseen_map`, ...).
pub fn parse_split(s: &str) -> Result<Split, String> {
    match s.to_ascii_lowercase().replace('-', "_").as_str() {
        "train" => Ok(Split::Train),
        "test_seen" | "seen" => Ok(Split::TestSeen),
        "test_unseen_map" | "unseen_map" => Ok(Split::TestUnseenMap),
        "test_unseen_object" | "unseen_object" => Ok(Split::TestUnseenObject),
        _ => Err(format!("unknown split '{s}' (expected train, test-seen, test-unseen-map or test-unseen-object)")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_scale_has_the_papers_counts_and_small_a_twentieth() {
        let full: Vec<_> = split_plans(Scale::Full).iter().map(|p| p.episodes).collect();
        assert_eq!(full, vec![9152, 1410, 958, 629]);
        let small: Vec<_> = split_plans(Scale::Small).iter().map(|p| p.episodes).collect();
        assert_eq!(small, vec![458, 71, 48, 32]);
        let plans = split_plans(Scale::Full);
        assert_eq!(plans[2].scenes, vec![20, 21]);
        assert!(plans[3].held_out_targets && plans[3].scenes.len() == 20);
    }

    #[test]
    fn split_names_parse() {
        assert_eq!(parse_split("test-seen"), Ok(Split::TestSeen));
        assert_eq!(parse_split("TEST_UNSEEN_OBJECT"), Ok(Split::TestUnseenObject));
        assert!(parse_split("val").unwrap_err().contains("unknown split 'val'"));
    }
}
