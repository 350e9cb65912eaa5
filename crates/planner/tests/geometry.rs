//! The geometry QP: the ring (lambda = 1 outer edge, lambda = 0 inner), a straight, plans
//! inside the shrunk borders, narrowed corridors without room, bad input.

mod common;

use common::{orca_limits, ring, shipped_track};
use racecars_planner::{Corridor, GlobalPlanner, PlanError, PlannerConfig};
use racecars_track::{TrackSample, Vec2};

#[test]
fn ring_minimum_curvature_is_the_outer_edge_and_shortest_path_the_inner() {
    // Centre radius 1 m, 0.2 m each side; the ring turns left, so the right border (alpha = 0)
    // is the outer one.
    let track = ring(1.0, 0.2, 200);
    let config = PlannerConfig::default();
    let limits = orca_limits(&config);
    let mut planner = GlobalPlanner::new(&config, &limits);
    let corridor = planner.corridor(&track).expect("corridor");
    let margin = planner.margin();
    let outer_radius = 1.0 + 0.2 - margin;
    let inner_radius = 1.0 - 0.2 + margin;

    let plan = planner
        .plan(&track, &corridor, 1.0, None)
        .expect("lambda 1");
    for (p, lo) in plan.points.iter().zip(corridor.lower()) {
        // On the bound to the QP's accuracy (1e-6 of the 0.4 m width is 0.4 um).
        assert!(
            (p.alpha - lo).abs() < 1e-6,
            "lambda 1: alpha {} vs outer bound {lo}",
            p.alpha
        );
        let r = p.x.hypot(p.y);
        // The spline ring's radius varies by ~1e-5 m between its 200 knots.
        assert!((r - outer_radius).abs() < 1e-4, "lambda 1: radius {r}");
    }
    // Curvature of the outer circle, discretised: theta / L of a regular polygon differs
    // from 1 / R by ~(h / R)^2 / 24, < 1e-4 relative here.
    let k_mean = plan.points.iter().map(|p| p.kappa).sum::<f64>() / plan.points.len() as f64;
    assert!((k_mean * outer_radius - 1.0).abs() < 1e-3, "kappa {k_mean}");

    let plan = planner
        .plan(&track, &corridor, 0.0, None)
        .expect("lambda 0");
    for (p, hi) in plan.points.iter().zip(corridor.upper()) {
        assert!(
            (p.alpha - hi).abs() < 1e-6,
            "lambda 0: alpha {} vs inner bound {hi}",
            p.alpha
        );
    }
    let length = plan.length;
    let inner = std::f64::consts::TAU * inner_radius;
    // The polygon is shorter than the circle by ~(2 pi R)(h / R)^2 / 24: 1e-4 relative.
    assert!(
        (length / inner - 1.0).abs() < 2e-4,
        "length {length} vs {inner}"
    );
}

/// A straight corridor along x, 0.4 m wide (right border at y = -0.2), `n` samples 2 cm apart.
fn straight(n: usize) -> Vec<TrackSample> {
    (0..n)
        .map(|k| TrackSample {
            s: 0.02 * k as f64,
            position: Vec2::new(0.02 * k as f64, 0.0),
            tangent: Vec2::new(1.0, 0.0),
            normal: Vec2::new(0.0, -1.0),
            curvature: 0.0,
            width_right: 0.2,
            width_left: 0.2,
        })
        .collect()
}

