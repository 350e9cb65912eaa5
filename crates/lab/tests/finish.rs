//! The end of a run in the lock-step loop: after the last lap the car brakes to a standstill
//! along its line (the controller's finish mode) instead of the drive being cut, and the loop
//! ends once it is stopped. Judged on the simulated car's true state, step by step.

use racecars_control::{BrakingEnd, NmpcTracker, STOP_SPEED_MPS};
use racecars_lab::lockstep::{LoopOptions, Scenario, StartAt, run_loop};
use racecars_nmpc::SlipNmpc;
use std::path::PathBuf;

fn file(rel: &str) -> PathBuf {
    PathBuf::from(format!("{}/../../{rel}", env!("CARGO_MANIFEST_DIR")))
}

/// One lap at the limit (`min_time`) on `track` with `car`, braking at the end; the trace's
/// rows by column name, and the report.
fn one_lap(track: &str, car: &str) -> (racecars_lab::lockstep::LoopResult, Vec<Row>) {
    // The preset's name and its planner settings are looked up from the workspace's root, as
    // `vcu simulate` does (one test in this file: nothing else depends on the directory).
    std::env::set_current_dir(file("")).expect("workspace root");
    let setup = Scenario::load(
        &file(track),
        &file(car),
        "min_time",
        None,
        None,
        StartAt::Line,
    )
    .expect("scenario");
    let tracker = NmpcTracker::new(SlipNmpc::new(&setup.car, &setup.preset).expect("nmpc"));
    let opts = LoopOptions {
        laps: 1,
        max_time: 60.0,
        estimates: false,
        replan: false,
        grid: None,
        keep_path: true,
        brake_at_end: true,
    };
    let mut trace = Vec::new();
    let r = run_loop(&setup, tracker, &opts, Some(&mut trace), None, None).expect("run");
    let text = String::from_utf8(trace).expect("utf-8");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).expect(n);
    let (t, st, d, brk) = (
        col("t_s"),
        col("steering_rad"),
        col("duty_cycle"),
        col("braking"),
    );
    let rows = lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let num = |i: usize| f[i].parse::<f64>().expect("number");
            Row {
                t: num(t),
                steering: num(st),
                duty: num(d),
                braking: f[brk] == "1",
            }
        })
        .collect();
    (r, rows)
}

struct Row {
    t: f64,
    steering: f64,
    duty: f64,
    braking: bool,
}

/// The thesis car (no motor braking: D >= 0) on a 0.25 m wide track, and the ORCA car (D down
/// to -0.1) on the paperclip: after the lap the car slows to below the stop speed within the
/// time bound, with no step off the track, the controller still steering and driving (the
/// duty cycle is not cut to 0 on the step after the lap), and no lap counted for the braking.
#[test]
fn after_the_last_lap_the_car_brakes_to_a_standstill_on_the_track() {
    for (track, car) in [
        (
            "tests/data/tracks/limit/sweepers_cw_narrow.csv",
            "configs/cars/thesis.toml",
        ),
        ("tests/data/tracks/hairpins.csv", "configs/cars/orca.toml"),
    ] {
        let (r, rows) = one_lap(track, car);
        let what = format!("{car} on {track}");
        assert_eq!(r.run.completed_laps, 1, "{what}");
        assert_eq!(r.run.laps.len(), 1, "{what}: a braking lap was counted");
        let b = r.run.braking.expect("braking report");
        assert_eq!(b.end, Some(BrakingEnd::Stopped), "{what}: {b:?}");
        assert_eq!(b.off_track_steps, 0, "{what}: {b:?}");
        assert!(
            b.start_speed_mps > 2.0,
            "{what}: at speed when the lap ended: {b:?}"
        );
        // Within the time bound (the controller's: 1.5 times its profile's time, at least
        // 3 s); the thesis car has only its rolling resistance and drag to stop with.
        assert!(b.time_s > 0.5 && b.time_s < 10.0, "{what}: {b:?}");
        let braking: Vec<&Row> = rows.iter().filter(|w| w.braking).collect();
        assert_eq!(braking.len() as u64, b.steps, "{what}");
        // The step after the lap: still driving, the duty cycle falls at its rate limit
        // rather than to 0 at once, and the steering follows the line.
        let first = braking[0];
        let before = rows.iter().rev().find(|w| !w.braking).expect("a lap step");
        assert!(
            first.duty > 0.5,
            "{what}: the drive was cut: {}",
            first.duty
        );
        assert!(
            (first.steering - before.steering).abs() < 0.15,
            "{what}: the steering jumped from {} to {}",
            before.steering,
            first.steering
        );
        let steered = braking.iter().filter(|w| w.steering.abs() > 0.01).count();
        assert!(
            steered > braking.len() / 2,
            "{what}: {steered} steps steered"
        );
        // Slower and slower to a standstill (the true speed, after each step's Ts).
        let path = &r.path;
        let n = path.len();
        let speeds: Vec<f64> = path[n - braking.len()..]
            .iter()
            .map(|(p, _)| p[4].hypot(p[5]))
            .collect();
        let last = *speeds.last().expect("speeds");
        assert!(last < STOP_SPEED_MPS, "{what}: ends at {last} m/s");
        for w in speeds.windows(25).step_by(25) {
            assert!(
                w[24] < w[0],
                "{what}: the speed rose: {} to {}",
                w[0],
                w[24]
            );
        }
        assert!(
            path[n - braking.len()..].iter().all(|(_, off)| !off),
            "{what}"
        );
        assert_eq!(r.run.off_track_steps, 0, "{what}");
        // The braking is near what the profile planned (no coasting on the line either).
        let dt = braking.last().expect("last").t - first.t;
        assert!((dt - b.time_s).abs() < 0.02, "{what}: {dt} vs {}", b.time_s);
        eprintln!(
            "{what}: {:.2} m/s to a standstill in {:.2} s over {:.3} m, max offset {:.3} m",
            b.start_speed_mps, b.time_s, b.distance_m, b.max_lateral_offset_m
        );
    }
}
