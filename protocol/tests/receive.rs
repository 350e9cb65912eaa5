//! The receiving side: sequence filter, counters, and the key policy of `Receiver`.

mod common;

use common::{KEY_A, KEY_B, RawHeader, command, frame, payload};
use racecars_protocol::{
    Acceptance, DecodeError, Encoder, Header, Key, MAX_DATAGRAM_LEN, MessageKind, ReceiveCounters,
    Receiver, Rejection, SequenceFilter, TagKind,
};

fn header(sender_id: u64, seq: u64) -> Header {
    Header {
        version: 4,
        kind: MessageKind::Command,
        tag: TagKind::Crc32,
        sender_id,
        seq,
        payload_len: 0,
        session: 0,
    }
}

#[test]
fn filter_accepts_newer_drops_duplicates_and_stale() {
    let mut f = SequenceFilter::new(4);
    assert_eq!(
        f.accept(&header(1, 10)),
        Acceptance::NewSender { evicted: None }
    );
    assert_eq!(f.accept(&header(1, 11)), Acceptance::Accepted);
    assert_eq!(f.accept(&header(1, 11)), Acceptance::Duplicate);
    assert_eq!(f.accept(&header(1, 10)), Acceptance::Stale);
    assert_eq!(f.accept(&header(1, 0)), Acceptance::Stale);
    // A gap is fine (lost datagrams, or datagrams sent to another receiver).
    assert_eq!(f.accept(&header(1, 50)), Acceptance::Accepted);
    assert_eq!(f.accept(&header(1, 49)), Acceptance::Stale);
    assert_eq!(f.newest_seq(1), Some(50));
    // Another sender has its own sequence: its 0 is new, not stale.
    assert_eq!(
        f.accept(&header(2, 0)),
        Acceptance::NewSender { evicted: None }
    );
    assert_eq!(f.accept(&header(2, 1)), Acceptance::Accepted);
    assert_eq!(f.len(), 2);
}

#[test]
fn restarted_sender_with_new_id_is_accepted() {
    // A restarted process gets a new random id, so its sequence restarting at 0 is accepted.
    let mut a = Encoder::with_random_sender(None);
    let mut rx = Receiver::new(None, 8);
    let mut out = [0u8; MAX_DATAGRAM_LEN];
    for i in 0..3 {
        let n = a.encode(&command(i), &mut out).unwrap();
        assert!(rx.receive(&out[..n]).is_some());
    }
    let mut b = Encoder::with_random_sender(None);
    // Two random u64 ids collide with probability 2^-64.
    assert_ne!(a.sender_id(), b.sender_id());
    let n = b.encode(&command(0), &mut out).unwrap();
    let (_, _, acc) = rx.try_receive(&out[..n]).unwrap();
    assert_eq!(acc, Acceptance::NewSender { evicted: None });
    assert_eq!(rx.counters().new_senders, 2);
    assert_eq!(rx.counters().accepted, 4);
}

#[test]
fn full_table_evicts_the_least_recently_accepted_sender() {
    let mut f = SequenceFilter::new(3);
    for s in 1..=3 {
        f.accept(&header(s, 0));
    }
    // Sender 1 is heard from again, so 2 is now the least recent.
    assert_eq!(f.accept(&header(1, 1)), Acceptance::Accepted);
    // Stale and duplicate datagrams do not refresh a sender: 3 sends a duplicate.
    assert_eq!(f.accept(&header(3, 0)), Acceptance::Duplicate);
    assert_eq!(
        f.accept(&header(4, 0)),
        Acceptance::NewSender { evicted: Some(2) }
    );
    assert_eq!(f.newest_seq(2), None);
    assert_eq!(f.len(), 3);
    // Next least recent is 3 (accepted before 1's refresh and 4).
    assert_eq!(
        f.accept(&header(5, 0)),
        Acceptance::NewSender { evicted: Some(3) }
    );
    // An evicted sender is new again: even an old sequence number is accepted (documented).
    assert_eq!(
        f.accept(&header(2, 0)),
        Acceptance::NewSender { evicted: Some(1) }
    );
    assert_eq!(f.capacity(), 3);
}

#[test]
fn zero_capacity_means_one_slot() {
    let mut f = SequenceFilter::new(0);
    assert_eq!(f.capacity(), 1);
    assert_eq!(
        f.accept(&header(1, 5)),
        Acceptance::NewSender { evicted: None }
    );
    assert_eq!(f.accept(&header(1, 5)), Acceptance::Duplicate);
    assert_eq!(
        f.accept(&header(2, 5)),
        Acceptance::NewSender { evicted: Some(1) }
    );
}

