//! The datagram format: header, bincode payload, CRC-32 or HMAC-SHA256 tag (the byte layout is
//! in the crate documentation), with [`Encoder`] and [`decode`]. Neither allocates.

use bincode::config::{Configuration, Limit, LittleEndian, Varint};
use bincode::enc::write::SizeWriter;
use bincode::{Decode, Encode};
use hmac::Mac;

use crate::{
    Challenge, Command, DecodeError, EncodeError, Key, Message, MessageKind, StateEstimate, Truth,
};

/// First four bytes of every datagram: ASCII `RCAR`.
pub const MAGIC: [u8; 4] = *b"RCAR";
/// The protocol version this build writes. It reads this one and
/// [`OLDEST_READ_VERSION`] to it (see the crate documentation for what changed).
pub const PROTOCOL_VERSION: u8 = 4;
/// The oldest protocol version this build still reads: version 2, whose StateEstimate has
/// no confidences and no `Suspect` status (read with confidence 1, as car 0); version 3's
/// has no `car_id` (read as car 0).
pub const OLDEST_READ_VERSION: u8 = 2;
/// Header length in bytes.
pub const HEADER_LEN: usize = 36;
/// Length of the CRC-32 tag.
pub const CRC_TAG_LEN: usize = 4;
/// Length of the HMAC-SHA256 tag.
pub const HMAC_TAG_LEN: usize = 32;
/// Largest datagram: 1500-byte Ethernet MTU - 20 (IPv4 header) - 8 (UDP header), so a
/// datagram never needs IP fragmentation. The largest valid message fits with room to spare
/// (a test checks it).
pub const MAX_DATAGRAM_LEN: usize = 1472;
/// Largest payload, whatever the tag: [`MAX_DATAGRAM_LEN`] - [`HEADER_LEN`] - [`HMAC_TAG_LEN`].
pub const MAX_PAYLOAD_LEN: usize = MAX_DATAGRAM_LEN - HEADER_LEN - HMAC_TAG_LEN;
/// Flags bit 0: the tag is HMAC-SHA256 (set) or CRC-32 (clear).
pub const FLAG_HMAC: u8 = 0x01;

/// bincode's decode limit, in bytes of decoded data it lets a payload claim. It only guards
/// against a decoder bug turning a short payload into a huge claim: the payload itself is at
/// most [`MAX_PAYLOAD_LEN`] bytes and lists are bounded by their type.
pub const PAYLOAD_DECODE_LIMIT: usize = 4096;

/// The bincode configuration of the payload: `bincode::config::standard()` (little endian,
/// varint integers) with [`PAYLOAD_DECODE_LIMIT`].
pub const PAYLOAD_CONFIG: Configuration<LittleEndian, Varint, Limit<PAYLOAD_DECODE_LIMIT>> =
    bincode::config::standard().with_limit::<PAYLOAD_DECODE_LIMIT>();

/// Which tag ends the datagram (flags bit 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TagKind {
    /// CRC-32 (IEEE), 4 bytes: detects damage, authenticates nothing.
    Crc32,
    /// HMAC-SHA256 with the pre-shared [`Key`], 32 bytes.
    HmacSha256,
}

impl TagKind {
    /// Tag length in bytes.
    pub fn byte_len(self) -> usize {
        match self {
            TagKind::Crc32 => CRC_TAG_LEN,
            TagKind::HmacSha256 => HMAC_TAG_LEN,
        }
    }

    fn flags(self) -> u8 {
        match self {
            TagKind::Crc32 => 0,
            TagKind::HmacSha256 => FLAG_HMAC,
        }
    }
}

/// The fixed header of a datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Header {
    /// Protocol version: [`PROTOCOL_VERSION`] when written, as read when decoded.
    pub version: u8,
    /// Which message the payload holds.
    pub kind: MessageKind,
    /// Which tag ends the datagram.
    pub tag: TagKind,
    /// The sending [`Encoder`]'s id, random per process start.
    pub sender_id: u64,
    /// The sending [`Encoder`]'s sequence number: 0 for its first datagram, then +1 per
    /// datagram, whatever the kind.
    pub seq: u64,
    /// Payload length in bytes.
    pub payload_len: u32,
    /// The receiving session this datagram is for (see [`Challenge`]): 0 for none (no key,
    /// a challenge, or a keyed sender not challenged yet).
    pub session: u64,
}

