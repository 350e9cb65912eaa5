//! The byte layout of the crate documentation, checked against the encoder, and the size
//! limits.

mod common;

use common::{KEY_A, RawHeader, frame, payload};
use racecars_protocol::{
    CarList, CarTruth, Command, Encoder, HEADER_LEN, HMAC_TAG_LEN, Key, MAX_CARS, MAX_DATAGRAM_LEN,
    MAX_OBSTACLES, MAX_PAYLOAD_LEN, Message, MessageKind, Obstacle, ObstacleList, Pose,
    StateEstimate, TagKind, Timestamp, TrackingStatus, Truth, decode,
};

fn doc_command() -> Message {
    Message::Command(Command {
        seq: 7,
        steering: 0.25,
        duty_cycle: 0.5,
        estimate_seq: 300,
        issue_time: Timestamp(1_000_000_000),
    })
}

/// The example datagram of the crate documentation, byte by byte.
#[test]
fn golden_command_datagram() {
    #[rustfmt::skip]
    let body: Vec<u8> = vec![
        0x52, 0x43, 0x41, 0x52, 0x04, 0x02, 0x00, 0x00,
        0xef, 0xcd, 0xab, 0x89, 0x67, 0x45, 0x23, 0x01,
        0x05, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
        0x19, 0x00, 0x00, 0x00,
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
        0x07,
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xd0, 0x3f,
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xe0, 0x3f,
        0xfb, 0x2c, 0x01,
        0xfc, 0x00, 0xca, 0x9a, 0x3b,
    ];
    let mut enc = Encoder::new(0x0123_4567_89ab_cdef, None);
    // Sequence 5: five datagrams before this one.
    let mut out = [0u8; MAX_DATAGRAM_LEN];
    for _ in 0..5 {
        enc.encode(&doc_command(), &mut out).unwrap();
    }
    let n = enc.encode(&doc_command(), &mut out).unwrap();
    assert_eq!(n, 65);
    assert_eq!(&out[..body.len()], &body[..]);
    let crc = crc32fast::hash(&body).to_le_bytes();
    assert_eq!(&out[body.len()..n], &crc);
    let hex: Vec<String> = crc.iter().map(|b| format!("{b:02x}")).collect();
    println!("CRC bytes of the documented example: {}", hex.join(" "));
    // The documentation prints the CRC bytes; keep it in step.
    let doc = include_str!("../src/lib.rs");
    assert!(
        doc.contains(&format!("//! {}", hex.join(" "))),
        "lib.rs example must show CRC bytes {}",
        hex.join(" ")
    );
}

/// The CRC is the IEEE/zlib one the documentation names (its standard check value).
#[test]
fn crc_is_the_ieee_crc32() {
    assert_eq!(crc32fast::hash(b"123456789"), 0xCBF4_3926);
}

/// HMAC datagrams: flags bit 0 set, 32-byte HMAC-SHA256 over header and payload.
#[test]
fn hmac_datagram_layout() {
    let key = Key::from_bytes(&KEY_A).unwrap();
    let mut enc = Encoder::new(0x0123_4567_89ab_cdef, Some(key.clone()));
    for _ in 0..5 {
        enc.encode(&doc_command(), &mut [0u8; MAX_DATAGRAM_LEN])
            .unwrap();
    }
    let mut out = [0u8; MAX_DATAGRAM_LEN];
    let n = enc.encode(&doc_command(), &mut out).unwrap();
    let expected = frame(RawHeader::new(2, 1), &payload(&doc_command()), Some(&KEY_A));
    assert_eq!(&out[..n], &expected[..]);
    let (h, m) = decode(&out[..n], Some(&key)).unwrap();
    assert_eq!(h.tag, TagKind::HmacSha256);
    assert_eq!(h.kind, MessageKind::Command);
    assert_eq!(
        (h.sender_id, h.seq, h.payload_len),
        (0x0123_4567_89ab_cdef, 5, 25)
    );
    assert_eq!(m, doc_command());

    // After a challenge, the header carries its session (bytes 28..36), under the MAC.
    let c = racecars_protocol::Challenge {
        sender_id: 0x0123_4567_89ab_cdef,
        answers_seq: 5,
        session: 0x1122_3344_5566_7788,
    };
    assert!(enc.take_challenge(&c));
    let n = enc.encode(&doc_command(), &mut out).unwrap();
    let mut h = RawHeader::new(2, 1);
    h.seq = 6;
    h.session = 0x1122_3344_5566_7788;
    let expected = frame(h, &payload(&doc_command()), Some(&KEY_A));
    assert_eq!(&out[..n], &expected[..]);
    assert_eq!(
        out[28..36],
        [0x88, 0x77, 0x66, 0x55, 0x44, 0x33, 0x22, 0x11]
    );
}

