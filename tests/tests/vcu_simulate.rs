//! `vcu simulate` end to end: the report's keys and the closed loop's verdict.

use std::path::PathBuf;
use std::process::Command;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn simulate(args: &[&str]) -> serde_json::Value {
    let out = Command::new(racecars_integration::binary("vcu"))
        .arg("simulate")
        .args(args)
        .arg("--json")
        .current_dir(repo())
        .output()
        .expect("run vcu");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON report")
}

/// One lap of the default track at the thesis's "constant, low" case with the ORCA car: the
/// report has the documented keys, the lap completes at about the planned 17 s (8.5 m at
/// 0.5 m/s), on the track.
#[test]
fn constant_low_lap_report() {
    let v = simulate(&["--preset", "constant_low", "--laps", "1"]);
    for key in [
        "completed_laps",
        "laps",
        "off_track_steps",
        "collisions",
        "max_lateral_offset_m",
        "step_ms",
    ] {
        assert!(v.get(key).is_some(), "no key {key}: {v}");
    }
    for key in ["median", "p99", "max"] {
        assert!(v["step_ms"][key].as_f64().is_some(), "step_ms.{key}");
    }
    assert_eq!(v["completed_laps"], 1);
    let lap = &v["laps"][0];
    for key in ["time_s", "err_mean_m", "err_max_m"] {
        assert!(lap[key].as_f64().is_some(), "laps[0].{key}");
    }
    let t = lap["time_s"].as_f64().expect("time");
    // From rest: the planned lap at 0.5 m/s plus the start, within 5 %.
    let plan = v["plan_lap_s"].as_f64().expect("plan lap");
    assert!(
        t > plan && t < 1.05 * plan + 1.0,
        "lap {t} s, plan {plan} s"
    );
    assert_eq!(v["off_track_steps"], 0);
    assert_eq!(v["fallback_steps"], 0);
}

/// The 4-state baseline runs through the same command and tracks at low speed (its E_rr is
/// larger than the slip model's, and its corners brush the borders where the plan runs close
/// to them: that is what the baseline is for, so only the tracking error is asserted).
#[test]
fn kinematic_baseline_completes_a_lap() {
    let v = simulate(&[
        "--preset",
        "constant_low",
        "--laps",
        "1",
        "--model",
        "kinematic",
    ]);
    assert_eq!(v["model"], "kinematic");
    assert_eq!(v["completed_laps"], 1);
    let e = v["laps"][0]["err_mean_m"].as_f64().expect("E_rr");
    assert!(e < 0.02, "mean E_rr {e} m");
}

/// Bad input: an unknown preset names the file it looked for.
#[test]
fn unknown_preset_is_a_clear_error() {
    let out = Command::new(racecars_integration::binary("vcu"))
        .args(["simulate", "--preset", "no_such_preset"])
        .current_dir(repo())
        .output()
        .expect("run vcu");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no_such_preset.toml"), "{err}");
}

/// The lap goal of the NMPC issue: the ORCA car, preset `race`, on the ORCA track narrowed to
/// the corridor ETH's MPCC keeps (+-0.14 m for the car's centre: widths 0.155 m), noise-free
/// plant: the flying lap (lap 2) within 8.3 s (MPCC: 8.32 s at N = 60) and no control step
/// with the car's body over a border.
#[test]
fn race_flying_lap_on_the_orca_corridor() {
    let v = simulate(&[
        "--preset",
        "race",
        "--car",
        "configs/cars/orca.toml",
        "--track",
        "configs/tracks/orca_corridor.csv",
        "--laps",
        "2",
    ]);
    assert_eq!(v["completed_laps"], 2);
    let flying = v["laps"][1]["time_s"].as_f64().expect("lap time");
    assert!(flying <= 8.3, "flying lap {flying} s");
    assert_eq!(v["off_track_steps"], 0, "{v}");
    assert!(v["max_lateral_offset_m"].as_f64().expect("offset") <= 0.14);
}

/// Issue 18's goal: the min_time preset on the ORCA corridor, pure slip, lock-step: flying laps
/// of at most 7.5 s (measured 7.45-7.46 s against the plan's 7.451 s; MPCC 8.32 s, the race
/// preset 8.23 s) with no step off the track, the first lap from a standing start included,
/// and no fallback.
#[test]
fn min_time_flying_lap_on_the_orca_corridor() {
    let v = simulate(&[
        "--preset",
        "min_time",
        "--car",
        "configs/cars/orca.toml",
        "--track",
        "configs/tracks/orca_corridor.csv",
        "--laps",
        "3",
    ]);
    assert_eq!(v["completed_laps"], 3);
    for lap in [1, 2] {
        let t = v["laps"][lap]["time_s"].as_f64().expect("lap time");
        assert!(t <= 7.5, "flying lap {lap}: {t} s");
    }
    let plan = v["plan_lap_s"].as_f64().expect("plan");
    assert!(plan < 7.5, "plan {plan}");
    assert_eq!(v["off_track_steps"], 0, "{v}");
    assert_eq!(v["fallback_steps"], 0, "{v}");
}

