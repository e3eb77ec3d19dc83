//! JSON Schema export for non-Rust clients.

use schemars::{Schema, schema_for};

use crate::*;

/// Every exported type with its file stem under `schemas/json/`.
pub fn json_schemas() -> Vec<(&'static str, Schema)> {
    vec![
        ("pose", schema_for!(Pose)),
        ("uav_state", schema_for!(UavState)),
        ("waypoint", schema_for!(Waypoint)),
        ("action", schema_for!(Action)),
        ("camera_frame", schema_for!(CameraFrame)),
        ("observation", schema_for!(Observation)),
        ("privileged", schema_for!(Privileged)),
        ("hint", schema_for!(Hint)),
        ("assistance_level", schema_for!(AssistanceLevel)),
        ("target_object", schema_for!(TargetObject)),
        ("episode_spec", schema_for!(EpisodeSpec)),
        ("end_reason", schema_for!(EndReason)),
        ("episode_metrics", schema_for!(EpisodeMetrics)),
        ("step_info", schema_for!(StepInfo)),
        ("episode_result", schema_for!(EpisodeResult)),
        ("episode_start", schema_for!(EpisodeStart)),
        ("lease_request", schema_for!(LeaseRequest)),
        ("lease_reply", schema_for!(LeaseReply)),
        ("assignment", schema_for!(Assignment)),
        ("submission", schema_for!(Submission)),
        ("submit_reply", schema_for!(SubmitReply)),
        ("accepted_result", schema_for!(AcceptedResult)),
        ("act_request", schema_for!(ActRequest)),
        ("act_reply", schema_for!(ActReply)),
        ("weights_announcement", schema_for!(WeightsAnnouncement)),
        ("live_pose", schema_for!(LivePose)),
        ("live_episode", schema_for!(LiveEpisode)),
        ("service_status", schema_for!(ServiceStatus)),
        ("rollout_job", schema_for!(RolloutJob)),
        ("sample_request", schema_for!(SampleRequest)),
        ("sample_reply", schema_for!(SampleReply)),
        ("features_request", schema_for!(FeaturesRequest)),
        ("features_reply", schema_for!(FeaturesReply)),
        ("reward_request", schema_for!(RewardRequest)),
        ("reward_reply", schema_for!(RewardReply)),
        ("rollout_submission", schema_for!(RolloutSubmission)),
        ("rollout_times", schema_for!(RolloutTimes)),
        ("weights_update", schema_for!(WeightsUpdate)),
        ("weights_request", schema_for!(WeightsRequest)),
        ("curve_point", schema_for!(CurvePoint)),
        ("checkpoint_request", schema_for!(CheckpointRequest)),
        ("checkpoint_files", schema_for!(CheckpointFiles)),
        ("live_frames", schema_for!(LiveFrames)),
        ("scene_request", schema_for!(SceneRequest)),
        ("scene_geometry", schema_for!(SceneGeometry)),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    /// Fails when `schemas/json/` is stale. Run with `OPENVLN_BLESS=1` to rewrite the files.
    #[test]
    fn checked_in_json_schemas_are_fresh() {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("json");
        let bless = std::env::var_os("OPENVLN_BLESS").is_some();
        let mut stale = Vec::new();
        for (stem, schema) in json_schemas() {
            let path = dir.join(format!("{stem}.schema.json"));
            let text = serde_json::to_string_pretty(&schema).unwrap() + "\n";
            if bless {
                std::fs::create_dir_all(&dir).unwrap();
                std::fs::write(&path, &text).unwrap();
            } else if std::fs::read_to_string(&path).ok().as_deref() != Some(text.as_str()) {
                stale.push(path.display().to_string());
            }
        }
        assert!(
            stale.is_empty(),
            "stale JSON Schema files (regenerate with `OPENVLN_BLESS=1 cargo test -p openvln-schemas`): {stale:?}"
        );
    }
}