#[test]
fn receiver_counts_duplicates_and_stale() {
    let mut enc = Encoder::new(7, None);
    let mut rx = Receiver::new(None, 4);
    let mut d = Vec::new();
    for i in 0..4 {
        let mut out = [0u8; MAX_DATAGRAM_LEN];
        let n = enc.encode(&command(i), &mut out).unwrap();
        d.push(out[..n].to_vec());
    }
    // Arrival order 0, 2, 2, 1, 3, 0: 1 and 0 arrive late.
    let mut got = Vec::new();
    for i in [0, 2, 2, 1, 3, 0] {
        if let Some((h, m)) = rx.receive(&d[i]) {
            assert_eq!(m, command(i as u64));
            got.push(h.seq);
        }
    }
    assert_eq!(got, [0, 2, 3]);
    assert_eq!(rx.last_rejection(), Some(Rejection::Stale));
    let c = rx.counters();
    assert_eq!(
        (c.accepted, c.new_senders, c.duplicates, c.stale),
        (3, 1, 1, 2)
    );
    assert_eq!(c.decode_errors(), 0);
    assert_eq!(c.received(), 6);
    assert_eq!(rx.try_receive(&d[3]), Err(Rejection::Duplicate));
}

#[test]
fn keyed_receiver_rejects_crc_only_and_wrong_key() {
    let key_a = Key::from_bytes(&KEY_A).unwrap();
    let key_b = Key::from_bytes(&KEY_B).unwrap();
    let mut rx = Receiver::new(Some(key_a.clone()), 4);
    let mut out = [0u8; MAX_DATAGRAM_LEN];

    let n = Encoder::new(1, None).encode(&command(1), &mut out).unwrap();
    assert_eq!(
        rx.try_receive(&out[..n]),
        Err(Rejection::Decode(DecodeError::MissingTag))
    );
    let n = Encoder::new(2, Some(key_b))
        .encode(&command(1), &mut out)
        .unwrap();
    assert_eq!(
        rx.try_receive(&out[..n]),
        Err(Rejection::Decode(DecodeError::BadTag))
    );
    let mut enc = Encoder::new(3, Some(key_a));
    let n = enc.encode(&command(1), &mut out).unwrap();
    let rej = rx.try_receive(&out[..n]).unwrap_err();
    let challenge = rx.challenge_for(&rej, 0.0).unwrap();
    assert!(enc.take_challenge(&challenge));
    let n = enc.encode(&command(1), &mut out).unwrap();
    let (h, m) = rx.receive(&out[..n]).unwrap();
    assert_eq!(
        (h.sender_id, h.tag, m),
        (3, TagKind::HmacSha256, command(1))
    );
    let c = rx.counters();
    assert_eq!((c.missing_tag, c.bad_tag, c.accepted), (1, 1, 1));
    // Rejected senders never entered the table.
    assert_eq!(rx.filter().len(), 1);
}

#[test]
fn keyless_receiver_accepts_crc_and_rejects_hmac() {
    let key = Key::from_bytes(&KEY_A).unwrap();
    let mut rx = Receiver::new(None, 4);
    let mut out = [0u8; MAX_DATAGRAM_LEN];
    let n = Encoder::new(1, Some(key))
        .encode(&command(1), &mut out)
        .unwrap();
    assert_eq!(rx.receive(&out[..n]), None);
    assert_eq!(
        rx.last_rejection(),
        Some(Rejection::Decode(DecodeError::NoKey))
    );
    let n = Encoder::new(2, None).encode(&command(1), &mut out).unwrap();
    assert!(rx.receive(&out[..n]).is_some());
    assert_eq!((rx.counters().no_key, rx.counters().accepted), (1, 1));
}

