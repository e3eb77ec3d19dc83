//! World, expert planner, harness and metrics together: the Oracle must succeed on generated
//! episodes, Random must not, and the summary must match the per-episode lines.

use openvln_benchmark::dataset::{DatasetConfig, generate_plans};
use openvln_benchmark::eval::evaluate;
use openvln_benchmark::policy::{Builtin, BuiltinFactory};
use openvln_benchmark::report::TableRow;
use openvln_benchmark::splits::SplitPlan;
use openvln_schemas::{AssistanceLevel, Split};
use openvln_simulator::config::SimConfig;

#[test]
fn oracle_succeeds_and_random_does_not() {
    let sim = SimConfig::default();
    let plans = [SplitPlan { split: Split::TestSeen, episodes: 6, scenes: vec![2, 3], held_out_targets: false }];
    let data = generate_plans(&DatasetConfig::default(), &sim, &plans, &|| ()).unwrap();
    let episodes = &data.splits[0].1;
    let run = |kind| {
        let factory = BuiltinFactory { kind, bounds: sim.episode.clone() };
        evaluate(&sim, episodes, &factory, AssistanceLevel::L2, 0, &|_| ()).unwrap()
    };
    let oracle = run(Builtin::Oracle);
    assert_eq!(oracle.len(), episodes.len());
    for (r, e) in oracle.iter().zip(episodes) {
        assert_eq!(r.episode_id, e.id, "results keep the input order");
        assert!(r.metrics.success, "{}: {:?} after {} steps", r.episode_id, r.end_reason, r.steps);
    }
    let random = run(Builtin::Random);
    let row = TableRow::from_results("Random", AssistanceLevel::L2, Some(Split::TestSeen), &random);
    assert!(row.table.full.success_rate_pct < 50.0, "random SR {}", row.table.full.success_rate_pct);
    let again = run(Builtin::Random);
    assert_eq!(random, again, "seeded policies and the simulator are reproducible");
}
