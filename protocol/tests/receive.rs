//! The receiving side: sequence filter, counters, and the key policy of `Receiver`.

mod common;

use common::{KEY_A, KEY_B, RawHeader, command, frame, payload};
use racecars_protocol::{
    Acceptance, DecodeError, Encoder, Header, Key, MAX_DATAGRAM_LEN, MessageKind, ReceiveCounters,
    Receiver, Rejection, SequenceFilter, TagKind,
};

fn header(sender_id: u64, seq: u64) -> Header {
    Header {
        version: 1,
        kind: MessageKind::Command,
        tag: TagKind::Crc32,
        sender_id,
        seq,
        payload_len: 0,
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
    let n = Encoder::new(3, Some(key_a))
        .encode(&command(1), &mut out)
        .unwrap();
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
    h.version = 2;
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
    b[30] ^= 1;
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
