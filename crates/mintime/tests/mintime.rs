//! The minimum-time planner on the default track: the optimum meets its constraints (checked
//! here from the track and the car, not by the solver's own bookkeeping), is a trajectory of the
//! time-domain model, is faster than the thesis's quasi-steady plan, converges under grid
//! refinement, and warm-starts.

use racecars_mintime::{MinTimeConfig, MinTimeProblem, resimulate, solve, solve_from, spatial};
use racecars_model::{CarParams, DynamicModel};
use racecars_planner::{GlobalPlanner, PlannerConfig, SpeedMode, VehicleLimits};

fn track(name: &str) -> racecars_track::Track {
    let p = format!("{}/../../configs/tracks/{name}", env!("CARGO_MANIFEST_DIR"));
    racecars_track::from_file(p).expect("track").track
}

fn car(name: &str) -> CarParams {
    CarParams::from_file(format!(
        "{}/../../configs/cars/{name}",
        env!("CARGO_MANIFEST_DIR")
    ))
    .expect("car")
}

/// Every constraint of the formulation at every node, recomputed from the track and the car:
/// body corners inside the borders less the margin (1e-6 m for the SQP's tolerance), inputs
/// and rates inside the car file's bounds, slip angles inside their bounds.
#[test]
fn the_optimum_meets_its_constraints_and_flies_in_time() {
    let t = track("default.csv");
    let c = CarParams::orca();
    let cfg = MinTimeConfig {
        margin_m: 0.01,
        ..MinTimeConfig::default()
    };
    let sol = solve(&t, &c, &cfg).expect("solves");
    assert!(sol.converged, "stopped on {:?}", sol.stop);
    let problem = MinTimeProblem::new(&t, &c, &cfg).unwrap();
    let (af_max, ar_max) = problem.slip_bounds();
    let m = DynamicModel::new(&c);
    let (hl, hw) = (0.5 * c.body.length_m, 0.5 * c.body.width_m);
    for (k, z) in sol.z.iter().enumerate() {
        let s = sol.s[k];
        let (n, mu) = (z[spatial::N], z[spatial::MU]);
        for (a, b) in [(hl, hw), (hl, -hw), (-hl, hw), (-hl, -hw)] {
            let lateral = n + a * mu.sin() + b * mu.cos();
            assert!(
                lateral <= t.width_left(s) - 0.01 + 1e-6
                    && lateral >= -t.width_right(s) + 0.01 - 1e-6,
                "node {k}: a corner {lateral:.4} m off the centre line"
            );
        }
        let l = &c.limits;
        assert!(l.steering_rad.lo - 1e-9 <= z[5] && z[5] <= l.steering_rad.hi + 1e-9);
        assert!(l.duty_cycle.lo - 1e-9 <= z[6] && z[6] <= l.duty_cycle.hi + 1e-9);
        assert!(z[7].abs() <= l.steering_rate_radps + 1e-9);
        assert!(z[8].abs() <= l.duty_rate_per_s + 1e-9);
        let x = nalgebra::SVector::<f64, 6>::from([0.0, 0.0, 0.0, z[2], z[3], z[4]]);
        let u = nalgebra::SVector::<f64, 2>::from([z[5], z[6]]);
        let (af, ar) = m.slip_angles(&x, &u);
        assert!(
            af.abs() <= af_max + 1e-6 && ar.abs() <= ar_max + 1e-6,
            "node {k}: slip"
        );
    }
    let sum: f64 = sol.interval_time.iter().sum();
    assert!((sum - sol.lap_time).abs() < 1e-9);
    // Each interval re-simulated in time (RK4, 1 ms) ends within 0.1 mm of the next node (the
    // spatial RK4 step of 4 cm against the time-domain one: measured 0.05 mm), and the whole
    // lap flown open loop on the optimum's inputs stays within 1 cm (measured 1.8 mm).
    let r = resimulate(&t, &c, &sol);
    assert!(r.interval_max_m < 1e-4, "{r:?}");
    assert!(r.open_loop_max_m < 0.01, "{r:?}");
    // Faster than the thesis's planner at the car's own limit (forward/backward pass with
    // a_y at the tyre limit): that one is 3.64 s here, the optimum 3.28 s.
    let mut pc = PlannerConfig::default();
    pc.speed.mode = SpeedMode::Limit;
    let limits = VehicleLimits::new(&c, &pc.speed).unwrap();
    let qs = GlobalPlanner::new(&pc, &limits).plan_track(&t).unwrap();
    assert!(
        sol.lap_time < 0.95 * qs.limit_time,
        "{} vs {}",
        sol.lap_time,
        qs.limit_time
    );
    // The plan for the NMPC: a closed lap through the nodes with the optimum's lap time, its
    // state on every point.
    let plan = sol.to_plan(&t);
    assert!(plan.closed && plan.points.len() == sol.z.len());
    assert!(plan.points.iter().all(|p| p.state.is_some()));
    let reference = racecars_planner::Reference::new(&plan, 0.05).unwrap();
    assert!((reference.duration() - sol.lap_time).abs() < 0.01 * sol.lap_time);
}

