//! The fuzz targets on stable Rust, bounded for CI: each target runs on every seed of
//! `fuzz/corpus/<target>/` and on a fixed number of seeded mutations of them (bit flips,
//! byte edits, inserts, cuts, splices, and for the text targets TOML/CSV tokens). A panic
//! is a failure, and prints the input (hex) that caused it. The long runs are cargo-fuzz's
//! (`fuzz/README.md`).
//!
//! `cargo test -p racecars-fuzz-targets -- --ignored write_seed_corpus` rewrites the seeds.

use racecars_fuzz_targets::{KEY, TARGETS, run};
use racecars_protocol::{
    Challenge, Command, Encoder, Key, MAX_DATAGRAM_LEN, Message, ObstacleList, Pose, StateEstimate,
    Timestamp, TrackingStatus, Truth,
};
use std::path::{Path, PathBuf};

fn corpus_dir(target: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fuzz/corpus")
        .join(target)
}

fn seeds(target: &str) -> Vec<Vec<u8>> {
    let dir = corpus_dir(target);
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("dir entry").path())
        .collect();
    files.sort();
    files
        .iter()
        .map(|p| std::fs::read(p).expect("seed"))
        .collect()
}

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const TOKENS: [&[u8]; 14] = [
    b"=", b"[", b"]", b"\"", b"\n", b",", b"nan", b"inf", b"1e309", b"-", b"0", b"[[", b"{", b"#",
];

fn mutate(rng: &mut Rng, seed: &[u8], other: &[u8], text: bool) -> Vec<u8> {
    let mut d = seed.to_vec();
    for _ in 0..1 + rng.below(4) {
        let len = d.len();
        match rng.below(if text { 8 } else { 7 }) {
            0 if len > 0 => {
                let i = rng.below(len);
                d[i] ^= 1 << rng.below(8);
            }
            1 if len > 0 => {
                let i = rng.below(len);
                d[i] = rng.next() as u8;
            }
            2 => {
                let i = rng.below(len + 1);
                d.insert(i, rng.next() as u8);
            }
            3 if len > 0 => {
                let a = rng.below(len);
                let b = (a + 1 + rng.below(16)).min(len);
                d.drain(a..b);
            }
            4 if len > 0 => {
                let a = rng.below(len);
                let b = (a + 1 + rng.below(32)).min(len);
                let piece = d[a..b].to_vec();
                let at = rng.below(d.len() + 1);
                d.splice(at..at, piece);
            }
            5 if !other.is_empty() => {
                let cut = rng.below(len + 1);
                let from = rng.below(other.len());
                d.truncate(cut);
                d.extend_from_slice(&other[from..]);
            }
            6 => d.truncate(rng.below(len + 1)),
            _ => {
                let t = TOKENS[rng.below(TOKENS.len())];
                let at = rng.below(len + 1);
                d.splice(at..at, t.iter().copied());
            }
        }
    }
    d
}

fn hex(d: &[u8]) -> String {
    d.iter().map(|b| format!("{b:02x}")).collect()
}

/// Runs `target` on its seeds and `mutations` mutations; returns the inputs run.
fn fuzz(target: &str, mutations: usize, text: bool) -> usize {
    let seeds = seeds(target);
    assert!(!seeds.is_empty(), "no seeds for {target}");
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15 ^ target.len() as u64);
    let mut inputs: Vec<Vec<u8>> = seeds.clone();
    for _ in 0..mutations {
        let a = &seeds[rng.below(seeds.len())];
        let b = &seeds[rng.below(seeds.len())];
        inputs.push(mutate(&mut rng, a, b, text));
    }
    let trace = std::env::var_os("RACECARS_FUZZ_TRACE");
    for d in &inputs {
        // RACECARS_FUZZ_TRACE=FILE: each input is written there before it runs (to find the
        // one that hangs or exhausts memory, which no panic hook sees).
        if let Some(f) = &trace {
            std::fs::write(f, d).expect("trace file");
        }
        let r = std::panic::catch_unwind(|| run(target, d));
        assert!(r.is_ok(), "{target} panicked on input {}", hex(d));
    }
    inputs.len()
}

#[test]
fn datagram_target_on_its_corpus() {
    assert!(fuzz("datagram", 200_000, false) > 200_000);
}

#[test]
fn serial_target_on_its_corpus() {
    assert!(fuzz("serial", 200_000, false) > 200_000);
}

#[test]
fn toml_targets_on_their_corpus() {
    assert!(fuzz("toml_configs", 20_000, true) > 20_000);
}

#[test]
fn track_csv_target_on_its_corpus() {
    assert!(fuzz("track_csv", 2_000, true) > 2_000);
}

