//! Feeds the decoder a million random and damaged datagrams (seeded, so reproducible): it
//! must never panic, and whatever it accepts must be a valid message of the announced size.
//!
//! Random bit flips almost never get past the CRC, so half of the cases mutate the header or
//! the payload and then recompute the tag: those reach bincode and `validate()`, and the test
//! checks that they did (accepted ones, and rejections from both the payload decoder and the
//! validation, all occur).

mod common;

use std::collections::BTreeMap;
use std::time::Instant;

use common::{KEY_A, random_message, retag};
use racecars_protocol::{
    DecodeError, Encoder, HEADER_LEN, Key, MAGIC, MAX_DATAGRAM_LEN, PROTOCOL_VERSION, decode,
};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const CASES: usize = 1_000_000;

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Case {
    RandomBytes,
    RandomAfterHeaderStart,
    BitFlips,
    TruncatedOrExtended,
    PayloadMutatedCrc,
    HeaderMutatedCrc,
    PayloadMutatedHmac,
}

const CASE_MIX: [Case; 10] = [
    Case::RandomBytes,
    Case::RandomAfterHeaderStart,
    Case::BitFlips,
    Case::TruncatedOrExtended,
    Case::PayloadMutatedCrc,
    Case::PayloadMutatedCrc,
    Case::PayloadMutatedCrc,
    Case::PayloadMutatedCrc,
    Case::HeaderMutatedCrc,
    Case::PayloadMutatedHmac,
];

#[derive(Default, Debug)]
struct Tally {
    accepted: u64,
    rejected: BTreeMap<String, u64>,
}

fn set_payload_len(buf: &mut [u8], len: usize) {
    buf[24..28].copy_from_slice(&(len as u32).to_le_bytes());
}

/// 1 to 3 edits of the payload (`buf` is header, payload, tag of `tag_len` bytes), keeping
/// the header's payload length right; the caller recomputes the tag.
fn mutate_payload(rng: &mut StdRng, buf: &mut Vec<u8>, tag_len: usize) {
    for _ in 0..rng.random_range(1..=3) {
        let end = buf.len() - tag_len;
        let plen = end - HEADER_LEN;
        let at = |rng: &mut StdRng| HEADER_LEN + rng.random_range(0..plen.max(1));
        match rng.random_range(0..7) {
            0 if plen > 0 => {
                for _ in 0..rng.random_range(1..=4) {
                    let i = at(rng);
                    buf[i] ^= 1 << rng.random_range(0..8);
                }
            }
            1 if plen > 0 => {
                let i = at(rng);
                buf[i] = rng.random();
            }
            2 if plen >= 8 => {
                // A float that validation must refuse (or accept: 0.0 is fine except as a
                // size, -1.0 is fine except as a size or variance).
                let v = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -1.0, 0.0, -0.0]
                    [rng.random_range(0..6)];
                let i = HEADER_LEN + rng.random_range(0..=plen - 8);
                buf[i..i + 8].copy_from_slice(&v.to_le_bytes());
            }
            3 if plen > 0 => {
                // A varint prefix or a large list length / enum index.
                let i = at(rng);
                buf[i] = [0xfb, 0xfc, 0xfd, 0xfe, 0xff, 17, 18, 3, 250][rng.random_range(0..9)];
            }
            4 if plen > 0 => {
                buf.remove(at(rng));
                set_payload_len(buf, plen - 1);
            }
            5 => {
                let i = HEADER_LEN + rng.random_range(0..=plen);
                buf.insert(i, rng.random());
                set_payload_len(buf, plen + 1);
            }
            _ => {
                let keep = rng.random_range(0..=plen);
                buf.drain(HEADER_LEN + keep..end);
                set_payload_len(buf, keep);
            }
        }
    }
}

fn mutate_header(rng: &mut StdRng, buf: &mut [u8]) {
    match rng.random_range(0..6) {
        0 => buf[5] = rng.random_range(0..=5), // kind, mostly another valid one
        1 => buf[6] = rng.random_range(0..=2), // flags
        2 => buf[7] = rng.random_range(0..=1), // reserved
        3 => buf[4] = rng.random_range(0..=4), // version
        4 => {
            let len = u32::from_le_bytes(buf[24..28].try_into().unwrap());
            let delta: i64 = rng.random_range(-3..=3);
            set_payload_len(buf, (len as i64 + delta).max(0) as usize);
        }
        _ => {
            // Sender, sequence, session: the decoder accepts any value (the session is the
            // receiver's business).
            let i = if rng.random() {
                rng.random_range(8..24)
            } else {
                rng.random_range(28..36)
            };
            buf[i] = rng.random();
        }
    }
}

