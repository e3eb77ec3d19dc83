//! Statistics of a paired comparison: two methods scored on the same episodes, each trained with
//! one or more seeds. The difference of means gets a 95% percentile-bootstrap interval that
//! resamples both the episodes and each method's seeds (the two sources of noise a reproduction
//! has), and success gets McNemar's exact test on the discordant pairs.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StatsError {
    #[error("{0}")]
    Shape(String),
}

/// Bootstrap replicates [`paired_difference`] draws by default.
pub const RESAMPLES: usize = 10_000;

/// One metric of A and of B on the same episodes, and A - B with its 95% interval.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Difference {
    /// Episodes paired.
    pub episodes: usize,
    /// Means over episodes and seeds.
    pub a: f64,
    pub b: f64,
    /// `a - b`.
    pub diff: f64,
    /// The 2.5% and 97.5% quantiles of the bootstrap distribution of `diff`.
    pub low: f64,
    pub high: f64,
}

impl Difference {
    /// The interval excludes 0.
    pub fn significant(&self) -> bool {
        self.low > 0.0 || self.high < 0.0
    }
}

/// How the bootstrap draws the two methods' seeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeedPairing {
    /// The methods were trained independently: A's and B's seeds are drawn separately.
    Independent,
    /// A's seed `s` was trained from B's seed `s` (an RL fine-tuning of that SFT run), so the
    /// two share that seed's luck: one draw of seed indices serves both. Needs as many seeds in A
    /// as in B.
    Matched,
}

/// `a[s][e]`: the metric of seed `s` of method A on episode `e` (every seed scored on the same
/// episodes, in the same order, as B's). Each replicate draws, with replacement, A's seeds, B's
/// seeds (the same indices for both under [`SeedPairing::Matched`]) and the episodes, and takes
/// the mean over the drawn episodes of (mean of A's drawn seeds - mean of B's drawn seeds) on that
/// episode. Deterministic for a given `rng_seed`.
pub fn paired_difference(
    a: &[Vec<f64>],
    b: &[Vec<f64>],
    pairing: SeedPairing,
    resamples: usize,
    rng_seed: u64,
) -> Result<Difference, StatsError> {
    let n = check_runs("A", a, None)?;
    check_runs("B", b, Some(n))?;
    if pairing == SeedPairing::Matched && a.len() != b.len() {
        return Err(StatsError::Shape(format!(
            "matched seeds need as many runs in A as in B, not {} and {}",
            a.len(),
            b.len()
        )));
    }
    if resamples == 0 {
        return Err(StatsError::Shape(
            "the bootstrap needs at least one resample".into(),
        ));
    }
    let mean_of = |runs: &[Vec<f64>]| {
        runs.iter().map(|r| r.iter().sum::<f64>()).sum::<f64>() / (runs.len() * n) as f64
    };
    let (mean_a, mean_b) = (mean_of(a), mean_of(b));
    let mut rng = ChaCha8Rng::seed_from_u64(rng_seed);
    let mut draws: Vec<f64> = Vec::with_capacity(resamples);
    let (mut seeds_a, mut seeds_b) = (vec![0; a.len()], vec![0; b.len()]);
    for _ in 0..resamples {
        seeds_a.fill_with(|| rng.random_range(0..a.len()));
        match pairing {
            SeedPairing::Independent => seeds_b.fill_with(|| rng.random_range(0..b.len())),
            SeedPairing::Matched => seeds_b.copy_from_slice(&seeds_a),
        }
        let mut total = 0.0;
        for _ in 0..n {
            let e = rng.random_range(0..n);
            let of = |runs: &[Vec<f64>], seeds: &[usize]| {
                seeds.iter().map(|&s| runs[s][e]).sum::<f64>() / seeds.len() as f64
            };
            total += of(a, &seeds_a) - of(b, &seeds_b);
        }
        draws.push(total / n as f64);
    }
    draws.sort_by(f64::total_cmp);
    Ok(Difference {
        episodes: n,
        a: mean_a,
        b: mean_b,
        diff: mean_a - mean_b,
        low: quantile(&draws, 0.025),
        high: quantile(&draws, 0.975),
    })
}

/// Every run has `n` finite values (`n` from the first run unless given), n >= 1.
fn check_runs(name: &str, runs: &[Vec<f64>], n: Option<usize>) -> Result<usize, StatsError> {
    let Some(first) = runs.first() else {
        return Err(StatsError::Shape(format!("method {name} has no runs")));
    };
    let n = n.unwrap_or(first.len());
    if n == 0 {
        return Err(StatsError::Shape("no episodes to compare".into()));
    }
    for (s, run) in runs.iter().enumerate() {
        if run.len() != n {
            return Err(StatsError::Shape(format!(
                "method {name}, run {s}: {} episodes, where the comparison pairs {n}",
                run.len()
            )));
        }
        if let Some(e) = run.iter().position(|v| !v.is_finite()) {
            return Err(StatsError::Shape(format!(
                "method {name}, run {s}, episode {e}: {} is not finite",
                run[e]
            )));
        }
    }
    Ok(n)
}

