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

/// A plan carrying a dynamic state (here: a quasi-steady plan with a made-up drifting state
/// on every vertex), caught up from rest: the stages' speeds grow by accel x Ts from the car's
/// speed, the positions stay on the plan's path, the state is scaled to the lower speed (yaw
/// rate by r, sideslip beyond the no-slip value by r^3 in v_y), and a car at the plan's speed
/// gets exactly `sample_into`'s stages.
#[test]
fn catching_up_from_rest_follows_the_path_at_the_cars_speed() {
    use racecars_planner::{CatchUp, FeedForward};
    let track = shipped_track("default.csv");
    let config = PlannerConfig::default();
    let limits = orca_limits(&config);
    let mut plan = GlobalPlanner::new(&config, &limits)
        .plan_track(&track)
        .expect("plan");
    let (lr, l) = (0.033, 0.062);
    for p in &mut plan.points {
        let omega = p.vx * p.kappa;
        p.state = Some(FeedForward {
            phi: p.psi - 0.1,
            vx: p.vx * 0.1_f64.cos(),
            vy: p.vx * 0.1_f64.sin(),
            omega,
            delta: (l * p.kappa).atan() + 0.05,
            duty: 0.5,
        });
    }
    let reference = Reference::new(&plan, 0.05).expect("reference");
    assert!(reference.has_state());
    let accel = |_v: f64| 5.0;
    let car = CatchUp {
        accel: &accel,
        lr_m: lr,
        wheelbase_m: l,
    };
    let (ts, n) = (0.01, 41);
    let (mut slow, mut plain) = (Vec::new(), Vec::new());
    reference
        .sample_catching_up(0.0, 0.0, ts, n, 0.0, &car, &mut slow)
        .expect("sample");
    reference.sample_into(0.0, 0.0, ts, n, &mut plain).unwrap();
    assert_eq!(slow.len(), n);
    for (k, p) in slow.iter().enumerate() {
        // v_min (0.05) then + 5 m/s^2 x 10 ms per stage, below the plan's speed here.
        let v = 0.05 + 0.05 * k as f64;
        assert!((p.vx - v).abs() < 1e-9, "stage {k}: {} vs {v}", p.vx);
        // On the plan's path: within 1 mm of the polyline through its vertices.
        let d = plan
            .points
            .windows(2)
            .map(|w| {
                let (a, b) = (&w[0], &w[1]);
                let (ex, ey) = (b.x - a.x, b.y - a.y);
                let t =
                    (((p.x - a.x) * ex + (p.y - a.y) * ey) / (ex * ex + ey * ey)).clamp(0.0, 1.0);
                (p.x - a.x - t * ex).hypot(p.y - a.y - t * ey)
            })
            .fold(f64::INFINITY, f64::min);
        assert!(d < 1e-3, "stage {k}: {d} m off the path");
        let f = p.state.expect("scaled state");
        let planned = plain.iter().map(|q| q.vx).fold(0.0, f64::max);
        assert!(f.vx.hypot(f.vy) <= planned);
        assert!(
            (f.vx.hypot(f.vy) - p.vx).abs() < 1e-9,
            "the state's speed is the stage's"
        );
    }
    // Slower stages cover less of the path than the plan's.
    assert!(slow[n - 1].s < plain[n - 1].s);
    // At the plan's speed nothing changes.
    let v_plan = plain[0].vx;
    let mut same = Vec::new();
    reference
        .sample_catching_up(0.0, 0.0, ts, n, v_plan, &car, &mut same)
        .unwrap();
    assert_eq!(same, plain);
}
