//! Summary tables in the layout of the OpenVLN paper's Table I: for each split, Full / Easy / Hard
//! columns of NE, SR, OSR and SPL, one row per method and assistance level.

use openvln_measures::{Summary, SummaryTable};
use openvln_schemas::{AssistanceLevel, EndReason, EpisodeResult, Split};
use serde::{Deserialize, Serialize};

/// One row: a method at an assistance level on a split.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TableRow {
    pub method: String,
    pub level: AssistanceLevel,
    pub split: Option<Split>,
    pub table: SummaryTable,
    /// Episodes the policy could not finish (`policy_error`): included in the table as failures,
    /// counted here so a broken policy is never mistaken for a poor one.
    #[serde(default)]
    pub policy_errors: usize,
}

impl TableRow {
    pub fn from_results(
        method: &str,
        level: AssistanceLevel,
        split: Option<Split>,
        results: &[EpisodeResult],
    ) -> Self {
        let metrics: Vec<_> = results.iter().map(|r| r.metrics).collect();
        let policy_errors = results
            .iter()
            .filter(|r| r.end_reason == EndReason::PolicyError)
            .count();
        Self {
            method: method.to_string(),
            level,
            split,
            table: SummaryTable::from_metrics(&metrics),
            policy_errors,
        }
    }
}

pub fn split_name(split: Option<Split>) -> &'static str {
    match split {
        Some(Split::Train) => "Train",
        Some(Split::TestSeen) => "Test-Seen",
        Some(Split::TestUnseenMap) => "Test-Unseen-Map",
        Some(Split::TestUnseenObject) => "Test-Unseen-Object",
        None => "(no split)",
    }
}

/// NE, SR, OSR, SPL; `-` where a group is empty.
fn cells(s: &Summary) -> String {
    let f = |v: Option<f64>, digits: usize| v.map_or("-".to_string(), |v| format!("{v:.digits$}"));
    format!(
        "{} | {} | {} | {}",
        f(s.navigation_error_m, 1),
        f(s.success_rate_pct, 2),
        f(s.oracle_success_rate_pct, 2),
        f(s.spl_pct, 2)
    )
}

/// Markdown: one table per split, in the order the rows first name them.
pub fn markdown(rows: &[TableRow]) -> String {
    let mut splits: Vec<Option<Split>> = Vec::new();
    for r in rows {
        if !splits.contains(&r.split) {
            splits.push(r.split);
        }
    }
    let mut out = String::new();
    for split in splits {
        out.push_str(&format!("### {}\n\n", split_name(split)));
        out.push_str("| method | level | n | policy errors | Full NE | Full SR | Full OSR | Full SPL | Easy NE | Easy SR | Easy OSR | Easy SPL | Hard NE | Hard SR | Hard OSR | Hard SPL |\n");
        out.push_str(&format!("|---|---|---:|---:|{}\n", "---:|".repeat(12)));
        for r in rows.iter().filter(|r| r.split == split) {
            let t = &r.table;
            out.push_str(&format!(
                "| {} | {:?} | {} | {} | {} | {} | {} |\n",
                r.method,
                r.level,
                t.full.count,
                r.policy_errors,
                cells(&t.full),
                cells(&t.easy),
                cells(&t.hard)
            ));
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_group_prints_dashes_not_zeros() {
        let row = TableRow::from_results("Oracle", AssistanceLevel::L1, Some(Split::TestSeen), &[]);
        let md = markdown(std::slice::from_ref(&row));
        assert!(
            md.contains("| Oracle | L1 | 0 | 0 | - | - | - | - | - |"),
            "{md}"
        );
        let json = serde_json::to_string(&row).unwrap();
        assert!(json.contains("\"navigation_error_m\":null"), "{json}");
    }
}
