//! Messages and wire format of racecars.
//!
//! The VPU, the VCU, the car link and the simulator exchange [`Message`]s, one per UDP
//! datagram. This crate owns the messages ([`messages`]), what makes one valid
//! ([`Message::validate`]), the datagram format ([`Encoder`], [`decode`]) and the receiving
//! side's session check, duplicate filter and counters ([`Receiver`]). It does no I/O and
//! neither encoding nor decoding allocates: lists are [`BoundedVec`]s stored inline.
//!
//! ```
//! use racecars_protocol::{Command, Encoder, Key, MAX_DATAGRAM_LEN, Message, Receiver, Timestamp};
//!
//! let key = Key::from_hex("000102030405060708090a0b0c0d0e0f").unwrap();
//! let mut tx = Encoder::with_random_sender(Some(key.clone()));
//! let mut rx = Receiver::new(Some(key), 16);
//!
//! let cmd = Message::Command(Command {
//!     seq: 1,
//!     steering: 0.1,
//!     duty_cycle: 0.3,
//!     estimate_seq: 41,
//!     issue_time: Timestamp(1_000),
//! });
//! let mut buf = [0u8; MAX_DATAGRAM_LEN];
//! // A keyed receiver refuses a sender it has not challenged yet, and says what to answer.
//! let n = tx.encode(&cmd, &mut buf).unwrap(); // then socket.send(&buf[..n])
//! let refused = rx.try_receive(&buf[..n]).unwrap_err();
//! let challenge = rx.challenge_for(&refused, 0.0).unwrap(); // sent back to the source
//! assert!(tx.take_challenge(&challenge)); // the sender reads it on its socket
//! let n = tx.encode(&cmd, &mut buf).unwrap();
//! let (header, msg) = rx.receive(&buf[..n]).unwrap();
//! assert_eq!((header.sender_id, msg), (tx.sender_id(), cmd));
//! // The same datagram again is a duplicate, dropped and counted.
//! assert!(rx.receive(&buf[..n]).is_none());
//! assert_eq!(rx.counters().duplicates, 1);
//! ```
//!
//! # Datagram format, version 4
//!
//! Everything is little-endian. A datagram is a 36-byte header, the payload, and a tag:
//!
//! | offset | size | field | value |
//! |---:|---:|---|---|
//! | 0 | 4 | magic | ASCII `RCAR`: `52 43 41 52` ([`MAGIC`]) |
//! | 4 | 1 | version | `04` ([`PROTOCOL_VERSION`]) when written; `02`, `03` and `04` are read (below), any other value is rejected |
//! | 5 | 1 | kind | `01` StateEstimate, `02` Command, `03` Truth, `04` Challenge ([`MessageKind`]) |
//! | 6 | 1 | flags | bit 0: tag is HMAC-SHA256 (1) or CRC-32 (0); bits 1–7 must be 0 |
//! | 7 | 1 | reserved | must be `00` |
//! | 8 | 8 | sender id | `u64`, random per process start ([`Encoder::with_random_sender`]) |
//! | 16 | 8 | sequence | `u64`: 0 for the sender's first datagram, +1 per datagram of any kind |
//! | 24 | 4 | payload length *n* | `u32`, at most 1404 ([`MAX_PAYLOAD_LEN`]) |
//! | 28 | 8 | session | `u64`: the receiver's session this datagram is for (below); 0 for none |
//! | 36 | *n* | payload | the message, bincode (below) |
//! | 36 + *n* | 4 or 32 | tag | over bytes 0 .. 36 + *n* (header and payload) |
//!
//! The datagram is exactly 36 + *n* + tag length bytes, and at most 1472 bytes
//! ([`MAX_DATAGRAM_LEN`]: a 1500-byte Ethernet MTU less the IPv4 and UDP headers, so no IP
//! fragmentation). The largest valid messages are far below it: a [`StateEstimate`] with
//! [`MAX_OBSTACLES`] obstacles has a payload of at most 1247 bytes, a [`Truth`] with
//! [`MAX_CARS`] cars at most 1183 bytes (1251 bytes with header and HMAC tag). Version 1
//! had no session field (a 28-byte header); it is rejected.
//!
//! **Versions.** Version 4 differs from version 3 in the StateEstimate payload only: it gains
//! `car_id` (u32, last), the car the estimate is about, for races of several cars (one
//! estimate per car per frame, the other cars in its obstacles). Version 3 differs from
//! version 2 in the StateEstimate payload only: the [`Obstacle`] gains `confidence` (f64,
//! after `width`), the [`StateEstimate`] gains `confidence` (f64, after `obstacles`), and
//! [`TrackingStatus`] gains `03` Suspect. Command, Truth and Challenge payloads are the same
//! in all three. A decoder reads a version-3 StateEstimate in the version-3 layout as car 0,
//! and a version-2 one in the version-2 layout (status `03` is malformed there) as car 0
//! with confidence 1 (0 when Lost) and its obstacles confidence 1. Encoders write version 4
//! only, so an older receiver rejects what this build sends: update the VCU with the VPU.
//!
//! **Tag.** Without a key: CRC-32 (IEEE 802.3, the zlib/PNG one: reflected polynomial
//! `0xEDB88320`, initial value and final xor `0xFFFFFFFF`; check value of `"123456789"` is
//! `0xCBF43926`), written as a little-endian `u32`. With a pre-shared [`Key`]: HMAC-SHA256
//! (RFC 2104) of the same bytes, the full 32 bytes in the order SHA-256 outputs them, and
//! flags bit 0 set. Because the flags byte and the session are inside the authenticated
//! bytes, an attacker can neither downgrade a datagram to CRC-32 nor move it to another
//! session without being caught.
//!
//! **Policy.** A receiver with a key accepts only HMAC-SHA256 datagrams made with that key:
//! a CRC-32 datagram is [`DecodeError::MissingTag`], a wrong tag [`DecodeError::BadTag`]. A
//! receiver without a key accepts only CRC-32 datagrams: an HMAC datagram is
//! [`DecodeError::NoKey`], since its tag cannot be checked and trusting it unchecked would
//! hide a configuration mistake. CRC-32 only detects damage; anyone on the network can
//! forge such a datagram.
//!
//! **Checks**, in this order (the first failing one is the error): length at most 1472
//! ([`DecodeError::TooLarge`]); at least 36 bytes ([`DecodeError::Truncated`]); magic
//! ([`DecodeError::BadMagic`]); version ([`DecodeError::UnsupportedVersion`]); kind
//! ([`DecodeError::UnknownKind`]); flags ([`DecodeError::UnknownFlags`]); reserved byte
//! ([`DecodeError::ReservedNotZero`]); payload length at most 1404
//! ([`DecodeError::PayloadTooLarge`]); datagram length exactly 36 + *n* + tag
//! ([`DecodeError::Truncated`] or [`DecodeError::TrailingBytes`]); tag policy
//! ([`DecodeError::MissingTag`], [`DecodeError::NoKey`]); tag ([`DecodeError::BadChecksum`],
//! [`DecodeError::BadTag`]); payload decodes as the kind and uses exactly *n* bytes, and the
//! message passes [`Message::validate`] ([`DecodeError::Malformed`]). The decoder takes any
//! session value; the [`Receiver`] checks it next (below), then the sequence.
//!
//! **Sequence.** One counter per [`Encoder`], that is per sender, shared by all kinds. A
//! receiver accepts a datagram whose sequence number is above the newest it accepted from
//! that sender, and drops the others as duplicates (equal) or stale (older); a sender id it
//! does not know starts afresh ([`SequenceFilter`]).
//!
//! **Sessions (keyed links only).** A keyed [`Receiver`] draws a random non-zero 64-bit
//! session when it starts, and accepts a data datagram (kinds 1 to 3) only when its header
//! carries that session. The exchange:
//!
//! 1. A sender starts with session 0. Its first datagram to a receiver is authentic but for
//!    no session: the receiver drops it ([`Rejection::WrongSession`], counted as
//!    `unchallenged`) and answers the datagram's source address with a [`Challenge`]
//!    datagram (kind 4, HMAC-tagged with the same key, its own header's session 0) that
//!    names the sender id, the sequence number it answers, and the receiver's session. The
//!    receiver challenges one sender id at most every 20 ms
//!    ([`Receiver::CHALLENGE_INTERVAL_S`]), and at most 200 times a second in all
//!    ([`Receiver::MAX_CHALLENGES_PER_S`]).
//! 2. The sender reads challenges on the socket it sends from. It takes one
//!    ([`Encoder::take_challenge`]) only when the tag is good, the sender id is its own, and
//!    the sequence number answered is one it has sent, above the one the previously taken
//!    challenge answered. From its next datagram on, the header carries the new session.
//! 3. A receiver that restarts has a new session: the sender's datagrams, still on the old
//!    one, are dropped as `wrong_session` and challenged, and the sender moves over. A
//!    sender that restarts has a new sender id, starts at session 0, and is challenged.
//!
//! So one round trip is lost when either end starts. One [`Encoder`] sends to one receiver.
//! Without a key the session is not used: encoders write 0, receivers do not check it.
//!
//! **Threat model.** The attacker can read, record, replay, drop and inject datagrams on the
//! network between the units, but does not have the key.
//!
//! What a key protects against:
//! - *Forgery and tampering:* no datagram is accepted that was not made with the key
//!   (HMAC-SHA256 over header and payload; tag kind, sender id, sequence and session
//!   included).
//! - *Replay within a session:* a datagram whose sequence number is not newer than its
//!   sender's newest is dropped (`duplicates`, `stale`).
//! - *Replay across sessions:* a recording of an earlier session carries that session's
//!   number under its tag, so a new receiver drops every datagram of it (`wrong_session`;
//!   the test `a_recorded_session_is_refused_by_a_new_one`). Answering the challenges does
//!   not help the attacker: moving a datagram to the new session needs the key. A recorded
//!   challenge, replayed to a sender, names an old sender id or answers an older datagram,
//!   and is ignored.
//!
//! What it does not protect against:
//! - *Reading:* nothing is encrypted; anyone on the path sees the car's state and commands.
//! - *Denial of service:* an attacker who can drop or delay datagrams can stop the car (it
//!   stops when estimates go stale, which is the safe outcome), and a flood costs the
//!   receiver an HMAC check per datagram (each rejected datagram is counted by its fault).
//! - *Delay within a session:* a datagram held back and delivered late, but before any newer
//!   one from its sender, is accepted; the VCU's watchdog and its estimate-age check bound
//!   what that can do.
//! - *More live senders than the receiver's table* (`net.max_senders`): a sender evicted
//!   from a full table starts afresh, so its own older datagrams of the same session could
//!   be replayed once. Only keyed senders of the current session get into the table, so
//!   this needs more legitimate senders than slots.
//! - *A stolen key:* whoever has the key is a legitimate sender. Keys come from a file named
//!   in the config (never the command line); keep it readable by the services only.
//!
//! Without a key, CRC-32 only detects damage and protects against none of the above: the
//! services refuse to bind or send beyond loopback then, unless `--insecure`
//! ([`check_exposure`]).
//!
//! ## Payload
//!
//! The payload is the message struct alone (the kind byte says which), encoded by bincode
//! 2.0 with `bincode::config::standard()` ([`PAYLOAD_CONFIG`]), which is:
//!
//! - **struct**: its fields in declaration order, nothing between them (no names, no padding);
//!   a one-field tuple struct such as [`Timestamp`] is just its field.
//! - **`f64`**: 8 bytes, IEEE 754 binary64, little-endian.
//! - **`u32`, `u64`** and list lengths: a varint. A value up to 250 is one byte, the value.
//!   Otherwise a prefix byte and the value little-endian: `FB` + 2 bytes (up to `0xFFFF`),
//!   `FC` + 4 bytes (up to `0xFFFF_FFFF`), `FD` + 8 bytes (a `u64` field only). Write the
//!   shortest form; a decoder also accepts a longer one if it fits the field (`FD` in a
//!   `u32` field is malformed), and rejects prefix bytes `FE` and `FF`.
//! - **enum**: the variant index (from 0, in declaration order) as a `u32` varint, then the
//!   variant's fields.
//! - **array `[T; N]`**: its N items, no length.
//! - **list** ([`ObstacleList`], [`CarList`]): the number of items as a `u64` varint, then the
//!   items. A length over the list's capacity is malformed.
//!
//! So the three payloads are (varint sizes are 1 to 9 bytes, see above):
//!
//! | message | fields, in order |
//! |---|---|
//! | [`StateEstimate`] | `frame_seq` u64, `capture_time` u64 ns, `send_time` u64 ns, `pose` (x, y, yaw: 3 × f64), `vx` f64, `vy` f64, `yaw_rate` f64, `variances` 6 × f64, `status` ([`TrackingStatus`]: `00` Tracking, `01` + u32 Coasting(frames), `02` Lost, `03` Suspect), `obstacles` list of ≤ 16 [`Obstacle`], `confidence` f64 in [0, 1], `car_id` u32 |
//! | [`Obstacle`] | `id` u32, `pose` 3 × f64, `vx` f64, `vy` f64, `length` f64, `width` f64, `confidence` f64 in [0, 1] |
//! | [`Command`] | `seq` u64, `steering` f64, `duty_cycle` f64, `estimate_seq` u64, `issue_time` u64 ns |
//! | [`Truth`] | `sim_time` u64 ns, `cars` list of ≤ 17 [`CarTruth`] |
//! | [`Challenge`] | `sender_id` u64, `answers_seq` u64, `session` u64 (non-zero) |
//! | [`CarTruth`] | `id` u32, `pose` 3 × f64, `vx` f64, `vy` f64, `yaw_rate` f64, `length` f64, `width` f64 |
//!
//! A decoded message must also be valid: every float finite, variances ≥ 0, confidences in
//! [0, 1], obstacle and car length and width > 0, a challenge's session non-zero
//! ([`Message::validate`]).
//!
//! ## Example
//!
//! Sender `0x0123456789ABCDEF`, sequence 5, no key,
//! `Command { seq: 7, steering: 0.25, duty_cycle: 0.5, estimate_seq: 300, issue_time:
//! Timestamp(1_000_000_000) }` is this 65-byte datagram (the test `golden_command_datagram`
//! checks it):
//!
//! ```text
//! 52 43 41 52 04 02 00 00                          magic, version 4, kind 2, flags 0, reserved
//! ef cd ab 89 67 45 23 01                          sender id
//! 05 00 00 00 00 00 00 00                          sequence 5
//! 19 00 00 00                                      payload length 25
//! 00 00 00 00 00 00 00 00                          session 0 (no key)
//! 07                                               seq 7
//! 00 00 00 00 00 00 d0 3f                          steering 0.25
//! 00 00 00 00 00 00 e0 3f                          duty_cycle 0.5
//! fb 2c 01                                         estimate_seq 300
//! fc 00 ca 9a 3b                                   issue_time 1 000 000 000
//! 16 9a 84 de                                      CRC-32
//! ```
#![warn(missing_docs)]

mod bounded;
pub mod carlink;
mod datagram;
mod error;
mod exposure;
mod key;
pub mod messages;
mod receive;
mod v2;
mod v3;
mod validate;

pub use bounded::{BoundedVec, CapacityError, OVER_CAPACITY};
pub use datagram::{
    CRC_TAG_LEN, Encoder, FLAG_HMAC, HEADER_LEN, HMAC_TAG_LEN, Header, MAGIC, MAX_DATAGRAM_LEN,
    MAX_PAYLOAD_LEN, OLDEST_READ_VERSION, PAYLOAD_CONFIG, PAYLOAD_DECODE_LIMIT, PROTOCOL_VERSION,
    TagKind, decode,
};
pub use error::{DecodeError, EncodeError};
pub use exposure::{Exposure, ExposureError, check_all_exposures, check_exposure};
pub use key::{Key, KeyError};
pub use messages::*;
pub use receive::{Acceptance, ReceiveCounters, Receiver, Rejection, SequenceFilter};
pub use validate::ValidationError;
