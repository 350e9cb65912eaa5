//! One crafted datagram per decoder error, and the encoder's errors.

mod common;

use common::{KEY_A, KEY_B, RawHeader, command, frame, payload, retag};
use racecars_protocol::{
    Command, DecodeError, EncodeError, Encoder, HEADER_LEN, Key, MAX_DATAGRAM_LEN, MAX_PAYLOAD_LEN,
    Message, OVER_CAPACITY, Obstacle, ObstacleList, Pose, StateEstimate, Timestamp, TrackingStatus,
    ValidationError, decode,
};

fn key_a() -> Key {
    Key::from_bytes(&KEY_A).unwrap()
}

fn valid() -> Vec<u8> {
    frame(RawHeader::new(2, 0), &payload(&command(1)), None)
}

fn estimate() -> StateEstimate {
    StateEstimate {
        frame_seq: 1,
        capture_time: Timestamp(1),
        send_time: Timestamp(2),
        pose: Pose::default(),
        vx: 0.5,
        vy: 0.0,
        yaw_rate: 0.0,
        variances: [0.01; 6],
        status: TrackingStatus::Tracking,
        obstacles: ObstacleList::try_from_slice(&[Obstacle {
            id: 3,
            pose: Pose::default(),
            vx: 0.0,
            vy: 0.0,
            length: 0.1,
            width: 0.05,
            confidence: 1.0,
        }])
        .unwrap(),
        confidence: 1.0,
        car_id: 0,
    }
}

/// A CRC datagram with this header and payload; the payload may be anything.
fn crafted(h: RawHeader, payload: &[u8]) -> Vec<u8> {
    frame(h, payload, None)
}

#[test]
fn the_valid_reference_datagram_decodes() {
    let (h, m) = decode(&valid(), None).unwrap();
    assert_eq!(m, command(1));
    assert_eq!(h.seq, 5);
}

#[test]
fn too_large() {
    let mut d = valid();
    d.resize(MAX_DATAGRAM_LEN + 1, 0);
    assert_eq!(
        decode(&d, None),
        Err(DecodeError::TooLarge {
            len: MAX_DATAGRAM_LEN + 1,
            max: MAX_DATAGRAM_LEN
        })
    );
}

#[test]
fn truncated_header_and_truncated_body() {
    let d = valid();
    for n in 0..HEADER_LEN {
        assert_eq!(
            decode(&d[..n], None),
            Err(DecodeError::Truncated {
                needed: HEADER_LEN,
                got: n
            })
        );
    }
    for n in HEADER_LEN..d.len() {
        assert_eq!(
            decode(&d[..n], None),
            Err(DecodeError::Truncated {
                needed: d.len(),
                got: n
            })
        );
    }
}

#[test]
fn trailing_bytes() {
    let mut d = valid();
    let expected = d.len();
    d.push(0);
    assert_eq!(
        decode(&d, None),
        Err(DecodeError::TrailingBytes {
            expected,
            got: expected + 1
        })
    );
}

#[test]
fn bad_magic() {
    let mut h = RawHeader::new(2, 0);
    h.magic = *b"RCAr";
    assert_eq!(
        decode(&crafted(h, &payload(&command(1))), None),
        Err(DecodeError::BadMagic { found: *b"RCAr" })
    );
}

#[test]
fn unsupported_version() {
    for v in [0u8, 1, 5, 255] {
        let mut h = RawHeader::new(2, 0);
        h.version = v;
        assert_eq!(
            decode(&crafted(h, &payload(&command(1))), None),
            Err(DecodeError::UnsupportedVersion(v))
        );
    }
}

#[test]
fn unknown_kind() {
    for k in [0u8, 5, 255] {
        assert_eq!(
            decode(&crafted(RawHeader::new(k, 0), &payload(&command(1))), None),
            Err(DecodeError::UnknownKind(k))
        );
    }
}

#[test]
fn unknown_flags() {
    for f in [0x02u8, 0x03, 0x80] {
        assert_eq!(
            decode(&crafted(RawHeader::new(2, f), &payload(&command(1))), None),
            Err(DecodeError::UnknownFlags(f))
        );
    }
}