/// Each decoder error lands in its own counter, and all of them are counted.
#[test]
fn every_decode_error_has_its_counter() {
    let p = payload(&command(1));
    let good = frame(RawHeader::new(2, 0), &p, None);
    let mut cases: Vec<Vec<u8>> = Vec::new();
    cases.push(vec![0; MAX_DATAGRAM_LEN + 1]); // too large
    cases.push(good[..10].to_vec()); // truncated
    let mut t = good.clone();
    t.push(0);
    cases.push(t); // trailing bytes
    let mut h = RawHeader::new(2, 0);
    h.magic = *b"XXXX";
    cases.push(frame(h, &p, None));
    let mut h = RawHeader::new(2, 0);
    h.version = 1;
    cases.push(frame(h, &p, None));
    cases.push(frame(RawHeader::new(9, 0), &p, None));
    cases.push(frame(RawHeader::new(2, 4), &p, None));
    let mut h = RawHeader::new(2, 0);
    h.reserved = 1;
    cases.push(frame(h, &p, None));
    let mut h = RawHeader::new(2, 0);
    h.payload_len = Some(5000);
    cases.push(frame(h, &p, None));
    let mut b = good.clone();
    b[40] ^= 1; // in the payload
    cases.push(b); // bad checksum
    cases.push(frame(RawHeader::new(2, 0), &p[..3], None)); // malformed
    let keyed = frame(RawHeader::new(2, 1), &p, Some(&KEY_A));

    let mut rx = Receiver::new(None, 4);
    for d in &cases {
        assert!(rx.receive(d).is_none());
    }
    assert!(rx.receive(&keyed).is_none()); // no key
    let mut keyed_rx = Receiver::new(Some(Key::from_bytes(&KEY_B).unwrap()), 4);
    assert!(keyed_rx.receive(&keyed).is_none()); // bad tag
    assert!(keyed_rx.receive(&good).is_none()); // missing tag

    let (a, b) = (rx.counters(), keyed_rx.counters());
    let sum = |f: fn(&ReceiveCounters) -> u64| f(a) + f(b);
    for (name, n) in [
        ("too_large", sum(|c| c.too_large)),
        ("truncated", sum(|c| c.truncated)),
        ("trailing_bytes", sum(|c| c.trailing_bytes)),
        ("bad_magic", sum(|c| c.bad_magic)),
        ("unsupported_version", sum(|c| c.unsupported_version)),
        ("unknown_kind", sum(|c| c.unknown_kind)),
        ("unknown_flags", sum(|c| c.unknown_flags)),
        ("reserved_not_zero", sum(|c| c.reserved_not_zero)),
        ("payload_too_large", sum(|c| c.payload_too_large)),
        ("bad_checksum", sum(|c| c.bad_checksum)),
        ("bad_tag", sum(|c| c.bad_tag)),
        ("missing_tag", sum(|c| c.missing_tag)),
        ("no_key", sum(|c| c.no_key)),
        ("malformed", sum(|c| c.malformed)),
    ] {
        assert_eq!(n, 1, "{name}");
    }
    assert_eq!(a.decode_errors() + b.decode_errors(), 14);
    assert_eq!(a.accepted + b.accepted, 0);
}

/// Sends `n` commands from `enc` into `rx`, answering each session rejection with the
/// challenge the receiver asks for (as a service does); returns how many were accepted.
fn exchange(enc: &mut Encoder, rx: &mut Receiver, n: usize, now_s: &mut f64) -> usize {
    let mut out = [0u8; MAX_DATAGRAM_LEN];
    let mut reply = [0u8; MAX_DATAGRAM_LEN];
    let mut challenger = Encoder::new(0xC4A1, Some(Key::from_bytes(&KEY_A).unwrap()));
    let mut accepted = 0;
    for i in 0..n {
        *now_s += 0.01;
        let len = enc.encode(&command(i as u64), &mut out).unwrap();
        match rx.try_receive(&out[..len]) {
            Ok(_) => accepted += 1,
            Err(rej) => {
                if let Some(c) = rx.challenge_for(&rej, *now_s) {
                    let m = challenger.encode(&c.into(), &mut reply).unwrap();
                    enc.take_challenge_datagram(&reply[..m]).unwrap();
                }
            }
        }
    }
    accepted
}

/// The handshake: a new sender's first datagram is refused and challenged, and from its next
/// datagram on everything is accepted; a restarted receiver (a new session) challenges again.
#[test]
fn a_keyed_sender_is_challenged_once_per_receiver_session() {
    let key = Key::from_bytes(&KEY_A).unwrap();
    let mut enc = Encoder::new(7, Some(key.clone()));
    let mut rx = Receiver::new(Some(key.clone()), 4);
    let mut t = 0.0;
    assert_eq!(exchange(&mut enc, &mut rx, 50, &mut t), 49);
    let c = rx.counters();
    assert_eq!(
        (c.unchallenged, c.wrong_session, c.challenges_sent),
        (1, 0, 1)
    );
    assert_eq!(enc.session(), rx.session());
    assert_eq!(enc.challenges_taken(), 1);

    // The receiver restarts: its new session refuses the old one once, then takes over.
    let mut rx2 = Receiver::new(Some(key), 4);
    assert_ne!(rx2.session(), rx.session());
    assert_eq!(exchange(&mut enc, &mut rx2, 50, &mut t), 49);
    assert_eq!(
        (rx2.counters().wrong_session, rx2.counters().challenges_sent),
        (1, 1)
    );
    assert_eq!(enc.challenges_taken(), 2);
}

