//! The receiving side: [`SequenceFilter`] drops duplicated and reordered datagrams per sender,
//! [`ReceiveCounters`] counts what came in, and [`Receiver`] combines them with [`decode`].

use serde::{Deserialize, Serialize};

use crate::{Challenge, DecodeError, Encoder, Header, Key, Message, MessageKind, decode};

/// What [`SequenceFilter::accept`] decided about a datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Acceptance {
    /// Newer than anything accepted from its sender: use it.
    Accepted,
    /// The first datagram of a sender not in the table (a new process, or one evicted
    /// earlier): use it. When the table was full, `evicted` is the sender dropped to make room.
    NewSender {
        /// The sender that was dropped from the table, if one was.
        evicted: Option<u64>,
    },
    /// The same sequence number as the newest accepted from its sender: drop it.
    Duplicate,
    /// Older than the newest accepted from its sender (reordered or replayed): drop it.
    Stale,
}

impl Acceptance {
    /// Whether the datagram is to be used ([`Acceptance::Accepted`] or
    /// [`Acceptance::NewSender`]).
    pub fn is_accepted(self) -> bool {
        matches!(self, Acceptance::Accepted | Acceptance::NewSender { .. })
    }
}

#[derive(Debug, Clone, Copy)]
struct Slot {
    sender_id: u64,
    newest_seq: u64,
    /// Value of the filter's tick when this sender last had a datagram accepted.
    last_accepted: u64,
}

/// Keeps, for each of the most recent senders, the newest sequence number accepted, and
/// accepts a datagram only when it is newer.
///
/// Sequence numbers are per sender (one counter per [`crate::Encoder`], shared by all kinds).
/// The table has a fixed number of slots, allocated by [`SequenceFilter::new`]; nothing is
/// allocated afterwards. When a new sender arrives and the table is full, the sender whose
/// last accepted datagram is the oldest is evicted (least recently heard from). An evicted
/// sender that comes back is a [`Acceptance::NewSender`] again, so its next datagram is
/// accepted whatever its sequence number: give the table more slots than there are live
/// senders (a restarted process leaves its old id behind until it is evicted).
#[derive(Debug, Clone)]
pub struct SequenceFilter {
    slots: Vec<Slot>,
    capacity: usize,
    tick: u64,
}

impl SequenceFilter {
    /// Slots of [`SequenceFilter::default`].
    pub const DEFAULT_SENDERS: usize = 16;

    /// A filter that remembers up to `max_senders` senders (at least 1).
    pub fn new(max_senders: usize) -> Self {
        let capacity = max_senders.max(1);
        Self {
            slots: Vec::with_capacity(capacity),
            capacity,
            tick: 0,
        }
    }

    /// Decides about the datagram with this header and remembers it when accepted.
    pub fn accept(&mut self, header: &Header) -> Acceptance {
        self.tick += 1;
        let tick = self.tick;
        if let Some(slot) = self
            .slots
            .iter_mut()
            .find(|s| s.sender_id == header.sender_id)
        {
            return match header.seq.cmp(&slot.newest_seq) {
                core::cmp::Ordering::Greater => {
                    slot.newest_seq = header.seq;
                    slot.last_accepted = tick;
                    Acceptance::Accepted
                }
                core::cmp::Ordering::Equal => Acceptance::Duplicate,
                core::cmp::Ordering::Less => Acceptance::Stale,
            };
        }
        let new = Slot {
            sender_id: header.sender_id,
            newest_seq: header.seq,
            last_accepted: tick,
        };
        if self.slots.len() < self.capacity {
            // Within the capacity reserved by `new`: no allocation.
            self.slots.push(new);
            return Acceptance::NewSender { evicted: None };
        }
        // Full (and so not empty, since capacity >= 1): replace the least recently heard from.
        let evicted = self
            .slots
            .iter_mut()
            .min_by_key(|s| s.last_accepted)
            .map(|oldest| core::mem::replace(oldest, new).sender_id);
        Acceptance::NewSender { evicted }
    }

