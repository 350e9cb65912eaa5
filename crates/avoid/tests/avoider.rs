//! The avoidance step on the default track's start straight (s in [0, 2.4] m drives +x along
//! y = 0; the right normal is -y): threats, population, the side taken, new borders,
//! blockages, moving obstacles, and no allocation per step.

mod common;

use common::{ego, obstacle, plan, track};
use racecars_avoid::{AvoidConfig, Avoider, HorizonSpec, ObstacleState, Prediction};
use racecars_planner::Narrowing;

#[global_allocator]
static GLOBAL: racecars_testkit::CountingAllocator = racecars_testkit::CountingAllocator;

/// The ORCA-sized car 0.1 x 0.05 m (the thesis's body); the planner keeps half its width plus
/// 1 cm from each border.
const CAR: (f64, f64) = (0.1, 0.05);
const CORRIDOR_MARGIN: f64 = 0.025 + 0.01;
/// About the ORCA car's lateral acceleration limit, m/s^2.
const A_Y_MAX: f64 = 8.0;
const HORIZON: HorizonSpec = HorizonSpec {
    samples: 100,
    spacing_m: 0.02,
};

fn avoider(cfg: &AvoidConfig) -> Avoider {
    Avoider::new(cfg, CAR.0, CAR.1, CORRIDOR_MARGIN, A_Y_MAX, HORIZON.samples)
}

/// The defaults without the heading allowance: the grown box is then half the sum of the two
/// bodies plus the margin, 0.115 m along and 0.065 m across for two 0.1 x 0.05 m cars.
fn parallel() -> AvoidConfig {
    AvoidConfig {
        heading_allowance_deg: 0.0,
        ..AvoidConfig::default()
    }
}

/// alpha of an offset (right of the centre) on the default track's straight (half-width 0.19).
fn alpha(off: f64) -> f64 {
    (0.19 - off) / 0.38
}

/// Which side of an obstacle at alpha `a_obs` the narrowed samples leave free: +1 left, -1
/// right; panics if the narrowings of one obstacle disagree.
fn side_of(narrowings: &[Narrowing], s0: f64, s_range: (f64, f64), a_obs: f64) -> i32 {
    let mut side = 0;
    for nw in narrowings {
        let s = s0 + nw.index as f64 * HORIZON.spacing_m;
        if s < s_range.0 || s > s_range.1 {
            continue;
        }
        let this = if nw.lo > a_obs {
            1
        } else if nw.hi < a_obs {
            -1
        } else {
            panic!(
                "sample at s = {s}: [{}, {}] contains the obstacle's alpha {a_obs}",
                nw.lo, nw.hi
            )
        };
        assert!(side == 0 || side == this, "sides disagree at s = {s}");
        side = this;
    }
    side
}

#[test]
fn an_empty_track_or_far_obstacles_change_nothing() {
    let t = track("default.csv");
    let g = plan(&t, |_| 0.5, 1.0);
    let mut a = avoider(&AvoidConfig::default());
    let car = ego(&t, 0.2, 0.0, 1.0);
    let out = a.step(&t, &car, &g, &[], &HORIZON);
    assert!(!out.active && out.narrowings.is_empty() && out.blocked.is_none());
    // Behind the car: no threat.
    let behind = [obstacle(&t, 1, t.length() - 0.3, 0.0, 0.0)];
    let out = a.step(&t, &car, &g, &behind, &HORIZON);
    assert_eq!(out.threats, 0, "{out:?}");
    // Beyond the threat radius d-bar (eq 5.1): the back straight at s = 4.5 m is 1.9 m away
    // in the plane, a threat at d-bar = 3 m, none at 1.5 m.
    let back = [obstacle(&t, 2, 4.5, 0.0, 0.0)];
    assert_eq!(a.step(&t, &car, &g, &back, &HORIZON).threats, 1);
    let mut near = avoider(&AvoidConfig {
        threat_radius_m: 1.5,
        ..AvoidConfig::default()
    });
    let out = near.step(&t, &car, &g, &back, &HORIZON);
    assert_eq!(out.threats, 0, "{out:?}");
    assert!(!out.active);
    // Ahead within 3 m but beyond the grid's 2 m: a threat that occupies no node yet.
    let beyond = [obstacle(&t, 3, 2.5, 0.0, 0.0)];
    let out = a.step(&t, &car, &g, &beyond, &HORIZON);
    assert_eq!(out.threats, 1);
    assert!(!out.active);
}

