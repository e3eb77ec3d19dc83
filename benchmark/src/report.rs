//! Summary tables in the layout of the OpenVLN paper's Table I: for each split, Full / Easy / Hard
//! columns of NE, SR, OSR and SPL, one row per method and assistance level.

use openvln_measures::{Summary, SummaryTable};
use openvln_schemas::{AssistanceLevel, EpisodeResult, Split};
use serde::{Deserialize, Serialize};

/// One row: a method at an assistance level on a split.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TableRow {
    pub method: String,
    pub level: AssistanceLevel,
    pub split: Option<Split>,
    pub table: SummaryTable,
}

impl TableRow {
    pub fn from_results(method: &str, level: AssistanceLevel, split: Option<Split>, results: &[EpisodeResult]) -> Self {
        let metrics: Vec<_> = results.iter().map(|r| r.metrics).collect();
        Self { method: method.to_string(), level, split, table: SummaryTable::from_metrics(&metrics) }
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

fn cells(s: &Summary) -> String {
    format!("{:.1} | {:.2} | {:.2} | {:.2}", s.navigation_error_m, s.success_rate_pct, s.oracle_success_rate_pct, s.spl_pct)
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
        out.push_str("| method | level | n | Full NE | Full SR | Full OSR | Full SPL | Easy NE | Easy SR | Easy OSR | Easy SPL | Hard NE | Hard SR | Hard OSR | Hard SPL |\n");
        out.push_str(&format!("|---|---|---:|{}\n", "---:|".repeat(12)));
        for r in rows.iter().filter(|r| r.split == split) {
            let t = &r.table;
            out.push_str(&format!(
                "| {} | {:?} | {} | {} | {} | {} |\n",
                r.method, r.level, t.full.count, cells(&t.full), cells(&t.easy), cells(&t.hard)
            ));
        }
        out.push('\n');
    }
    out
}
