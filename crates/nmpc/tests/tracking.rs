//! Tracking on the simulated plant (the dynamic model behind the actuator limits, 1 kHz): a
//! straight and a circle at 0.5 m/s, and convergence from an offset start.

use racecars_closed_loop::{RunStats, car, preset, run, track, world_at};
use racecars_nmpc::{KinematicNmpc, SlipNmpc};
use racecars_track::Track;

/// A circular track of centre-line radius `r` (counter-clockwise), 0.19 m either side.
fn circle(r: f64) -> Track {
    let n = 400;
    let mut text = String::from("# x_m,y_m,w_tr_right_m,w_tr_left_m\n");
    for i in 0..n {
        let a = std::f64::consts::TAU * i as f64 / n as f64;
        text += &format!("{},{},0.19,0.19\n", r * a.cos(), r * a.sin());
    }
    Track::from_tum_csv(&text, "circle").expect("circle").track
}

/// Largest |E_rr| and |lateral offset| over the steps from `from` on.
fn steady(st: &RunStats, from: usize) -> (f64, f64) {
    (
        RunStats::max_abs(&st.err[from..]),
        RunStats::max_abs(&st.lateral[from..]),
    )
}

#[test]
fn straight_at_half_a_metre_per_second() {
    // The default track starts with a 3 m straight along +x; start at rest at its beginning
    // and drive 2.5 m (5 s at 0.5 m/s) on it.
    let trk = track("default.csv");
    for car_file in ["thesis.toml", "orca.toml"] {
        let car = car(car_file);
        let mut world = world_at(&car, trk.clone(), 0.0, 0.0, 0.0, 0.0);
        let mut nmpc = SlipNmpc::new(&car, &preset("constant_low")).expect("nmpc");
        let st = run(&mut nmpc, &mut world, &trk, 0.5, 500, |_, _, _| {});
        // Steady: the last 2 s, after the start from rest.
        let (err, lat) = steady(&st, 300);
        // 5 mm: the brief's bound for a steady error.
        assert!(
            err < 5e-3 && lat < 5e-3,
            "{car_file}: E_rr {err} m, lateral {lat} m"
        );
        let v = RunStats::mean(&st.speed[300..]);
        eprintln!(
            "straight {car_file}: steady E_rr {err:.2e} m, lateral {lat:.2e} m, speed {v:.4} m/s"
        );
        // Speed within 2 % of the target in steady state (only v_x is weighted; the plant
        // and the model share the drive-train, so the duty cycle feed-forward is exact).
        assert!((v - 0.5).abs() < 0.01, "{car_file}: mean speed {v} m/s");
        assert_eq!(st.not_solved, 0, "{car_file}: every QP solved");
    }
}

#[test]
fn circle_at_half_a_metre_per_second() {
    // Radius 0.5 m: 0.5 m/s^2 lateral, delta about 0.12 rad; 1.5 laps (9.4 s).
    let trk = circle(0.5);
    for car_file in ["thesis.toml", "orca.toml"] {
        let car = car(car_file);
        let mut world = world_at(&car, trk.clone(), 0.0, 0.0, 0.0, 0.5);
        let mut nmpc = SlipNmpc::new(&car, &preset("constant_low")).expect("nmpc");
        let st = run(&mut nmpc, &mut world, &trk, 0.5, 940, |_, _, _| {});
        let (err, lat) = steady(&st, 400);
        eprintln!("circle {car_file}: steady E_rr {err:.2e} m, lateral {lat:.2e} m");
        // 5 mm: the brief's bound for a steady error.
        assert!(
            err < 5e-3 && lat < 5e-3,
            "{car_file}: E_rr {err} m, lateral {lat} m"
        );
        assert_eq!(world.stats().off_track_steps, 0);
        assert_eq!(st.not_solved, 0);
    }
}

