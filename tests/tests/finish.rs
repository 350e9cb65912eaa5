//! How `vcu run` ends, through the binaries with the simulator as a fake VPU: a run that is
//! over (its laps, a signal) brakes the car to a standstill along its line before D = 0, and
//! replays bit for bit; the watchdog's stop still cuts the drive at once while it brakes, and a
//! second signal cuts the braking short.

use racecars_integration::{Service, write_vcu_config};
use racecars_telemetry::{Recording, TOPIC_STEP, VcuStep};
use std::path::Path;
use std::time::{Duration, Instant};

/// The watchdog's stale time of the configs here, s (the default's).
const STALE_AFTER_S: f64 = 0.1;

/// The speed below which the controller's finish mode counts the car as stopped, m/s
/// (`racecars_control::STOP_SPEED_MPS`).
const STOP_SPEED_MPS: f64 = 0.05;

fn json(out: &str) -> serde_json::Value {
    serde_json::from_str(out).unwrap_or_else(|e| panic!("JSON: {e}: {out}"))
}

fn steps(path: &Path) -> Vec<VcuStep> {
    Recording::read(path)
        .expect("recording")
        .parse(TOPIC_STEP)
        .expect("steps")
}

/// `vcu run` (`extra` in its config) with the fake VPU, recording to `rec`.
fn recorded_service(dir: &Path, extra: &str, rec: &Path) -> (Service, Service) {
    let cfg = write_vcu_config(
        dir,
        &format!("stale_after_s = {STALE_AFTER_S}\n{extra}"),
        "127.0.0.1:0",
        "\n[link.sim]\nreply_to_sender = true\n",
    );
    let r = rec.display().to_string();
    let vcu = Service::start("vcu", &["run", "--config", &cfg, "--json", "--record", &r]);
    let addr = vcu.listening_addr().to_string();
    let sim = racecars_integration::start_fake_vpu(&addr, &["--duration", "120"]);
    let _ = sim.listening_addr();
    (vcu, sim)
}

fn speed(s: &VcuStep) -> f64 {
    s.state[3].hypot(s.state[4])
}

/// One lap, then the end: the steps after the lap brake (still steering, the duty cycle not cut
/// to 0 on the first of them) until the car is below the stop speed, with no step off the
/// track, no lap counted for them; D = 0 last; and the recording replays bit for bit.
#[test]
fn after_its_laps_the_service_brakes_to_a_standstill_and_the_run_replays() {
    let dir = racecars_integration::temp_dir("finish", "laps");
    let rec = dir.join("run.mcap");
    let (vcu, sim) = recorded_service(&dir, "laps = 1", &rec);
    let (status, out, err) = vcu.outcome(Duration::from_secs(90));
    sim.terminate();
    let _ = sim.finish(Duration::from_secs(10));
    assert!(status.success(), "{status}: {err:?}");
    let report = json(&out);
    assert_eq!(report["completed_laps"], 1, "{report}");
    assert_eq!(report["laps"].as_array().map(Vec::len), Some(1), "{report}");
    assert_eq!(report["off_track_steps"], 0, "{report}");
    let b = &report["braking"];
    assert_eq!(b["end"], "stopped", "{report}");
    assert_eq!(b["off_track_steps"], 0, "{report}");
    assert!(b["start_speed_mps"].as_f64().expect("speed") > 0.5, "{b}");
    let time = b["time_s"].as_f64().expect("time");
    eprintln!("braking at the end of the lap: {b}");
    assert!(time > 0.3 && time < 3.0, "{b}");
    assert!(
        err.iter().any(|l| l.contains("stopped on the line")),
        "{err:?}"
    );
    let st = steps(&rec);
    let first = st.iter().position(|s| s.finishing).expect("braking steps");
    let braking: Vec<&VcuStep> = st[first..].iter().filter(|s| s.driving).collect();
    assert_eq!(
        braking.len() as u64,
        b["steps"].as_u64().expect("steps"),
        "{b}"
    );
    assert!(braking.iter().all(|s| s.finishing && !s.off_track));
    // The first step after the lap still drives and steers: not a cut.
    let before = &st[first - 1];
    let (d0, d1) = (before.command.duty_cycle, st[first].command.duty_cycle);
    assert!(d1 > 0.0 && d1 > d0 - 0.2, "D {d0} then {d1}: cut");
    // Steered all along, not held.
    let s0 = braking[0].command.steering;
    assert!(braking.iter().any(|s| s.command.steering != s0));
    // Slower and slower, to below the stop speed.
    let last = braking.last().expect("last braking step");
    assert!(speed(last) < STOP_SPEED_MPS, "{last:?}");
    assert!(speed(braking[braking.len() / 2]) < speed(braking[0]));
    // The stop after it: D = 0.
    assert_eq!(st.last().expect("a step").command.duty_cycle, 0.0);
    let r = rec.display().to_string();
    let (status, out, err) =
        Service::start("vcu", &["replay", &r, "--json"]).outcome(Duration::from_secs(120));
    assert!(status.success(), "{status}: {err:?}");
    let rp = json(&out);
    assert_eq!(rp["identical"].as_u64(), Some(st.len() as u64), "{rp}");
}

