//! Fixtures of the avoidance tests: tracks from configs/tracks, a plain closed plan.
#![allow(dead_code)]

use racecars_avoid::{EgoState, ObstacleState};
use racecars_planner::{Plan, PlanPoint};
use racecars_track::{Track, Vec2};
use std::path::PathBuf;

/// The workspace's configs/ folder.
pub fn configs() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs"))
}

/// A shipped track.
pub fn track(name: &str) -> Track {
    racecars_track::from_file(configs().join("tracks").join(name))
        .expect("track loads")
        .track
}

/// A closed plan along the line alpha(s) at speed v (samples every 2 cm).
pub fn plan(track: &Track, alpha: impl Fn(f64) -> f64, v: f64) -> Plan {
    let l = track.length();
    let n = (l / 0.02).round() as usize;
    let points = (0..n)
        .map(|i| {
            let s = l * i as f64 / n as f64;
            let a = alpha(s);
            let p = track.point_at(s, a);
            let t = track.tangent(s);
            PlanPoint {
                s,
                alpha: a,
                x: p.x,
                y: p.y,
                psi: t.y.atan2(t.x),
                vx: v,
                v_limit: v,
                ..PlanPoint::default()
            }
        })
        .collect();
    Plan {
        points,
        closed: true,
        track_length: l,
        ..Plan::default()
    }
}

/// The car at arc length s, offset `off` right of the centre, along the track at speed v.
pub fn ego(track: &Track, s: f64, off: f64, v: f64) -> EgoState {
    let p = track.position(s) + track.normal(s) * off;
    let t = track.tangent(s);
    EgoState {
        x: p.x,
        y: p.y,
        yaw: t.y.atan2(t.x),
        vx: v,
        s,
        offset: off,
    }
}

/// A car-sized (0.1 x 0.05 m) obstacle parallel to the track at s, offset `off` right of the
/// centre, driving along the track at `v` (negative: towards the car).
pub fn obstacle(track: &Track, id: u32, s: f64, off: f64, v: f64) -> ObstacleState {
    let p: Vec2 = track.position(s) + track.normal(s) * off;
    let t = track.tangent(s);
    ObstacleState {
        id,
        x: p.x,
        y: p.y,
        yaw: t.y.atan2(t.x),
        vx: t.x * v,
        vy: t.y * v,
        length: 0.1,
        width: 0.05,
    }
}