#[test]
fn one_car_on_the_racing_line_is_passed_on_one_side() {
    let t = track("default.csv");
    let g = plan(&t, |_| 0.5, 1.0);
    let mut a = avoider(&parallel());
    let car = ego(&t, 0.2, 0.0, 1.0);
    let obs = [obstacle(&t, 1, 1.2, 0.0, 0.0)];
    let out = a.step(&t, &car, &g, &obs, &HORIZON).clone();
    assert!(out.active && out.blocked.is_none(), "{out:?}");
    assert_eq!(out.path_lines, 40);
    // The grown box: half lengths 0.05 + 0.05 + margin 0.015 along, half widths 0.025 + 0.025
    // + 0.015 = 0.065 m across. Every sample within it is narrowed to one side of it.
    let side = side_of(&out.narrowings, car.s, (1.2 - 0.115, 1.2 + 0.115), 0.5);
    assert_ne!(side, 0);
    for nw in &out.narrowings {
        let s = car.s + nw.index as f64 * HORIZON.spacing_m;
        if (s - 1.2).abs() < 0.1 {
            // Free room starts at least 0.065 m from the obstacle's centre line (alpha 0.171).
            let free = if side > 0 { nw.lo - 0.5 } else { 0.5 - nw.hi };
            assert!(free * 0.38 >= 0.065 - 1e-9, "s = {s}: {nw:?}");
        }
    }
    // The new path's nodes keep out of the box on every line.
    let n = a.config().nodes;
    for (k, line) in a.lines().iter().enumerate() {
        let p = a.node_positions()[k * n + line.path_node];
        let dx = (p.x - 1.2).abs();
        let dy = p.y.abs();
        assert!(dx > 0.115 || dy > 0.065, "line {k} at {p:?}");
    }
}

#[test]
fn the_side_follows_the_free_room() {
    // An obstacle right of the centre is passed on the left, and the other way round.
    let t = track("default.csv");
    let g = plan(&t, |_| 0.5, 1.0);
    let mut a = avoider(&AvoidConfig::default());
    let car = ego(&t, 0.2, 0.0, 1.0);
    for (off, want) in [(0.06, 1), (-0.06, -1)] {
        a.reset();
        let obs = [obstacle(&t, 1, 1.0, off, 0.0)];
        let out = a.step(&t, &car, &g, &obs, &HORIZON).clone();
        let side = side_of(&out.narrowings, car.s, (0.9, 1.1), alpha(off));
        assert_eq!(side, want, "offset {off}");
    }
}

/// The Figure 5.2 scene on the straight: a first obstacle right of the line, a second one a
/// little left of it further on. Returns the side each is passed on.
fn figure_5_2_sides(weights: (f64, f64, f64)) -> (i32, i32) {
    let t = track("default.csv");
    let g = plan(&t, |_| 0.5, 1.0);
    let cfg = AvoidConfig {
        angle_weight: weights.0,
        distance_weight: weights.1,
        deviation_weight: weights.2,
        hysteresis_weight: 0.0,
        ..AvoidConfig::default()
    };
    let mut a = avoider(&cfg);
    let car = ego(&t, 0.1, 0.0, 1.0);
    // The first obstacle leaves no room on its right (0.09 + 0.077 > 0.155, the corridor's
    // edge for this car): both weight sets pass it on the left; the second is the choice.
    let (o1, o2) = ((0.7, 0.09), (1.45, -0.035));
    let obs = [
        obstacle(&t, 1, o1.0, o1.1, 0.0),
        obstacle(&t, 2, o2.0, o2.1, 0.0),
    ];
    let out = a.step(&t, &car, &g, &obs, &HORIZON).clone();
    assert!(out.active && out.blocked.is_none(), "{out:?}");
    let s1 = side_of(
        &out.narrowings,
        car.s,
        (o1.0 - 0.1, o1.0 + 0.1),
        alpha(o1.1),
    );
    let s2 = side_of(
        &out.narrowings,
        car.s,
        (o2.0 - 0.1, o2.0 + 0.1),
        alpha(o2.1),
    );
    (s1, s2)
}