impl Header {
    /// The header's bytes on the wire.
    pub fn to_bytes(&self) -> [u8; HEADER_LEN] {
        let mut b = [0u8; HEADER_LEN];
        b[0..4].copy_from_slice(&MAGIC);
        b[4] = self.version;
        b[5] = self.kind.as_byte();
        b[6] = self.tag.flags();
        b[7] = 0;
        b[8..16].copy_from_slice(&self.sender_id.to_le_bytes());
        b[16..24].copy_from_slice(&self.seq.to_le_bytes());
        b[24..28].copy_from_slice(&self.payload_len.to_le_bytes());
        b[28..36].copy_from_slice(&self.session.to_le_bytes());
        b
    }

    /// Reads and checks a header: magic, version, kind, flags, reserved byte, payload length.
    pub fn parse(b: &[u8; HEADER_LEN]) -> Result<Self, DecodeError> {
        let [m0, m1, m2, m3, version, kind, flags, reserved, rest @ ..] = *b;
        if [m0, m1, m2, m3] != MAGIC {
            return Err(DecodeError::BadMagic {
                found: [m0, m1, m2, m3],
            });
        }
        if !(OLDEST_READ_VERSION..=PROTOCOL_VERSION).contains(&version) {
            return Err(DecodeError::UnsupportedVersion(version));
        }
        let kind = MessageKind::from_byte(kind).ok_or(DecodeError::UnknownKind(kind))?;
        let tag = match flags {
            0 => TagKind::Crc32,
            FLAG_HMAC => TagKind::HmacSha256,
            _ => return Err(DecodeError::UnknownFlags(flags)),
        };
        if reserved != 0 {
            return Err(DecodeError::ReservedNotZero(reserved));
        }
        let (sender, rest) = rest.split_at(8);
        let (seq, rest) = rest.split_at(8);
        let (len, session) = rest.split_at(4);
        let le8 = |s: &[u8]| {
            let mut a = [0u8; 8];
            a.copy_from_slice(s);
            u64::from_le_bytes(a)
        };
        let payload_len = u32::from_le_bytes([len[0], len[1], len[2], len[3]]);
        if payload_len as usize > MAX_PAYLOAD_LEN {
            return Err(DecodeError::PayloadTooLarge { len: payload_len });
        }
        Ok(Header {
            version,
            kind,
            tag,
            sender_id: le8(sender),
            seq: le8(seq),
            payload_len,
            session: le8(session),
        })
    }

    /// Length of the whole datagram this header announces.
    pub fn datagram_len(&self) -> usize {
        HEADER_LEN + self.payload_len as usize + self.tag.byte_len()
    }
}

/// Writes datagrams for one sender: holds its id, its sequence counter and its key.
///
/// One counter per encoder (per sender), shared by all message kinds: a receiver filters
/// duplicates and reordering per sender (see [`crate::SequenceFilter`]).
#[derive(Debug, Clone)]
pub struct Encoder {
    sender_id: u64,
    seq: u64,
    key: Option<Key>,
    /// The session written in every header: the last challenge taken, or 0.
    session: u64,
    /// `answers_seq` of the challenge taken last.
    answered: Option<u64>,
    /// Challenges taken.
    challenges_taken: u64,
}

impl Encoder {
    /// An encoder with a given sender id. Services should use [`Encoder::with_random_sender`]
    /// so that a restarted process is a new sender to its receivers; a fixed id suits
    /// tests and replays.
    pub fn new(sender_id: u64, key: Option<Key>) -> Self {
        Self {
            sender_id,
            seq: 0,
            key,
            session: 0,
            answered: None,
            challenges_taken: 0,
        }
    }

    /// An encoder with a random sender id (from the thread RNG, seeded by the OS).
    pub fn with_random_sender(key: Option<Key>) -> Self {
        Self::new(rand::random(), key)
    }

    /// The sender id written in every header.
    pub fn sender_id(&self) -> u64 {
        self.sender_id
    }

    /// The sequence number the next datagram will carry.
    pub fn next_seq(&self) -> u64 {
        self.seq
    }

