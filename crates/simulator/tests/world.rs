//! The simulated scene on the default track with the ORCA car: actuators, failsafe, battery,
//! contacts and laps, on the simulation clock (no sockets, no sleeps).

use racecars_model::CarParams;
use racecars_simulator::config::ObstacleConfig;
use racecars_simulator::{SimConfig, World};

mod common;
use common::{cmd, track};

/// Drive with a fixed command, repeated every 10 ms (the VCU's rate), until `t_end`.
fn drive(w: &mut World, steering: f64, duty: f64, t_end: f64) {
    while w.time() < t_end - 1e-9 {
        w.command(&cmd(steering, duty));
        let t = w.time() + 0.01;
        w.advance_to(t);
    }
}

#[test]
fn at_rest_without_commands_the_car_stays() {
    let mut w = World::new(&CarParams::orca(), track(), &SimConfig::default()).unwrap();
    w.advance_to(1.0);
    let c = w.car();
    assert_eq!((c.x, c.y, c.vx), (0.0, 0.0, 0.0));
    assert_eq!(c.duty_cycle, 0.0);
    assert!((w.time() - 1.0).abs() < 1e-9);
    assert_eq!(w.stats().plant_steps, 1000, "1 kHz plant");
}

#[test]
fn full_throttle_reaches_the_force_balance_speed_scaled_by_the_battery() {
    for battery in [1.0, 0.7] {
        let mut cfg = SimConfig::default();
        cfg.plant.battery = battery;
        let car = CarParams::orca();
        let mut w = World::new(&car, track(), &cfg).unwrap();
        // The straight is 2.4 m long: drive 1.2 s and compare with the model's own speed over
        // the same time (from the force balance it approaches with time constant ~0.6 s);
        // what must hold is that a weaker battery is slower, by the voltage term Cm1.
        drive(&mut w, 0.0, 1.0, 1.2);
        let v = w.car().vx;
        let mut scaled = car.clone();
        scaled.drivetrain.cm1 *= battery;
        let top = scaled.max_speed(1.0);
        assert!(
            v > 0.6 * top && v < top,
            "battery {battery}: {v} m/s vs top {top}"
        );
        if battery < 1.0 {
            // Top speeds: 4.20 m/s at 1.0 and about 2.9 m/s at 0.7.
            assert!(top < 0.75 * car.max_speed(1.0));
        }
        assert!(!w.is_off_track(), "still on the straight");
    }
}

#[test]
fn steering_servo_is_rate_limited_and_commands_are_clamped() {
    let car = CarParams::orca();
    let mut w = World::new(&car, track(), &SimConfig::default()).unwrap();
    w.command(&cmd(1.0, 0.2)); // beyond the 0.35 rad bound
    w.advance_to(0.01);
    let rate = car.limits.steering_rate_radps;
    // 10 plant steps of 1 ms at the servo's rate.
    assert!(
        (w.car().steering - rate * 0.01).abs() < 1e-12,
        "{}",
        w.car().steering
    );
    w.advance_to(0.2);
    assert_eq!(
        w.car().steering,
        car.limits.steering_rad.hi,
        "clamped to the car's bound"
    );
    // A non-finite command is refused and the last one stays (the refresh keeps the
    // failsafe, 0.2 s, from cutting in: a refused command does not count as one).
    w.command(&cmd(1.0, 0.2));
    w.command(&cmd(f64::NAN, 0.5));
    w.advance_to(0.3);
    assert_eq!(w.stats().commands_rejected, 1);
    assert_eq!(w.car().duty_cycle, 0.2);
}

#[test]
fn input_delay_holds_the_command_back() {
    let mut cfg = SimConfig::default();
    cfg.plant.input_delay_s = 0.05;
    let mut w = World::new(&CarParams::orca(), track(), &cfg).unwrap();
    w.command(&cmd(0.0, 0.5));
    w.advance_to(0.045);
    assert_eq!(w.car().duty_cycle, 0.0, "not yet");
    w.advance_to(0.06);
    assert_eq!(w.car().duty_cycle, 0.5, "after 50 ms");
}