/// The two weight sets of Figure 5.5, as (angle, distance, deviation) weights. Section 5.3 says
/// the second set gives "low cost ... at the deviation from the old trajectory while high cost
/// for the distance traveled" and that it increases "the influence of path length as well as of
/// orientation change": so its printed vector (1e-2; 1e2; 1e2) lists the deviation first there,
/// and here it is angle 1e2, distance 1e2, deviation 1e-2.
#[test]
fn the_weights_of_figure_5_5_pick_different_sides() {
    // (1, 1, 1): the deviation from the old path (the centre line here) counts: an S that
    // passes the first obstacle on the left and the second, a little left of the line, on the
    // right. The second set: the path keeps its direction and passes both on the left.
    let ones = figure_5_2_sides((1.0, 1.0, 1.0));
    let straight = figure_5_2_sides((1e2, 1e2, 1e-2));
    eprintln!("(1,1,1): {ones:?}; (1e2,1e2,1e-2): {straight:?}");
    assert_eq!(ones, (1, -1), "an S through both");
    assert_eq!(straight, (1, 1), "both on the left");
}

#[test]
fn a_blocked_corridor_says_where_to_stop() {
    let t = track("default.csv");
    let g = plan(&t, |_| 0.5, 1.0);
    let mut a = avoider(&parallel());
    let car = ego(&t, 0.2, 0.0, 1.0);
    // Three cars side by side across the 0.38 m track.
    let obs: Vec<ObstacleState> = [-0.12, 0.0, 0.12]
        .iter()
        .enumerate()
        .map(|(i, &off)| obstacle(&t, i as u32 + 1, 1.2, off, 0.0))
        .collect();
    let out = a.step(&t, &car, &g, &obs, &HORIZON).clone();
    let b = out.blocked.expect("blocked");
    // The car's centre must stop before the grown boxes begin (1.2 - 0.115).
    assert!(
        b.stop_s < 1.2 - 0.115 && b.stop_s > 1.2 - 0.115 - 0.06,
        "{b:?}"
    );
    assert!((b.distance_m - (b.stop_s - car.s)).abs() < 1e-12);
    assert_eq!(b.speed_mps, 0.0);
    // No narrowing reaches past the stop.
    for nw in &out.narrowings {
        assert!(car.s + nw.index as f64 * HORIZON.spacing_m <= b.stop_s + 1e-9);
    }
    // Removed: free again.
    let out = a.step(&t, &car, &g, &obs[..1], &HORIZON);
    assert!(out.blocked.is_none() && out.active);
}

/// The arc length of the first line with an occupied node.
fn first_occupied(a: &Avoider) -> Option<f64> {
    let full = (1u32 << a.config().nodes) - 1;
    a.lines().iter().find(|l| l.free != full).map(|l| l.s)
}

#[test]
fn moving_obstacles_are_met_where_they_will_be() {
    let t = track("default.csv");
    let g = plan(&t, |_| 0.5, 1.0);
    let car = ego(&t, 0.2, 0.0, 1.0);
    let mut predicted = avoider(&parallel());
    let mut frozen = avoider(&AvoidConfig {
        prediction: Prediction::Static,
        ..parallel()
    });
    // A car 0.6 m ahead driving away at the car's own speed: the thesis's static assumption
    // sees a car to pass, the prediction sees the gap stay open.
    let same = [obstacle(&t, 1, 0.8, 0.0, 1.0)];
    assert!(frozen.step(&t, &car, &g, &same, &HORIZON).active);
    assert!(!predicted.step(&t, &car, &g, &same, &HORIZON).active);
    // A car coming towards the car at 0.5 m/s from 1.7 m: met nearer than where it is now.
    let towards = [obstacle(&t, 2, 1.9, 0.0, -0.5)];
    predicted.step(&t, &car, &g, &towards, &HORIZON);
    frozen.step(&t, &car, &g, &towards, &HORIZON);
    let (p, f) = (first_occupied(&predicted), first_occupied(&frozen));
    eprintln!("oncoming: first occupied line predicted {p:?}, static {f:?}");
    let (p, f) = (p.expect("predicted occupies"), f.expect("static occupies"));
    // Static: the grown box starts at 1.9 - 0.115. Predicted: the car reaches s at about
    // (s - 0.2) / 1.0 s, the obstacle is then at 1.9 - 0.5 (s - 0.2): they meet near s = 1.33.
    assert!(f > 1.7 && p < 1.45, "predicted {p}, static {f}");
}

