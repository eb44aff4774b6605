//! The CDR encoding ros2-client puts on the wire: RustDDS's `CDRSerializerAdapter` (little
//! endian, XCDR1) for what a `Publisher` writes, and its decoder for what a `Subscription` reads.
//! The bytes here are the serialized payload after the 4-byte encapsulation header
//! (`00 01 00 00`, CDR_LE) that RustDDS adds in front of them on the wire.

use ros2_client::dds::rustdds::no_key::SerializerAdapter;
use ros2_client::dds::rustdds::serialization::{
    deserialize_from_cdr_with_rep_id, CDRSerializerAdapter,
};
use ros2_client::dds::rustdds::RepresentationIdentifier;
use serde::de::DeserializeOwned;
use serde::Serialize;

/// A CDR encoding or decoding failure.
#[derive(Debug, thiserror::Error)]
#[error("CDR: {0}")]
pub struct CdrError(String);

/// The payload a ros2-client `Publisher<T>` writes for `value` (little-endian CDR).
pub fn to_bytes<T: Serialize>(value: &T) -> Result<Vec<u8>, CdrError> {
    <CDRSerializerAdapter<T> as SerializerAdapter<T>>::to_bytes(value)
        .map(|b| b.to_vec())
        .map_err(|e| CdrError(e.to_string()))
}

/// Decodes a little-endian CDR payload as a ros2-client `Subscription<T>` does; also returns the
/// bytes consumed.
pub fn from_bytes<T: DeserializeOwned>(bytes: &[u8]) -> Result<(T, usize), CdrError> {
    deserialize_from_cdr_with_rep_id::<T>(bytes, RepresentationIdentifier::CDR_LE)
        .map_err(|e| CdrError(e.to_string()))
}