#[test]
fn a_million_bad_datagrams() {
    let start = Instant::now();
    let mut rng = StdRng::seed_from_u64(0x00C0_FFEE);
    let key = Key::from_bytes(&KEY_A).unwrap();
    // A pool of valid datagrams of every kind and list length.
    let mut crc_enc = Encoder::new(11, None);
    let mut hmac_enc = Encoder::new(12, Some(key.clone()));
    let mut crc_pool = Vec::new();
    let mut hmac_pool = Vec::new();
    let mut out = [0u8; MAX_DATAGRAM_LEN];
    for _ in 0..256 {
        let m = random_message(&mut rng);
        let n = crc_enc.encode(&m, &mut out).unwrap();
        crc_pool.push(out[..n].to_vec());
        let n = hmac_enc.encode(&m, &mut out).unwrap();
        hmac_pool.push(out[..n].to_vec());
    }

    let mut tallies: BTreeMap<Case, Tally> = BTreeMap::new();
    let mut reasons: BTreeMap<&'static str, u64> = BTreeMap::new();
    let mut buf: Vec<u8> = Vec::with_capacity(2 * MAX_DATAGRAM_LEN);
    let mut flips_undone = 0u64;
    for _ in 0..CASES {
        let case = CASE_MIX[rng.random_range(0..CASE_MIX.len())];
        buf.clear();
        let mut use_key = false;
        match case {
            Case::RandomBytes => {
                let n = rng.random_range(0..=MAX_DATAGRAM_LEN + 8);
                buf.resize(n, 0);
                rng.fill(&mut buf[..]);
                use_key = rng.random();
            }
            Case::RandomAfterHeaderStart => {
                let n = rng.random_range(6..=300);
                buf.resize(n, 0);
                rng.fill(&mut buf[..]);
                buf[..4].copy_from_slice(&MAGIC);
                buf[4] = PROTOCOL_VERSION;
                buf[5] = rng.random_range(1..=4);
                use_key = rng.random();
            }
            Case::BitFlips => {
                use_key = rng.random();
                let pool = if use_key { &hmac_pool } else { &crc_pool };
                let original = &pool[rng.random_range(0..pool.len())];
                buf.extend_from_slice(original);
                for _ in 0..rng.random_range(1..=8) {
                    let i = rng.random_range(0..buf.len());
                    buf[i] ^= 1 << rng.random_range(0..8);
                }
                // The same bit flipped twice restores the original: count that apart.
                if buf == *original {
                    flips_undone += 1;
                    continue;
                }
            }
            Case::TruncatedOrExtended => {
                buf.extend_from_slice(&crc_pool[rng.random_range(0..crc_pool.len())]);
                if rng.random() {
                    buf.truncate(rng.random_range(0..buf.len()));
                } else {
                    for _ in 0..rng.random_range(1..=40) {
                        buf.push(rng.random());
                    }
                }
            }
            Case::PayloadMutatedCrc => {
                buf.extend_from_slice(&crc_pool[rng.random_range(0..crc_pool.len())]);
                mutate_payload(&mut rng, &mut buf, 4);
                retag(&mut buf, None);
            }
            Case::HeaderMutatedCrc => {
                buf.extend_from_slice(&crc_pool[rng.random_range(0..crc_pool.len())]);
                mutate_header(&mut rng, &mut buf);
                if rng.random() {
                    mutate_payload(&mut rng, &mut buf, 4);
                }
                retag(&mut buf, None);
            }
            Case::PayloadMutatedHmac => {
                use_key = true;
                buf.extend_from_slice(&hmac_pool[rng.random_range(0..hmac_pool.len())]);
                mutate_payload(&mut rng, &mut buf, 32);
                retag(&mut buf, Some(&KEY_A));
            }
        }

        let tally = tallies.entry(case).or_default();
        match decode(&buf, if use_key { Some(&key) } else { None }) {
            Ok((h, m)) => {
                tally.accepted += 1;
                assert_eq!(m.validate(), Ok(()), "accepted an invalid message: {m:?}");
                assert_eq!(h.datagram_len(), buf.len());
                assert_eq!(h.kind, m.kind());
            }
            Err(e) => {
                let name = format!("{e:?}");
                let name = name.split(['(', ' ', '{']).next().unwrap_or("").to_string();
                *tally.rejected.entry(name).or_default() += 1;
                if let DecodeError::Malformed(r) = e {
                    *reasons.entry(r).or_default() += 1;
                }
            }
        }
    }
    let elapsed = start.elapsed();
    println!("{CASES} datagrams in {:.2} s", elapsed.as_secs_f64());
    for (case, t) in &tallies {
        println!(
            "{case:?}: accepted {}, rejected {:?}",
            t.accepted, t.rejected
        );
    }
    println!("malformed reasons: {reasons:#?}");

    let total: u64 = tallies
        .values()
        .map(|t| t.accepted + t.rejected.values().sum::<u64>())
        .sum();
    assert_eq!(total + flips_undone, CASES as u64);
    // The payload mutations really reached the payload decoder and the validation: some were
    // accepted, and rejections came from bincode (short, bad varint, bad variant, over
    // capacity, leftover bytes) and from validate() (floats, variances, sizes).
    let payload = &tallies[&Case::PayloadMutatedCrc];
    assert!(payload.accepted > 1000, "{payload:?}");
    assert!(
        payload.rejected.get("Malformed").copied().unwrap_or(0) > 100_000,
        "{payload:?}"
    );
    for reason in [
        "payload ends inside a field",
        "payload has bytes after the message",
        "varint prefix too wide for its field",
        "unknown enum variant",
        racecars_protocol::OVER_CAPACITY,
        "state estimate variance is negative or not finite",
        "obstacle length is not finite and positive",
        "car width is not finite and positive",
        "command steering is not finite",
    ] {
        assert!(
            reasons.get(reason).copied().unwrap_or(0) > 0,
            "never saw {reason:?}"
        );
    }
    let hmac = &tallies[&Case::PayloadMutatedHmac];
    assert!(
        hmac.accepted > 100 && hmac.rejected.contains_key("Malformed"),
        "{hmac:?}"
    );
    // Random flips never pass a tag here: CRC-32 detects every error of up to 3 bits at these
    // lengths (Hamming distance 4) and lets through about one in 2^32 others; HMAC none.
    let flips = &tallies[&Case::BitFlips];
    assert_eq!(flips.accepted, 0, "{flips:?}");
    println!("bit flips that undid themselves (not decoded): {flips_undone}");
}
