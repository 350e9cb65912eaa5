//! Failure injection: a QP that fails, a NaN state, a NaN reference. The controller falls
//! back on its shifted previous plan for k samples, then cuts the motor, and never commands
//! a non-finite or out-of-bounds value.

use racecars_closed_loop::{car, preset, run, track, world_at};
use racecars_nmpc::qp::QpStatus;
use racecars_nmpc::reference::fill_along_path;
use racecars_nmpc::{Measurement, Reference, ReferenceError, SlipNmpc, StepStatus};

fn in_bounds(car: &racecars_model::CarParams, steering: f64, duty: f64) -> bool {
    car.limits.steering_rad.contains(steering) && car.limits.duty_cycle.contains(duty)
}

#[test]
fn failing_qp_falls_back_then_stops_then_recovers() {
    let trk = track("default.csv");
    let car = car("thesis.toml");
    let p = preset("constant_low");
    let k = p.fallback_steps;
    assert!(k >= 2, "the preset's k must leave room for a fallback");
    let mut world = world_at(&car, trk.clone(), 2.0, 0.0, 0.0, 0.5);
    let mut nmpc = SlipNmpc::new(&car, &p).expect("nmpc");
    let good = *nmpc.solver_mut().settings();
    let mut commands = Vec::new();
    // 100 good samples, then the QP fails (no iterations allowed) for k + 5 samples, then
    // works again.
    let fail_from = 100;
    let fail_to = fail_from + k as usize + 5;
    let st = run(&mut nmpc, &mut world, &trk, 0.5, 300, |i, nmpc, _| {
        let mut s = good;
        if (fail_from..fail_to).contains(&i) {
            s.max_iterations = 0;
        }
        nmpc.solver_mut().set_settings(s);
        commands.push(nmpc.last_command());
    });
    assert_eq!(st.not_solved, fail_to - fail_from, "failed samples");
    assert_eq!(st.stopped, 5, "samples beyond k");
    for (i, c) in commands.iter().enumerate() {
        assert!(
            in_bounds(&car, c.steering, c.duty_cycle),
            "sample {i}: command {c:?} out of bounds"
        );
    }
    assert_eq!(
        world.stats().off_track_steps,
        0,
        "the fallback keeps the car on track"
    );
    assert_eq!(
        world.stats().commands_rejected,
        0,
        "no non-finite command reached the car"
    );
}

#[test]
fn statuses_in_order_and_motor_cut_after_k() {
    let trk = track("default.csv");
    let car = car("orca.toml");
    let mut p = preset("constant_low");
    p.fallback_steps = 3;
    let mut nmpc = SlipNmpc::new(&car, &p).expect("nmpc");
    let mut reference = Reference::new(p.horizon);
    let path = |s: f64| racecars_closed_loop::centre(&trk, s);
    let m = Measurement {
        x: 0.3,
        y: 0.0,
        yaw: 0.0,
        vx: 0.5,
        ..Default::default()
    };
    // A few good samples first.
    for _ in 0..20 {
        fill_along_path(&mut reference, 0.3, p.sample_time_s, path, |_| 0.5);
        nmpc.prepare(&reference).expect("reference");
        assert_eq!(nmpc.feedback(&m).status, StepStatus::Solved);
    }
    let planned: Vec<_> = (0..5).map(|k| *nmpc.predicted_state(k)).collect();
    let mut settings = *nmpc.solver_mut().settings();
    settings.max_iterations = 0;
    nmpc.solver_mut().set_settings(settings);
    let mut got = Vec::new();
    for i in 0..5 {
        fill_along_path(&mut reference, 0.3, p.sample_time_s, path, |_| 0.5);
        nmpc.prepare(&reference).expect("reference");
        let r = nmpc.feedback(&m);
        assert_eq!(r.qp_status, Some(QpStatus::MaxIterations));
        got.push(r.status);
        if i < 3 {
            // The shifted previous plan: its actuator states at the end of sample i + 1.
            let x = planned[i + 2];
            assert!(
                (r.command.steering - x[6]).abs() < 1e-12,
                "sample {i}: steering"
            );
            assert!(
                (r.command.duty_cycle - x[7]).abs() < 1e-12,
                "sample {i}: duty"
            );
        } else {
            assert_eq!(r.command.duty_cycle, 0.0, "motor cut after k samples");
        }
    }
    assert_eq!(
        got,
        vec![
            StepStatus::Fallback { step: 1 },
            StepStatus::Fallback { step: 2 },
            StepStatus::Fallback { step: 3 },
            StepStatus::Stopped,
            StepStatus::Stopped,
        ]
    );
    // Solving again recovers at once.
    settings.max_iterations = 30;
    nmpc.solver_mut().set_settings(settings);
    fill_along_path(&mut reference, 0.3, p.sample_time_s, path, |_| 0.5);
    nmpc.prepare(&reference).expect("reference");
    assert_eq!(nmpc.feedback(&m).status, StepStatus::Solved);
}

#[test]
fn nan_state_and_nan_reference_give_the_fallback_never_a_nan_command() {
    let trk = track("default.csv");
    let car = car("thesis.toml");
    let p = preset("constant_low");
    let mut world = world_at(&car, trk.clone(), 1.0, 0.0, 0.0, 0.5);
    let mut nmpc = SlipNmpc::new(&car, &p).expect("nmpc");
    // Samples 50-54: NaN position; 80: infinite yaw rate; 120-139 (20 > k): NaN speed.
    let st = run(&mut nmpc, &mut world, &trk, 0.5, 200, |i, _, m| {
        if (50..55).contains(&i) {
            m.x = f64::NAN;
        }
        if i == 80 {
            m.yaw_rate = f64::INFINITY;
        }
        if (120..140).contains(&i) {
            m.vx = f64::NAN;
        }
    });
    // Every injected sample is a failure, and only those.
    assert_eq!(st.not_solved, 5 + 1 + 20);
    assert_eq!(st.stopped, 20 - p.fallback_steps as usize);
    assert_eq!(world.stats().commands_rejected, 0);
    // After the stop the plan restarts from the measured state and the car goes on.
    assert!(
        st.speed[199] > 0.3,
        "speed after recovery {}",
        st.speed[199]
    );

    // A NaN reference is refused; the previous one, shifted, is used and the step solves.
    let mut reference = Reference::new(p.horizon);
    fill_along_path(
        &mut reference,
        0.5,
        p.sample_time_s,
        |s| racecars_closed_loop::centre(&trk, s),
        |_| 0.5,
    );
    reference.stages_mut()[7].y = f64::NAN;
    assert_eq!(nmpc.prepare(&reference), Err(ReferenceError::NonFinite));
    let c = world.car();
    let r = nmpc.feedback(&Measurement {
        x: c.x,
        y: c.y,
        yaw: c.yaw,
        vx: c.vx,
        vy: c.vy,
        yaw_rate: c.yaw_rate,
    });
    assert_eq!(r.status, StepStatus::Solved);
    let short = Reference::new(p.horizon - 1);
    assert!(matches!(
        nmpc.prepare(&short),
        Err(ReferenceError::WrongHorizon { .. })
    ));
}

#[test]
fn no_reference_yet_means_motor_off() {
    let car = car("orca.toml");
    let mut nmpc = SlipNmpc::new(&car, &preset("constant_low")).expect("nmpc");
    let r = nmpc.feedback(&Measurement::default());
    assert_eq!(r.status, StepStatus::Stopped);
    assert_eq!(r.qp_status, None);
    assert_eq!(r.command.duty_cycle, 0.0);
    assert!(r.command.steering.is_finite());
}
