//! Aggregates per-episode metrics into TravelUAV's Full / Easy / Hard table.

use openvln_schemas::{Difficulty, EpisodeMetrics};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Means over a set of episodes, in the units TravelUAV reports (rates and SPL as percentages).
///
/// An empty set has no means: every value is `None` (JSON `null`), never a 0 that would read as
/// a perfect NE or a measured 0% SR.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct Summary {
    /// Number of episodes aggregated.
    pub count: usize,
    /// SR: percentage of successful episodes, 0-100.
    pub success_rate_pct: Option<f64>,
    /// OSR: percentage of oracle-successful episodes, 0-100.
    pub oracle_success_rate_pct: Option<f64>,
    /// NE: mean navigation error, metres.
    pub navigation_error_m: Option<f64>,
    /// Mean SPL times 100, 0-100.
    pub spl_pct: Option<f64>,
}

impl Summary {
    pub fn from_metrics<'a>(metrics: impl IntoIterator<Item = &'a EpisodeMetrics>) -> Self {
        let (mut count, mut successes, mut oracle_successes) = (0usize, 0usize, 0usize);
        let (mut ne_sum, mut spl_sum) = (0.0, 0.0);
        for m in metrics {
            count += 1;
            successes += usize::from(m.success);
            oracle_successes += usize::from(m.oracle_success);
            ne_sum += m.navigation_error_m;
            spl_sum += m.spl;
        }
        if count == 0 {
            return Self::default();
        }
        // `100 * k / n` (not `k * (100 / n)`) so that all-success gives exactly 100.0.
        let n = count as f64;
        let pct = |k: f64| 100.0 * k / n;
        Self {
            count,
            success_rate_pct: Some(pct(successes as f64)),
            oracle_success_rate_pct: Some(pct(oracle_successes as f64)),
            navigation_error_m: Some(ne_sum / n),
            spl_pct: Some(pct(spl_sum)),
        }
    }
}

/// TravelUAV's results table: all episodes, and the Easy and Hard subsets.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct SummaryTable {
    pub full: Summary,
    pub easy: Summary,
    pub hard: Summary,
}

impl SummaryTable {
    pub fn from_metrics(metrics: &[EpisodeMetrics]) -> Self {
        let of =
            |d: Difficulty| Summary::from_metrics(metrics.iter().filter(|m| m.difficulty == d));
        Self {
            full: Summary::from_metrics(metrics),
            easy: of(Difficulty::Easy),
            hard: of(Difficulty::Hard),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn episode(
        success: bool,
        oracle: bool,
        ne: f64,
        spl: f64,
        difficulty: Difficulty,
    ) -> EpisodeMetrics {
        EpisodeMetrics {
            success,
            oracle_success: oracle,
            navigation_error_m: ne,
            spl,
            path_length_m: 100.0,
            reference_length_m: 100.0,
            difficulty,
        }
    }

    #[test]
    fn hand_computed_table() {
        let metrics = [
            episode(true, true, 10.0, 0.5, Difficulty::Easy),
            episode(false, true, 30.0, 0.0, Difficulty::Easy),
            episode(false, false, 50.0, 0.0, Difficulty::Hard),
            episode(true, true, 6.0, 1.0, Difficulty::Hard),
        ];
        let t = SummaryTable::from_metrics(&metrics);
        assert_eq!(
            t.full,
            Summary {
                count: 4,
                success_rate_pct: Some(50.0),
                oracle_success_rate_pct: Some(75.0),
                navigation_error_m: Some(24.0),
                spl_pct: Some(37.5),
            }
        );
        assert_eq!(
            t.easy,
            Summary {
                count: 2,
                success_rate_pct: Some(50.0),
                oracle_success_rate_pct: Some(100.0),
                navigation_error_m: Some(20.0),
                spl_pct: Some(25.0),
            }
        );
        assert_eq!(t.hard.count, 2);
        assert_eq!(t.hard.spl_pct, Some(50.0));
        assert_eq!(t.hard.navigation_error_m, Some(28.0));
    }

    #[test]
    fn empty_subsets_have_no_values_not_zeros() {
        let t = SummaryTable::from_metrics(&[episode(true, true, 3.0, 1.0, Difficulty::Easy)]);
        assert_eq!(
            t.hard,
            Summary {
                count: 0,
                success_rate_pct: None,
                oracle_success_rate_pct: None,
                navigation_error_m: None,
                spl_pct: None
            }
        );
        assert_eq!(SummaryTable::from_metrics(&[]), SummaryTable::default());
        let json = serde_json::to_string(&t).unwrap();
        assert!(
            json.contains("\"hard\":{\"count\":0,\"success_rate_pct\":null"),
            "{json}"
        );
        assert_eq!(serde_json::from_str::<SummaryTable>(&json).unwrap(), t);
    }

    fn metrics() -> impl Strategy<Value = EpisodeMetrics> {
        (
            any::<bool>(),
            any::<bool>(),
            0.0f64..1000.0,
            0.0f64..=1.0,
            any::<bool>(),
        )
            .prop_map(|(success, oracle, ne, spl, hard)| {
                let d = if hard {
                    Difficulty::Hard
                } else {
                    Difficulty::Easy
                };
                episode(
                    success,
                    success || oracle,
                    ne,
                    if success { spl } else { 0.0 },
                    d,
                )
            })
    }

    proptest! {
        #[test]
        fn rates_are_percentages_and_subsets_partition(ms in prop::collection::vec(metrics(), 0..50)) {
            let t = SummaryTable::from_metrics(&ms);
            prop_assert_eq!(t.full.count, ms.len());
            prop_assert_eq!(t.full.count, t.easy.count + t.hard.count);
            for s in [t.full, t.easy, t.hard] {
                prop_assert_eq!(s.count == 0, s.success_rate_pct.is_none());
                let (Some(sr), Some(osr), Some(spl)) = (s.success_rate_pct, s.oracle_success_rate_pct, s.spl_pct) else { continue };
                prop_assert!((0.0..=100.0).contains(&sr));
                prop_assert!((0.0..=100.0).contains(&osr));
                prop_assert!((0.0..=100.0).contains(&spl));
                prop_assert!(sr <= osr);
            }
        }
    }
}