    /// The session written in the headers: the one the last challenge taken named, or 0.
    pub fn session(&self) -> u64 {
        self.session
    }

    /// Challenges taken so far (each one a receiver that started, or restarted, a session).
    pub fn challenges_taken(&self) -> u64 {
        self.challenges_taken
    }

    /// Takes a receiver's [`Challenge`]: from now on the headers carry its session. Only a
    /// keyed encoder takes one, and only when it names this encoder's sender id and answers a
    /// datagram this encoder sent after the one the previously taken challenge answered
    /// (so a recorded challenge, or one overtaken by a newer, changes nothing). Returns
    /// whether it was taken. The challenge must come from a datagram that passed [`decode`]
    /// with this encoder's key; [`Encoder::take_challenge_datagram`] does both.
    pub fn take_challenge(&mut self, c: &Challenge) -> bool {
        let fresh = self.key.is_some()
            && c.session != 0
            && c.sender_id == self.sender_id
            && c.answers_seq < self.seq
            && self.answered.is_none_or(|a| c.answers_seq > a);
        if fresh {
            self.session = c.session;
            self.answered = Some(c.answers_seq);
            self.challenges_taken += 1;
        }
        fresh
    }

    /// Decodes `datagram` with this encoder's key and takes it if it is a [`Challenge`]
    /// ([`Encoder::take_challenge`]). For the socket a sender sends from: whatever else
    /// arrives there is an error or `Ok(false)`.
    pub fn take_challenge_datagram(&mut self, datagram: &[u8]) -> Result<bool, DecodeError> {
        match decode(datagram, self.key.as_ref())? {
            (_, Message::Challenge(c)) => Ok(self.take_challenge(&c)),
            _ => Ok(false),
        }
    }

    /// Which tag this encoder writes.
    pub fn tag_kind(&self) -> TagKind {
        if self.key.is_some() {
            TagKind::HmacSha256
        } else {
            TagKind::Crc32
        }
    }

    /// Writes `msg` as one datagram at the start of `out` and returns its length; the
    /// sequence number advances only when this succeeds. `out` of [`MAX_DATAGRAM_LEN`] bytes
    /// is always large enough.
    pub fn encode(&mut self, msg: &Message, out: &mut [u8]) -> Result<usize, EncodeError> {
        msg.validate()?;
        let payload_len = match msg {
            Message::StateEstimate(m) => payload_size(m),
            Message::Command(m) => payload_size(m),
            Message::Truth(m) => payload_size(m),
            Message::Challenge(m) => payload_size(m),
        }?;
        if payload_len > MAX_PAYLOAD_LEN {
            return Err(EncodeError::PayloadTooLarge { len: payload_len });
        }
        let header = Header {
            version: PROTOCOL_VERSION,
            kind: msg.kind(),
            tag: self.tag_kind(),
            sender_id: self.sender_id,
            seq: self.seq,
            // At most MAX_PAYLOAD_LEN, so it fits.
            payload_len: payload_len as u32,
            // A challenge answers whoever asked; it is for no session of its own.
            session: match msg {
                Message::Challenge(_) => 0,
                _ => self.session,
            },
        };
        let total = header.datagram_len();
        let got = out.len();
        let out = out
            .get_mut(..total)
            .ok_or(EncodeError::BufferTooSmall { needed: total, got })?;
        let (body, tag) = out.split_at_mut(HEADER_LEN + payload_len);
        body[..HEADER_LEN].copy_from_slice(&header.to_bytes());
        let payload = &mut body[HEADER_LEN..];
        let written = match msg {
            Message::StateEstimate(m) => bincode::encode_into_slice(m, payload, PAYLOAD_CONFIG),
            Message::Command(m) => bincode::encode_into_slice(m, payload, PAYLOAD_CONFIG),
            Message::Truth(m) => bincode::encode_into_slice(m, payload, PAYLOAD_CONFIG),
            Message::Challenge(m) => bincode::encode_into_slice(m, payload, PAYLOAD_CONFIG),
        }
        .map_err(|_| EncodeError::Payload)?;
        if written != payload_len {
            return Err(EncodeError::Payload);
        }
        match &self.key {
            None => tag.copy_from_slice(&crc32fast::hash(body).to_le_bytes()),
            Some(key) => {
                let mut mac = key.mac();
                mac.update(body);
                tag.copy_from_slice(&mac.finalize().into_bytes());
            }
        }
        self.seq = self.seq.wrapping_add(1);
        Ok(total)
    }
}

