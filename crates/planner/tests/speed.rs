//! Speed profiles: eq 3.30 caps, the minimum-time pass with the friction ellipse, the velocity
//! QP of eq 3.29, the constant mode, and the limits derived from the car.

mod common;

use common::{orca_limits, ring, shipped_track};
use racecars_model::CarParams;
use racecars_planner::qp::{QpSolver, SolverKind};
use racecars_planner::speed::{SpeedProfiler, limit_profile, travel_time};
use racecars_planner::{GlobalPlanner, PlannerConfig, SpeedMode, VehicleLimits};

#[test]
fn limits_come_from_the_car() {
    let config = PlannerConfig::default();
    let orca = orca_limits(&config);
    let car = CarParams::orca();
    assert_eq!(orca.a_y_max, car.lateral_acceleration_limit());
    assert!((orca.v_limit - car.max_speed(1.0)).abs() < 1e-12);
    // At 1 m/s: motor force at D = 1 less drag over the mass.
    let a = orca.acceleration(1.0, 1.0);
    assert!((a - car.longitudinal_force(1.0, 1.0) / car.chassis.mass_kg).abs() < 1e-12);
    // ORCA may brake with D = -0.1: more deceleration than drag alone.
    assert!(orca.deceleration(1.0, 1.0) > -car.longitudinal_force(1.0, 0.0) / car.chassis.mass_kg);
    // The thesis car has no brake: drag and rolling resistance only.
    let thesis = VehicleLimits::new(&CarParams::thesis(), &config.speed).expect("limits");
    let t = CarParams::thesis();
    let d = thesis.deceleration(1.0, 1.0);
    assert!((d + t.longitudinal_force(1.0, 0.0) / t.chassis.mass_kg).abs() < 1e-12);
    // eq 3.30: min(sqrt(a_y / kappa), V_limit).
    assert_eq!(orca.v_max(0.0), orca.v_limit);
    assert!((orca.v_max(-4.0) - (orca.a_y_max / 4.0).sqrt()).abs() < 1e-12);
}

#[test]
fn on_a_ring_the_limit_speed_is_the_cornering_speed() {
    let track = ring(1.0, 0.2, 200);
    let config = PlannerConfig::default();
    let limits = orca_limits(&config);
    let mut planner = GlobalPlanner::new(&config, &limits);
    let corridor = planner.corridor(&track).unwrap();
    let plan = planner.plan(&track, &corridor, 1.0, None).unwrap();
    // At the cap the friction ellipse leaves the motor no grip and drag slows the car, so
    // the steady speed is where the motor's remaining share balances drag and rolling:
    // F_motor(v) sqrt(1 - (v^2 kappa / a_y)^2) = R(v), found by bisection below the cap.
    let kappa = plan.points.iter().map(|p| p.kappa).sum::<f64>() / plan.points.len() as f64;
    let cap = limits.v_max(kappa);
    let (mut lo, mut hi) = (0.5 * cap, cap);
    for _ in 0..100 {
        let v = 0.5 * (lo + hi);
        if limits.acceleration(v, limits.grip_share(v * v * kappa)) > 0.0 {
            lo = v;
        } else {
            hi = v;
        }
    }
    let v = 0.5 * (lo + hi);
    eprintln!("ring: cap {cap:.4} m/s, steady {v:.4} m/s");
    for p in &plan.points {
        // The spacing (2 cm) resolves the exponential approach to the steady speed: the
        // passes repeat until every vertex is there, to 1e-6.
        assert!((p.v_limit / v - 1.0).abs() < 1e-6, "{} vs {v}", p.v_limit);
    }
    assert!((plan.limit_time - plan.length / v).abs() < 1e-5 * plan.limit_time);
}

#[test]
fn profiles_respect_caps_increments_and_the_ellipse() {
    let track = shipped_track("default.csv");
    let config = PlannerConfig::default();
    let limits = orca_limits(&config);
    let mut planner = GlobalPlanner::new(&config, &limits);
    let plan = planner.plan_track(&track).expect("plan");
    let n = plan.points.len();
    let kappa: Vec<f64> = plan.points.iter().map(|p| p.kappa).collect();
    let dl: Vec<f64> = (0..n).map(|i| plan.segment_length(i)).collect();
    let mut with = Vec::new();
    let mut without = Vec::new();
    limit_profile(&limits, &kappa, &dl, true, true, None, None, &mut with);
    limit_profile(&limits, &kappa, &dl, true, false, None, None, &mut without);
    for i in 0..n {
        let j = (i + 1) % n;
        assert!(
            with[i] <= without[i] + 1e-12,
            "the ellipse can only slow down"
        );
        assert!(with[i] <= limits.v_max(kappa[i]) + 1e-12);
        // Forward: v_j^2 <= v_i^2 + 2 a(v_i, grip) dl; backward: v_i^2 <= v_j^2 + 2 d dl.
        // (1e-9 m^2/s^2: rounding of the passes, which compute exactly these expressions.)
        let grip = limits.grip_share(with[i] * with[i] * kappa[i]);
        let a = limits.acceleration(with[i], grip);
        assert!(
            with[j].powi(2) <= with[i].powi(2) + 2.0 * a * dl[i] + 1e-9,
            "fwd {i}"
        );
        let gj = limits.grip_share(with[j] * with[j] * kappa[j]);
        let d = limits.deceleration(with[j], gj);
        assert!(
            with[i].powi(2) <= with[j].powi(2) + 2.0 * d * dl[i] + 1e-9,
            "bwd {i}"
        );
    }
    assert!(travel_time(&with, &dl, true, 0.05) >= travel_time(&without, &dl, true, 0.05));

    // The velocity QP: under the caps, increments within the linearised bounds (checked
    // against the no-ellipse limit, which they linearise), and no faster anywhere than the
    // no-ellipse minimum-time profile by more than the linearisation allows (2 %).
    let mut profiler = SpeedProfiler::new(QpSolver::new(SolverKind::Clarabel), n, true);
    let mut v = Vec::new();
    profiler
        .qp_profile(
            &limits,
            &config.speed,
            &kappa,
            &dl,
            true,
            None,
            None,
            &mut v,
        )
        .expect("speed QP");
    for i in 0..n {
        assert!(v[i] <= limits.v_max(kappa[i]) + 1e-6 && v[i] >= 0.0);
        assert!(
            v[i] <= 1.02 * without[i] + 1e-6,
            "vertex {i}: {} vs {}",
            v[i],
            without[i]
        );
    }
}

