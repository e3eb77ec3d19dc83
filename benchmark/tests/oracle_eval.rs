//! World, expert planner, harness and metrics together: the Oracle must succeed on generated
//! episodes, Random must not, and the summary must match the per-episode lines.

use openvln_benchmark::dataset::{DatasetConfig, generate_plans};
use openvln_benchmark::eval::evaluate;
use openvln_benchmark::policy::{Builtin, BuiltinFactory, Policy, PolicyError, PolicyFactory};
use openvln_benchmark::report::TableRow;
use openvln_benchmark::results::check_result;
use openvln_benchmark::splits::SplitPlan;
use openvln_schemas::{Action, AssistanceLevel, EndReason, EpisodeStart, Observation, Split};
use openvln_world::config::SimConfig;

#[test]
fn oracle_succeeds_and_random_does_not() {
    let sim = SimConfig::default();
    let plans = [SplitPlan {
        split: Split::TestSeen,
        episodes: 6,
        scenes: vec![2, 3],
        held_out_targets: false,
    }];
    let data = generate_plans(&DatasetConfig::default(), &sim, &plans, &|| ()).unwrap();
    let episodes = &data.splits[0].1;
    let run = |kind| {
        let factory = BuiltinFactory::new(kind, sim.episode.clone(), episodes);
        evaluate(
            &sim,
            episodes,
            &factory,
            AssistanceLevel::L2,
            0,
            &|_| Ok(()),
        )
        .into_result()
        .unwrap()
    };
    let oracle = run(Builtin::Oracle);
    assert_eq!(oracle.len(), episodes.len());
    for (r, e) in oracle.iter().zip(episodes) {
        assert_eq!(r.episode_id, e.id, "results keep the input order");
        assert!(
            r.metrics.success,
            "{}: {:?} after {} steps",
            r.episode_id, r.end_reason, r.steps
        );
    }
    let random = run(Builtin::Random);
    let row = TableRow::from_results(
        "Random",
        AssistanceLevel::L2,
        Some(Split::TestSeen),
        &random,
    );
    assert!(
        row.table.full.success_rate_pct.unwrap() < 50.0,
        "random SR {:?}",
        row.table.full.success_rate_pct
    );
    let again = run(Builtin::Random);
    assert_eq!(
        random, again,
        "seeded policies and the simulator are reproducible"
    );
    for r in oracle.iter().chain(&random) {
        check_result(r).unwrap_or_else(|e| panic!("{}: {e}", r.episode_id));
    }

    // A policy that fails (an error, or a NaN waypoint) ends its episode as a policy error: never a
    // STOP, never a success, counted in the table's own column.
    for broken in [Broken::Errs, Broken::NaN] {
        let results = evaluate(
            &sim,
            episodes,
            &BrokenFactory(broken),
            AssistanceLevel::L1,
            0,
            &|_| Ok(()),
        )
        .into_result()
        .unwrap();
        for r in &results {
            assert_eq!(r.end_reason, EndReason::PolicyError, "{broken:?}");
            assert!(!r.metrics.success && r.metrics.spl == 0.0);
            assert!(
                r.error
                    .as_deref()
                    .is_some_and(|e| e.contains(broken.message())),
                "{:?}",
                r.error
            );
            check_result(r).unwrap();
        }
        let row = TableRow::from_results(
            "Broken",
            AssistanceLevel::L1,
            Some(Split::TestSeen),
            &results,
        );
        assert_eq!(row.policy_errors, episodes.len());
        assert_eq!(row.table.full.success_rate_pct, Some(0.0));
    }
}

#[derive(Debug, Clone, Copy)]
enum Broken {
    Errs,
    NaN,
}

impl Broken {
    fn message(self) -> &'static str {
        match self {
            Broken::Errs => "camera too small",
            Broken::NaN => "forward = NaN",
        }
    }
}

struct BrokenFactory(Broken);

impl PolicyFactory for BrokenFactory {
    fn name(&self) -> String {
        "broken".into()
    }
    fn make(&self) -> Box<dyn Policy> {
        Box::new(BrokenPolicy(self.0))
    }
}

struct BrokenPolicy(Broken);

impl Policy for BrokenPolicy {
    fn reset(&mut self, _start: &EpisodeStart) {}
    fn act(&mut self, observation: &Observation) -> Result<Action, PolicyError> {
        if observation.step < 2 {
            return Ok(Action::fly(2.0, 0.0, 2.0, 0.0));
        }
        match self.0 {
            Broken::Errs => Err(PolicyError::new("camera too small")),
            Broken::NaN => Ok(Action::fly(f64::NAN, 0.0, 0.0, 0.0)),
        }
    }
}
