//! The metrics service: listens to accepted episode results (`openvln/results/**`) and keeps,
//! per run, method, split and level, the Full / Easy / Hard x SR / OSR / SPL / NE table (the same
//! rows `openvln eval` writes) and live counters (episodes done, episodes/s, steps/s per worker).
//! It answers `openvln/metrics/**` with JSON:
//! - `openvln/metrics/{run}/table`: the table rows of the run;
//! - `openvln/metrics/{run}/counters`: [`RunCounters`];
//! - `openvln/metrics/curves/{run}`: a training run's curves so far (`[CurvePoint]`, one per
//!   iteration, from the trainer's puts on `openvln/train/{run}/curves`; a resumed trainer's
//!   repeated iterations replace the earlier ones).

pub mod cli;

use std::collections::{BTreeMap, HashSet};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use anyhow::Result;
use openvln_benchmark::report::TableRow;
use openvln_bus::{Bus, Presence, Served};
use openvln_schemas::{
    AcceptedResult, AssistanceLevel, CurvePoint, EpisodeResult, Split, WireEncoding, keys,
};
use serde::Serialize;

pub const SERVICE: &str = "metrics";

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct WorkerCounters {
    pub episodes: u64,
    pub steps: u64,
    pub steps_per_s: f64,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RunCounters {
    pub run: String,
    pub episodes_done: u64,
    /// Episodes the run's groups hold in all (done when equal to `episodes_done`).
    pub episodes_total: u64,
    pub episodes_per_s: f64,
    pub steps_per_s: f64,
    pub workers: BTreeMap<String, WorkerCounters>,
    /// Results received twice for one episode (the coordinator publishes each once, so this
    /// stays 0 unless a result was replayed).
    pub duplicates: u64,
}

type Group = (String, Option<Split>, AssistanceLevel);

#[derive(Default)]
struct Run {
    groups: BTreeMap<Group, (u64, Vec<(u64, EpisodeResult)>)>,
    seen: HashSet<(Group, String)>,
    first: Option<Instant>,
    last: Option<Instant>,
    workers: BTreeMap<String, (u64, u64, Instant, Instant)>,
    duplicates: u64,
}

/// The tables and counters of every run seen.
#[derive(Default)]
pub struct Tables {
    runs: BTreeMap<String, Run>,
    curves: BTreeMap<String, BTreeMap<u64, CurvePoint>>,
}

impl Tables {
    pub fn add_curve(&mut self, p: CurvePoint) {
        self.curves
            .entry(p.run.clone())
            .or_default()
            .insert(p.iteration, p);
    }

    /// The curves of every training run, by run, in iteration order.
    pub fn curves(&self) -> impl Iterator<Item = (&String, Vec<&CurvePoint>)> {
        self.curves.iter().map(|(r, c)| (r, c.values().collect()))
    }

    pub fn add(&mut self, a: AcceptedResult, now: Instant) {
        let run = self.runs.entry(a.run.clone()).or_default();
        let group = (a.method.clone(), a.split, a.result.level);
        if !run
            .seen
            .insert((group.clone(), a.result.episode_id.clone()))
        {
            run.duplicates += 1;
            return;
        }
        run.first.get_or_insert(now);
        run.last = Some(now);
        let w = run
            .workers
            .entry(a.worker.clone())
            .or_insert((0, 0, now, now));
        w.0 += 1;
        w.1 += a.result.steps as u64;
        w.3 = now;
        let g = run
            .groups
            .entry(group)
            .or_insert((a.group_size, Vec::new()));
        g.0 = g.0.max(a.group_size);
        g.1.push((a.index, a.result));
    }

    /// The table rows of `run`, episodes in their group's order (so the row is the same bits as
    /// the in-process one, whatever order the results arrived in).
    pub fn table(&self, run: &str) -> Option<Vec<TableRow>> {
        let r = self.runs.get(run)?;
        Some(
            r.groups
                .iter()
                .map(|((method, split, level), (_, results))| {
                    let mut sorted = results.clone();
                    sorted.sort_by_key(|(i, _)| *i);
                    let sorted: Vec<EpisodeResult> = sorted.into_iter().map(|(_, r)| r).collect();
                    TableRow::from_results(method, *level, *split, &sorted)
                })
                .collect(),
        )
    }

    pub fn counters(&self, run: &str) -> Option<RunCounters> {
        let r = self.runs.get(run)?;
        let span = |a: Option<Instant>, b: Option<Instant>| match (a, b) {
            (Some(a), Some(b)) => b.duration_since(a).as_secs_f64(),
            _ => 0.0,
        };
        let rate = |n: u64, s: f64| if s > 0.0 { n as f64 / s } else { 0.0 };
        let secs = span(r.first, r.last);
        let done: u64 = r.groups.values().map(|(_, v)| v.len() as u64).sum();
        let steps: u64 = r.workers.values().map(|w| w.1).sum();
        Some(RunCounters {
            run: run.to_string(),
            episodes_done: done,
            episodes_total: r.groups.values().map(|(n, _)| *n).sum(),
            episodes_per_s: rate(done, secs),
            steps_per_s: rate(steps, secs),
            workers: r
                .workers
                .iter()
                .map(|(w, (e, s, _, b))| {
                    (
                        w.clone(),
                        WorkerCounters {
                            episodes: *e,
                            steps: *s,
                            // From the run's first result, so a worker that joined late or flew
                            // one episode is not credited with a burst.
                            steps_per_s: rate(
                                *s,
                                r.first.map_or(0.0, |f| b.duration_since(f).as_secs_f64()),
                            ),
                        },
                    )
                })
                .collect(),
            duplicates: r.duplicates,
        })
    }

    pub fn runs(&self) -> Vec<String> {
        self.runs.keys().cloned().collect()
    }
}

/// A running metrics service.
pub struct MetricsService {
    pub tables: Arc<Mutex<Tables>>,
    _results: Served,
    _curves: Served,
    _queries: Served,
    _presence: Presence,
}

impl MetricsService {
    pub fn start(bus: &Bus, id: &str) -> Result<Self> {
        openvln_schemas::check_name("metrics service id", id).map_err(anyhow::Error::msg)?;
        let presence = Presence::start(bus, SERVICE, id, env!("CARGO_PKG_VERSION"))?;
        let tables = Arc::new(Mutex::new(Tables::default()));
        let results = {
            let (tables, counters) = (tables.clone(), presence.counters.clone());
            bus.subscribe(
                keys::RESULTS_ALL,
                WireEncoding::Json,
                move |_key, a: AcceptedResult| {
                    counters.add("results", 1);
                    tables.lock().expect("tables lock").add(a, Instant::now());
                },
            )?
        };
        let curves = {
            let (tables, counters) = (tables.clone(), presence.counters.clone());
            bus.subscribe(
                keys::TRAIN_CURVES_ALL,
                WireEncoding::Json,
                move |_key, p: CurvePoint| {
                    counters.add("curve_points", 1);
                    tables.lock().expect("tables lock").add_curve(p);
                },
            )?
        };
        let queries = {
            let tables = tables.clone();
            bus.serve_json(keys::METRICS_ALL, move |_asked| {
                let t = tables.lock().expect("tables lock");
                let mut out = Vec::new();
                for run in t.runs() {
                    if let Some(rows) = t.table(&run) {
                        out.push((Some(keys::metrics(&run, "table")), json(&rows)));
                    }
                    if let Some(c) = t.counters(&run) {
                        out.push((Some(keys::metrics(&run, "counters")), json(&c)));
                    }
                }
                for (run, points) in t.curves() {
                    out.push((Some(keys::metrics_curves(run)), json(&points)));
                }
                out
            })?
        };
        Ok(Self {
            tables,
            _results: results,
            _curves: curves,
            _queries: queries,
            _presence: presence,
        })
    }
}

fn json<T: Serialize>(v: &T) -> Vec<u8> {
    openvln_schemas::codec::encode(v, WireEncoding::Json)
}

#[cfg(test)]
mod tests {
    use super::*;
    use openvln_schemas::{Difficulty, EndReason, EpisodeMetrics};

    fn result(id: &str, success: bool) -> EpisodeResult {
        EpisodeResult {
            episode_id: id.into(),
            scene: 0,
            split: Some(Split::TestSeen),
            level: AssistanceLevel::L1,
            steps: 10,
            end_reason: EndReason::Stop,
            metrics: EpisodeMetrics {
                success,
                oracle_success: success,
                navigation_error_m: if success { 1.0 } else { 50.0 },
                spl: if success { 0.9 } else { 0.0 },
                path_length_m: 100.0,
                reference_length_m: 90.0,
                difficulty: Difficulty::Easy,
            },
            trajectory: vec![],
            hints: vec![],
            error: None,
            traveluav: None,
        }
    }

    fn accepted(id: &str, worker: &str, success: bool) -> AcceptedResult {
        let index = if id == "e1" { 0 } else { 1 };
        AcceptedResult {
            run: "r".into(),
            method: "m".into(),
            worker: worker.into(),
            split: Some(Split::TestSeen),
            group_size: 2,
            index,
            result: result(id, success),
        }
    }

    #[test]
    fn tables_match_the_in_process_rows_whatever_the_arrival_order() {
        let t0 = Instant::now();
        let mut a = Tables::default();
        a.add(accepted("e1", "w1", true), t0);
        a.add(
            accepted("e2", "w2", false),
            t0 + std::time::Duration::from_secs(2),
        );
        let mut b = Tables::default();
        b.add(accepted("e2", "w1", false), t0);
        b.add(accepted("e1", "w1", true), t0);
        b.add(accepted("e1", "w2", true), t0);
        let expected = TableRow::from_results(
            "m",
            AssistanceLevel::L1,
            Some(Split::TestSeen),
            &[result("e1", true), result("e2", false)],
        );
        assert_eq!(
            serde_json::to_string(&a.table("r").unwrap()).unwrap(),
            serde_json::to_string(&vec![expected.clone()]).unwrap()
        );
        assert_eq!(
            serde_json::to_string(&b.table("r").unwrap()).unwrap(),
            serde_json::to_string(&vec![expected]).unwrap()
        );
        let c = a.counters("r").unwrap();
        assert_eq!((c.episodes_done, c.episodes_total, c.duplicates), (2, 2, 0));
        assert!(
            (c.episodes_per_s - 1.0).abs() < 1e-9 && (c.steps_per_s - 10.0).abs() < 1e-9,
            "{c:?}"
        );
        assert_eq!(b.counters("r").unwrap().duplicates, 1);
    }
}
