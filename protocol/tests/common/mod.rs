//! Helpers shared by the integration tests: a datagram builder written from the crate
//! documentation (independent of the crate's encoder) and random valid messages.
#![allow(dead_code)]

use hmac::{Hmac, Mac};
use racecars_protocol::{
    CarList, CarTruth, Challenge, Command, MAX_CARS, MAX_OBSTACLES, Message, Obstacle,
    ObstacleList, Pose, StateEstimate, Timestamp, TrackingStatus, Truth,
};
use rand::Rng;
use sha2::Sha256;

/// A 32-byte test key, as bytes.
pub const KEY_A: [u8; 32] = *b"racecars test key number one !!!";
/// Another 32-byte test key.
pub const KEY_B: [u8; 32] = *b"racecars test key number two ???";

/// Header fields as raw bytes, so tests can write values the encoder never would.
#[derive(Clone, Copy, Debug)]
pub struct RawHeader {
    pub magic: [u8; 4],
    pub version: u8,
    pub kind: u8,
    pub flags: u8,
    pub reserved: u8,
    pub sender_id: u64,
    pub seq: u64,
    /// `None`: the real payload length.
    pub payload_len: Option<u32>,
    pub session: u64,
}

impl RawHeader {
    pub fn new(kind: u8, flags: u8) -> Self {
        Self {
            magic: *b"RCAR",
            version: 4,
            kind,
            flags,
            reserved: 0,
            sender_id: 0x0123_4567_89ab_cdef,
            seq: 5,
            payload_len: None,
            session: 0,
        }
    }
}

/// Builds a datagram byte by byte as the crate documentation describes it. `key`: HMAC-SHA256
/// tag with that key, else CRC-32. The tag is appended whatever the flags say.
pub fn frame(h: RawHeader, payload: &[u8], key: Option<&[u8]>) -> Vec<u8> {
    let mut d = Vec::new();
    d.extend_from_slice(&h.magic);
    d.push(h.version);
    d.push(h.kind);
    d.push(h.flags);
    d.push(h.reserved);
    d.extend_from_slice(&h.sender_id.to_le_bytes());
    d.extend_from_slice(&h.seq.to_le_bytes());
    let len = h.payload_len.unwrap_or(payload.len() as u32);
    d.extend_from_slice(&len.to_le_bytes());
    d.extend_from_slice(&h.session.to_le_bytes());
    d.extend_from_slice(payload);
    let tag = tag(&d, key);
    d.extend_from_slice(&tag);
    d
}

/// The tag of `body` (header and payload): HMAC-SHA256 with `key`, else CRC-32 little-endian.
pub fn tag(body: &[u8], key: Option<&[u8]>) -> Vec<u8> {
    match key {
        None => crc32fast::hash(body).to_le_bytes().to_vec(),
        Some(k) => {
            let mut m = Hmac::<Sha256>::new_from_slice(k).unwrap();
            m.update(body);
            m.finalize().into_bytes().to_vec()
        }
    }
}

/// Recomputes the trailing tag of a datagram in place (whatever its contents), so that a
/// mutated header or payload gets past the tag check.
pub fn retag(d: &mut [u8], key: Option<&[u8]>) {
    let tag_len = if key.is_some() { 32 } else { 4 };
    if d.len() < tag_len {
        return;
    }
    let (body, t) = d.split_at_mut(d.len() - tag_len);
    t.copy_from_slice(&tag(body, key));
}

/// The bincode payload of a message, encoded by bincode directly.
pub fn payload(m: &Message) -> Vec<u8> {
    let cfg = bincode::config::standard();
    match m {
        Message::StateEstimate(m) => bincode::encode_to_vec(m, cfg),
        Message::Command(m) => bincode::encode_to_vec(m, cfg),
        Message::Truth(m) => bincode::encode_to_vec(m, cfg),
        Message::Challenge(m) => bincode::encode_to_vec(m, cfg),
    }
    .unwrap()
}