/// Issue 18 with combined slip, on tracks generated for it and never tuned on (a bounded set of
/// scripts/limit's): with the friction-ellipse car as plant, planner and NMPC, the flying lap
/// is within 3 % of the planner's own optimum (measured 0.0-0.4 %), with no step off the track.
/// And the thesis car (pure slip) on the same tracks: no step off either.
#[test]
fn min_time_within_three_percent_on_generated_tracks() {
    for track in ["hairpins_cw", "chicanes", "sweepers_cw_narrow"] {
        for car in ["orca_ellipse", "thesis"] {
            let t = format!("tests/data/tracks/limit/{track}.csv");
            let c = format!("configs/cars/{car}.toml");
            let v = simulate(&[
                "--preset", "min_time", "--car", &c, "--track", &t, "--laps", "2",
            ]);
            assert_eq!(v["completed_laps"], 2, "{track} {car}");
            assert_eq!(v["off_track_steps"], 0, "{track} {car}: {v}");
            let flying = v["laps"][1]["time_s"].as_f64().expect("lap");
            let plan = v["plan_lap_s"].as_f64().expect("plan");
            assert!(
                flying <= 1.03 * plan,
                "{track} {car}: flying lap {flying} s against the optimum's {plan} s"
            );
        }
    }
}

/// `vcu simulate --trace` then `vcu plot`: a PNG of the run.
#[test]
fn trace_and_plot_write_a_png() {
    let dir = std::env::temp_dir().join(format!("racecars-plot-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let trace = dir.join("run.csv");
    let png = dir.join("run.png");
    let trace_s = trace.to_str().expect("utf-8");
    let v = simulate(&[
        "--preset",
        "constant_mid",
        "--laps",
        "1",
        "--trace",
        trace_s,
    ]);
    assert_eq!(v["completed_laps"], 1);
    let rows = std::fs::read_to_string(&trace)
        .expect("trace")
        .lines()
        .count();
    // One row per 10 ms step of a ~8.5 s lap, plus the header.
    assert!(rows > 800 && rows < 1000, "{rows} rows");
    let out = Command::new(racecars_integration::binary("vcu"))
        .args([
            "plot",
            "--trace",
            trace_s,
            "--out",
            png.to_str().expect("utf-8"),
        ])
        .current_dir(repo())
        .output()
        .expect("run vcu plot");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bytes = std::fs::read(&png).expect("png written");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    // Width and height from the IHDR chunk: 1400 x 1350.
    let w = u32::from_be_bytes(bytes[16..20].try_into().expect("4 bytes"));
    let h = u32::from_be_bytes(bytes[20..24].try_into().expect("4 bytes"));
    assert_eq!((w, h), (1400, 1350));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `vcu plot --log --raceline`: a simulator log (the true path of a run over UDP) drawn with
/// the raceline of `vcu plan --out`; a log without the needed columns is a clear error.
#[test]
fn plot_from_a_simulator_log_and_a_raceline() {
    let dir = std::env::temp_dir().join(format!("racecars-plotlog-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let raceline = dir.join("line.csv");
    let out = Command::new(racecars_integration::binary("vcu"))
        .args([
            "plan",
            "--track",
            "configs/tracks/default.csv",
            "--car",
            "configs/cars/orca.toml",
        ])
        .args([
            "--preset",
            "constant_mid",
            "--out",
            raceline.to_str().expect("utf-8"),
        ])
        .current_dir(repo())
        .output()
        .expect("vcu plan");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // A log in racecars-sim's columns: 2 s along the start straight at 1 m/s.
    let log = dir.join("log.csv");
    let mut text = String::from(
        "t_s,x_m,y_m,yaw_rad,vx_mps,vy_mps,yaw_rate_radps,steering_rad,duty_cycle,s_m,offset_m,off_track\n",
    );
    for k in 0..200 {
        let t = k as f64 * 0.01;
        text += &format!("{t:.4},{t:.5},0.0,0.0,1.0,0.0,0.0,0.0,0.3,{t:.4},0.0,0\n");
    }
    std::fs::write(&log, text).expect("write log");
    let png = dir.join("run.png");
    let plot = |log: &std::path::Path| {
        Command::new(racecars_integration::binary("vcu"))
            .args(["plot", "--log", log.to_str().expect("utf-8")])
            .args(["--raceline", raceline.to_str().expect("utf-8")])
            .args(["--out", png.to_str().expect("utf-8")])
            .current_dir(repo())
            .output()
            .expect("vcu plot")
    };
    let ok = plot(&log);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert_eq!(&std::fs::read(&png).expect("png")[..4], b"\x89PNG");
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, "a,b\n1,2\n3,4\n").expect("write");
    let err = plot(&bad);
    assert!(!err.status.success());
    let msg = String::from_utf8_lossy(&err.stderr);
    assert!(msg.contains("bad.csv") && msg.contains("t_s"), "{msg}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--replan`: the receding-horizon planner in the loop (every step from the car's state)
/// drives a clean lap at the thesis's "constant, intermediate" case.
#[test]
fn replanning_every_step_completes_a_clean_lap() {
    let v = simulate(&["--preset", "constant_mid", "--laps", "1", "--replan"]);
    assert_eq!(v["completed_laps"], 1);
    assert_eq!(v["off_track_steps"], 0);
    let e = v["laps"][0]["err_mean_m"].as_f64().expect("E_rr");
    assert!(e < 0.01, "mean E_rr {e} m");
}