/// Halving the interval (4 cm to 2 cm) moves the lap time by under 0.2 % (fourth-order RK4 in
/// s; the change is the discretisation's, the bound what a 0.5 % comparison needs), and a warm
/// start from the solution for another car file converges in fewer iterations than a cold one.
#[test]
fn grid_refinement_and_warm_start() {
    let t = track("default.csv");
    let c = CarParams::thesis();
    let coarse = solve(&t, &c, &MinTimeConfig::default()).expect("coarse");
    let fine = solve(
        &t,
        &c,
        &MinTimeConfig {
            spacing_m: 0.02,
            ..MinTimeConfig::default()
        },
    )
    .expect("fine");
    let rel = (coarse.lap_time - fine.lap_time).abs() / fine.lap_time;
    assert!(rel < 2e-3, "{} vs {}", coarse.lap_time, fine.lap_time);
    // The ORCA car's file changed: a motor 5 % weaker. From the previous optimum the SQP
    // needs fewer iterations than from the quasi-steady plan, and finds the same lap (to 0.1 %;
    // the problem is not convex, so two starts need not end in the same local optimum).
    let cfg = MinTimeConfig::default();
    let pure = solve(&t, &CarParams::orca(), &cfg).unwrap();
    let mut weaker = CarParams::orca();
    weaker.drivetrain.cm1 *= 0.95;
    let cold = solve(&t, &weaker, &cfg).expect("cold");
    let warm = solve_from(&t, &weaker, &cfg, &pure).expect("warm");
    assert!(cold.converged && warm.converged);
    assert!(
        warm.iterations < cold.iterations,
        "{} vs {}",
        warm.iterations,
        cold.iterations
    );
    assert!((warm.lap_time / cold.lap_time - 1.0).abs() < 1e-3);
    assert!(warm.lap_time > pure.lap_time, "a weaker motor is slower");
    // The friction ellipse costs time: the rear tyre no longer keeps its grip under power.
    let ellipse = solve_from(&t, &car("orca_ellipse.toml"), &cfg, &pure).expect("ellipse");
    assert!(ellipse.converged && ellipse.lap_time > pure.lap_time * 1.05);
}

#[test]
fn bad_settings_are_named() {
    let t = track("default.csv");
    let c = CarParams::orca();
    for (cfg, key) in [
        (
            MinTimeConfig {
                spacing_m: 0.0,
                ..MinTimeConfig::default()
            },
            "spacing_m",
        ),
        (
            MinTimeConfig {
                margin_m: -0.1,
                ..MinTimeConfig::default()
            },
            "margin_m",
        ),
        (
            MinTimeConfig {
                min_radius_ratio: 1.0,
                ..MinTimeConfig::default()
            },
            "min_radius_ratio",
        ),
    ] {
        let e = MinTimeProblem::new(&t, &c, &cfg).err().expect("refused");
        assert!(e.to_string().contains(key), "{e}");
    }
}