fn float(rng: &mut impl Rng) -> f64 {
    match rng.random_range(0..10) {
        0 => 0.0,
        1 => -0.0,
        2 => f64::MAX * if rng.random() { 1.0 } else { -1.0 },
        3 => f64::MIN_POSITIVE / 8.0, // subnormal
        _ => rng.random_range(-100.0..100.0),
    }
}

fn positive(rng: &mut impl Rng) -> f64 {
    match rng.random_range(0..6) {
        0 => f64::MIN_POSITIVE / 8.0,
        1 => f64::MAX,
        _ => rng.random_range(0.01..1.0),
    }
}

fn big_u64(rng: &mut impl Rng) -> u64 {
    // Every varint width: 1, 3, 5 and 9 bytes.
    match rng.random_range(0..4) {
        0 => rng.random_range(0..=250),
        1 => rng.random_range(251..=0xffff),
        2 => rng.random_range(0x1_0000..=0xffff_ffff),
        _ => rng.random(),
    }
}

fn pose(rng: &mut impl Rng) -> Pose {
    Pose {
        x: float(rng),
        y: float(rng),
        yaw: float(rng),
    }
}

pub fn random_obstacle(rng: &mut impl Rng) -> Obstacle {
    Obstacle {
        id: big_u64(rng) as u32,
        pose: pose(rng),
        vx: float(rng),
        vy: float(rng),
        length: positive(rng),
        width: positive(rng),
        confidence: 1.0,
    }
}

pub fn random_car(rng: &mut impl Rng) -> CarTruth {
    CarTruth {
        id: big_u64(rng) as u32,
        pose: pose(rng),
        vx: float(rng),
        vy: float(rng),
        yaw_rate: float(rng),
        length: positive(rng),
        width: positive(rng),
    }
}

/// A random valid message of a random kind, lists of random length up to their capacity.
pub fn random_message(rng: &mut impl Rng) -> Message {
    match rng.random_range(0..4) {
        0 => {
            let mut obstacles = ObstacleList::new();
            for _ in 0..rng.random_range(0..=MAX_OBSTACLES) {
                obstacles.push(random_obstacle(rng)).unwrap();
            }
            let mut variances = [0.0; 6];
            for v in &mut variances {
                *v = float(rng).abs();
            }
            Message::StateEstimate(StateEstimate {
                frame_seq: big_u64(rng),
                capture_time: Timestamp(big_u64(rng)),
                send_time: Timestamp(big_u64(rng)),
                pose: pose(rng),
                vx: float(rng),
                vy: float(rng),
                yaw_rate: float(rng),
                variances,
                status: match rng.random_range(0..3) {
                    0 => TrackingStatus::Tracking,
                    1 => TrackingStatus::Coasting(big_u64(rng) as u32),
                    _ => TrackingStatus::Lost,
                },
                obstacles,
                confidence: 1.0,
                car_id: 0,
            })
        }
        1 => Message::Command(Command {
            seq: big_u64(rng),
            steering: float(rng),
            duty_cycle: float(rng),
            estimate_seq: big_u64(rng),
            issue_time: Timestamp(big_u64(rng)),
        }),
        2 => Message::Challenge(Challenge {
            sender_id: big_u64(rng),
            answers_seq: big_u64(rng),
            session: big_u64(rng).max(1),
        }),
        _ => {
            let mut cars = CarList::new();
            for _ in 0..rng.random_range(0..=MAX_CARS) {
                cars.push(random_car(rng)).unwrap();
            }
            Message::Truth(Truth {
                sim_time: Timestamp(big_u64(rng)),
                cars,
            })
        }
    }
}

/// A small valid command.
pub fn command(seq: u64) -> Message {
    Message::Command(Command {
        seq,
        steering: 0.1,
        duty_cycle: 0.4,
        estimate_seq: seq,
        issue_time: Timestamp(1000 + seq),
    })
}
