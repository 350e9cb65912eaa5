//! The NMPC reference: a plan resampled in time at Ts, across the lap seam.

mod common;

use common::{orca_limits, shipped_track};
use racecars_planner::{GlobalPlanner, PlannerConfig, Reference};

#[test]
fn resampling_is_continuous_across_the_seam() {
    let track = shipped_track("default.csv");
    let config = PlannerConfig::default();
    let limits = orca_limits(&config);
    let plan = GlobalPlanner::new(&config, &limits)
        .plan_track(&track)
        .expect("plan");
    let reference = Reference::new(&plan, 0.05).expect("reference");
    assert!((reference.duration() - plan.profile_time).abs() < 1e-12);
    let l = track.length();
    let ts = 0.01;
    let mut out = Vec::new();
    // Start 0.5 m before the seam (s = L - 0.5) on the second lap, 2 s of reference: it
    // crosses the seam.
    let s0 = 2.0 * l - 0.5;
    let n = reference
        .sample_into(s0, 100.0, ts, 200, &mut out)
        .expect("sample");
    assert_eq!(n, 200);
    // The first point is where the plan passes s0 (linear interpolation between vertices
    // 2 cm apart: within 1e-9 m in s).
    assert!((out[0].s - s0).abs() < 1e-9, "{}", out[0].s);
    let v_max = plan.points.iter().fold(0.0_f64, |a, p| a.max(p.vx));
    for w in out.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        assert!((b.t - a.t - ts).abs() < 1e-12);
        // s grows continuously (no jump of L at the seam), by at most v_max Ts (+ 1 % for
        // the path being longer than the centre line around corners).
        let ds = b.s - a.s;
        assert!(ds > 0.0 && ds < 1.5 * v_max * ts, "ds {ds}");
        // phi is unwrapped: no 2 pi jump; a step turns by at most kappa v Ts (< 0.2 rad).
        assert!((b.phi - a.phi).abs() < 0.2, "dphi {}", b.phi - a.phi);
        // Positions move by about v Ts (chord of the path).
        let d = (b.x - a.x).hypot(b.y - a.y);
        assert!(d <= 0.5 * (a.vx + b.vx) * ts * 1.05 + 1e-9, "step {d}");
    }
    assert!(out.last().expect("points").s > 2.0 * l, "crossed the seam");
    // A full lap later the reference repeats, with s + L and phi + 2 pi (counter-clockwise).
    let lap = reference.duration();
    let a = reference.at_time(0.3);
    let b = reference.at_time(0.3 + lap);
    assert!((b.x - a.x).abs() < 1e-9 && (b.y - a.y).abs() < 1e-9);
    assert!((b.s - a.s - l).abs() < 1e-9);
    assert!((b.phi - a.phi - std::f64::consts::TAU).abs() < 1e-9);
    // Bad input.
    assert!(
        reference
            .sample_into(f64::NAN, 0.0, ts, 10, &mut out)
            .is_err()
    );
    assert!(reference.sample_into(0.0, 0.0, 0.0, 10, &mut out).is_err());
}
