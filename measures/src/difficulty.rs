//! Difficulty: TravelUAV's Easy/Hard split by reference path length.

use openvln_schemas::Difficulty;

/// Classifies an episode by its reference path length: [`Difficulty::Easy`] strictly below the
/// boundary (250 m by default), [`Difficulty::Hard`] from it on. Based on the reference, not the
/// flown path, so an episode's difficulty does not depend on the policy.
pub struct DifficultySplit;

impl DifficultySplit {
    pub fn compute(reference_length_m: f64, easy_max_length_m: f64) -> Difficulty {
        if reference_length_m < easy_max_length_m {
            Difficulty::Easy
        } else {
            Difficulty::Hard
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::EASY_MAX_LENGTH_M;

    #[test]
    fn boundary_is_hard() {
        assert_eq!(
            DifficultySplit::compute(249.9, EASY_MAX_LENGTH_M),
            Difficulty::Easy
        );
        assert_eq!(
            DifficultySplit::compute(250.0, EASY_MAX_LENGTH_M),
            Difficulty::Hard
        );
        assert_eq!(
            DifficultySplit::compute(0.0, EASY_MAX_LENGTH_M),
            Difficulty::Easy
        );
        assert_eq!(
            DifficultySplit::compute(1000.0, EASY_MAX_LENGTH_M),
            Difficulty::Hard
        );
    }

    #[test]
    fn boundary_is_configurable() {
        assert_eq!(DifficultySplit::compute(120.0, 100.0), Difficulty::Hard);
    }
}