/// Issue 13: a recording of a keyed session, replayed into a new receiver session, is refused
/// to the last datagram and counted, even when the replayer answers every challenge (it
/// cannot: the MAC covers the session, and it has no key).
#[test]
fn a_recorded_session_is_refused_by_a_new_one() {
    let key = Key::from_bytes(&KEY_A).unwrap();
    let mut enc = Encoder::new(9, Some(key.clone()));
    let mut live = Receiver::new(Some(key.clone()), 4);
    let mut out = [0u8; MAX_DATAGRAM_LEN];
    let mut t = 0.0;
    exchange(&mut enc, &mut live, 1, &mut t);
    let mut recording = Vec::new();
    for i in 0..1000 {
        let n = enc.encode(&command(i), &mut out).unwrap();
        assert!(live.receive(&out[..n]).is_some());
        recording.push(out[..n].to_vec());
    }
    let mut new = Receiver::new(Some(key), 4);
    for (i, d) in recording.iter().enumerate() {
        let rej = new.try_receive(d).unwrap_err();
        assert!(matches!(rej, Rejection::WrongSession { sender_id: 9, .. }));
        // A challenge per 20 ms at most, at 1 kHz here.
        new.challenge_for(&rej, i as f64 * 0.001);
    }
    let c = new.counters();
    assert_eq!((c.accepted, c.wrong_session), (0, 1000));
    assert_eq!(c.challenges_sent, 50);
    assert_eq!(c.received(), 1000);
    assert!(new.filter().is_empty());
}

/// The encoder takes only a challenge meant for it, answering a datagram it sent, newer than
/// the one it took before; never without a key.
#[test]
fn the_encoder_takes_only_fresh_challenges_for_itself() {
    use racecars_protocol::Challenge;
    let key = Key::from_bytes(&KEY_A).unwrap();
    let mut enc = Encoder::new(5, Some(key.clone()));
    let mut out = [0u8; MAX_DATAGRAM_LEN];
    for i in 0..10 {
        enc.encode(&command(i), &mut out).unwrap();
    }
    let c = |sender_id, answers_seq, session| Challenge {
        sender_id,
        answers_seq,
        session,
    };
    assert!(!enc.take_challenge(&c(6, 3, 77)), "another sender's");
    assert!(
        !enc.take_challenge(&c(5, 10, 77)),
        "answers a datagram not sent yet"
    );
    assert!(!enc.take_challenge(&c(5, 3, 0)), "session 0");
    assert!(enc.take_challenge(&c(5, 3, 77)));
    assert!(
        !enc.take_challenge(&c(5, 3, 88)),
        "the same datagram answered again"
    );
    assert!(
        !enc.take_challenge(&c(5, 2, 88)),
        "an older challenge (a recording)"
    );
    assert_eq!(enc.session(), 77);
    assert!(enc.take_challenge(&c(5, 9, 88)));
    assert_eq!(enc.session(), 88);

    let mut plain = Encoder::new(5, None);
    plain.encode(&command(0), &mut out).unwrap();
    assert!(!plain.take_challenge(&c(5, 0, 77)));
    assert_eq!(plain.session(), 0);

    // A challenge datagram made with another key is an error, and is not taken.
    let other = Key::from_bytes(&KEY_B).unwrap();
    let n = Encoder::new(1, Some(other))
        .encode(&c(5, 9, 99).into(), &mut out)
        .unwrap();
    assert_eq!(
        enc.take_challenge_datagram(&out[..n]),
        Err(DecodeError::BadTag)
    );
    assert_eq!(enc.session(), 88);
}

/// Without a key the session is not checked: an unkeyed sender is accepted at once.
#[test]
fn an_unkeyed_receiver_needs_no_challenge() {
    let mut rx = Receiver::new(None, 4);
    assert_eq!(rx.session(), 0);
    let mut enc = Encoder::new(1, None);
    let mut t = 0.0;
    assert_eq!(exchange(&mut enc, &mut rx, 10, &mut t), 10);
    assert_eq!(rx.counters().challenges_sent, 0);
}

/// A flood of one recording does not hold back a new sender's challenge: the limit is per
/// sender id (and 200 a second in all).
#[test]
fn challenges_are_limited_per_sender_and_overall() {
    let key = Key::from_bytes(&KEY_A).unwrap();
    let mut rx = Receiver::new(Some(key), 4);
    let rej = |sender_id, seq| Rejection::WrongSession {
        sender_id,
        seq,
        session: 0,
    };
    assert!(rx.challenge_for(&rej(1, 0), 0.0).is_some());
    assert!(
        rx.challenge_for(&rej(1, 1), 0.001).is_none(),
        "same sender, 1 ms later"
    );
    assert!(
        rx.challenge_for(&rej(2, 0), 0.002).is_some(),
        "another sender is answered"
    );
    assert!(rx.challenge_for(&rej(1, 2), 0.021).is_some(), "20 ms later");
    // 300 distinct senders within a second: 200 answered in all (3 were already).
    let answered = (0..300u64)
        .filter(|i| {
            rx.challenge_for(&rej(100 + i, 0), 0.1 + *i as f64 * 1e-3)
                .is_some()
        })
        .count();
    assert_eq!(answered, 197);
    assert!(
        rx.challenge_for(&rej(9999, 0), 1.05).is_some(),
        "a new second"
    );
}