#[test]
fn baseline_tracks_the_circle_too() {
    let trk = circle(0.5);
    let car = car("thesis.toml");
    let mut world = world_at(&car, trk.clone(), 0.0, 0.0, 0.0, 0.5);
    let mut nmpc = KinematicNmpc::new(&car, &preset("constant_low")).expect("nmpc");
    let st = run(&mut nmpc, &mut world, &trk, 0.5, 940, |_, _, _| {});
    let (err, lat) = steady(&st, 400);
    eprintln!("circle, baseline: steady E_rr {err:.2e} m, lateral {lat:.2e} m");
    // The no-slip model differs from the plant by the slip (a few mm at this speed), so the
    // bound is looser than the slip model's: 1 cm.
    assert!(err < 1e-2 && lat < 1e-2, "E_rr {err} m, lateral {lat} m");
    assert_eq!(st.not_solved, 0);
}

#[test]
fn converges_from_a_5_cm_and_0_2_rad_offset() {
    let trk = track("default.csv");
    for car_file in ["thesis.toml", "orca.toml"] {
        for (offset, heading) in [(0.05, 0.2), (-0.05, -0.2), (0.05, -0.2)] {
            let car = car(car_file);
            // On the straight, already at 0.5 m/s, 5 cm right (or left) and turned 0.2 rad.
            let mut world = world_at(&car, trk.clone(), 0.2, offset, heading, 0.5);
            let mut nmpc = SlipNmpc::new(&car, &preset("constant_low")).expect("nmpc");
            let st = run(&mut nmpc, &mut world, &trk, 0.5, 400, |_, _, _| {});
            assert_eq!(
                world.stats().off_track_steps,
                0,
                "{car_file} {offset} {heading}: left the track"
            );
            // Converged: within 5 mm of the path after 2 s (1 m), and it stays there.
            let (err, lat) = steady(&st, 200);
            assert!(
                err < 5e-3 && lat < 5e-3,
                "{car_file} {offset} {heading}: E_rr {err} m, lateral {lat} m after 2 s"
            );
            // The largest excursion stays near the start offset (no overshoot beyond 1 cm).
            let worst = RunStats::max_abs(&st.lateral);
            eprintln!(
                "offset {car_file} {offset} {heading}: after 2 s E_rr {err:.2e} m, lateral {lat:.2e} m; largest {worst:.3} m"
            );
            assert!(
                worst < offset.abs() + 0.01,
                "{car_file}: excursion {worst} m"
            );
        }
    }
}

/// A stage with a full reference state (a dynamic optimum's) is tracked as it is: the slip
/// model's reference state is the stage's position with that state, not the steady-state
/// values for the curvature; the no-slip model takes its heading, steering and duty cycle.
#[test]
fn a_full_reference_state_is_used_as_it_is() {
    use racecars_nmpc::{
        ActuatorReference, KinematicTracking, SlipModel, StageReference, TrackingModel,
    };
    let car = racecars_model::CarParams::orca();
    let full = [0.3, 2.0, -0.4, 5.0, 0.2, 0.7];
    let r = StageReference {
        x: 1.0,
        y: 2.0,
        phi: 0.5,
        v: 2.1,
        kappa: 2.0,
        full: Some(full),
    };
    let x = SlipModel::new(&car).reference_state(&r, ActuatorReference::Feedforward);
    assert_eq!(x.as_slice(), &[1.0, 2.0, 0.3, 2.0, -0.4, 5.0, 0.2, 0.7]);
    let steady = SlipModel::new(&car).reference_state(
        &StageReference { full: None, ..r },
        ActuatorReference::Feedforward,
    );
    assert!(
        (steady[5] - 2.1 * 2.0).abs() < 1e-12,
        "omega = v kappa without it"
    );
    let k = KinematicTracking::new(&car).reference_state(&r, ActuatorReference::Feedforward);
    assert_eq!(k.as_slice(), &[1.0, 2.0, 0.3, 2.1, 0.2, 0.7]);
}
