//! CDR, the bytes of a message on the wire and in a bag: the 4-byte encapsulation header (`00 01
//! 00 00`, little-endian plain CDR, what every ROS 2 RMW writes), the serde-encoded payload in
//! `.msg` field order, zero padding to a multiple of 4 (as RustDDS sends it).

use serde::de::DeserializeOwned;
use serde::Serialize;

/// Encapsulation header of little-endian plain CDR.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Why bytes did not decode as a message.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[error("{0}")]
pub struct CdrError(pub String);

/// Serialise a message as RustDDS puts it on the wire.
pub fn cdr_encode<T: Serialize>(msg: &T) -> Vec<u8> {
    let payload = cdr_encoding::to_vec::<T, byteorder::LittleEndian>(msg).expect("qvec messages always serialise");
    let mut out = Vec::with_capacity(8 + payload.len());
    out.extend_from_slice(&CDR_LE_HEADER);
    out.extend_from_slice(&payload);
    while out.len() % 4 != 0 {
        out.push(0);
    }
    out
}

/// Decode CDR bytes with their encapsulation header (little- or big-endian plain CDR). Every
/// length in the payload is checked against the bytes there are, so a corrupt one is an error,
/// not an allocation.
pub fn cdr_decode<T: DeserializeOwned>(data: &[u8]) -> Result<T, CdrError> {
    cdr_decode_counted(data).map(|(v, _)| v)
}

/// [`cdr_decode`], with the payload bytes the message took (the rest is padding or trailing data).
pub(crate) fn cdr_decode_counted<T: DeserializeOwned>(data: &[u8]) -> Result<(T, usize), CdrError> {
    if data.len() < 4 {
        return Err(CdrError(format!("CDR message of {} bytes has no encapsulation header", data.len())));
    }
    let payload = &data[4..];
    let r = match (data[0], data[1]) {
        (0x00, 0x01) => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(payload),
        (0x00, 0x00) => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(payload),
        (a, b) => return Err(CdrError(format!("unsupported CDR encapsulation {a:02x} {b:02x} (expected 00 01, little-endian CDR)"))),
    };
    r.map_err(|e| CdrError(format!("CDR decode: {e}")))
}