/// A challenge: kind 4, session 0 in its own header, payload three u64 varints.
#[test]
fn challenge_datagram_layout() {
    let key = Key::from_bytes(&KEY_A).unwrap();
    let mut enc = Encoder::new(0x42, Some(key.clone()));
    let c = racecars_protocol::Challenge {
        sender_id: 300,
        answers_seq: 7,
        session: 0xffff_ffff_ffff_ffff,
    };
    let mut out = [0u8; MAX_DATAGRAM_LEN];
    let n = enc.encode(&c.into(), &mut out).unwrap();
    #[rustfmt::skip]
    let p = [
        0xfb, 0x2c, 0x01,
        0x07,
        0xfd, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff,
    ];
    let mut h = RawHeader::new(4, 1);
    h.sender_id = 0x42;
    h.seq = 0;
    assert_eq!(&out[..n], &frame(h, &p, Some(&KEY_A))[..]);
    assert_eq!(
        decode(&out[..n], Some(&key)).unwrap().1,
        Message::Challenge(c)
    );
}

/// Every kind's payload is the bincode standard encoding of the inner struct.
#[test]
fn payload_is_bincode_standard_of_the_inner_struct() {
    let mut rng = <rand::rngs::StdRng as rand::SeedableRng>::seed_from_u64(7);
    let mut enc = Encoder::new(42, None);
    let mut out = [0u8; MAX_DATAGRAM_LEN];
    for _ in 0..200 {
        let m = common::random_message(&mut rng);
        let n = enc.encode(&m, &mut out).unwrap();
        let p = payload(&m);
        assert_eq!(&out[HEADER_LEN..HEADER_LEN + p.len()], &p[..]);
        assert_eq!(n, HEADER_LEN + p.len() + 4);
        assert_eq!(out[5], m.kind().as_byte());
    }
}

fn max_estimate() -> StateEstimate {
    let o = Obstacle {
        id: u32::MAX,
        pose: Pose {
            x: 1.0,
            y: 2.0,
            yaw: 3.0,
        },
        vx: 1.0,
        vy: 1.0,
        length: 1.0,
        width: 1.0,
        confidence: 1.0,
    };
    StateEstimate {
        frame_seq: u64::MAX,
        capture_time: Timestamp(u64::MAX),
        send_time: Timestamp(u64::MAX),
        pose: Pose::default(),
        vx: 1.0,
        vy: 1.0,
        yaw_rate: 1.0,
        variances: [1.0; 6],
        status: TrackingStatus::Coasting(u32::MAX),
        obstacles: ObstacleList::try_from_slice(&[o; MAX_OBSTACLES]).unwrap(),
        confidence: 1.0,
        car_id: u32::MAX,
    }
}

fn max_truth() -> Truth {
    let c = CarTruth {
        id: u32::MAX,
        pose: Pose::default(),
        vx: 1.0,
        vy: 1.0,
        yaw_rate: 1.0,
        length: 1.0,
        width: 1.0,
    };
    Truth {
        sim_time: Timestamp(u64::MAX),
        cars: CarList::try_from_slice(&[c; MAX_CARS]).unwrap(),
    }
}

/// The largest valid messages (full lists, every varint at its widest) fit one datagram with
/// the longer tag, and their sizes are those the documentation states.
#[test]
fn largest_messages_fit_one_datagram() {
    // Sizes from the documented layout: varint u64 max 9 bytes, u32 max 5, f64 8.
    let estimate_payload =
        3 * 9 + 3 * 8 + 3 * 8 + 6 * 8 + (1 + 5) + 1 + MAX_OBSTACLES * (5 + 8 * 8) + 8 + 5;
    let truth_payload = 9 + 1 + MAX_CARS * (5 + 8 * 8);
    assert_eq!(estimate_payload, 1247);
    assert_eq!(truth_payload, 1183);
    let key = Key::from_bytes(&KEY_A).unwrap();
    let mut enc = Encoder::new(1, Some(key.clone()));
    for (m, p) in [
        (Message::StateEstimate(max_estimate()), estimate_payload),
        (Message::Truth(max_truth()), truth_payload),
    ] {
        let mut out = [0u8; MAX_DATAGRAM_LEN];
        let n = enc.encode(&m, &mut out).unwrap();
        assert_eq!(n, HEADER_LEN + p + HMAC_TAG_LEN);
        assert!(p <= MAX_PAYLOAD_LEN && n <= MAX_DATAGRAM_LEN);
        let (_, back) = decode(&out[..n], Some(&key)).unwrap();
        assert_eq!(back, m);
    }
    // The headroom: even Truth leaves this much for future fields.
    assert!(MAX_PAYLOAD_LEN - truth_payload >= 200);
}