    /// The newest sequence number accepted from `sender_id`, if it is in the table.
    pub fn newest_seq(&self, sender_id: u64) -> Option<u64> {
        self.slots
            .iter()
            .find(|s| s.sender_id == sender_id)
            .map(|s| s.newest_seq)
    }

    /// Number of senders in the table.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// Whether no sender is in the table.
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// Number of slots.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Forgets every sender.
    pub fn clear(&mut self) {
        self.slots.clear();
    }
}

impl Default for SequenceFilter {
    fn default() -> Self {
        Self::new(Self::DEFAULT_SENDERS)
    }
}

/// Counts of what a receiver did with its datagrams, one counter per outcome.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct ReceiveCounters {
    /// Datagrams handed on: [`Acceptance::Accepted`] and [`Acceptance::NewSender`].
    pub accepted: u64,
    /// Of `accepted`, those from a sender not in the table.
    pub new_senders: u64,
    /// Senders evicted from a full table.
    pub evicted_senders: u64,
    /// Dropped as [`Acceptance::Duplicate`].
    pub duplicates: u64,
    /// Dropped as [`Acceptance::Stale`].
    pub stale: u64,
    /// [`DecodeError::TooLarge`].
    pub too_large: u64,
    /// [`DecodeError::Truncated`].
    pub truncated: u64,
    /// [`DecodeError::TrailingBytes`].
    pub trailing_bytes: u64,
    /// [`DecodeError::BadMagic`].
    pub bad_magic: u64,
    /// [`DecodeError::UnsupportedVersion`].
    pub unsupported_version: u64,
    /// [`DecodeError::UnknownKind`].
    pub unknown_kind: u64,
    /// [`DecodeError::UnknownFlags`].
    pub unknown_flags: u64,
    /// [`DecodeError::ReservedNotZero`].
    pub reserved_not_zero: u64,
    /// [`DecodeError::PayloadTooLarge`].
    pub payload_too_large: u64,
    /// [`DecodeError::BadChecksum`].
    pub bad_checksum: u64,
    /// [`DecodeError::BadTag`].
    pub bad_tag: u64,
    /// [`DecodeError::MissingTag`].
    pub missing_tag: u64,
    /// [`DecodeError::NoKey`].
    pub no_key: u64,
    /// [`DecodeError::Malformed`].
    pub malformed: u64,
    /// Keyed and authentic, but with session 0: a sender that was not challenged yet
    /// ([`Rejection::WrongSession`]).
    pub unchallenged: u64,
    /// Keyed and authentic, but for another session than this receiver's: a recording of an
    /// earlier session, or a sender still on the session of a receiver that restarted
    /// ([`Rejection::WrongSession`]).
    pub wrong_session: u64,
    /// [`Challenge`]s this receiver asked for ([`Receiver::challenge_for`]).
    pub challenges_sent: u64,
    /// [`Challenge`] datagrams that arrived (handed on, not counted in `accepted`).
    pub challenges_received: u64,
}

impl ReceiveCounters {
    /// Adds another receiver's counters to these (a service with several sockets reports
    /// one sum).
    pub fn add(&mut self, other: &ReceiveCounters) {
        self.accepted += other.accepted;
        self.new_senders += other.new_senders;
        self.evicted_senders += other.evicted_senders;
        self.duplicates += other.duplicates;
        self.stale += other.stale;
        self.too_large += other.too_large;
        self.truncated += other.truncated;
        self.trailing_bytes += other.trailing_bytes;
        self.bad_magic += other.bad_magic;
        self.unsupported_version += other.unsupported_version;
        self.unknown_kind += other.unknown_kind;
        self.unknown_flags += other.unknown_flags;
        self.reserved_not_zero += other.reserved_not_zero;
        self.payload_too_large += other.payload_too_large;
        self.bad_checksum += other.bad_checksum;
        self.bad_tag += other.bad_tag;
        self.missing_tag += other.missing_tag;
        self.no_key += other.no_key;
        self.malformed += other.malformed;
        self.unchallenged += other.unchallenged;
        self.wrong_session += other.wrong_session;
        self.challenges_sent += other.challenges_sent;
        self.challenges_received += other.challenges_received;
    }

