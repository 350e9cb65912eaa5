//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

use racecars_track::{Track, TrackData, Vec2};

/// The peer tracks the repository carries (tests/data/peers: TUM racetrack-database and
/// ETH ORCA files, byte copies; their README gives source, commit and licence).
pub fn anchors_tracks() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/data/peers"
    ))
}

/// The ORCA peer folder (`track.json`, the upstream `C++/Params/track.json`).
pub fn anchors_orca() -> PathBuf {
    anchors_tracks().join("orca")
}

/// The repository's configs/tracks.
pub fn config_tracks() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/tracks"))
}

/// Loads a track file with the default options, panicking with the error.
pub fn load(path: &std::path::Path) -> racecars_track::LoadedTrack {
    racecars_track::from_file(path).unwrap_or_else(|e| panic!("{e}"))
}

/// A small deterministic generator (xorshift64*), so tests need no crate.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed.max(1))
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let v = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d);
        (v >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [a, b).
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.uniform()
    }
}

/// Track data from a closed parametric curve sampled at `n` parameter
/// values t in [0, 2 pi), with constant widths.
pub fn parametric(
    name: &str,
    n: usize,
    width_right: f64,
    width_left: f64,
    f: impl Fn(f64) -> Vec2,
) -> TrackData {
    let points: Vec<Vec2> = (0..n)
        .map(|i| f(std::f64::consts::TAU * i as f64 / n as f64))
        .collect();
    TrackData {
        name: name.to_string(),
        width_right: vec![width_right; n],
        width_left: vec![width_left; n],
        origins: Vec::new(),
        points,
    }
}

/// TUM CSV text of track data (4 columns, header, 9 decimals).
pub fn csv_of(data: &TrackData) -> String {
    let mut s = String::from("# x_m,y_m,w_tr_right_m,w_tr_left_m\n");
    for i in 0..data.len() {
        s += &format!(
            "{:.9},{:.9},{:.9},{:.9}\n",
            data.points[i].x, data.points[i].y, data.width_right[i], data.width_left[i]
        );
    }
    s
}

/// Polyline length of the data points (closed).
pub fn polyline_length(data: &TrackData) -> f64 {
    let n = data.len();
    (0..n)
        .map(|i| (data.points[(i + 1) % n] - data.points[i]).norm())
        .sum()
}

/// A circle of radius r, counter-clockwise, n points.
pub fn circle(r: f64, n: usize, wr: f64, wl: f64) -> TrackData {
    parametric("circle", n, wr, wl, |t| Vec2::new(r * t.cos(), r * t.sin()))
}

/// Builds with default options, panicking with the error.
pub fn build(data: TrackData) -> racecars_track::LoadedTrack {
    Track::from_data(data).unwrap_or_else(|e| panic!("{e}"))
}
