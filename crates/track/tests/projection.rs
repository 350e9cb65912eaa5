//! Projection of world points back to (s, offset), with and without a hint,
//! across the start line, and lap counting on top of it.

mod common;

use common::{Rng, anchors_tracks, config_tracks, load};
use racecars_track::{LapCounter, Track};

/// Points built as r0(s) + offset n0(s) with offsets within 80 % of the
/// width on each side: there the foot point is unique (|kappa| |offset| <
/// 0.9 even in the ORCA hairpins), so the projection must return s and the
/// offset. The Newton iteration stops at steps below 1e-11 L; with the
/// conditioning 1 / (1 - kappa offset) <= 10 that leaves < 1e-9 L, so the
/// tolerance is 1e-8 L + 1e-9 m (1.8e-7 m on ORCA, 5.8e-5 m on Monza).
fn check_round_trip(t: &Track, seed: u64, count: usize) -> (f64, f64) {
    let l = t.length();
    let tol = 1e-8 * l + 1e-9;
    let mut rng = Rng::new(seed);
    let (mut worst_s, mut worst_offset) = (0.0_f64, 0.0_f64);
    for _ in 0..count {
        let s0 = rng.range(0.0, l);
        let sample = t.sample(s0);
        let offset = rng.range(-0.8 * sample.width_left, 0.8 * sample.width_right);
        let p = sample.position + offset * sample.normal;
        let global = t.project(p, None);
        let ds = t.delta_s(s0, global.s).abs();
        assert!(
            ds < tol && (global.offset - offset).abs() < tol,
            "{}: s0 {s0} offset {offset} -> {global:?}",
            t.name()
        );
        assert!((global.distance - offset.abs()).abs() < tol);
        worst_s = worst_s.max(ds);
        worst_offset = worst_offset.max((global.offset - offset).abs());
        // A hint near the true s (the car moved up to 2 % of the window
        // since the last step, either way) gives the same answer.
        let hint = s0 + rng.range(-0.02, 0.02) * l.min(50.0);
        let local = t.project(p, Some(hint));
        assert!(
            t.delta_s(global.s, local.s).abs() < tol && (local.offset - global.offset).abs() < tol,
            "hint {hint}: {local:?} vs {global:?}"
        );
    }
    (worst_s, worst_offset)
}

#[test]
fn random_points_project_back_on_the_shipped_tracks() {
    for file in ["default.csv", "orca.csv"] {
        let t = load(&config_tracks().join(file)).track;
        let (ds, doff) = check_round_trip(&t, 7, 2000);
        eprintln!("{file}: worst s error {ds:.2e} m, offset error {doff:.2e} m");
    }
}

#[test]
fn random_points_project_back_on_full_size_tracks() {
    let dir = anchors_tracks();
    for file in ["tumftm_Monza.csv", "tumftm_Norisring.csv"] {
        let t = load(&dir.join(file)).track;
        let (ds, doff) = check_round_trip(&t, 11, 500);
        eprintln!("{file}: worst s error {ds:.2e} m, offset error {doff:.2e} m");
    }
}

#[test]
fn projection_across_the_start_line() {
    let t = load(&config_tracks().join("orca.csv")).track;
    let l = t.length();
    let tol = 1e-8 * l + 1e-9;
    for &s0 in &[0.0, 1e-9, 0.004, 0.02, l - 0.02, l - 0.004, l - 1e-9] {
        for &offset in &[-0.1, 0.0, 0.12] {
            let sample = t.sample(s0);
            let p = sample.position + offset * sample.normal;
            for hint in [
                None,
                Some(l - 0.01),
                Some(0.01),
                Some(-0.01),
                Some(l + 0.01),
            ] {
                let pr = t.project(p, hint);
                assert!(pr.s >= 0.0 && pr.s < l, "{pr:?}");
                assert!(
                    t.delta_s(s0, pr.s).abs() < tol,
                    "s0 {s0} hint {hint:?}: {pr:?}"
                );
                assert!((pr.offset - offset).abs() < tol);
            }
        }
    }
}

#[test]
fn a_stale_hint_falls_back_to_the_global_search() {
    let t = load(&config_tracks().join("orca.csv")).track;
    let l = t.length();
    let mut rng = Rng::new(3);
    for _ in 0..200 {
        let s0 = rng.range(0.0, l);
        let sample = t.sample(s0);
        let p = sample.position + 0.05 * sample.normal;
        // The hint is half a lap away: far outside the local window.
        let pr = t.project(p, Some(s0 + 0.5 * l));
        assert!(t.delta_s(s0, pr.s).abs() < 1e-6, "{s0}: {pr:?}");
        // Not-a-number hints are ignored.
        let pr = t.project(p, Some(f64::NAN));
        assert!(t.delta_s(s0, pr.s).abs() < 1e-6);
    }
}

#[test]
fn a_hint_on_a_neighbouring_part_of_the_track_is_not_trusted() {
    // ORCA: the two diagonal straights run side by side (centre lines about
    // 0.6 m apart). A point on one with a hint on the other is outside the
    // corridor of the hinted part by more than half the width, so the global
    // search decides.
    let t = load(&config_tracks().join("orca.csv")).track;
    let l = t.length();
    let mut found = 0;
    let samples = t.samples(0.05);
    for a in &samples {
        // The nearest other part: a sample far along s but close in space.
        for b in &samples {
            let gap = t.delta_s(a.s, b.s).abs();
            let dist = (a.position - b.position).norm();
            if gap > 2.0 && dist < 0.7 && dist > 0.45 {
                let pr = t.project(a.position, Some(b.s));
                assert!(
                    t.delta_s(a.s, pr.s).abs() < 1e-6,
                    "{} vs {}: {pr:?}",
                    a.s,
                    b.s
                );
                found += 1;
            }
        }
    }
    assert!(
        found > 10,
        "the ORCA track has parts side by side ({found} pairs)"
    );
    let _ = l;
}

#[test]
fn lap_counting_along_a_projected_drive() {
    // Drive 3.5 laps around the default track at 1 m/s sampled at 100 Hz,
    // weaving across the corridor, projecting each position with the
    // previous s as the hint.
    let t = load(&config_tracks().join("default.csv")).track;
    let l = t.length();
    let mut laps = LapCounter::new(l);
    let mut hint = None;
    let mut events = Vec::new();
    let steps = (3.5 * l / 0.01) as usize;
    for k in 0..steps {
        let s_true = 0.3 + 0.01 * k as f64;
        let sample = t.sample(s_true);
        let offset = 0.12 * (0.7 * s_true).sin();
        let p = sample.position + offset * sample.normal;
        let pr = t.project(p, hint);
        hint = Some(pr.s);
        if let Some(lap) = laps.update(pr.s) {
            events.push((lap, s_true));
        }
        // Progress follows the true distance (start at s = 0.3).
        let expected = s_true / l;
        assert!((laps.progress() - expected).abs() < 1e-6, "{k}");
    }
    assert_eq!(laps.completed_laps(), 3);
    assert_eq!(events.len(), 3);
    for (i, (lap, s_true)) in events.iter().enumerate() {
        assert_eq!(*lap as usize, i + 1);
        // Each lap is counted on the step that crosses s = k L.
        let crossing = (i + 1) as f64 * l;
        assert!(
            *s_true >= crossing && *s_true < crossing + 0.011,
            "{s_true}"
        );
    }
    assert!((laps.distance() - (steps - 1) as f64 * 0.01).abs() < 1e-6);
}