#[test]
fn straight_stays_straight() {
    use racecars_planner::geometry::{
        GeometryOptimizer, GeometryWeights, HorizonEnds, IterationSettings,
    };
    use racecars_planner::qp::{QpSolver, SolverKind};
    let n = 60;
    let corridor = Corridor::from_samples(straight(n), 0.02, 0.025, false).expect("corridor");
    let settings = IterationSettings {
        max_qps: 40,
        step_tolerance: 1e-9,
        objective_tolerance: 0.0,
    };
    for solver in [SolverKind::Banded, SolverKind::Clarabel] {
        for lambda in [0.0, 0.5, 1.0] {
            let weights = GeometryWeights::new(lambda, 10.0, 1.0, 10.0).expect("weights");
            let mut opt = GeometryOptimizer::new(QpSolver::new(solver), n, false);
            // Start, heading and end on the line alpha = 0.3, from a bulging initial guess that
            // meets the ends smoothly. (A start with sideways jumps, slopes above 1, can end in
            // a local minimum that keeps them, where theta / L is small because L is long: the
            // planners start from smooth lines.)
            let ends = HorizonEnds {
                alpha_start: 0.3,
                heading: Vec2::new(1.0, 0.0),
                heading_weight: 1.0,
                alpha_end: [0.3, 0.3],
            };
            let mut alpha: Vec<f64> = (0..n)
                .map(|i| {
                    0.3 + 0.3
                        * (std::f64::consts::PI * i as f64 / (n - 1) as f64)
                            .sin()
                            .powi(2)
                })
                .collect();
            opt.optimize(&corridor, &weights, Some(&ends), &settings, &mut alpha)
                .expect("solves");
            for (i, a) in alpha.iter().enumerate() {
                // The optimum is exactly alpha = 0.3; the QPs' accuracy is ~1e-8.
                assert!(
                    (a - 0.3).abs() < 1e-6,
                    "{solver:?} lambda {lambda}: alpha[{i}] = {a}"
                );
            }
            // From one side to the other, the shortest path is the straight segment between
            // the ends (the heading term is off: lambda 0 and heading weight 0).
            if lambda == 0.0 {
                let ends = HorizonEnds {
                    alpha_start: 0.2,
                    heading_weight: 0.0,
                    alpha_end: [0.8 - 0.6 / (n - 1) as f64, 0.8],
                    ..ends
                };
                opt.optimize(&corridor, &weights, Some(&ends), &settings, &mut alpha)
                    .expect("solves");
                for (i, a) in alpha.iter().enumerate() {
                    let line = 0.2 + 0.6 * i as f64 / (n - 1) as f64;
                    assert!(
                        (a - line).abs() < 1e-6,
                        "{solver:?}: alpha[{i}] = {a} vs {line}"
                    );
                }
            }
        }
    }
}

#[test]
fn every_plan_lies_inside_the_shrunk_borders() {
    let config = PlannerConfig::default();
    let limits = orca_limits(&config);
    for name in ["default.csv", "orca.csv"] {
        let track = shipped_track(name);
        let mut planner = GlobalPlanner::new(&config, &limits);
        let corridor = planner.corridor(&track).expect("corridor");
        let margin = planner.margin();
        for lambda in [0.0, 0.5, 1.0] {
            let plan = planner.plan(&track, &corridor, lambda, None).expect("plan");
            for (i, p) in plan.points.iter().enumerate() {
                let t = &corridor.samples()[i];
                // Lateral offset of the vertex from the centre, along the right normal.
                let e = (Vec2::new(p.x, p.y) - t.position).dot(&t.normal);
                assert!(
                    e <= t.width_right - margin + 1e-9 && e >= -t.width_left + margin - 1e-9,
                    "{name} lambda {lambda} vertex {i}: offset {e} outside [{}, {}]",
                    -t.width_left + margin,
                    t.width_right - margin
                );
                assert!(p.alpha >= corridor.lower()[i] && p.alpha <= corridor.upper()[i]);
            }
        }
    }
}

#[test]
fn a_narrowed_corridor_without_room_is_a_typed_error() {
    let track = ring(1.0, 0.2, 100);
    let config = PlannerConfig::default();
    let limits = orca_limits(&config);
    let planner = GlobalPlanner::new(&config, &limits);
    let mut corridor = planner.corridor(&track).expect("corridor");
    corridor.narrow(10, 0.0, 0.4).expect("room left");
    match corridor.narrow(10, 0.6, 1.0) {
        Err(PlanError::NoRoom {
            index: 10, lo, hi, ..
        }) => assert!(lo > hi),
        other => panic!("expected NoRoom, got {other:?}"),
    }
    assert!(matches!(
        corridor.narrow(3, f64::NAN, 1.0),
        Err(PlanError::NotFinite { .. })
    ));
    // A car wider than the track.
    let wide = Corridor::closed(&track, 0.02, 0.25);
    assert!(matches!(wide, Err(PlanError::NoRoom { .. })), "{wide:?}");
}

#[test]
fn bad_lambda_and_nan_samples_are_rejected() {
    let track = ring(1.0, 0.2, 100);
    let config = PlannerConfig::default();
    let limits = orca_limits(&config);
    let mut planner = GlobalPlanner::new(&config, &limits);
    let corridor = planner.corridor(&track).expect("corridor");
    assert!(matches!(
        planner.plan(&track, &corridor, 1.5, None),
        Err(PlanError::Invalid { .. })
    ));
    assert!(planner.plan(&track, &corridor, f64::NAN, None).is_err());
    let mut samples = straight(10);
    samples[4].width_left = f64::NAN;
    assert!(matches!(
        Corridor::from_samples(samples, 0.02, 0.02, false),
        Err(PlanError::NotFinite { .. })
    ));
}
