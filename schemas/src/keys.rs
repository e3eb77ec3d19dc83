//! Key expressions of the platform: every key a service puts, subscribes to, queries or answers
//! is built here, so that the table in the crate docs and the code cannot drift apart.
//!
//! # The contract
//!
//! | key expression | payload (`schemas` type) | encoding | put / answered by | subscribed / queried by |
//! |---|---|---|---|---|
//! | `openvln/alive/{service}/{id}` | liveliness token | - | every service instance (and the coordinator) | coordinator (a vanished simulator's leases reopen), `zenoh liveliness get` |
//! | `openvln/{service}/{id}/status` | `ServiceStatus` (version, uptime, counters, rejects, detail) | JSON | every service (queryable) | `openvln metrics get`, curl, tests |
//! | `openvln/eval/{job}/lease` | `LeaseRequest` -> `LeaseReply` (`Granted(Assignment)`, `Renewed`, `Wait`, `Lost`, `Done`) | JSON | coordinator (queryable; `{job}` = run, split, level) | simulator workers ask `openvln/*/*/lease` (evaluations and training runs), renew on `{job}` |
//! | `openvln/eval/{job}/submit` | `Submission` -> `SubmitReply` (`Accepted`, `Duplicate`, `Unknown`) | JSON | coordinator (queryable) | simulator workers |
//! | `openvln/policy/act` | `ActRequest` (worker, episode, `EpisodeStart` on the first step, `Observation`) -> `ActReply` (action, log-prob, weights version, or error) | CBOR, camera buffers as byte strings | policy service (queryable; Rust or `examples/python_policy`) | simulator workers |
//! | `openvln/policy/weights` | `WeightsAnnouncement` (version, checkpoint path on a shared file system) | JSON | by hand, tests | policy services |
//! | `openvln/policy/weights/update` | `WeightsUpdate` (run, version, architecture, action bounds, safetensors bytes) | CBOR | trainer (before each iteration) | policy services (reload, or refuse another architecture) |
//! | `openvln/policy/sample` | `SampleRequest` (version, network inputs, instruction features) -> `SampleReply` (`Row`: mean, log-std, stop logit, critic; `Stale`) | CBOR | policy service (checkpoint policies) | simulator workers flying rollouts with `worker.rollout_policy = "service"` |
//! | `openvln/value/features` | `FeaturesRequest` (observations of one instruction) -> `FeaturesReply` (frozen features, V) | CBOR | value service | verifier |
//! | `openvln/value/weights/update` | `WeightsUpdate` (the value head) | CBOR | trainer, tests | value services |
//! | `openvln/verifier/reward` | `RewardRequest` (a flown rollout: episode, start, the network inputs of every state, how each step ended) -> `RewardReply` (per step: terms, weighted reward, terminal) | CBOR | verifier (holds the expert references) | simulator workers, once per rollout |
//! | `openvln/train/{job}/lease`, `openvln/train/{job}/submit` | as the eval lease and submit; the `Assignment` carries a `RolloutJob`, the hand-in is a `RolloutSubmission` (CBOR) | JSON / CBOR | trainer (one `{job}` per run and iteration) | simulator workers ask `openvln/*/*/lease` |
//! | `openvln/train/{job}/weights` | `WeightsRequest` (version) -> `WeightsUpdate` (the policy weights the job's rollouts fly) | JSON / CBOR | trainer (while the job runs) | simulator workers sampling rollouts themselves (`worker.rollout_policy = "local"`), once per job |
//! | `openvln/train/{run}/checkpoint/{stage}` | `CheckpointRequest` -> `CheckpointFiles` (a checkpoint directory's weights and sidecar; `{stage}` = `sft` or `value`) | CBOR | `openvln train all --connect`, once its SFT and value stages are done | policy and value services started with `--from-run` |
//! | `openvln/train/{run}/curves` | `CurvePoint` (one row per iteration) | JSON | trainer | metrics service, recorder |
//! | `openvln/metrics/curves/{run}` | `[CurvePoint]` (the run's curves so far) | JSON | metrics service | curl via REST, `openvln metrics get`, dashboards |
//! | `openvln/scene/{scene}` | `SceneRequest` -> `SceneGeometry` (every primitive: shape, pose, colour, kind) | JSON | simulator workers (queryable) | dashboards, recorder |
//! | `openvln/cameras/{worker}` | `LiveFrames` (the five views' RGB and depth, about 2 Hz, dropped under congestion) | CBOR, frames as byte strings | simulator workers | recorder, dashboards |
//! | `openvln/poses/{worker}` | `LivePose` (pose, commanded waypoint, value-guidance candidates, hint, distance to the target; about 10 Hz, dropped under congestion) | JSON | simulator workers | dashboards, recorder |
//! | `openvln/episodes/{worker}` | `LiveEpisode` (instruction, split, level, target, reference path; put at the start and the end with its end reason; also a queryable answering any JSON request with the last one) | JSON | simulator workers | dashboards, recorder |
//! | `openvln/privileged/{worker}` | `Privileged` (instance ids per view) | CBOR | reserved: recorder, dashboard (issue 11); SFT reads its target masks in-process, RL needs none | - |
//! | `openvln/results/{run}/{worker}` | `AcceptedResult` (each episode exactly once) | JSON | coordinator | metrics service, recorder |
//! | `openvln/metrics/{run}/table` | `[TableRow]` (Full / Easy / Hard x SR / OSR / SPL / NE per method, split, level) | JSON | metrics service (queryable on `openvln/metrics/**`) | curl via REST, zenoh CLI, `openvln metrics get` |
//! | `openvln/metrics/{run}/counters` | `RunCounters` (episodes done/total, episodes/s, steps/s, per worker) | JSON | metrics service | same |
//!
//! Every put and reply sets its Zenoh encoding (`application/json` or `application/cbor`) and
//! every consumer checks it (see [`crate::codec`]); JSON Schema for every payload is in
//! `schemas/json/`.
//!
//! Segments that come from users (service ids, run names, worker ids) are checked with
//! [`crate::check_name`], which admits no `/`, `*`, `$`, `?` or `#`: a name can never widen a key
//! into a wildcard or another service's space.