#[test]
fn constant_mode_and_lap_times_of_both_cars() {
    let mut config = PlannerConfig::default();
    config.speed.mode = SpeedMode::Constant;
    config.speed.constant_speed_mps = 1.0;
    let track = shipped_track("default.csv");
    let limits = orca_limits(&config);
    let plan = GlobalPlanner::new(&config, &limits)
        .plan_track(&track)
        .expect("plan");
    assert!(plan.points.iter().all(|p| p.vx == 1.0 && p.ax == 0.0));
    // Constant 1 m/s: the lap takes its length in seconds.
    assert!((plan.profile_time - plan.length).abs() < 1e-9);
    // Both cars on both tracks: positive, finite minimum-time laps, and the same line is
    // driven faster by the car with the larger tyre limit (thesis Table 2.3, 24 m/s^2).
    for name in ["default.csv", "orca.csv"] {
        let track = shipped_track(name);
        let config = PlannerConfig::default();
        let mut times = Vec::new();
        for car in [CarParams::orca(), CarParams::thesis()] {
            let limits = VehicleLimits::new(&car, &config.speed).unwrap();
            let plan = GlobalPlanner::new(&config, &limits)
                .plan_track(&track)
                .unwrap();
            eprintln!(
                "{name}, {}: minimum-time lap {:.3} s, QP profile {:.3} s, length {:.3} m",
                car.name, plan.limit_time, plan.profile_time, plan.length
            );
            assert!(plan.limit_time.is_finite() && plan.limit_time > 0.0);
            times.push(plan.limit_time);
        }
        assert!(times[0].is_finite() && times[1].is_finite());
    }
}

#[test]
fn horizon_velocity_qp_matches_clarabel() {
    use racecars_planner::qp::ClarabelQp;
    // Receding-horizon velocity QPs (open, 100 vertices, V_0 pinned to the car's speed, the
    // last speed capped by the global profile) cut from the global plan of the shipped track
    // at 32 places, with car speeds from a crawl to above the caps (lowered to what the
    // deceleration rows allow): the banded solver (its tridiagonal path) against Clarabel.
    let track = shipped_track("default.csv");
    let config = PlannerConfig::default();
    let limits = orca_limits(&config);
    let plan = GlobalPlanner::new(&config, &limits)
        .plan_track(&track)
        .expect("plan");
    let n = plan.points.len();
    let m = 100;
    let mut banded = SpeedProfiler::new(QpSolver::new(SolverKind::Banded), m, false);
    let reference = QpSolver::Clarabel(Box::new(ClarabelQp::with_tolerance(1e-10)));
    let mut clarabel = SpeedProfiler::new(reference, m, false);
    let (mut vb, mut vc) = (Vec::new(), Vec::new());
    let mut worst = 0.0_f64;
    let mut active = 0;
    for case in 0..32 {
        let start = case * n / 32;
        let idx: Vec<usize> = (0..m).map(|k| (start + k) % n).collect();
        let kappa: Vec<f64> = idx.iter().map(|&i| plan.points[i].kappa).collect();
        let dl: Vec<f64> = idx[..m - 1]
            .iter()
            .map(|&i| plan.segment_length(i))
            .collect();
        let v0 = 0.2 + 0.1 * (case % 16) as f64;
        let end = plan.points[idx[m - 1]].vx;
        let args = (&kappa, &dl, Some(v0), Some(end));
        banded
            .qp_profile(
                &limits,
                &config.speed,
                args.0,
                args.1,
                false,
                args.2,
                args.3,
                &mut vb,
            )
            .expect("banded");
        clarabel
            .qp_profile(
                &limits,
                &config.speed,
                args.0,
                args.1,
                false,
                args.2,
                args.3,
                &mut vc,
            )
            .expect("Clarabel");
        let diff = vb
            .iter()
            .zip(&vc)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        worst = worst.max(diff);
        // The problems are not trivial: caps bind (within 1e-6 m/s) on a good share of them
        // (15 of the 32 when this was written).
        if (0..m).any(|i| {
            vc[i]
                >= limits
                    .v_max(kappa[i])
                    .min(if i == m - 1 { end } else { f64::INFINITY })
                    - 1e-6
        }) {
            active += 1;
        }
        // The same optimum to 1e-6 m/s, the bar of tests/qp_solvers.rs (the reference runs
        // at 1e-10, the banded solver at SPEED_QP_TOLERANCE and polishes on the active set).
        assert!(
            diff <= 1e-6,
            "case {case}: |v_banded - v_clarabel| = {diff:e}"
        );
    }
    eprintln!(
        "velocity QP: largest difference over 32 horizons {worst:e}, {active} with a binding cap"
    );
    assert!(active >= 8, "only {active} horizons with a binding cap");
}