#[test]
fn reserved_not_zero() {
    let mut h = RawHeader::new(2, 0);
    h.reserved = 9;
    assert_eq!(
        decode(&crafted(h, &payload(&command(1))), None),
        Err(DecodeError::ReservedNotZero(9))
    );
}

#[test]
fn payload_too_large() {
    let mut h = RawHeader::new(2, 0);
    h.payload_len = Some(MAX_PAYLOAD_LEN as u32 + 1);
    assert_eq!(
        decode(&crafted(h, &payload(&command(1))), None),
        Err(DecodeError::PayloadTooLarge {
            len: MAX_PAYLOAD_LEN as u32 + 1
        })
    );
    h.payload_len = Some(u32::MAX);
    assert_eq!(
        decode(&crafted(h, &[]), None),
        Err(DecodeError::PayloadTooLarge { len: u32::MAX })
    );
}

#[test]
fn bad_checksum() {
    // Every single-bit flip after the header's checked fields gets caught by the CRC (the
    // header fields are checked first and may fail sooner).
    let d = valid();
    for i in HEADER_LEN..d.len() {
        for bit in 0..8 {
            let mut c = d.clone();
            c[i] ^= 1 << bit;
            assert_eq!(
                decode(&c, None),
                Err(DecodeError::BadChecksum),
                "byte {i} bit {bit}"
            );
        }
    }
    // Sender and sequence are covered too.
    let mut c = d.clone();
    c[9] ^= 0x10;
    assert_eq!(decode(&c, None), Err(DecodeError::BadChecksum));
}

#[test]
fn bad_tag() {
    let d = frame(RawHeader::new(2, 1), &payload(&command(1)), Some(&KEY_B));
    assert_eq!(decode(&d, Some(&key_a())), Err(DecodeError::BadTag));
    let good = frame(RawHeader::new(2, 1), &payload(&command(1)), Some(&KEY_A));
    assert!(decode(&good, Some(&key_a())).is_ok());
    let mut c = good.clone();
    let last = c.len() - 1;
    c[last] ^= 1;
    assert_eq!(decode(&c, Some(&key_a())), Err(DecodeError::BadTag));
}

#[test]
fn missing_tag() {
    // A receiver with a key refuses a CRC-only datagram, even with a correct CRC.
    assert!(decode(&valid(), None).is_ok());
    assert_eq!(
        decode(&valid(), Some(&key_a())),
        Err(DecodeError::MissingTag)
    );
}

#[test]
fn no_key() {
    let d = frame(RawHeader::new(2, 1), &payload(&command(1)), Some(&KEY_A));
    assert_eq!(decode(&d, None), Err(DecodeError::NoKey));
}

#[test]
fn downgrade_by_clearing_the_flag_is_caught() {
    // An attacker clears the HMAC flag and appends a fresh CRC: a keyed receiver refuses it
    // as unauthenticated, whatever the CRC.
    let mut d = frame(RawHeader::new(2, 1), &payload(&command(1)), Some(&KEY_A));
    d[6] = 0;
    d.truncate(d.len() - 32);
    d.extend_from_slice(&[0; 4]);
    retag(&mut d, None);
    assert_eq!(decode(&d, Some(&key_a())), Err(DecodeError::MissingTag));
    // A keyless receiver accepts it: CRC-32 authenticates nothing, as documented.
    assert!(decode(&d, None).is_ok());
}

fn malformed(kind: u8, payload: &[u8]) -> Result<(), DecodeError> {
    decode(&crafted(RawHeader::new(kind, 0), payload), None).map(|_| ())
}