/// The root of every key.
pub const ROOT: &str = "openvln";

/// The services of the platform, as they appear in keys.
pub const SERVICES: [&str; 8] = [
    "simulator",
    "policy",
    "value",
    "verifier",
    "trainer",
    "metrics",
    "coordinator",
    "recorder",
];

/// Liveliness token of one service instance: `openvln/alive/{service}/{id}`.
pub fn alive(service: &str, id: &str) -> String {
    format!("{ROOT}/alive/{service}/{id}")
}

/// Every liveliness token of a service (`*` for all services).
pub fn alive_all(service: &str) -> String {
    format!("{ROOT}/alive/{service}/*")
}

/// The status queryable of one instance: `openvln/{service}/{id}/status`.
pub fn status(service: &str, id: &str) -> String {
    format!("{ROOT}/{service}/{id}/status")
}

/// The status of every instance of every service.
pub const STATUS_ALL: &str = "openvln/*/*/status";

/// The coordinator's work queue of an evaluation run: workers ask here for a lease (or renew it).
pub fn lease(run: &str) -> String {
    format!("{ROOT}/eval/{run}/lease")
}

/// Any running evaluation's or training run's work queue: what an idle worker asks.
pub const LEASE_ANY: &str = "openvln/*/*/lease";

/// A training run's work queue for one iteration (`{job}` = run and iteration).
pub fn train_lease(job: &str) -> String {
    format!("{ROOT}/train/{job}/lease")
}

/// Where a worker hands in a rollout of a training job.
pub fn train_submit(job: &str) -> String {
    format!("{ROOT}/train/{job}/submit")
}

/// The policy weights a training job's rollouts fly, for workers that sample them themselves.
pub fn train_weights(job: &str) -> String {
    format!("{ROOT}/train/{job}/weights")
}

/// A training run's curves, one put per iteration.
pub fn train_curves(run: &str) -> String {
    format!("{ROOT}/train/{run}/curves")
}

/// One stage's checkpoint of a training run (`sft`, `value`), as files.
pub fn train_checkpoint(run: &str, stage: &str) -> String {
    format!("{ROOT}/train/{run}/checkpoint/{stage}")
}

