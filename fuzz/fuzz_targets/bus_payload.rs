//! Every payload a service or worker decodes off the bus, as it decodes it
//! (`openvln_schemas::codec::decode` with the key's encoding), then the checks the receiving
//! service runs before it acts: the first byte picks the message, the rest is the payload.
//! Never panics; whatever decodes encodes again and decodes to the same value.
#![no_main]

use std::sync::Arc;

use libfuzzer_sys::fuzz_target;
use openvln_fuzz::report;
use openvln_learning::wire::{
    check_reward_request, instruction_from_wire, obs_from_wire, policy_from_update,
    rollout_from_wire,
};
use openvln_nn::action::ActionScale;
use openvln_nn::features::{InstructionFeatures, TEXT_DIM};
use openvln_schemas::codec::{decode, encode};
use openvln_schemas::*;
use serde::Serialize;
use serde::de::DeserializeOwned;

/// Decodes `bytes` as the receiver of a `T` in `enc` does; an accepted value must survive a
/// round trip through the same encoding.
fn receive<T>(bytes: &[u8], enc: WireEncoding) -> Option<T>
where
    T: DeserializeOwned + Serialize + PartialEq + std::fmt::Debug,
{
    match decode::<T>(bytes, enc.mime(), enc) {
        Ok(v) => {
            let again: T = decode(&encode(&v, enc), enc.mime(), enc)
                .unwrap_or_else(|e| panic!("{v:?} decoded but does not decode re-encoded: {e}"));
            // NaN never equals itself: compare the encodings instead.
            assert!(
                again == v || encode(&again, enc) == encode(&v, enc),
                "{v:?} changed in a round trip"
            );
            Some(v)
        }
        Err(e) => {
            report(|| format!("refused: {e}"));
            None
        }
    }
}

/// An instruction's features of the right shape.
fn instruction() -> InstructionFeatures {
    instruction_from_wire(&InstructionInputs {
        tokens: vec![0.0; TEXT_DIM],
        sentence: vec![0.0; TEXT_DIM],
    })
    .expect("a well-formed instruction")
}

fuzz_target!(|data: &[u8]| {
    let Some((&which, bytes)) = data.split_first() else {
        return;
    };
    use WireEncoding::{Cbor, Json};
    match which % 22 {
        // The policy service.
        0 => {
            receive::<ActRequest>(bytes, Cbor);
        }
        1 => {
            if let Some(r) = receive::<SampleRequest>(bytes, Cbor) {
                let _ = obs_from_wire(&r.obs);
                let _ = instruction_from_wire(&r.instruction);
            }
        }
        2 => {
            // Policy and value services reload from it; workers fly rollouts with it.
            if let Some(w) = receive::<WeightsUpdate>(bytes, Cbor) {
                let _ = policy_from_update(&w, &ActionScale::default());
            }
        }
        3 => {
            receive::<WeightsAnnouncement>(bytes, Json);
        }
        // The value service and the verifier.
        4 => {
            if let Some(r) = receive::<FeaturesRequest>(bytes, Cbor) {
                r.observations.iter().for_each(|o| {
                    let _ = obs_from_wire(o);
                });
                let _ = instruction_from_wire(&r.instruction);
            }
        }
        5 => {
            if let Some(r) = receive::<RewardRequest>(bytes, Cbor) {
                let _ = check_reward_request(&r);
            }
        }
        // Coordinators: leases and hand-ins.
        6 => {
            receive::<LeaseRequest>(bytes, Json);
        }
        7 => {
            receive::<Submission>(bytes, Json);
        }
        8 => {
            // The trainer converts it with the episode's instruction, which it holds itself.
            if let Some(s) = receive::<RolloutSubmission>(bytes, Cbor) {
                let _ = rollout_from_wire(&s, Arc::new(instruction()));
            }
        }
        9 => {
            receive::<WeightsRequest>(bytes, Json);
        }
        10 => {
            receive::<CheckpointRequest>(bytes, Cbor);
        }
        // The metrics service and the recorder.
        11 => {
            receive::<AcceptedResult>(bytes, Json);
        }
        12 => {
            receive::<CurvePoint>(bytes, Json);
        }
        13 => {
            receive::<SceneRequest>(bytes, Json);
        }
        // Replies the workers and the CLI decode.
        14 => {
            receive::<LeaseReply>(bytes, Json);
        }
        15 => {
            receive::<SubmitReply>(bytes, Json);
        }
        16 => {
            receive::<ActReply>(bytes, Cbor);
        }
        17 => {
            receive::<SampleReply>(bytes, Cbor);
        }
        18 => {
            receive::<FeaturesReply>(bytes, Cbor);
        }
        19 => {
            receive::<RewardReply>(bytes, Cbor);
        }
        20 => {
            receive::<CheckpointFiles>(bytes, Cbor);
        }
        _ => {
            receive::<LivePose>(bytes, Json);
            receive::<LiveEpisode>(bytes, Json);
        }
    }
});