/// The `p` quantile of sorted values, linearly interpolated between order statistics (R's
/// default, type 7).
pub fn quantile(sorted: &[f64], p: f64) -> f64 {
    let h = (sorted.len() - 1) as f64 * p;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// McNemar's exact test of paired successes: of the pairs where exactly one method succeeded,
/// `a_only` are A's and `b_only` B's; under "the methods succeed equally often" each such pair is
/// a fair coin, and `p_value` is the two-sided binomial probability of a split at least this
/// uneven.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct McNemar {
    pub a_only: usize,
    pub b_only: usize,
    pub p_value: f64,
}

impl McNemar {
    pub fn of_counts(a_only: usize, b_only: usize) -> Self {
        let n = a_only + b_only;
        let k = a_only.min(b_only);
        // P(X <= k) for X ~ Binomial(n, 1/2), summed in logs: 0.5^n underflows past n = 1074.
        let mut log_term = -(n as f64) * std::f64::consts::LN_2;
        let mut log_sum = log_term;
        for i in 1..=k {
            log_term += ((n - i + 1) as f64 / i as f64).ln();
            let (hi, lo) = (log_sum.max(log_term), log_sum.min(log_term));
            log_sum = hi + (lo - hi).exp().ln_1p();
        }
        Self {
            a_only,
            b_only,
            p_value: (2.0 * log_sum.exp()).min(1.0),
        }
    }

