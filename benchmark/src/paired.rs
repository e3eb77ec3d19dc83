//! Two methods' per-episode results paired on the same episodes (`openvln compare`): for each
//! split, assistance level and Full / Easy / Hard subset, the difference A - B of SR, OSR, SPL and
//! NE with its bootstrap 95% interval over episodes and seeds (drawn apart, or in pairs where A was
//! trained from B), and McNemar's test of SR.
//!
//! Each method is any number of result files; those of a method that hold a given split and level
//! are its training seeds there. An episode is paired when every such file of both methods holds
//! it (same id, split and level); the others are counted, not compared. McNemar pairs seed i of A
//! with seed i of B (the first min(seeds) of each) on every episode.

use std::collections::{BTreeMap, BTreeSet};

use openvln_schemas::{AssistanceLevel, Difficulty, EpisodeResult, Split};
use serde::Serialize;

use crate::report::split_name;
use crate::stats::{Difference, McNemar, SeedPairing, StatsError, paired_difference};

/// One split, level and subset of the comparison.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairedRow {
    pub split: Option<Split>,
    pub level: AssistanceLevel,
    /// `Full`, `Easy` or `Hard`.
    pub subset: &'static str,
    /// Percentage points.
    pub sr: Difference,
    pub osr: Difference,
    pub spl: Difference,
    /// Metres.
    pub ne: Difference,
    pub mcnemar_sr: McNemar,
    /// Episodes of this split and level some file lacks (Full rows only; 0 elsewhere).
    pub unpaired: usize,
}

type Group = (Option<Split>, AssistanceLevel);

type Results = BTreeMap<(Group, String), EpisodeResult>;

/// `a` and `b`: each method's result files, of any splits and levels; the files of a method that
/// hold a given split and level are its seeds there, in the order given (`pairing` says whether
/// A's seed i was trained from B's seed i). Groups without a paired episode are left out; none at
/// all is an error.
pub fn paired_table(
    a: &[Vec<EpisodeResult>],
    b: &[Vec<EpisodeResult>],
    pairing: SeedPairing,
    resamples: usize,
    rng_seed: u64,
) -> Result<Vec<PairedRow>, StatsError> {
    if a.is_empty() || b.is_empty() {
        return Err(StatsError::Shape(
            "each method needs at least one result file".into(),
        ));
    }
    let index = |files: &[Vec<EpisodeResult>]| -> Vec<Results> {
        files
            .iter()
            .map(|file| {
                file.iter()
                    .map(|r| (((r.split, r.level), r.episode_id.clone()), r.clone()))
                    .collect()
            })
            .collect()
    };
    let (files_a, files_b) = (index(a), index(b));
    let groups: BTreeSet<Group> = files_a
        .iter()
        .chain(&files_b)
        .flat_map(|f| f.keys().map(|(g, _)| *g))
        .collect();
    let mut rows = Vec::new();
    for group in groups {
        let (seeds_a, seeds_b) = (holding(&files_a, group), holding(&files_b, group));
        if seeds_a.is_empty() || seeds_b.is_empty() {
            continue;
        }
        let every = seeds_a.iter().chain(&seeds_b);
        let all: BTreeSet<&(Group, String)> = every
            .clone()
            .flat_map(|f| f.keys().filter(|(g, _)| *g == group))
            .collect();
        let keys: Vec<&(Group, String)> = all
            .iter()
            .copied()
            .filter(|k| every.clone().all(|f| f.contains_key(*k)))
            .collect();
        let unpaired = all.len() - keys.len();
        for (subset, keep) in [
            ("Full", None),
            ("Easy", Some(Difficulty::Easy)),
            ("Hard", Some(Difficulty::Hard)),
        ] {
            // The difficulty is the reference path's, the same in every file.
            let keys: Vec<&(Group, String)> = keys
                .iter()
                .copied()
                .filter(|k| keep.is_none_or(|d| seeds_a[0][*k].metrics.difficulty == d))
                .collect();
            if keys.is_empty() {
                continue;
            }
            let metric = |files: &[&Results], f: &dyn Fn(&EpisodeResult) -> f64| {
                files
                    .iter()
                    .map(|file| keys.iter().map(|k| f(&file[*k])).collect())
                    .collect::<Vec<Vec<f64>>>()
            };
            let diff = |f: &dyn Fn(&EpisodeResult) -> f64| {
                paired_difference(
                    &metric(&seeds_a, f),
                    &metric(&seeds_b, f),
                    pairing,
                    resamples,
                    rng_seed,
                )
            };
            let successes = |files: &[&Results]| {
                files
                    .iter()
                    .take(seeds_a.len().min(seeds_b.len()))
                    .flat_map(|file| keys.iter().map(|k| file[*k].metrics.success))
                    .collect::<Vec<bool>>()
            };
            let pct = |v: bool| if v { 100.0 } else { 0.0 };
            rows.push(PairedRow {
                split: group.0,
                level: group.1,
                subset,
                sr: diff(&|r| pct(r.metrics.success))?,
                osr: diff(&|r| pct(r.metrics.oracle_success))?,
                spl: diff(&|r| 100.0 * r.metrics.spl)?,
                ne: diff(&|r| r.metrics.navigation_error_m)?,
                mcnemar_sr: McNemar::of_pairs(&successes(&seeds_a), &successes(&seeds_b))?,
                unpaired: if keep.is_none() { unpaired } else { 0 },
            });
        }
    }
    if rows.is_empty() {
        return Err(StatsError::Shape(
            "no episode is in every result file of both methods".into(),
        ));
    }
    Ok(rows)
}