#[test]
fn failsafe_cuts_the_motor_after_the_timeout() {
    let mut w = World::new(&CarParams::orca(), track(), &SimConfig::default()).unwrap();
    drive(&mut w, 0.0, 0.5, 0.5);
    assert_eq!(w.car().duty_cycle, 0.5);
    let v = w.car().vx;
    // Last command at 0.49 s; the timeout is 0.2 s.
    w.advance_to(0.68);
    assert_eq!(w.car().duty_cycle, 0.5, "within the timeout");
    w.advance_to(0.70);
    assert_eq!(w.car().duty_cycle, 0.0, "failsafe");
    assert_eq!(w.stats().failsafe_events, 1);
    w.advance_to(1.5);
    assert!(w.car().vx < v, "coasting down");
    // Commands again: the motor comes back.
    drive(&mut w, 0.0, 0.5, 1.6);
    assert_eq!(w.car().duty_cycle, 0.5);
}

#[test]
fn off_track_when_a_body_corner_crosses_the_border() {
    let car = CarParams::orca();
    let half = 0.19; // the default track's half-width
    // The body is 0.06 x 0.03 m: at an offset of half - 0.01 m the outer corners stick out.
    for (offset, off) in [
        (0.0, false),
        (half - 0.02, false),
        (half - 0.01, true),
        (-half, true),
    ] {
        let mut cfg = SimConfig::default();
        cfg.start.s_m = 1.0;
        cfg.start.offset_m = offset;
        let w = World::new(&car, track(), &cfg).unwrap();
        assert_eq!(w.is_off_track(), off, "offset {offset}");
    }
}

#[test]
fn driving_into_a_parked_car_is_one_collision() {
    let mut cfg = SimConfig::default();
    cfg.obstacles.push(ObstacleConfig {
        s_m: 1.0,
        ..Default::default()
    });
    let mut w = World::new(&CarParams::orca(), track(), &cfg).unwrap();
    assert!(!w.is_colliding());
    drive(&mut w, 0.0, 0.3, 3.0);
    assert_eq!(
        w.stats().collisions,
        1,
        "one contact begins; the plant drives through it"
    );
    // The cars' boxes overlap once the centres are closer than (0.06 + 0.10) / 2 = 0.08 m.
    let truth = w.truth();
    assert_eq!(truth.cars.len(), 2);
}

#[test]
fn a_moving_obstacle_drives_along_the_track() {
    let mut cfg = SimConfig::default();
    cfg.obstacles.push(ObstacleConfig {
        s_m: 0.5,
        speed_mps: 0.25,
        ..Default::default()
    });
    let mut w = World::new(&CarParams::orca(), track(), &cfg).unwrap();
    w.advance_to(2.0);
    let o = w.obstacles()[0];
    assert!(
        (o.s - 1.0).abs() < 1e-9,
        "0.25 m/s for 2 s from 0.5 m: {}",
        o.s
    );
}