#[test]
fn malformed_payloads() {
    let p = payload(&command(1));
    // Too short for the struct.
    assert_eq!(
        malformed(2, &p[..p.len() - 1]),
        Err(DecodeError::Malformed("payload ends inside a field"))
    );
    assert_eq!(
        malformed(2, &[]),
        Err(DecodeError::Malformed("payload ends inside a field"))
    );
    // Longer than the struct.
    let mut long = p.clone();
    long.push(0);
    assert_eq!(
        malformed(2, &long),
        Err(DecodeError::Malformed(
            "payload has bytes after the message"
        ))
    );
    // A command payload announced as a state estimate: too short for it.
    assert!(matches!(malformed(1, &p), Err(DecodeError::Malformed(_))));
    // Varint prefix FE (u128) and FF in a u64 field.
    for prefix in [0xfe, 0xff] {
        let mut bad = p.clone();
        bad[0] = prefix;
        assert_eq!(
            malformed(2, &bad),
            Err(DecodeError::Malformed(
                "varint prefix too wide for its field"
            ))
        );
    }
    // Unknown TrackingStatus variant (4; 3 is Suspect since version 3): the status byte sits after 3 u64 varints of one
    // byte each, 6 + 6 floats.
    let e = Message::StateEstimate(estimate());
    let mut bad = payload(&e);
    let status_at = 3 + 12 * 8;
    assert_eq!(bad[status_at], 0, "Tracking is variant 0");
    bad[status_at] = 4;
    assert_eq!(
        malformed(1, &bad),
        Err(DecodeError::Malformed("unknown enum variant"))
    );
    // Obstacle list longer than MAX_OBSTACLES: length 17 then nothing.
    let mut bad = payload(&e);
    bad[status_at + 1] = 17;
    assert_eq!(
        malformed(1, &bad),
        Err(DecodeError::Malformed(OVER_CAPACITY))
    );
}

#[test]
fn invalid_messages_are_malformed() {
    let mut nan = estimate();
    nan.variances[2] = f64::NAN;
    let mut negative = estimate();
    negative.variances[0] = -1.0;
    let mut flat = estimate();
    flat.obstacles[0].width = 0.0;
    let mut inf = estimate();
    inf.pose.x = f64::INFINITY;
    let mut sure = estimate();
    sure.confidence = 1.5;
    let mut unsure = estimate();
    unsure.obstacles[0].confidence = f64::NAN;
    let steer = Message::Command(Command {
        seq: 1,
        steering: f64::NAN,
        duty_cycle: 0.0,
        estimate_seq: 0,
        issue_time: Timestamp(0),
    });
    for m in [nan, negative, flat, inf, sure, unsure]
        .map(Message::StateEstimate)
        .into_iter()
        .chain([steer])
    {
        let reason = m.validate().unwrap_err();
        let d = crafted(RawHeader::new(m.kind().as_byte(), 0), &payload(&m));
        assert_eq!(
            decode(&d, None),
            Err(DecodeError::Malformed(reason.0)),
            "{m:?}"
        );
        // And the encoder refuses to write it.
        let mut enc = Encoder::new(1, None);
        assert_eq!(
            enc.encode(&m, &mut [0u8; MAX_DATAGRAM_LEN]),
            Err(EncodeError::Invalid(reason))
        );
        assert_eq!(
            enc.next_seq(),
            0,
            "a failed encode does not use a sequence number"
        );
    }
}

#[test]
fn encoder_buffer_too_small() {
    let mut enc = Encoder::new(1, None);
    let n = enc
        .encode(&command(1), &mut [0u8; MAX_DATAGRAM_LEN])
        .unwrap();
    let mut small = vec![0u8; n - 1];
    assert_eq!(
        enc.encode(&command(1), &mut small),
        Err(EncodeError::BufferTooSmall {
            needed: n,
            got: n - 1
        })
    );
    assert_eq!(enc.next_seq(), 1);
    let mut exact = vec![0u8; n];
    assert_eq!(enc.encode(&command(1), &mut exact), Ok(n));
    assert_eq!(enc.next_seq(), 2);
}

#[test]
fn errors_say_what_was_wrong() {
    let shown = [
        (DecodeError::BadMagic { found: *b"abcd" }, "magic"),
        (DecodeError::UnsupportedVersion(9), "version 9"),
        (DecodeError::UnknownKind(7), "kind 7"),
        (
            DecodeError::Truncated {
                needed: 40,
                got: 30,
            },
            "30 bytes where 40",
        ),
        (DecodeError::MissingTag, "requires an HMAC"),
        (DecodeError::NoKey, "no key"),
        (DecodeError::Malformed("x is bad"), "x is bad"),
    ];
    for (e, part) in shown {
        assert!(e.to_string().contains(part), "{e}");
    }
    let v = ValidationError("command steering is not finite");
    assert!(EncodeError::Invalid(v).to_string().contains("steering"));
}