    /// Pairs `a[i]` with `b[i]`.
    pub fn of_pairs(a: &[bool], b: &[bool]) -> Result<Self, StatsError> {
        if a.len() != b.len() {
            return Err(StatsError::Shape(format!(
                "McNemar pairs {} outcomes of A with {} of B",
                a.len(),
                b.len()
            )));
        }
        let a_only = a.iter().zip(b).filter(|(x, y)| **x && !**y).count();
        let b_only = a.iter().zip(b).filter(|(x, y)| !**x && **y).count();
        Ok(Self::of_counts(a_only, b_only))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const IND: SeedPairing = SeedPairing::Independent;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn mcnemar_matches_hand_computed_binomial_tails() {
        // No discordant pair: nothing against the null.
        assert_eq!(McNemar::of_counts(0, 0).p_value, 1.0);
        // 0 vs 5: 2 * 0.5^5.
        assert!(close(McNemar::of_counts(0, 5).p_value, 2.0 / 32.0));
        // 1 vs 9: 2 * (1 + 10) / 1024.
        assert!(close(McNemar::of_counts(1, 9).p_value, 22.0 / 1024.0));
        // 3 vs 3: the middle term is counted twice; the p-value is capped at 1.
        assert_eq!(McNemar::of_counts(3, 3).p_value, 1.0);
        // 2 vs 6: 2 * (1 + 8 + 28) / 256.
        assert!(close(McNemar::of_counts(6, 2).p_value, 74.0 / 256.0));
        // 2,000 discordant pairs split 1,000 : 1,000 (0.5^2000 underflows in direct arithmetic).
        assert_eq!(McNemar::of_counts(1000, 1000).p_value, 1.0);
        // 60 vs 140: far in the tail, but not 0.
        let p = McNemar::of_counts(60, 140).p_value;
        assert!(p > 0.0 && p < 1e-7, "{p}");
    }

    #[test]
    fn mcnemar_counts_the_discordant_pairs() {
        let a = [true, true, false, false, true];
        let b = [true, false, true, false, false];
        let m = McNemar::of_pairs(&a, &b).unwrap();
        assert_eq!((m.a_only, m.b_only), (2, 1));
        assert!(McNemar::of_pairs(&a, &b[..2]).is_err());
    }

    #[test]
    fn quantile_interpolates_like_r_type_7() {
        let v = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert_eq!(quantile(&v, 1.0), 4.0);
        assert!(close(quantile(&v, 0.5), 2.5));
        assert!(close(quantile(&v, 0.25), 1.75));
    }

    #[test]
    fn a_constant_difference_has_a_zero_width_interval() {
        let a = vec![vec![3.0, 5.0, 7.0]];
        let b = vec![vec![1.0, 3.0, 5.0]];
        let d = paired_difference(&a, &b, IND, 500, 0).unwrap();
        assert_eq!((d.a, d.b, d.diff, d.low, d.high), (5.0, 3.0, 2.0, 2.0, 2.0));
        assert!(d.significant());
    }

    #[test]
    fn two_episodes_give_the_hand_enumerated_bootstrap() {
        // Differences 0 and 1: resampled means are 0, 1/2, 1 with probabilities 1/4, 1/2, 1/4,
        // so the 2.5% and 97.5% quantiles are 0 and 1.
        let d = paired_difference(&[vec![1.0, 1.0]], &[vec![1.0, 0.0]], IND, RESAMPLES, 7).unwrap();
        assert_eq!((d.diff, d.low, d.high), (0.5, 0.0, 1.0));
        assert!(!d.significant());
    }

    #[test]
    fn the_seeds_are_resampled_too() {
        // A's two seeds disagree on every episode, B's one seed scores 0: A's drawn seeds are
        // {0, 0}, {0, 1} or {1, 1} (1/4, 1/2, 1/4), the same draw for all episodes of a
        // replicate, so the difference is 1, 1/2 or 0. Resampling episodes alone would give a
        // zero-width interval at 1/2.
        let a = vec![vec![1.0; 4], vec![0.0; 4]];
        let b = vec![vec![0.0; 4]];
        let d = paired_difference(&a, &b, IND, RESAMPLES, 3).unwrap();
        assert_eq!((d.diff, d.low, d.high), (0.5, 0.0, 1.0));
    }

    #[test]
    fn matched_seeds_are_drawn_together() {
        // A is B plus 1 on every episode of every seed, and B's seeds are 10 apart: drawn
        // together, every replicate's difference is exactly 1; drawn apart, A's mean of the drawn
        // seeds is 1, 6 or 11 and B's 0, 5 or 10, so the interval reaches past 0 both ways.
        let b = vec![vec![0.0; 4], vec![10.0; 4]];
        let a: Vec<Vec<f64>> = b
            .iter()
            .map(|r| r.iter().map(|v| v + 1.0).collect())
            .collect();
        let m = paired_difference(&a, &b, SeedPairing::Matched, 2000, 3).unwrap();
        assert_eq!((m.diff, m.low, m.high), (1.0, 1.0, 1.0));
        let i = paired_difference(&a, &b, IND, 2000, 3).unwrap();
        assert_eq!((i.diff, i.low, i.high), (1.0, -9.0, 11.0));
        let err = paired_difference(&a, &b[..1], SeedPairing::Matched, 10, 0).unwrap_err();
        assert!(err.to_string().contains("2 and 1"), "{err}");
    }

    #[test]
    fn the_bootstrap_is_deterministic_and_close_to_the_normal_interval() {
        // 400 paired differences of 0 or 1 with mean 0.25: the normal interval is
        // 0.25 +- 1.96 * sqrt(0.25 * 0.75 / 400) = 0.25 +- 0.0424.
        let a: Vec<f64> = (0..400).map(|i| f64::from(i % 4 == 0)).collect();
        let b = vec![0.0; 400];
        let d = paired_difference(
            std::slice::from_ref(&a),
            std::slice::from_ref(&b),
            IND,
            4000,
            11,
        )
        .unwrap();
        assert_eq!(d, paired_difference(&[a], &[b], IND, 4000, 11).unwrap());
        assert!((d.low - (0.25 - 0.0424)).abs() < 0.01, "{d:?}");
        assert!((d.high - (0.25 + 0.0424)).abs() < 0.01, "{d:?}");
    }

    #[test]
    fn bad_shapes_are_named() {
        let err = paired_difference(&[vec![1.0, 2.0]], &[vec![1.0]], IND, 10, 0).unwrap_err();
        assert!(
            err.to_string().contains("method B, run 0: 1 episodes"),
            "{err}"
        );
        let err = paired_difference(&[], &[vec![1.0]], IND, 10, 0).unwrap_err();
        assert!(err.to_string().contains("method A has no runs"), "{err}");
        let err = paired_difference(&[vec![f64::NAN]], &[vec![1.0]], IND, 10, 0).unwrap_err();
        assert!(err.to_string().contains("not finite"), "{err}");
        assert!(paired_difference(&[vec![]], &[vec![]], IND, 10, 0).is_err());
        assert!(paired_difference(&[vec![1.0]], &[vec![1.0]], IND, 0, 0).is_err());
    }

    proptest! {
        #[test]
        fn mcnemar_is_symmetric_and_a_probability(a in 0usize..300, b in 0usize..300) {
            let (x, y) = (McNemar::of_counts(a, b), McNemar::of_counts(b, a));
            prop_assert_eq!(x.p_value, y.p_value);
            prop_assert!(x.p_value > 0.0 && x.p_value <= 1.0);
            // A more uneven split is never less significant.
            if a < b {
                prop_assert!(McNemar::of_counts(a, b + 1).p_value <= x.p_value + 1e-15);
            }
        }

        #[test]
        fn the_interval_holds_the_estimate_and_swapping_negates_it(
            pairs in prop::collection::vec((0.0f64..1.0, 0.0f64..1.0), 1..40),
        ) {
            let (a, b): (Vec<f64>, Vec<f64>) = pairs.into_iter().unzip();
            let d = paired_difference(std::slice::from_ref(&a), std::slice::from_ref(&b), IND, 300, 5).unwrap();
            prop_assert!(d.low <= d.high);
            let (lo, hi) = (
                a.iter().zip(&b).map(|(x, y)| x - y).fold(f64::INFINITY, f64::min),
                a.iter().zip(&b).map(|(x, y)| x - y).fold(f64::NEG_INFINITY, f64::max),
            );
            prop_assert!(d.low >= lo - 1e-12 && d.high <= hi + 1e-12);
            let s = paired_difference(&[b], &[a], IND, 300, 5).unwrap();
            prop_assert!((s.diff + d.diff).abs() < 1e-12);
        }
    }
}