fn payload_size<T: Encode>(m: &T) -> Result<usize, EncodeError> {
    let mut size = SizeWriter::default();
    bincode::encode_into_writer(m, &mut size, PAYLOAD_CONFIG).map_err(|_| EncodeError::Payload)?;
    Ok(size.bytes_written)
}

/// Reads one datagram and checks it, in this order: length limit, header (magic, version,
/// kind, flags, reserved byte, payload length), exact length, tag policy, tag, payload, and
/// [`Message::validate`]. With `key`, only HMAC-SHA256 datagrams made with that key are
/// accepted; without, only CRC-32 ones (an HMAC tag cannot be checked without the key, so it
/// is [`DecodeError::NoKey`], not silently trusted). Never panics, never allocates.
pub fn decode(datagram: &[u8], key: Option<&Key>) -> Result<(Header, Message), DecodeError> {
    let got = datagram.len();
    if got > MAX_DATAGRAM_LEN {
        return Err(DecodeError::TooLarge {
            len: got,
            max: MAX_DATAGRAM_LEN,
        });
    }
    let header_bytes: &[u8; HEADER_LEN] = datagram
        .get(..HEADER_LEN)
        .and_then(|h| h.try_into().ok())
        .ok_or(DecodeError::Truncated {
            needed: HEADER_LEN,
            got,
        })?;
    let header = Header::parse(header_bytes)?;
    let expected = header.datagram_len();
    if got < expected {
        return Err(DecodeError::Truncated {
            needed: expected,
            got,
        });
    }
    if got > expected {
        return Err(DecodeError::TrailingBytes { expected, got });
    }
    let (body, tag) = datagram.split_at(HEADER_LEN + header.payload_len as usize);
    match (header.tag, key) {
        (TagKind::Crc32, Some(_)) => return Err(DecodeError::MissingTag),
        (TagKind::HmacSha256, None) => return Err(DecodeError::NoKey),
        (TagKind::Crc32, None) => {
            if crc32fast::hash(body).to_le_bytes() != tag {
                return Err(DecodeError::BadChecksum);
            }
        }
        (TagKind::HmacSha256, Some(key)) => {
            let mut mac = key.mac();
            mac.update(body);
            // Constant-time comparison.
            mac.verify_slice(tag).map_err(|_| DecodeError::BadTag)?;
        }
    }
    let payload = &body[HEADER_LEN..];
    let msg = match header.kind {
        MessageKind::StateEstimate if header.version == 2 => {
            Message::StateEstimate(decode_payload::<crate::v2::StateEstimateV2>(payload)?.into())
        }
        MessageKind::StateEstimate if header.version == 3 => {
            Message::StateEstimate(decode_payload::<crate::v3::StateEstimateV3>(payload)?.into())
        }
        MessageKind::StateEstimate => {
            Message::StateEstimate(decode_payload::<StateEstimate>(payload)?)
        }
        MessageKind::Command => Message::Command(decode_payload::<Command>(payload)?),
        MessageKind::Truth => Message::Truth(decode_payload::<Truth>(payload)?),
        MessageKind::Challenge => Message::Challenge(decode_payload::<Challenge>(payload)?),
    };
    msg.validate()?;
    Ok((header, msg))
}

fn decode_payload<T: Decode<()>>(payload: &[u8]) -> Result<T, DecodeError> {
    use bincode::error::DecodeError as E;
    let (m, used) = bincode::decode_from_slice(payload, PAYLOAD_CONFIG).map_err(|e| {
        DecodeError::Malformed(match e {
            E::UnexpectedEnd { .. } => "payload ends inside a field",
            E::LimitExceeded => "payload claims more than the decode limit",
            E::InvalidIntegerType { .. } => "varint prefix too wide for its field",
            E::UnexpectedVariant { .. } => "unknown enum variant",
            E::Other(reason) => reason,
            _ => "payload does not decode",
        })
    })?;
    if used != payload.len() {
        return Err(DecodeError::Malformed(
            "payload has bytes after the message",
        ));
    }
    Ok(m)
}
