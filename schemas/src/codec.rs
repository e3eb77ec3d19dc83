//! Payload encodings. Low-rate payloads (status, leases, results, metrics, poses) are JSON, so a
//! shell can read them; high-rate ones (observations, actions) are CBOR (RFC 8949), which every
//! language decodes with a registry package and which carries camera buffers as byte strings.
//!
//! Every put names its encoding and every consumer checks it: a payload in the wrong encoding or
//! one that does not decode is a [`DecodeError`], never a panic.

use serde::Serialize;
use serde::de::DeserializeOwned;

/// The two encodings of the platform, as their MIME types (Zenoh's predefined
/// `application/json` and `application/cbor`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum WireEncoding {
    Json,
    Cbor,
}

impl WireEncoding {
    pub fn mime(self) -> &'static str {
        match self {
            WireEncoding::Json => "application/json",
            WireEncoding::Cbor => "application/cbor",
        }
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DecodeError {
    #[error("expected encoding {expected}, got '{got}'")]
    Encoding { expected: &'static str, got: String },
    #[error("not a valid {what}: {reason}")]
    Payload { what: &'static str, reason: String },
}

/// Payloads larger than this are refused before decoding (an observation of five 1024x1024
/// views with depth is 35 MB).
pub const MAX_PAYLOAD_BYTES: usize = 64 << 20;

pub fn encode<T: Serialize>(value: &T, encoding: WireEncoding) -> Vec<u8> {
    match encoding {
        WireEncoding::Json => serde_json::to_vec(value).expect("wire types serialise to JSON"),
        WireEncoding::Cbor => {
            let mut out = Vec::new();
            ciborium::into_writer(value, &mut out).expect("wire types serialise to CBOR");
            out
        }
    }
}

/// Decodes `bytes` that arrived with encoding `got` (a MIME string, possibly with a `;schema`
/// suffix) as a `T` that must be in `expected`.
pub fn decode<T: DeserializeOwned>(
    bytes: &[u8],
    got: &str,
    expected: WireEncoding,
) -> Result<T, DecodeError> {
    let mime = got.split(';').next().unwrap_or("");
    if mime != expected.mime() {
        return Err(DecodeError::Encoding {
            expected: expected.mime(),
            got: got.to_string(),
        });
    }
    let what = std::any::type_name::<T>()
        .rsplit("::")
        .next()
        .unwrap_or("payload");
    if bytes.len() > MAX_PAYLOAD_BYTES {
        return Err(DecodeError::Payload {
            what,
            reason: format!(
                "{} bytes, over the limit of {MAX_PAYLOAD_BYTES}",
                bytes.len()
            ),
        });
    }
    let payload = |reason: String| DecodeError::Payload { what, reason };
    match expected {
        WireEncoding::Json => serde_json::from_slice(bytes).map_err(|e| payload(e.to_string())),
        WireEncoding::Cbor => {
            // ciborium's default recursion limit (256) bounds nesting, so a hostile payload
            // cannot overflow the stack.
            ciborium::from_reader(bytes).map_err(|e| payload(e.to_string()))
        }
    }
}

/// Serde helpers that carry numeric buffers as one CBOR byte string (little-endian), not as an
/// array of numbers: five 256x256 depth images are 1.3 MB instead of several times that.
pub mod f32_bytes {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &[f32], s: S) -> Result<S::Ok, S::Error> {
        let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        s.serialize_bytes(&bytes)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f32>, D::Error> {
        let bytes = serde_bytes::ByteBuf::deserialize(d)?;
        if bytes.len() % 4 != 0 {
            return Err(serde::de::Error::custom(format!(
                "{} bytes is not a whole number of f32s",
                bytes.len()
            )));
        }
        Ok(bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    }
}

/// As [`f32_bytes`], for instance ids.
pub mod u32_bytes {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &[u32], s: S) -> Result<S::Ok, S::Error> {
        let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        s.serialize_bytes(&bytes)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u32>, D::Error> {
        let bytes = serde_bytes::ByteBuf::deserialize(d)?;
        if bytes.len() % 4 != 0 {
            return Err(serde::de::Error::custom(format!(
                "{} bytes is not a whole number of u32s",
                bytes.len()
            )));
        }
        Ok(bytes
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::*;
    use proptest::prelude::*;

    fn observation(w: u32, depth: Vec<f32>, rgb: Vec<u8>) -> Observation {
        Observation {
            step: 3,
            state: UavState::default(),
            frames: vec![CameraFrame {
                view: CameraView::Front,
                width: w,
                height: 1,
                rgb,
                depth,
            }],
            instruction: "fly to the red car".into(),
            hint: Some(Hint::Cruise),
        }
    }

    proptest! {
        #[test]
        fn observations_round_trip_bit_for_bit(depth in proptest::collection::vec(any::<f32>(), 0..64), rgb in proptest::collection::vec(any::<u8>(), 0..64)) {
            let o = observation(depth.len() as u32, depth.clone(), rgb);
            let bytes = encode(&o, WireEncoding::Cbor);
            let back: Observation = decode(&bytes, "application/cbor", WireEncoding::Cbor).unwrap();
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            prop_assert_eq!(bits(&back.frames[0].depth), bits(&depth));
            prop_assert_eq!(&back.frames[0].rgb, &o.frames[0].rgb);
        }

        #[test]
        fn garbage_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
            let _ = decode::<ActRequest>(&bytes, "application/cbor", WireEncoding::Cbor);
            let _ = decode::<LeaseRequest>(&bytes, "application/json", WireEncoding::Json);
        }
    }

    #[test]
    fn buffers_are_byte_strings_and_encodings_are_checked() {
        let o = observation(256, vec![1.5; 256], vec![7; 768]);
        let bytes = encode(&o, WireEncoding::Cbor);
        // 256 f32 + 768 u8 as byte strings, plus a little framing.
        assert!(bytes.len() < 256 * 4 + 768 + 400, "{} bytes", bytes.len());
        let e = decode::<Observation>(&bytes, "application/json", WireEncoding::Cbor).unwrap_err();
        assert!(matches!(e, DecodeError::Encoding { .. }), "{e}");
        let e = decode::<Observation>(b"{}", "application/json", WireEncoding::Json).unwrap_err();
        assert!(e.to_string().contains("not a valid Observation"), "{e}");
        let ok: LeaseRequest = decode(
            br#"{"worker":"w"}"#,
            "application/json;x",
            WireEncoding::Json,
        )
        .unwrap();
        assert_eq!(ok.worker, "w");
    }
}
