//! Property test: every message kind, with random field values and list lengths, survives
//! encode then decode unchanged, with and without a key.

mod common;

use proptest::collection::vec;
use proptest::num::f64 as pf;
use proptest::prelude::*;
use racecars_protocol::{
    CRC_TAG_LEN, CarList, CarTruth, Command, Encoder, HEADER_LEN, HMAC_TAG_LEN, Key, MAX_CARS,
    MAX_DATAGRAM_LEN, MAX_OBSTACLES, Message, Obstacle, ObstacleList, Pose, StateEstimate, TagKind,
    Timestamp, TrackingStatus, Truth, decode,
};

fn finite() -> impl Strategy<Value = f64> {
    pf::POSITIVE | pf::NEGATIVE | pf::NORMAL | pf::SUBNORMAL | pf::ZERO
}

fn non_negative() -> impl Strategy<Value = f64> {
    pf::POSITIVE | pf::NORMAL | pf::SUBNORMAL | pf::ZERO
}

fn positive() -> impl Strategy<Value = f64> {
    pf::POSITIVE | pf::NORMAL | pf::SUBNORMAL
}

fn pose() -> impl Strategy<Value = Pose> {
    (finite(), finite(), finite()).prop_map(|(x, y, yaw)| Pose { x, y, yaw })
}

fn obstacle() -> impl Strategy<Value = Obstacle> {
    (
        any::<u32>(),
        pose(),
        finite(),
        finite(),
        positive(),
        positive(),
    )
        .prop_map(|(id, pose, vx, vy, length, width)| Obstacle {
            id,
            pose,
            vx,
            vy,
            length,
            width,
            confidence: 1.0,
        })
}

fn car() -> impl Strategy<Value = CarTruth> {
    (
        any::<u32>(),
        pose(),
        (finite(), finite(), finite()),
        positive(),
        positive(),
    )
        .prop_map(|(id, pose, (vx, vy, yaw_rate), length, width)| CarTruth {
            id,
            pose,
            vx,
            vy,
            yaw_rate,
            length,
            width,
        })
}

fn status() -> impl Strategy<Value = TrackingStatus> {
    prop_oneof![
        Just(TrackingStatus::Tracking),
        any::<u32>().prop_map(TrackingStatus::Coasting),
        Just(TrackingStatus::Lost),
    ]
}

fn estimate() -> impl Strategy<Value = Message> {
    (
        (any::<u64>(), any::<u64>(), any::<u64>()),
        pose(),
        (finite(), finite(), finite()),
        proptest::array::uniform6(non_negative()),
        status(),
        vec(obstacle(), 0..=MAX_OBSTACLES),
    )
        .prop_map(
            |((frame_seq, c, s), pose, (vx, vy, yaw_rate), variances, status, obs)| {
                Message::StateEstimate(StateEstimate {
                    frame_seq,
                    capture_time: Timestamp(c),
                    send_time: Timestamp(s),
                    pose,
                    vx,
                    vy,
                    yaw_rate,
                    variances,
                    status,
                    obstacles: ObstacleList::try_from_slice(&obs).unwrap(),
                    confidence: 1.0,
                    car_id: 0,
                })
            },
        )
}

fn command() -> impl Strategy<Value = Message> {
    (any::<u64>(), finite(), finite(), any::<u64>(), any::<u64>()).prop_map(
        |(seq, steering, duty_cycle, estimate_seq, t)| {
            Message::Command(Command {
                seq,
                steering,
                duty_cycle,
                estimate_seq,
                issue_time: Timestamp(t),
            })
        },
    )
}

fn truth() -> impl Strategy<Value = Message> {
    (any::<u64>(), vec(car(), 0..=MAX_CARS)).prop_map(|(t, cars)| {
        Message::Truth(Truth {
            sim_time: Timestamp(t),
            cars: CarList::try_from_slice(&cars).unwrap(),
        })
    })
}

fn message() -> impl Strategy<Value = Message> {
    prop_oneof![estimate(), command(), truth()]
}

/// Bit-exact comparison: `PartialEq` on f64 would call -0.0 equal to 0.0.
fn bits(m: &Message) -> Vec<u8> {
    common::payload(m)
}

fn round_trip(msgs: &[Message], key: Option<Key>) -> Result<(), TestCaseError> {
    let sender: u64 = 0xfeed_0000_0000_0001;
    let mut enc = Encoder::new(sender, key.clone());
    let mut out = [0u8; MAX_DATAGRAM_LEN];
    for (i, m) in msgs.iter().enumerate() {
        prop_assert_eq!(enc.next_seq(), i as u64);
        let n = enc
            .encode(m, &mut out)
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        let (h, back) =
            decode(&out[..n], key.as_ref()).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(&back, m);
        prop_assert_eq!(bits(&back), bits(m));
        prop_assert_eq!(h.kind, m.kind());
        prop_assert_eq!(h.sender_id, sender);
        prop_assert_eq!(h.seq, i as u64);
        let tag = if key.is_some() {
            HMAC_TAG_LEN
        } else {
            CRC_TAG_LEN
        };
        prop_assert_eq!(h.payload_len as usize, n - HEADER_LEN - tag);
        prop_assert_eq!(
            h.tag,
            if key.is_some() {
                TagKind::HmacSha256
            } else {
                TagKind::Crc32
            }
        );
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    #[test]
    fn round_trip_with_crc(msgs in vec(message(), 1..6)) {
        round_trip(&msgs, None)?;
    }

    #[test]
    fn round_trip_with_hmac(msgs in vec(message(), 1..6), key in vec(any::<u8>(), 16..80)) {
        round_trip(&msgs, Some(Key::from_bytes(&key).unwrap()))?;
    }

    /// Full lists specifically (the random lengths reach them only now and then).
    #[test]
    fn round_trip_full_lists(
        mut e in estimate(),
        obs in vec(obstacle(), MAX_OBSTACLES),
        cars in vec(car(), MAX_CARS),
    ) {
        if let Message::StateEstimate(e) = &mut e {
            e.obstacles = ObstacleList::try_from_slice(&obs).unwrap();
        }
        let t = Message::Truth(Truth { sim_time: Timestamp(1), cars: CarList::try_from_slice(&cars).unwrap() });
        round_trip(&[e, t], None)?;
    }
}