#[test]
fn a_step_allocates_nothing() {
    let t = track("default.csv");
    let g = plan(&t, |_| 0.5, 1.0);
    let mut a = avoider(&AvoidConfig::default());
    let obs = [
        obstacle(&t, 1, 1.0, 0.06, 0.0),
        obstacle(&t, 2, 1.6, -0.05, 0.25),
        obstacle(&t, 3, 2.0, 0.0, -0.25),
    ];
    // Warm up once (the projection hints are stored on the first sight of an id).
    let car = ego(&t, 0.2, 0.0, 1.0);
    a.step(&t, &car, &g, &obs, &HORIZON);
    let (count, _) = racecars_testkit::allocations(|| {
        for k in 0..50 {
            let car = ego(&t, 0.2 + 0.01 * k as f64, 0.0, 1.0);
            let out = a.step(&t, &car, &g, &obs, &HORIZON);
            assert!(out.active);
        }
    });
    assert_eq!(count, 0);
}

#[test]
fn swerving_past_at_an_angle_needs_more_room() {
    // At 15 degrees the 0.1 x 0.05 m car reaches 0.05 sin 15 + 0.025 cos 15 = 0.0371 m
    // sideways (not 0.025): the free room beside an obstacle starts 12 mm further out.
    let t = track("default.csv");
    let g = plan(&t, |_| 0.5, 1.0);
    let car = ego(&t, 0.2, 0.0, 1.0);
    let obs = [obstacle(&t, 1, 1.0, 0.06, 0.0)];
    let room = |cfg: &AvoidConfig| {
        let mut a = avoider(cfg);
        let out = a.step(&t, &car, &g, &obs, &HORIZON);
        out.narrowings
            .iter()
            .filter(|nw| (car.s + nw.index as f64 * 0.02 - 1.0).abs() < 0.01)
            .map(|nw| nw.lo)
            .fold(0.0, f64::max)
    };
    let (flat, angled) = (room(&parallel()), room(&AvoidConfig::default()));
    let extra = (angled - flat) * 0.38;
    let want = 0.05 * 15f64.to_radians().sin() + 0.025 * 15f64.to_radians().cos() - 0.025;
    assert!((extra - want).abs() < 1e-6, "{extra} vs {want}");
}

#[test]
fn the_shipped_settings_file_is_the_defaults() {
    let path = common::configs().join("avoid/default.toml");
    let cfg = AvoidConfig::from_file(&path).expect("configs/avoid/default.toml");
    assert_eq!(cfg, AvoidConfig::default());
}

#[test]
fn a_slower_car_behind_is_no_threat_a_faster_one_is() {
    let t = track("default.csv");
    let g = plan(&t, |_| 0.5, 1.0);
    let mut a = avoider(&AvoidConfig::default());
    let car = ego(&t, 1.0, 0.0, 1.0);
    // 12 cm behind on the car's line at 0.6 m/s: its box stretched for the timing would reach
    // the first lines, but it falls back; the car must not stop for it.
    let slower = [obstacle(&t, 1, 0.88, 0.0, 0.6)];
    let out = a.step(&t, &car, &g, &slower, &HORIZON);
    assert_eq!(out.threats, 0, "{out:?}");
    assert!(out.blocked.is_none());
    // The same car at 1.5 m/s catches the car up: a threat.
    let faster = [obstacle(&t, 2, 0.88, 0.0, 1.5)];
    assert_eq!(a.step(&t, &car, &g, &faster, &HORIZON).threats, 1);
}

