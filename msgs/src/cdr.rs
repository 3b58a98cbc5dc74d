//! CDR (XCDR1) encoding with the 4-byte RTPS encapsulation header, as bags store messages.

use crate::RosMessage;
use byteorder::{BigEndian, LittleEndian};

/// Encapsulation header for plain CDR, little endian (`CDR_LE`).
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// Encapsulation header for plain CDR, big endian (`CDR_BE`).
pub const CDR_BE_HEADER: [u8; 4] = [0x00, 0x00, 0x00, 0x00];

/// Why bytes could not be turned into a message (or back).
#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    #[error("{type_name}: message is {len} bytes, shorter than the 4-byte encapsulation header")]
    TooShort { type_name: String, len: usize },
    #[error(
        "{type_name}: unsupported encapsulation {kind:#06x} (only plain CDR, little or big endian, is supported)"
    )]
    Encapsulation { type_name: String, kind: u16 },
    #[error("{type_name}: cannot decode {len} CDR bytes: {reason}")]
    Decode {
        type_name: String,
        len: usize,
        reason: String,
    },
    #[error("{type_name}: cannot encode: {reason}")]
    Encode { type_name: String, reason: String },
}

/// Byte order named by an encapsulation header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Endian {
    Little,
    Big,
}

fn endian_of(type_name: &str, bytes: &[u8]) -> Result<Endian, CdrError> {
    if bytes.len() < 4 {
        return Err(CdrError::TooShort {
            type_name: type_name.to_owned(),
            len: bytes.len(),
        });
    }
    match u16::from_be_bytes([bytes[0], bytes[1]]) {
        0x0001 => Ok(Endian::Little),
        0x0000 => Ok(Endian::Big),
        kind => Err(CdrError::Encapsulation {
            type_name: type_name.to_owned(),
            kind,
        }),
    }
}

/// Serialises a message as little-endian CDR with its encapsulation header.
pub fn to_cdr<T: RosMessage>(msg: &T) -> Result<Vec<u8>, CdrError> {
    let mut out = Vec::with_capacity(64);
    out.extend_from_slice(&CDR_LE_HEADER);
    // The serializer aligns relative to the bytes it wrote itself, so writing after the
    // header keeps the XCDR1 alignment rules (offsets from the start of the body).
    cdr_encoding::to_writer::<T, LittleEndian, _>(&mut out, msg).map_err(|e| CdrError::Encode {
        type_name: T::type_name(),
        reason: e.to_string(),
    })?;
    Ok(out)
}

/// Deserialises a message from CDR bytes with an encapsulation header (either endianness).
pub fn from_cdr<T: RosMessage>(bytes: &[u8]) -> Result<T, CdrError> {
    let endian = endian_of(&T::type_name(), bytes)?;
    let body = &bytes[4..];
    let decoded = match endian {
        Endian::Little => cdr_encoding::from_bytes::<T, LittleEndian>(body),
        Endian::Big => cdr_encoding::from_bytes::<T, BigEndian>(body),
    };
    decoded
        .map(|(msg, _consumed)| msg)
        .map_err(|e| CdrError::Decode {
            type_name: T::type_name(),
            len: bytes.len(),
            reason: e.to_string(),
        })
}