    /// Counts one rejected datagram under its error.
    pub fn count_error(&mut self, e: &DecodeError) {
        let c = match e {
            DecodeError::TooLarge { .. } => &mut self.too_large,
            DecodeError::Truncated { .. } => &mut self.truncated,
            DecodeError::TrailingBytes { .. } => &mut self.trailing_bytes,
            DecodeError::BadMagic { .. } => &mut self.bad_magic,
            DecodeError::UnsupportedVersion(_) => &mut self.unsupported_version,
            DecodeError::UnknownKind(_) => &mut self.unknown_kind,
            DecodeError::UnknownFlags(_) => &mut self.unknown_flags,
            DecodeError::ReservedNotZero(_) => &mut self.reserved_not_zero,
            DecodeError::PayloadTooLarge { .. } => &mut self.payload_too_large,
            DecodeError::BadChecksum => &mut self.bad_checksum,
            DecodeError::BadTag => &mut self.bad_tag,
            DecodeError::MissingTag => &mut self.missing_tag,
            DecodeError::NoKey => &mut self.no_key,
            DecodeError::Malformed(_) => &mut self.malformed,
        };
        *c += 1;
    }

    /// Counts one decoded datagram under the filter's decision.
    pub fn count_acceptance(&mut self, a: Acceptance) {
        match a {
            Acceptance::Accepted => self.accepted += 1,
            Acceptance::NewSender { evicted } => {
                self.accepted += 1;
                self.new_senders += 1;
                if evicted.is_some() {
                    self.evicted_senders += 1;
                }
            }
            Acceptance::Duplicate => self.duplicates += 1,
            Acceptance::Stale => self.stale += 1,
        }
    }

    /// Datagrams rejected by the decoder, all errors together.
    pub fn decode_errors(&self) -> u64 {
        self.too_large
            + self.truncated
            + self.trailing_bytes
            + self.bad_magic
            + self.unsupported_version
            + self.unknown_kind
            + self.unknown_flags
            + self.reserved_not_zero
            + self.payload_too_large
            + self.bad_checksum
            + self.bad_tag
            + self.missing_tag
            + self.no_key
            + self.malformed
    }

    /// Datagrams rejected for their session, both causes together.
    pub fn session_errors(&self) -> u64 {
        self.unchallenged + self.wrong_session
    }

    /// Every datagram counted: accepted, a challenge, dropped by the filter, rejected for its
    /// session, or rejected by the decoder.
    pub fn received(&self) -> u64 {
        self.accepted
            + self.challenges_received
            + self.duplicates
            + self.stale
            + self.session_errors()
            + self.decode_errors()
    }
}

/// Why [`Receiver::try_receive`] did not hand a datagram on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Rejection {
    /// The decoder rejected it.
    #[error(transparent)]
    Decode(#[from] DecodeError),
    /// A duplicate of the newest datagram from its sender.
    #[error("duplicate datagram")]
    Duplicate,
    /// Older than the newest datagram from its sender.
    #[error("stale datagram (older than the newest from its sender)")]
    Stale,
    /// Keyed and authentic, but not for this receiver's session: `session` 0 is a sender not
    /// challenged yet; another value a recording of an earlier session, or a sender that
    /// has not taken this receiver's challenge yet. Answer it with
    /// [`Receiver::challenge_for`].
    #[error(
        "datagram of sender {sender_id:#018x} (seq {seq}) is for session {session:#018x}, not \
         this receiver's: a sender not challenged yet, or a recording of another session"
    )]
    WrongSession {
        /// The datagram's sender id.
        sender_id: u64,
        /// The datagram's sequence number.
        seq: u64,
        /// The session it carried.
        session: u64,
    },
}

