//! Errors of the datagram encoder and decoder: small `Copy` enums that say what was wrong.

use crate::ValidationError;
use crate::datagram::{MAX_PAYLOAD_LEN, OLDEST_READ_VERSION, PROTOCOL_VERSION};

/// Why a datagram was rejected. Every variant names one check of the decoder, in the order the
/// decoder makes them (see the crate documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The datagram is longer than [`crate::MAX_DATAGRAM_LEN`].
    #[error("datagram of {len} bytes is over the maximum of {max} bytes")]
    TooLarge {
        /// Datagram length.
        len: usize,
        /// [`crate::MAX_DATAGRAM_LEN`].
        max: usize,
    },
    /// The datagram ends before the header, or before the payload and tag the header announces.
    #[error("truncated datagram: {got} bytes where {needed} are needed")]
    Truncated {
        /// Bytes needed: the header length, or header + payload + tag.
        needed: usize,
        /// Datagram length.
        got: usize,
    },
    /// The datagram is longer than header + payload + tag.
    #[error("datagram of {got} bytes is longer than the {expected} bytes its header announces")]
    TrailingBytes {
        /// Header + payload + tag.
        expected: usize,
        /// Datagram length.
        got: usize,
    },
    /// The first four bytes are not [`crate::MAGIC`]: not a racecars datagram.
    #[error("bad magic bytes {found:02x?}: not a racecars datagram")]
    BadMagic {
        /// The first four bytes.
        found: [u8; 4],
    },
    /// A protocol version this build does not speak.
    #[error(
        "unsupported protocol version {0} (this build writes version {PROTOCOL_VERSION} and reads {OLDEST_READ_VERSION} to {PROTOCOL_VERSION})"
    )]
    UnsupportedVersion(u8),
    /// A kind byte that names no [`crate::MessageKind`].
    #[error("unknown message kind {0}")]
    UnknownKind(u8),
    /// Flag bits this version does not define are set.
    #[error("unknown flag bits in flags byte {0:#04x}")]
    UnknownFlags(u8),
    /// The reserved header byte is not zero.
    #[error("reserved header byte is {0}, must be 0")]
    ReservedNotZero(u8),
    /// The header announces a payload longer than [`crate::MAX_PAYLOAD_LEN`].
    #[error("header announces a payload of {len} bytes, over the maximum of {MAX_PAYLOAD_LEN}")]
    PayloadTooLarge {
        /// The announced payload length.
        len: u32,
    },
    /// The CRC-32 does not match: the datagram was damaged.
    #[error("CRC-32 mismatch: damaged datagram")]
    BadChecksum,
    /// The HMAC-SHA256 tag does not match: another key, or a damaged or forged datagram.
    #[error("HMAC-SHA256 tag mismatch: wrong key, or a damaged or forged datagram")]
    BadTag,
    /// The receiver has a key but the datagram carries only a CRC-32.
    #[error("datagram carries only a CRC-32 but this receiver requires an HMAC-SHA256 tag")]
    MissingTag,
    /// The datagram carries an HMAC-SHA256 tag but the receiver has no key to check it.
    #[error("datagram carries an HMAC-SHA256 tag but this receiver has no key to check it")]
    NoKey,
    /// The payload does not decode as the announced kind, or the message fails
    /// [`crate::Message::validate`]; the text says which field.
    #[error("malformed payload: {0}")]
    Malformed(&'static str),
}

impl From<ValidationError> for DecodeError {
    fn from(e: ValidationError) -> Self {
        DecodeError::Malformed(e.0)
    }
}

/// Why a message could not be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// The message fails [`crate::Message::validate`]: no receiver would accept it.
    #[error("invalid message: {0}")]
    Invalid(ValidationError),
    /// The output buffer cannot hold the datagram ([`crate::MAX_DATAGRAM_LEN`] bytes always
    /// suffice).
    #[error("output buffer of {got} bytes is too small: the datagram needs {needed}")]
    BufferTooSmall {
        /// Datagram length.
        needed: usize,
        /// Buffer length.
        got: usize,
    },
    /// The payload is over [`crate::MAX_PAYLOAD_LEN`]. Cannot happen for a valid message (a
    /// test checks the largest); kept so that a future field cannot overflow silently.
    #[error("payload of {len} bytes is over the maximum of {MAX_PAYLOAD_LEN}")]
    PayloadTooLarge {
        /// Payload length.
        len: usize,
    },
    /// bincode failed to write the payload (cannot happen once the size is known).
    #[error("payload encoding failed")]
    Payload,
}

impl From<ValidationError> for EncodeError {
    fn from(e: ValidationError) -> Self {
        EncodeError::Invalid(e)
    }
}
