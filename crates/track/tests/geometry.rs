//! The queries on tracks whose geometry is known in closed form.

mod common;

use std::f64::consts::{PI, TAU};

use common::{build, circle, parametric};
use racecars_track::{Direction, Side, Vec2};

#[test]
fn circle_has_its_length_curvature_and_frame() {
    let r = 1.5;
    let t = build(circle(r, 96, 0.2, 0.3)).track;
    // A periodic cubic spline through 96 points of a circle is within
    // O((h/r)^4) of it: the length to 1e-7 relative.
    assert!(
        (t.length() - TAU * r).abs() < 1e-7 * TAU * r,
        "{}",
        t.length()
    );
    assert_eq!(t.direction(), Direction::CounterClockwise);
    for k in 0..200 {
        let s = t.length() * k as f64 / 200.0 + 0.013;
        let p = t.position(s);
        let tan = t.tangent(s);
        let n = t.normal(s);
        // Unit vectors by construction (round-off only).
        assert!((tan.norm() - 1.0).abs() < 1e-12);
        assert!((n.norm() - 1.0).abs() < 1e-12);
        // The normal points to the right: t x n = -1.
        assert!((tan.x * n.y - tan.y * n.x + 1.0).abs() < 1e-12);
        // On a ccw circle the right normal points outwards.
        assert!((n - p / p.norm()).norm() < 1e-5, "s = {s}");
        // Positive (left-turning) curvature 1/r, to the spline's accuracy:
        // the second derivative of a cubic interpolant is O(h^2) accurate,
        // about (h/r)^2 / 12 = 3.6e-4 relative here (measured 1.5e-4).
        assert!(
            (t.curvature(s) * r - 1.0).abs() < 1e-3,
            "{}",
            t.curvature(s)
        );
        assert!((p.norm() - r).abs() < 1e-6);
        // Borders and alpha (eq 3.17-3.20 as corrected).
        assert!((t.border_right(s).norm() - (r + 0.2)).abs() < 1e-6);
        assert!((t.border_left(s).norm() - (r - 0.3)).abs() < 1e-6);
        assert!((t.point_at(s, 0.0) - t.border_right(s)).norm() < 1e-12);
        assert!((t.point_at(s, 1.0) - t.border_left(s)).norm() < 1e-12);
        let mid = t.point_at(s, 0.5);
        assert!((mid.norm() - (r - 0.05)).abs() < 1e-6);
        assert!((t.alpha_of_offset(s, t.offset_of_alpha(s, 0.3)) - 0.3).abs() < 1e-12);
        assert!((t.width(s) - 0.5).abs() < 1e-12);
    }
    // The centre moves along the tangent: s is arc length.
    let ds = 1e-4;
    let s = 2.0;
    let fd = (t.position(s + ds) - t.position(s - ds)) / (2.0 * ds);
    assert!((fd - t.tangent(s)).norm() < 1e-6);
}

#[test]
fn clockwise_track_has_negative_curvature_and_inward_right_normal() {
    let r = 2.0;
    let data = parametric("cw circle", 80, 0.25, 0.25, |t| {
        Vec2::new(r * t.cos(), -r * t.sin())
    });
    let t = build(data).track;
    assert_eq!(t.direction(), Direction::Clockwise);
    for k in 0..50 {
        let s = t.length() * k as f64 / 50.0;
        // O((h/r)^2) as above: (0.157/2)^2 / 12 = 5e-4 relative.
        assert!(
            (t.curvature(s) * r + 1.0).abs() < 2e-3,
            "{}",
            t.curvature(s)
        );
        // Driving clockwise, the right side is the inside.
        let p = t.position(s);
        assert!((t.normal(s) + p / p.norm()).norm() < 1e-5);
        assert_eq!(t.fold_ratio(s).0, Side::Right);
    }
}

#[test]
fn s_wraps_modulo_the_length_everywhere() {
    let t = build(circle(1.0, 64, 0.2, 0.2)).track;
    let l = t.length();
    for s in [0.0, 0.3, 1.7, 5.9] {
        for k in [-2.0, -1.0, 1.0, 3.0] {
            let a = t.sample(s);
            let b = t.sample(s + k * l);
            // Same point (round-off from adding multiples of L).
            assert!((a.position - b.position).norm() < 1e-12);
            assert!((a.s - b.s).abs() < 1e-12);
            assert!(b.s >= 0.0 && b.s < l);
        }
    }
    assert_eq!(t.wrap(l), 0.0);
    assert_eq!(t.wrap(-1e-18), 0.0);
    assert!((t.delta_s(l - 0.1, 0.1) - 0.2).abs() < 1e-12);
    assert!((t.delta_s(0.1, l - 0.1) + 0.2).abs() < 1e-12);
}

#[test]
fn samples_are_equally_spaced_and_close_the_loop() {
    let t = build(circle(1.0, 64, 0.2, 0.2)).track;
    let samples = t.samples(0.1);
    let n = samples.len();
    assert_eq!(n, (TAU / 0.1).round() as usize);
    let step = t.length() / n as f64;
    for (k, s) in samples.iter().enumerate() {
        assert!((s.s - k as f64 * step).abs() < 1e-12);
        // Neighbouring samples are one step apart along the arc: chord
        // 2 r sin(step / 2r) (r = 1).
        let next = &samples[(k + 1) % n];
        let chord = (next.position - s.position).norm();
        assert!((chord - 2.0 * (step / 2.0).sin()).abs() < 1e-6);
    }
    assert_eq!(t.samples(100.0).len(), 4);
}

#[test]
fn width_and_curvature_follow_an_ellipse() {
    // Ellipse a = 2, b = 1: curvature a b / (a^2 sin^2 + b^2 cos^2)^(3/2),
    // 2 at the ends of the major axis, 0.25 at the minor axis.
    let data = parametric("ellipse", 200, 0.1, 0.2, |t| {
        Vec2::new(2.0 * t.cos(), t.sin())
    });
    let t = build(data).track;
    // Curvature to O(h^2): at the sharp end the points are 0.031 m apart on
    // a 0.5 m radius (measured 1.1e-3 relative), at the flat side 0.063 m on
    // 4 m.
    let k0 = t.curvature(0.0);
    assert!((k0 - 2.0).abs() < 5e-3, "{k0}");
    let quarter = t.data_point_s(50);
    assert!(
        (t.curvature(quarter) - 0.25).abs() < 1e-3,
        "{}",
        t.curvature(quarter)
    );
    assert!((t.width_right(quarter) - 0.1).abs() < 1e-12);
    assert!((t.width_left(1.234) - 0.2).abs() < 1e-12);
    // Ramanujan's perimeter approximation, exact to ~1e-5 relative here.
    let (a, b) = (2.0_f64, 1.0_f64);
    let h = ((a - b) / (a + b)).powi(2);
    let perimeter = PI * (a + b) * (1.0 + 3.0 * h / (10.0 + (4.0 - 3.0 * h).sqrt()));
    assert!((t.length() - perimeter).abs() < 1e-4 * perimeter);
}