/// A ring of radius 0.6 m: the car circles it at constant steering, and each lap is counted
/// once, its time that of one circle; a start a hair behind the line is not a lap.
#[test]
fn laps_are_counted_once_per_circle() {
    let r = 0.6;
    let n = 240;
    let mut csv = String::from("# x_m,y_m,w_tr_right_m,w_tr_left_m\n");
    for i in 0..n {
        let a = std::f64::consts::TAU * i as f64 / n as f64;
        csv += &format!("{:.6},{:.6},0.25,0.25\n", r * a.sin(), r - r * a.cos());
    }
    let track = racecars_track::Track::from_tum_csv(&csv, "ring")
        .expect("ring")
        .track;
    let car = CarParams::orca();
    let mut cfg = SimConfig::default();
    cfg.start.s_m = -1e-9;
    cfg.start.speed_mps = 0.8;
    let mut w = World::new(&car, track, &cfg).unwrap();
    // Kinematic steering for the ring, a little more for the understeer at 0.8 m/s.
    let steer = (car.chassis.wheelbase_m() / r).atan() + 0.01;
    let mut d = car.duty_for_speed(0.8).expect("duty for 0.8 m/s");
    while w.stats().lap_times_s.len() < 2 && w.time() < 30.0 {
        // Hold 0.8 m/s with a crude proportional throttle.
        d = (d + 0.05 * (0.8 - w.car().vx)).clamp(0.0, 1.0);
        let t = w.time() + 0.01;
        drive(&mut w, steer, d, t);
    }
    let laps = &w.stats().lap_times_s;
    assert_eq!(laps.len(), 2, "two laps in {} s", w.time());
    let circle = std::f64::consts::TAU * r / 0.8;
    for l in laps {
        // The car's own circle is not the centre line's: within 15 % of 2 pi r / v.
        assert!(
            (l - circle).abs() < 0.15 * circle,
            "lap {l} s vs {circle} s"
        );
    }
    assert!(!w.is_off_track());
}

/// A racing line on the start straight (s in [0, 2.4] m) that swerves right at 17 degrees
/// (0.3 m across a metre) from the centre at s = 1 m, at 1 m/s.
fn swerving_line(track: &racecars_track::Track) -> racecars_simulator::RacingLine {
    let points: Vec<(f64, f64, f64)> = (0..(track.length() / 0.02) as usize)
        .map(|i| {
            let s = i as f64 * 0.02;
            let off = if s < 2.4 {
                (0.3 * (s - 1.0)).clamp(0.0, 0.12)
            } else {
                0.0
            };
            let p = track.position(s) + track.normal(s) * off;
            (p.x, p.y, 1.0)
        })
        .collect();
    racecars_simulator::RacingLine::from_points(track, &points).unwrap()
}

#[test]
fn a_racing_line_car_does_not_swerve_into_a_car_alongside() {
    // The controlled car (0.06 x 0.03 m) parked at s = 1 m, 4.5 cm right of the centre; the
    // racing-line car (0.1 x 0.05 m) beside it, 6 cm ahead (the car alongside its rear half,
    // not in front of it), 1.2 cm between the bodies. Its line would take it into the car's
    // side; it waits instead.
    let t = track();
    let mut cfg = SimConfig::default();
    cfg.start.s_m = 1.0;
    cfg.start.offset_m = 0.045;
    cfg.obstacles.push(ObstacleConfig {
        s_m: 1.06,
        line: racecars_simulator::config::ObstacleLine::Racing,
        pace: 1.0,
        ..Default::default()
    });
    let line = swerving_line(&t);
    let mut w = World::with_racing_line(&CarParams::orca(), t.clone(), &cfg, Some(line)).unwrap();
    assert!(!w.is_colliding());
    w.advance_to(1.0);
    assert_eq!(w.stats().collisions, 0, "gap {:?}", w.gap());
    assert!(w.gap().unwrap() > 0.0);
    // With the car out of its way (the far side of the track) it drives its line on.
    cfg.start.offset_m = -0.15;
    let line = swerving_line(&t);
    let mut w = World::with_racing_line(&CarParams::orca(), t, &cfg, Some(line)).unwrap();
    w.advance_to(1.0);
    assert!(w.obstacles()[0].s > 1.9, "{}", w.obstacles()[0].s);
}

#[test]
fn a_start_off_the_track_is_refused_naming_the_key() {
    let mut cfg = SimConfig::default();
    cfg.start.offset_m = 5.0;
    let Err(e) = World::new(&CarParams::orca(), track(), &cfg) else {
        panic!("5 m off the centre line is accepted");
    };
    let e = e.to_string();
    assert!(e.contains("start.offset_m"), "{e}");
    // The default track is 0.38 m wide: 0.15 m right and left are on it.
    for off in [0.15, -0.15] {
        cfg.start.offset_m = off;
        assert!(
            World::new(&CarParams::orca(), track(), &cfg).is_ok(),
            "{off}"
        );
    }
}