/// Decoder, session check, sequence filter and counters together: the usual receiving end
/// of a socket.
///
/// With a key, the receiver draws a random non-zero session when it is made and accepts a
/// data datagram (any kind but [`Challenge`]) only when its header carries that session;
/// others are [`Rejection::WrongSession`], to be answered with
/// [`Receiver::challenge_for`]. [`Challenge`] datagrams are handed on without the session
/// check or the sequence filter: the [`crate::Encoder`] that takes them checks that they
/// are fresh. Without a key, sessions are not checked (a CRC-32 datagram can be forged
/// anyway).
#[derive(Debug, Clone)]
pub struct Receiver {
    key: Option<Key>,
    session: u64,
    filter: SequenceFilter,
    counters: ReceiveCounters,
    last_rejection: Option<Rejection>,
    /// The senders challenged last, and when: at most one challenge per sender every
    /// [`Receiver::CHALLENGE_INTERVAL_S`].
    challenged: [Option<(u64, f64)>; CHALLENGE_SLOTS],
    /// Start of the current one-second window of the overall limit, and its challenges.
    window: (f64, u32),
}

/// Senders whose last challenge time a [`Receiver`] keeps.
const CHALLENGE_SLOTS: usize = 8;

impl Receiver {
    /// Shortest time between two challenges to one sender id, s: at most 50 a second for
    /// each (a flood of one recording gets no more answers than that, and a new sender is
    /// answered whatever the flood).
    pub const CHALLENGE_INTERVAL_S: f64 = 0.02;
    /// At most this many challenges a second in all (what a flood of many recordings can make
    /// this receiver send).
    pub const MAX_CHALLENGES_PER_S: u32 = 200;

    /// A receiver that checks tags with `key` (see [`decode`] for what is accepted with and
    /// without one) and remembers up to `max_senders` senders; with a key, its session is
    /// drawn from the OS-seeded thread RNG.
    pub fn new(key: Option<Key>, max_senders: usize) -> Self {
        let session = if key.is_some() {
            rand::random::<u64>().max(1)
        } else {
            0
        };
        Self::with_session(key, max_senders, session)
    }

    /// Like [`Receiver::new`] with a given session (tests and replays; 0 becomes 1 with a
    /// key, since 0 means none; it is ignored without one).
    pub fn with_session(key: Option<Key>, max_senders: usize, session: u64) -> Self {
        let session = if key.is_some() { session.max(1) } else { 0 };
        Self {
            key,
            session,
            filter: SequenceFilter::new(max_senders),
            counters: ReceiveCounters::default(),
            last_rejection: None,
            challenged: [None; CHALLENGE_SLOTS],
            window: (f64::NEG_INFINITY, 0),
        }
    }

    /// [`Receiver::challenge_for`], encoded by `enc` (this end's keyed encoder) into `out`:
    /// the length of the datagram to send back to the rejected datagram's source, if one is
    /// due.
    pub fn answer(
        &mut self,
        rejection: &Rejection,
        now_s: f64,
        enc: &mut Encoder,
        out: &mut [u8],
    ) -> Option<usize> {
        let c = self.challenge_for(rejection, now_s)?;
        enc.encode(&Message::Challenge(c), out).ok()
    }

    /// This receiver's session (0 without a key).
    pub fn session(&self) -> u64 {
        self.session
    }