/// Killed simulator while the car brakes at the end: no more estimates, and the watchdog stops
/// the car as ever, D = 0 within its stale time (no waiting for the braking); the report says
/// the braking was cut.
#[test]
fn the_watchdog_still_cuts_the_drive_at_once_while_the_car_brakes() {
    let dir = racecars_integration::temp_dir("finish", "watchdog");
    let rec = dir.join("run.mcap");
    let (vcu, mut sim) = recorded_service(&dir, "laps = 1", &rec);
    vcu.wait_for_stderr(
        "braking to a standstill along the line",
        Duration::from_secs(60),
    );
    sim.kill();
    let killed = Instant::now();
    let (status, out, err) = vcu.outcome(Duration::from_secs(30));
    assert!(status.success(), "{status}: {err:?}");
    assert!(
        killed.elapsed() < Duration::from_secs(2),
        "it went on braking"
    );
    let report = json(&out);
    assert_eq!(report["braking"]["end"], "cut", "{report}");
    assert!(report["stale_stops"].as_u64() >= Some(1), "{report}");
    let st = steps(&rec);
    let first = st.iter().position(|s| s.finishing).expect("braking steps");
    let stop = first
        + st[first..]
            .iter()
            .position(|s| !s.driving)
            .expect("a stop step");
    // D = 0 from the stop on, and the stop within the stale time of the last fresh estimate.
    assert!(st[stop..].iter().all(|s| s.command.duty_cycle == 0.0));
    let last_fresh = st[..stop]
        .windows(2)
        .rev()
        .find(|w| w[1].frame_seq != w[0].frame_seq)
        .map(|w| w[1].t_s)
        .expect("a fresh estimate");
    let wait = st[stop].t_s - last_fresh;
    assert!(
        wait <= STALE_AFTER_S + 0.05,
        "D = 0 {wait:.3} s after the last estimate"
    );
}

/// SIGTERM ends the run the same way (the car brakes along its line); a second one cuts the
/// braking: D = 0 at once, said in the report and on stderr.
#[test]
fn a_signal_brakes_and_a_second_one_cuts_the_braking() {
    let dir = racecars_integration::temp_dir("finish", "signal");
    let rec = dir.join("run.mcap");
    let (vcu, sim) = recorded_service(&dir, "", &rec);
    vcu.wait_for_stderr("estimates fresh: driving", Duration::from_secs(60));
    // Up to speed first.
    std::thread::sleep(Duration::from_secs(2));
    vcu.terminate();
    vcu.wait_for_stderr("SIGTERM: braking to a standstill", Duration::from_secs(10));
    // Some braking steps (the braking from about 1 m/s takes about 0.7 s), then the second.
    std::thread::sleep(Duration::from_millis(150));
    vcu.terminate();
    let (status, out, err) = vcu.outcome(Duration::from_secs(30));
    sim.terminate();
    let _ = sim.finish(Duration::from_secs(10));
    assert!(status.success(), "{status}: {err:?}");
    let report = json(&out);
    assert_eq!(report["braking"]["end"], "cut", "{report}");
    assert!(
        err.iter()
            .any(|l| l.contains("SIGTERM while braking to a standstill: the motor is cut")),
        "{err:?}"
    );
    assert!(
        err.iter().any(|l| l.contains("D = 0 sent, exiting")),
        "{err:?}"
    );
    let st = steps(&rec);
    assert!(st.iter().any(|s| s.finishing), "no braking step");
}