/// Three decimals, or two significant digits below 0.001 (a p-value of "0.000" says nothing).
fn p_cell(p: f64) -> String {
    if p < 1e-3 {
        format!("{p:.1e}")
    } else {
        format!("{p:.3}")
    }
}

/// The files that hold results of `group`.
fn holding(files: &[Results], group: Group) -> Vec<&Results> {
    files
        .iter()
        .filter(|f| f.keys().any(|(g, _)| *g == group))
        .collect()
}

/// Markdown: a table per split, a row per level and subset.
/// `pairing`: how `rows` were bootstrapped, as given to [`paired_table`].
pub fn markdown(a: &str, b: &str, pairing: SeedPairing, rows: &[PairedRow]) -> String {
    let cell = |d: &Difference, digits: usize| {
        format!(
            "{:+.digits$} [{:+.digits$}, {:+.digits$}]{}",
            d.diff,
            d.low,
            d.high,
            if d.significant() { " *" } else { "" }
        )
    };
    let seeds = match pairing {
        SeedPairing::Independent => "seeds, A's and B's drawn independently",
        SeedPairing::Matched => "seeds, A's i-th drawn with B's i-th (it was trained from it)",
    };
    let mut out = format!(
        "A = {a}, B = {b}. Differences A - B with bootstrap 95% intervals over episodes and \
         {seeds} (* where the interval excludes 0); SR, OSR and SPL in points, NE in metres \
         (lower is better); McNemar's exact p of SR; A's SR % / B's SR %.\n\n"
    );
    let mut splits: Vec<Option<Split>> = Vec::new();
    for r in rows {
        if !splits.contains(&r.split) {
            splits.push(r.split);
        }
    }
    for split in splits {
        out.push_str(&format!("### {}\n\n", split_name(split)));
        out.push_str("| level | subset | n | SR A / B | ΔSR | McNemar p (A-only : B-only) | ΔOSR | ΔSPL | ΔNE |\n");
        out.push_str("|---|---|---:|---:|---|---|---|---|---|\n");
        for r in rows.iter().filter(|r| r.split == split) {
            out.push_str(&format!(
                "| {:?} | {} | {}{} | {:.1} / {:.1} | {} | {} ({} : {}) | {} | {} | {} |\n",
                r.level,
                r.subset,
                r.sr.episodes,
                if r.unpaired > 0 {
                    format!(" ({} unpaired)", r.unpaired)
                } else {
                    String::new()
                },
                r.sr.a,
                r.sr.b,
                cell(&r.sr, 1),
                p_cell(r.mcnemar_sr.p_value),
                r.mcnemar_sr.a_only,
                r.mcnemar_sr.b_only,
                cell(&r.osr, 1),
                cell(&r.spl, 1),
                cell(&r.ne, 1),
            ));
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use openvln_schemas::EpisodeMetrics;

    fn result(id: usize, level: AssistanceLevel, success: bool, easy: bool) -> EpisodeResult {
        let mut r = crate::results::tests::result(&format!("e{id}"));
        r.level = level;
        r.metrics = EpisodeMetrics {
            success,
            oracle_success: success,
            navigation_error_m: if success { 10.0 } else { 50.0 },
            spl: if success { 0.5 } else { 0.0 },
            difficulty: if easy {
                Difficulty::Easy
            } else {
                Difficulty::Hard
            },
            ..r.metrics
        };
        r
    }

    #[test]
    fn pairs_by_episode_and_level_and_reports_each_subset() {
        let l1 = AssistanceLevel::L1;
        // A succeeds on e0..e5, B on e0 only; e0..e3 easy. B lacks e7; A holds an L2 episode.
        let a: Vec<_> = (0..8).map(|i| result(i, l1, i < 6, i < 4)).collect();
        let mut a_with_l2 = a.clone();
        a_with_l2.push(result(0, AssistanceLevel::L2, true, true));
        let b: Vec<_> = (0..7).map(|i| result(i, l1, i == 0, i < 4)).collect();
        let rows = paired_table(&[a_with_l2], &[b], SeedPairing::Independent, 2000, 1).unwrap();
        assert_eq!(rows.len(), 3, "only L1 has paired episodes: {rows:?}");
        let full = &rows[0];
        assert_eq!(
            (full.subset, full.sr.episodes, full.unpaired),
            ("Full", 7, 1)
        );
        // SR 6/7 vs 1/7: +71.4 points; 5 discordant pairs all A's: p = 2 / 32.
        assert!((full.sr.diff - 500.0 / 7.0).abs() < 1e-9, "{full:?}");
        assert_eq!((full.mcnemar_sr.a_only, full.mcnemar_sr.b_only), (5, 0));
        assert!((full.mcnemar_sr.p_value - 0.0625).abs() < 1e-12);
        assert!((full.ne.diff - -200.0 / 7.0).abs() < 1e-9);
        assert!((full.spl.diff - 250.0 / 7.0).abs() < 1e-9);
        let (easy, hard) = (&rows[1], &rows[2]);
        assert_eq!((easy.subset, easy.sr.episodes), ("Easy", 4));
        assert_eq!((hard.subset, hard.sr.episodes), ("Hard", 3));
        assert!((easy.sr.diff - 75.0).abs() < 1e-9);
        assert!((hard.sr.diff - 200.0 / 3.0).abs() < 1e-9);
        let md = markdown("ours", "sft", SeedPairing::Independent, &rows);
        assert!(md.contains("### Test-Seen"), "{md}");
        assert!(md.contains("A's and B's drawn independently"), "{md}");
        let matched = markdown("ours", "sft", SeedPairing::Matched, &rows);
        assert!(
            matched.contains("A's i-th drawn with B's i-th"),
            "{matched}"
        );
        assert!(
            md.contains("| L1 | Full | 7 (1 unpaired) | 85.7 / 14.3 |"),
            "{md}"
        );
        assert!(md.contains("| 0.062 (5 : 0) |"), "{md}");
        assert_eq!(
            (p_cell(0.0625), p_cell(1.5e-8)),
            ("0.062".into(), "1.5e-8".into())
        );
    }

    #[test]
    fn files_of_other_levels_are_groups_and_files_of_one_level_are_seeds() {
        let (l1, l2) = (AssistanceLevel::L1, AssistanceLevel::L2);
        let file = |level, wins: usize| -> Vec<EpisodeResult> {
            (0..4).map(|i| result(i, level, i < wins, true)).collect()
        };
        // A: two seeds at L1 (2 and 4 successes of 4), one at L2; B: one file each.
        let a = [file(l1, 2), file(l1, 4), file(l2, 1)];
        let b = [file(l1, 1), file(l2, 1)];
        let rows = paired_table(&a, &b, SeedPairing::Independent, 1000, 0).unwrap();
        let full: Vec<_> = rows.iter().filter(|r| r.subset == "Full").collect();
        assert_eq!(full.len(), 2);
        assert_eq!(
            (full[0].level, full[0].sr.a, full[0].sr.b),
            (l1, 75.0, 25.0)
        );
        assert_eq!((full[1].level, full[1].sr.diff), (l2, 0.0));
        // McNemar pairs A's first L1 seed with B's: e1 A-only.
        assert_eq!(
            (full[0].mcnemar_sr.a_only, full[0].mcnemar_sr.b_only),
            (1, 0)
        );
        // Matched seeds need a partner for each: L1 has two of A's and one of B's.
        let err = paired_table(&a, &b, SeedPairing::Matched, 10, 0).unwrap_err();
        assert!(err.to_string().contains("2 and 1"), "{err}");
    }

    #[test]
    fn nothing_paired_is_an_error() {
        let a = vec![result(0, AssistanceLevel::L1, true, true)];
        let b = vec![result(1, AssistanceLevel::L1, true, true)];
        let err = paired_table(
            std::slice::from_ref(&a),
            &[b],
            SeedPairing::Independent,
            10,
            0,
        )
        .unwrap_err();
        assert!(err.to_string().contains("no episode is in every"), "{err}");
        assert!(paired_table(&[a], &[], SeedPairing::Independent, 10, 0).is_err());
    }
}
