//! The bodies of the fuzz targets. Each takes any bytes and must not panic; where the input is
//! accepted, it checks what acceptance promises (a decoded message is valid and survives a
//! round trip, a scanned frame has a good CRC). `fuzz/` (cargo-fuzz, nightly) drives them with
//! libFuzzer; `tests/corpus.rs` runs them on stable over the seed corpus in `fuzz/corpus/`
//! with a bounded number of seeded mutations, in CI.
//!
//! The targets: [`datagram`] (the protocol's decoder, receiver and challenge path, with and
//! without a key), [`serial`] (the car link's frame scanner), [`toml_configs`] (every TOML
//! loader of the pure crates: car, NMPC preset, planner, simulator, obstacle scene,
//! avoidance) and [`track_csv`] (the track CSV reader and the track built from it).

use racecars_protocol::carlink::{FRAME_LEN, Frame, FrameScanner};
use racecars_protocol::{Encoder, Key, MAX_DATAGRAM_LEN, Receiver, decode};

/// The key the keyed half of [`datagram`] checks tags with (a test key).
pub const KEY: [u8; 32] = *b"racecars fuzzing key, not secret";

/// The names of the targets, as `fuzz/fuzz_targets/<name>.rs` and `fuzz/corpus/<name>/`.
pub const TARGETS: [&str; 4] = ["datagram", "serial", "toml_configs", "track_csv"];

/// Runs the target `name` on `data`.
pub fn run(name: &str, data: &[u8]) {
    match name {
        "datagram" => datagram(data),
        "serial" => serial(data),
        "toml_configs" => toml_configs(data),
        "track_csv" => track_csv(data),
        _ => panic!("no fuzz target {name}"),
    }
}

/// The datagram decoder, without and with a key, the receiver (session and sequence checks)
/// and an encoder taking it as a challenge. An accepted datagram must be exactly as long as
/// its header says, carry a valid message, and re-encode to a datagram that decodes to the
/// same message.
///
/// The first byte picks the mode: even, the rest is the datagram as it arrives (a random
/// mutation almost never keeps its tag right, so this mostly tries the header checks); odd,
/// the rest is header and payload, and a correct tag is appended (CRC-32, or HMAC-SHA256 with
/// [`KEY`] when bit 1 is set, the flags byte set to match), so the payload decoder and the
/// message checks get every mutation.
pub fn datagram(data: &[u8]) {
    let Some((&mode, rest)) = data.split_first() else {
        return datagram_as_is(data);
    };
    if mode & 1 == 0 {
        return datagram_as_is(rest);
    }
    let mut d = rest.to_vec();
    let keyed = mode & 2 != 0;
    if let Some(flags) = d.get_mut(6) {
        *flags = u8::from(keyed);
    }
    if keyed {
        use hmac::Mac;
        let mut mac = hmac::Hmac::<sha2::Sha256>::new_from_slice(&KEY).expect("any key length");
        mac.update(&d);
        let tag = mac.finalize().into_bytes();
        d.extend_from_slice(&tag);
    } else {
        let crc = crc32fast::hash(&d);
        d.extend_from_slice(&crc.to_le_bytes());
    }
    datagram_as_is(&d);
}

fn datagram_as_is(data: &[u8]) {
    let key = Key::from_bytes(&KEY).expect("key");
    for k in [None, Some(&key)] {
        if let Ok((h, m)) = decode(data, k) {
            assert_eq!(h.datagram_len(), data.len(), "length as announced");
            assert_eq!(m.validate(), Ok(()), "accepted an invalid message");
            assert_eq!(h.kind, m.kind());
            let mut enc = Encoder::new(h.sender_id, k.cloned());
            let mut out = [0u8; MAX_DATAGRAM_LEN];
            let n = enc.encode(&m, &mut out).expect("a decoded message encodes");
            let (_, back) = decode(&out[..n], k).expect("and decodes again");
            assert_eq!(back, m, "round trip");
        }
        let mut rx = Receiver::with_session(k.cloned(), 2, 0x1234);
        let first = rx.try_receive(data);
        let mut calls = 1;
        // The same datagram again is never accepted twice (a challenge is not filtered).
        if let Ok((h, _, _)) = first
            && h.kind != racecars_protocol::MessageKind::Challenge
        {
            calls += 1;
            assert!(rx.try_receive(data).is_err(), "accepted twice");
        }
        if let Err(rej) = first {
            let _ = rx.challenge_for(&rej, 0.0);
        }
        assert_eq!(
            rx.counters().received(),
            calls,
            "every datagram counted once"
        );
        let mut enc = Encoder::new(1, k.cloned());
        let _ = enc.take_challenge_datagram(data);
    }
}

/// The serial frame scanner on any byte stream: every frame it yields is valid (its CRC
/// checks, and it is the frame its bytes say), and it never accounts for more bytes than it
/// was given.
pub fn serial(data: &[u8]) {
    let mut s = FrameScanner::default();
    let mut frames = 0u64;
    for &b in data {
        if let Some(f) = s.push(b) {
            frames += 1;
            assert_eq!(Frame::from_bytes(&f.to_bytes()), Some(f), "a valid frame");
        }
    }
    assert!(
        frames * FRAME_LEN as u64 + s.skipped <= data.len() as u64,
        "{frames} frames and {} skipped bytes from {} bytes",
        s.skipped,
        data.len()
    );
}

/// Every TOML loader of the pure crates on any text: an error or a config, never a panic.
pub fn toml_configs(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = racecars_model::CarParams::from_toml_str(text, "fuzz.toml");
    let _ = racecars_nmpc::Preset::from_toml_str(text, "fuzz.toml");
    let _ = racecars_planner::PlannerConfig::from_toml_str(text, "fuzz.toml");
    let _ = racecars_simulator::SimConfig::from_toml_str(text, "fuzz.toml");
    let _ = racecars_simulator::SceneConfig::from_toml_str(text, "fuzz.toml");
    let _ = racecars_avoid::AvoidConfig::from_toml_str(text, "fuzz.toml");
}

/// The track CSV reader on any text, and the track built from what it accepts (arc length,
/// borders, the checks of a drivable track).
pub fn track_csv(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = racecars_track::Track::from_tum_csv(text, "fuzz.csv");
}
