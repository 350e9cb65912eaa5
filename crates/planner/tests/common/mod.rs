//! Shared fixtures of the planner's tests.
#![allow(dead_code)]

use std::path::PathBuf;

use racecars_model::CarParams;
use racecars_planner::{PlannerConfig, VehicleLimits};
use racecars_track::{Locator, Track, TrackData, Vec2};

/// The workspace's configs/ folder.
pub fn configs() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs"))
}

/// The peer tracks and racelines the repository carries (tests/data/peers, see its README).
pub fn anchors() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/data/peers"
    ))
}

/// A counter-clockwise ring of centre radius `r`, half-width `w` each side, `n` points.
pub fn ring(r: f64, w: f64, n: usize) -> Track {
    let points = (0..n)
        .map(|k| {
            let t = std::f64::consts::TAU * k as f64 / n as f64;
            Vec2::new(r * t.cos(), r * t.sin())
        })
        .collect();
    let data = TrackData {
        name: "ring".into(),
        points,
        width_right: vec![w; n],
        width_left: vec![w; n],
        origins: (0..n).map(Locator::Index).collect(),
    };
    Track::from_data(data).expect("ring builds").track
}

/// The ORCA car's limits with the default settings.
pub fn orca_limits(config: &PlannerConfig) -> VehicleLimits {
    VehicleLimits::new(&CarParams::orca(), &config.speed).expect("limits")
}

/// A track from configs/tracks.
pub fn shipped_track(name: &str) -> Track {
    racecars_track::from_file(configs().join("tracks").join(name))
        .expect("shipped track loads")
        .track
}
