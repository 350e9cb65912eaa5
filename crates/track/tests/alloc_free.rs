//! The per-step queries (evaluation, sampling into a reused buffer,
//! projection with and without a hint, lap counting) do not allocate after
//! construction: a counting allocator shows it. This file holds one test so
//! that no other test thread allocates while it counts.

mod common;

use common::config_tracks;
use racecars_track::{LapCounter, Vec2};

#[global_allocator]
static GLOBAL: racecars_testkit::CountingAllocator = racecars_testkit::CountingAllocator;

#[test]
fn queries_do_not_allocate() {
    let track = racecars_track::from_file(config_tracks().join("orca.csv"))
        .expect("orca loads")
        .track;
    let l = track.length();
    let mut buffer = Vec::with_capacity(1000);
    let mut laps = LapCounter::new(l);
    racecars_testkit::start();
    let mut hint = None;
    let mut acc = Vec2::zeros();
    for k in 0..3000 {
        let s = 0.006 * k as f64;
        let sample = track.sample(s);
        acc += track.position(s) + track.tangent(s) + track.normal(s);
        acc.x += track.curvature(s) + track.width_left(s) + track.width_right(s);
        acc += track.point_at(s, 0.3) + track.border_left(s) + track.border_right(s);
        let p = sample.position + 0.1 * sample.normal;
        let pr = track.project(p, hint);
        hint = Some(pr.s);
        let _ = track.project(p, None);
        laps.update(pr.s);
    }
    track.samples_into(1000, &mut buffer);
    let count = racecars_testkit::stop();
    assert_eq!(count, 0, "{count} allocations on the query path");
    assert!(acc.x.is_finite() && laps.completed_laps() == 1);
    assert_eq!(buffer.len(), 1000);
}