pub const TRAIN_CURVES_ALL: &str = "openvln/train/*/curves";

/// Policy weights as bytes (a [`crate::WeightsUpdate`]).
pub const POLICY_WEIGHTS_UPDATE: &str = "openvln/policy/weights/update";

/// The policy's distribution at one observation, for rollouts.
pub const POLICY_SAMPLE: &str = "openvln/policy/sample";

/// Frozen features and values.
pub const VALUE_FEATURES: &str = "openvln/value/features";

/// Value-head weights as bytes (a [`crate::WeightsUpdate`]).
pub const VALUE_WEIGHTS_UPDATE: &str = "openvln/value/weights/update";

/// A step's reward terms.
pub const VERIFIER_REWARD: &str = "openvln/verifier/reward";

/// The metrics service's curves of a run.
pub fn metrics_curves(run: &str) -> String {
    format!("{ROOT}/metrics/curves/{run}")
}

/// Where a worker hands in an episode result; the reply says whether it was accepted.
pub fn submit(run: &str) -> String {
    format!("{ROOT}/eval/{run}/submit")
}

/// Accepted episode results of a run (one put per episode, exactly once):
/// `openvln/results/{run}/{worker}`.
pub fn result(run: &str, worker: &str) -> String {
    format!("{ROOT}/results/{run}/{worker}")
}

/// Every accepted result of every run.
pub const RESULTS_ALL: &str = "openvln/results/**";

/// The policy service's decision queryable.
pub const POLICY_ACT: &str = "openvln/policy/act";

/// New policy weights: a put of [`crate::WeightsAnnouncement`] makes every policy service reload.
pub const POLICY_WEIGHTS: &str = "openvln/policy/weights";

/// Live pose of a simulator worker, about 10 Hz, for dashboards: `openvln/poses/{worker}`.
pub fn pose(worker: &str) -> String {
    format!("{ROOT}/poses/{worker}")
}

pub const POSES_ALL: &str = "openvln/poses/*";

/// The episode worker `worker` flies (at its start and its end): `openvln/episodes/{worker}`.
pub fn episode(worker: &str) -> String {
    format!("{ROOT}/episodes/{worker}")
}

/// What worker `worker`'s cameras see, about 2 Hz: `openvln/cameras/{worker}`.
pub fn cameras(worker: &str) -> String {
    format!("{ROOT}/cameras/{worker}")
}

/// The geometry of scene `scene`, answered by simulator workers.
pub fn scene(scene: u32) -> String {
    format!("{ROOT}/scene/{scene}")
}

pub const SCENES_ALL: &str = "openvln/scene/*";

/// Privileged ground truth of a worker's steps (instance ids): only training supervision, the
/// recorder and the dashboard subscribe. `openvln/privileged/{worker}`.
pub fn privileged(worker: &str) -> String {
    format!("{ROOT}/privileged/{worker}")
}

/// The metrics service's tables and counters: `openvln/metrics/{run}/...`.
pub fn metrics(run: &str, rest: &str) -> String {
    format!("{ROOT}/metrics/{run}/{rest}")
}

pub const METRICS_ALL: &str = "openvln/metrics/**";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_under_the_root_and_have_no_wildcards_but_the_declared_ones() {
        for k in [
            alive("simulator", "w1"),
            status("policy", "p"),
            lease("run-1"),
            submit("run-1"),
            result("run-1", "w1"),
            pose("w1"),
            privileged("w1"),
            metrics("run-1", "table"),
            POLICY_ACT.to_string(),
            POLICY_WEIGHTS.to_string(),
            POLICY_WEIGHTS_UPDATE.to_string(),
            POLICY_SAMPLE.to_string(),
            VALUE_FEATURES.to_string(),
            VALUE_WEIGHTS_UPDATE.to_string(),
            VERIFIER_REWARD.to_string(),
            train_lease("run-1-it3"),
            train_submit("run-1-it3"),
            train_weights("run-1-it3"),
            train_curves("run-1"),
            metrics_curves("run-1"),
        ] {
            assert!(k.starts_with("openvln/") && !k.contains('*'), "{k}");
        }
        assert_eq!(status("metrics", "m"), "openvln/metrics/m/status");
    }
}