/// Messages also serialize to JSON (other tools log them), lists as arrays.
#[test]
fn json_round_trip() {
    let m = Message::Truth(Truth {
        sim_time: Timestamp(5),
        cars: CarList::try_from_slice(&max_truth().cars[..2]).unwrap(),
    });
    let json = serde_json::to_string(&m).unwrap();
    assert!(json.contains("\"cars\":[{"), "{json}");
    let back: Message = serde_json::from_str(&json).unwrap();
    assert_eq!(back, m);
}

/// A version-2 StateEstimate (no confidences, no Suspect) still decodes, read with
/// confidence 1 as car 0; status 3 (Suspect) is malformed in version 2 and valid since
/// version 3. A version-3 one (no car id) is read as car 0.
#[test]
fn version_2_and_3_estimates_are_read_as_car_0() {
    let obstacle = Obstacle {
        id: 4,
        pose: Pose {
            x: 0.5,
            y: -0.25,
            yaw: 1.0,
        },
        vx: 0.5,
        vy: 0.0,
        length: 0.1,
        width: 0.05,
        confidence: 0.25,
    };
    let v4 = StateEstimate {
        frame_seq: 12,
        capture_time: Timestamp(1_000),
        send_time: Timestamp(2_000),
        pose: Pose {
            x: 1.0,
            y: 2.0,
            yaw: 0.5,
        },
        vx: 1.5,
        vy: 0.1,
        yaw_rate: -0.5,
        variances: [1e-6; 6],
        status: TrackingStatus::Coasting(2),
        obstacles: ObstacleList::try_from_slice(&[obstacle]).unwrap(),
        confidence: 0.75,
        car_id: 7,
    };
    let p4 = payload(&Message::StateEstimate(v4.clone()));
    // The documented layouts: v4 = v3 with the car id (a one-byte varint for 7) at the end;
    // v3 = v2 with 8 bytes after the (last) obstacle's width and 8 at the end. With one
    // obstacle all sit at the end.
    let p3 = &p4[..p4.len() - 1];
    let p2 = &p3[..p3.len() - 16];
    let mut h3 = RawHeader::new(1, 0);
    h3.version = 3;
    let (_, m) = decode(&frame(h3, p3, None), None).unwrap();
    assert_eq!(
        m,
        Message::StateEstimate(StateEstimate {
            car_id: 0,
            ..v4.clone()
        })
    );
    let mut h = RawHeader::new(1, 0);
    h.version = 2;
    let (_, m) = decode(&frame(h, p2, None), None).unwrap();
    let Message::StateEstimate(e) = m else {
        panic!("not an estimate: {m:?}")
    };
    assert_eq!(e.confidence, 1.0);
    assert_eq!(e.obstacles[0].confidence, 1.0);
    assert_eq!(e.car_id, 0);
    assert_eq!(
        StateEstimate {
            confidence: 0.75,
            obstacles: v4.obstacles,
            car_id: 7,
            ..e
        },
        v4
    );
    // Each older layout is short as a newer version: malformed.
    let h4 = RawHeader::new(1, 0);
    assert!(decode(&frame(h4, p3, None), None).is_err());
    assert!(decode(&frame(h3, p2, None), None).is_err());
    // Suspect: 03 after the variances. Valid since version 3, malformed in version 2.
    let suspect = StateEstimate {
        status: TrackingStatus::Suspect,
        obstacles: ObstacleList::new(),
        ..v4
    };
    let p4 = payload(&Message::StateEstimate(suspect.clone()));
    let (_, m) = decode(&frame(h4, &p4, None), None).unwrap();
    assert_eq!(m, Message::StateEstimate(suspect));
    let p2 = &p4[..p4.len() - 9];
    assert!(matches!(
        decode(&frame(h, p2, None), None),
        Err(racecars_protocol::DecodeError::Malformed(_))
    ));
}