#[test]
fn a_car_already_alongside_does_not_block_the_way_on() {
    let t = track("default.csv");
    let g = plan(&t, |_| 0.5, 1.0);
    let mut a = avoider(&AvoidConfig::default());
    // Stopped beside a stopped car near the right border, 2 cm between the bodies (centres
    // 7 cm apart across): closer than the grown box allows, so the car's own place is inside
    // it, and there is no room further right. It may drive on straight past (the other car,
    // a driver, waits for it), and nothing is narrowed through the other car's body.
    let car = ego(&t, 1.0, 0.15, 0.0);
    let beside = [obstacle(&t, 1, 0.98, 0.08, 0.0)];
    let out = a.step(&t, &car, &g, &beside, &HORIZON).clone();
    assert!(out.active && out.blocked.is_none(), "{out:?}");
    let body = alpha(0.08 + 0.05);
    for nw in &out.narrowings {
        assert!(
            nw.hi <= body + 1e-9 || nw.lo >= alpha(0.08 - 0.05) - 1e-9,
            "{nw:?}"
        );
    }
}

#[test]
fn the_clearance_weight_prefers_the_wide_side_to_a_one_node_gap() {
    // The old path 9 cm right of the centre, through a car parked 7 cm right of it: the grown
    // box (0.065 m across) leaves one node free between it and the corridor's right edge
    // (0.155 m), 2.7 nodes from the old path, and the whole left side from 4.3 nodes away.
    let t = track("default.csv");
    let g = plan(&t, |_| alpha(0.09), 1.0);
    let car = ego(&t, 0.2, 0.09, 1.0);
    let obs = [obstacle(&t, 1, 1.2, 0.07, 0.0)];
    let side = |w: f64| {
        let mut a = avoider(&AvoidConfig {
            clearance_weight: w,
            ..parallel()
        });
        let out = a.step(&t, &car, &g, &obs, &HORIZON).clone();
        assert!(out.blocked.is_none(), "{out:?}");
        side_of(
            &out.narrowings,
            car.s,
            (1.2 - 0.115, 1.2 + 0.115),
            alpha(0.07),
        )
    };
    // alpha grows to the left: +1 is the left side.
    assert_eq!(
        side(0.0),
        -1,
        "without it: the squeeze nearest the old path"
    );
    assert_eq!(side(100.0), 1, "with it: the wide side");
}

/// `yield_to_faster` (racing): a faster car alongside is let by, a blockage at the car's own
/// place moving at the other car's speed (the car lifts off); a slower car alongside is not,
/// and without the setting neither is.
#[test]
fn a_faster_car_alongside_is_let_by_when_racing() {
    let t = track("default.csv");
    let g = plan(&t, |_| 1.5, 1.0);
    let racing = AvoidConfig {
        yield_to_faster: true,
        ..AvoidConfig::default()
    };
    let car = ego(&t, 1.0, 0.06, 1.5);
    // 3 cm behind the car's centre, 8 cm to its left: alongside (overlapping along the track).
    let faster = [obstacle(&t, 1, 0.97, -0.02, 2.0)];
    let slower = [obstacle(&t, 1, 0.97, -0.02, 1.0)];
    let mut a = avoider(&racing);
    let out = a.step(&t, &car, &g, &faster, &HORIZON).clone();
    let b = out.blocked.expect("a faster car alongside is let by");
    assert!(
        (b.stop_s - 1.0).abs() < 1e-9 && b.distance_m == 0.0,
        "{b:?}"
    );
    assert!((b.speed_mps - 2.0).abs() < 1e-6, "{b:?}");
    let mut a = avoider(&racing);
    assert!(a.step(&t, &car, &g, &slower, &HORIZON).blocked.is_none());
    let mut a = avoider(&AvoidConfig::default());
    assert!(a.step(&t, &car, &g, &faster, &HORIZON).blocked.is_none());
}