    /// The challenge to send back to the source of a datagram rejected as
    /// [`Rejection::WrongSession`], when one is due: at most one per sender id every
    /// [`Receiver::CHALLENGE_INTERVAL_S`] and [`Receiver::MAX_CHALLENGES_PER_S`] in all, on
    /// the clock `now_s` (any monotonic clock, in seconds). Counts it in `challenges_sent`;
    /// `None` for any other rejection, or too soon.
    pub fn challenge_for(&mut self, rejection: &Rejection, now_s: f64) -> Option<Challenge> {
        let Rejection::WrongSession { sender_id, seq, .. } = *rejection else {
            return None;
        };
        let recent = |t: f64| now_s >= t && now_s - t < Self::CHALLENGE_INTERVAL_S;
        let slot = self
            .challenged
            .iter()
            .position(|c| c.is_some_and(|(id, _)| id == sender_id));
        if slot.is_some_and(|i| self.challenged[i].is_some_and(|(_, t)| recent(t))) {
            return None;
        }
        if !(now_s >= self.window.0 && now_s - self.window.0 < 1.0) {
            self.window = (now_s, 0);
        }
        if self.window.1 >= Self::MAX_CHALLENGES_PER_S {
            return None;
        }
        self.window.1 += 1;
        // This sender's slot, else a free one, else the one challenged longest ago.
        let i = slot
            .or_else(|| self.challenged.iter().position(Option::is_none))
            .unwrap_or_else(|| {
                (0..CHALLENGE_SLOTS)
                    .min_by(|&a, &b| {
                        let t = |k: usize| self.challenged[k].map_or(f64::NEG_INFINITY, |c| c.1);
                        t(a).total_cmp(&t(b))
                    })
                    .unwrap_or(0)
            });
        self.challenged[i] = Some((sender_id, now_s));
        self.counters.challenges_sent += 1;
        Some(Challenge {
            sender_id,
            answers_seq: seq,
            session: self.session,
        })
    }

    /// Decodes and filters one datagram and counts the outcome; says why when it is dropped.
    pub fn try_receive(
        &mut self,
        datagram: &[u8],
    ) -> Result<(Header, Message, Acceptance), Rejection> {
        let r = self.decide(datagram);
        if let Err(rej) = r {
            self.last_rejection = Some(rej);
        }
        r
    }

    fn decide(&mut self, datagram: &[u8]) -> Result<(Header, Message, Acceptance), Rejection> {
        let (header, msg) = match decode(datagram, self.key.as_ref()) {
            Ok(d) => d,
            Err(e) => {
                self.counters.count_error(&e);
                return Err(Rejection::Decode(e));
            }
        };
        if header.kind == MessageKind::Challenge {
            self.counters.challenges_received += 1;
            return Ok((header, msg, Acceptance::Accepted));
        }
        if self.key.is_some() && header.session != self.session {
            let c = if header.session == 0 {
                &mut self.counters.unchallenged
            } else {
                &mut self.counters.wrong_session
            };
            *c += 1;
            return Err(Rejection::WrongSession {
                sender_id: header.sender_id,
                seq: header.seq,
                session: header.session,
            });
        }
        let a = self.filter.accept(&header);
        self.counters.count_acceptance(a);
        match a {
            Acceptance::Duplicate => Err(Rejection::Duplicate),
            Acceptance::Stale => Err(Rejection::Stale),
            Acceptance::Accepted | Acceptance::NewSender { .. } => Ok((header, msg, a)),
        }
    }

    /// Like [`Receiver::try_receive`], for callers that only want the accepted messages
    /// (the reason of the last drop stays in [`Receiver::last_rejection`]).
    pub fn receive(&mut self, datagram: &[u8]) -> Option<(Header, Message)> {
        self.try_receive(datagram).ok().map(|(h, m, _)| (h, m))
    }

    /// The counters so far.
    pub fn counters(&self) -> &ReceiveCounters {
        &self.counters
    }

    /// Why the most recent dropped datagram was dropped.
    pub fn last_rejection(&self) -> Option<Rejection> {
        self.last_rejection
    }

    /// The sequence filter.
    pub fn filter(&self) -> &SequenceFilter {
        &self.filter
    }
}