/// Every target named has a corpus directory and a cargo-fuzz target file.
#[test]
fn every_target_has_its_seeds_and_its_cargo_fuzz_file() {
    for t in TARGETS {
        assert!(!seeds(t).is_empty(), "{t}: no seeds");
        let f = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../fuzz/fuzz_targets")
            .join(format!("{t}.rs"));
        let text = std::fs::read_to_string(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        assert!(
            text.contains(&format!("racecars_fuzz_targets::{t}(")),
            "{}",
            f.display()
        );
    }
}

/// Writes the seed corpus: valid datagrams of every kind (keyed and not), serial frames, the
/// repository's TOML configs and track CSVs.
#[test]
#[ignore]
fn write_seed_corpus() {
    let write = |t: &str, name: &str, d: &[u8]| {
        let dir = corpus_dir(t);
        std::fs::create_dir_all(&dir).expect("corpus dir");
        std::fs::write(dir.join(name), d).expect("seed");
    };
    let key = Key::from_bytes(&KEY).expect("key");
    let mut obstacles = ObstacleList::new();
    obstacles
        .push(racecars_protocol::Obstacle {
            id: 1,
            pose: Pose {
                x: 1.0,
                y: 0.5,
                yaw: 0.1,
            },
            vx: 0.3,
            vy: 0.0,
            length: 0.1,
            width: 0.05,
            confidence: 1.0,
        })
        .expect("capacity");
    let msgs = [
        Message::StateEstimate(StateEstimate {
            frame_seq: 300,
            capture_time: Timestamp(1_000_000_000),
            send_time: Timestamp(1_002_000_000),
            pose: Pose {
                x: 0.2,
                y: -0.3,
                yaw: 1.5,
            },
            vx: 1.0,
            vy: 0.01,
            yaw_rate: 0.2,
            variances: [1e-6; 6],
            status: TrackingStatus::Coasting(3),
            obstacles,
            confidence: 1.0,
            car_id: 0,
        }),
        Message::Command(Command {
            seq: 7,
            steering: 0.25,
            duty_cycle: 0.5,
            estimate_seq: 300,
            issue_time: Timestamp(1_000_000_000),
        }),
        Message::Truth(Truth {
            sim_time: Timestamp(5),
            cars: Default::default(),
        }),
        Message::Challenge(Challenge {
            sender_id: 42,
            answers_seq: 3,
            session: 0x1234,
        }),
    ];
    let mut out = [0u8; MAX_DATAGRAM_LEN];
    for (i, m) in msgs.iter().enumerate() {
        for (k, name) in [(None, "crc"), (Some(key.clone()), "hmac")] {
            let keyed = k.is_some();
            let mut enc = Encoder::new(42, k);
            let n = enc.encode(m, &mut out).expect("encode");
            // Mode byte 0: the datagram as it arrives.
            let mut as_is = vec![0u8];
            as_is.extend_from_slice(&out[..n]);
            write("datagram", &format!("{i}_{name}"), &as_is);
            // Mode 1 (CRC) or 3 (HMAC): header and payload, the target appends the tag.
            let tag = if keyed { 32 } else { 4 };
            let mut retag = vec![if keyed { 3u8 } else { 1 }];
            retag.extend_from_slice(&out[..n - tag]);
            write("datagram", &format!("{i}_{name}_retag"), &retag);
        }
    }
    let cal = racecars_protocol::carlink::Calibration::default();
    let mut stream = Vec::new();
    for i in 0..4u8 {
        let (steering, throttle) = cal.counts(0.1 * f64::from(i), 0.2);
        let f = racecars_protocol::carlink::Frame {
            seq: i,
            steering,
            throttle,
        };
        stream.extend_from_slice(&f.to_bytes());
        stream.push(0xA5); // a false start between frames
    }
    write("serial", "frames", &stream);
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    for dir in [
        "configs/cars",
        "configs/controllers",
        "configs/planner",
        "configs/sim",
        "configs/obstacles",
        "configs/avoid",
    ] {
        for e in std::fs::read_dir(root.join(dir)).expect(dir) {
            let p = e.expect("entry").path();
            if p.extension().is_some_and(|x| x == "toml") {
                let name = format!(
                    "{}_{}",
                    dir.trim_start_matches("configs/"),
                    p.file_name().expect("name").to_string_lossy()
                );
                write("toml_configs", &name, &std::fs::read(&p).expect("read"));
            }
        }
    }
    for p in [
        "configs/tracks/default.csv",
        "tests/data/tracks/hairpins.csv",
    ] {
        let name = Path::new(p).file_name().expect("name").to_string_lossy();
        write("track_csv", &name, &std::fs::read(root.join(p)).expect(p));
    }
}
