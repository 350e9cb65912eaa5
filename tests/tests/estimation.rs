//! Issue 14 through the binaries: the VCU's EKF over loopback (recorded, replayed bit for bit,
//! scored against the simulator's truth beside the VPU's own filter), a slow camera in
//! lock-step, and parameter identification on the simulator (`vcu identify run / fit /
//! validate`).

use racecars_integration::{Service, repo_file, write_vcu_config};
use std::path::Path;
use std::time::Duration;

fn temp_dir(name: &str) -> std::path::PathBuf {
    racecars_integration::temp_dir("estimation", name)
}

fn run(args: &[&str], timeout: Duration) -> (bool, String, String) {
    let (status, stdout, err) = Service::start("vcu", args).outcome(timeout);
    (status.success(), stdout, err.join("\n"))
}

fn run_ok(args: &[&str], timeout: Duration) -> String {
    let (ok, out, err) = run(args, timeout);
    assert!(ok, "vcu {args:?} failed:\n{err}");
    out
}

fn json(out: &str) -> serde_json::Value {
    serde_json::from_str(out).unwrap_or_else(|e| panic!("JSON: {e}: {out}"))
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// `vcu run` with the EKF (the default estimator) against the fake VPU with the VPU's
/// measured noise, at 30 frames/s with 20 ms of latency: the car laps, the recording replays
/// bit for bit (the filter re-run from the recorded estimates), and the EKF's yaw rate and
/// v_y against the simulator's truth meet issue 14's goals (0.1 rad/s, 0.01 m/s) and beat the
/// VPU's own filter's.
#[test]
fn the_ekf_over_loopback_replays_bit_identical_and_beats_the_vpu_filter() {
    let dir = temp_dir("loopback");
    let rec = dir.join("run.mcap");
    let truth = dir.join("truth.csv");
    let cfg = write_vcu_config(
        &dir,
        "laps = 2\n[estimator]\nkind = \"ekf\"",
        "127.0.0.1:0",
        "\n[link.sim]\nreply_to_sender = true\n",
    );
    let vcu = Service::start(
        "vcu",
        &["run", "--config", &cfg, "--json", "--record", &s(&rec)],
    );
    let addr = vcu.listening_addr().to_string();
    let sim_cfg = s(&repo_file("configs/sim/fake_vpu_30fps.toml"));
    let sim = racecars_integration::start_fake_vpu(
        &addr,
        &[
            "--duration",
            "120",
            "--config",
            &sim_cfg,
            "--log",
            &s(&truth),
        ],
    );
    let _ = sim.listening_addr();
    let report = json(&vcu.finish(Duration::from_secs(120)));
    sim.terminate();
    let sim_report = json(&sim.finish(Duration::from_secs(10)));
    assert_eq!(report["completed_laps"], 2, "{report}");
    assert_eq!(sim_report["off_track_steps"], 0, "{sim_report}");
    let rp = json(&run_ok(
        &["replay", &s(&rec), "--json"],
        Duration::from_secs(120),
    ));
    assert_eq!(rp["identical"], report["recording"]["records"], "{rp}");
    let est = json(&run_ok(
        &["estimates", &s(&rec), "--truth", &s(&truth), "--json"],
        Duration::from_secs(60),
    ));
    let (vpu, ekf) = (&est["vpu"], &est["ekf"]);
    let f = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    assert!(f(ekf, "frames") > 100.0, "{est}");
    // The truth is logged at 30 Hz here, so its interpolation adds to both filters' errors:
    // the goals must hold all the same.
    assert!(f(ekf, "yaw_rate_radps") <= 0.1, "{est}");
    assert!(f(ekf, "vy_mps") <= 0.01, "{est}");
    assert!(
        f(ekf, "yaw_rate_radps") < 0.5 * f(vpu, "yaw_rate_radps"),
        "{est}"
    );
    assert_eq!(est["not_fused"], 0, "{est}");
}

/// The in-process loop with the EKF on the fake VPU at 30 frames/s and 20 ms: `race` laps
/// with no step off the track.
#[test]
fn a_30_fps_camera_with_20_ms_latency_laps_race_clean_with_the_ekf() {
    let r = json(&run_ok(
        &[
            "simulate",
            "--preset",
            "race",
            "--laps",
            "3",
            "--estimates",
            "--estimator",
            "ekf",
            "--sim-config",
            "configs/sim/fake_vpu_30fps.toml",
            "--json",
        ],
        Duration::from_secs(300),
    ));
    assert_eq!(r["completed_laps"], 3, "{r}");
    assert_eq!(r["off_track_steps"], 0, "{r}");
    let (ok, _, err) = run(
        &["simulate", "--estimator", "ekf", "--laps", "1"],
        Duration::from_secs(60),
    );
    assert!(!ok && err.contains("--estimates"), "{err}");
}

/// Identification on the simulator: the experiments keep the car on the track, the
/// drivetrain is recovered (C_m1 within 5 %, issue 14's goal), a noise-free run recovers the
/// tyres within the goals (the method is right; with the VPU's noise the ORCA car's data does not
/// reach the tyres' saturation, and the fit says so), the fitted file loads and validates.
#[test]
fn identification_on_the_simulator() {
    let dir = temp_dir("identify");
    let noisy = dir.join("noisy");
    let out = json(&run_ok(
        &["identify", "run", "--sim", "--out", &s(&noisy), "--json"],
        Duration::from_secs(600),
    ));
    let runs = out["runs"].as_array().expect("runs");
    assert_eq!(runs.len(), 4, "{out}");
    for r in runs {
        assert_eq!(
            r["off_track_steps"], 0,
            "the experiment left the track: {r}"
        );
        assert!(r["samples"].as_u64().unwrap_or(0) > 1000, "{r}");
    }
    let logs: Vec<String> = runs
        .iter()
        .map(|r| r["csv"].as_str().expect("csv").to_string())
        .collect();
    let fitted = dir.join("fitted.toml");
    let mut args = vec!["identify", "fit"];
    args.extend(logs.iter().map(String::as_str));
    let fit_args = [
        "--compare",
        "configs/cars/orca.toml",
        "--out",
        &s(&fitted),
        "--json",
    ];
    args.extend(fit_args);
    let fit = json(&run_ok(&args, Duration::from_secs(120)));
    let value = |f: &serde_json::Value, k: &str| {
        f["values"]
            .as_array()
            .and_then(|v| v.iter().find(|x| x["key"] == k))
            .cloned()
            .unwrap_or_else(|| panic!("no {k}: {f}"))
    };
    let cm1 = value(&fit, "drivetrain.cm1");
    assert!(
        cm1["rel_error"].as_f64().expect("error").abs() < 0.05,
        "{cm1}"
    );
    assert!(cm1["ci95"].as_f64().expect("ci") > 0.0, "{cm1}");
    let warnings = fit["warnings"].to_string();
    assert!(
        warnings.contains("rear axle"),
        "the unsaturated rear is reported: {warnings}"
    );
    assert!(fitted.exists());
    // The fitted car laps with the true one simulated, and the open-loop comparison runs.
    let v = json(&run_ok(
        &[
            "identify",
            "validate",
            "--car",
            &s(&fitted),
            "--log",
            &logs[0],
            "--true-car",
            "configs/cars/orca.toml",
            "--laps",
            "2",
            "--json",
        ],
        Duration::from_secs(300),
    ));
    assert!(v["windows"].as_u64().unwrap_or(0) > 50, "{v}");
    assert!(
        v["position_rms_m"].as_f64().expect("rms").is_finite(),
        "{v}"
    );
    assert!(v["lap_fitted_s"].as_f64().expect("lap") > 0.0, "{v}");

    // Noise free: the tyres within issue 14's goals, D within 5 % and B, C within 10 %
    // (measured: D 1.1 %, B and C 4.9 % at worst).
    let clean_cfg = dir.join("clean.toml");
    std::fs::write(&clean_cfg, "[fake_vpu]\nrate_hz = 100.0\nlatency_s = 0.0\n").expect("write");
    let clean = dir.join("clean");
    let out = json(&run_ok(
        &[
            "identify",
            "run",
            "--sim",
            "--sim-config",
            &s(&clean_cfg),
            "--out",
            &s(&clean),
            "--json",
        ],
        Duration::from_secs(600),
    ));
    let mut args = vec!["identify".to_string(), "fit".to_string()];
    for r in out["runs"].as_array().expect("runs") {
        args.push(r["csv"].as_str().expect("csv").to_string());
    }
    args.extend(
        ["--compare", "configs/cars/orca.toml", "--json"]
            .iter()
            .map(|a| a.to_string()),
    );
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let fit = json(&run_ok(&refs, Duration::from_secs(120)));
    for (k, goal) in [
        ("tyres.bf", 0.10),
        ("tyres.cf", 0.10),
        ("tyres.df", 0.05),
        ("tyres.br", 0.10),
        ("tyres.cr", 0.10),
        ("tyres.dr", 0.05),
    ] {
        let v = value(&fit, k);
        assert!(
            v["rel_error"].as_f64().expect("error").abs() < goal,
            "{k}: {v}"
        );
    }
}

/// `vcu identify run` on "the real car": the service path (`vcu run` with the experiment's
/// driver, over UDP) against the simulator as a fake VPU in real time, the longitudinal
/// experiment (its schedule, about 50 s): the run ends with its schedule, the car stays on the
/// track, and the log it writes fits C_m1 with the truth inside the fit's interval.
#[test]
fn identification_runs_through_the_service_on_a_live_car() {
    let dir = temp_dir("live");
    let cfg = write_vcu_config(
        &dir,
        "",
        "127.0.0.1:0",
        "\n[link.sim]\nreply_to_sender = true\n",
    );
    let out = dir.join("logs");
    let id = Service::start(
        "vcu",
        &[
            "identify",
            "run",
            "--config",
            &cfg,
            "--kind",
            "longitudinal",
            "--out",
            &s(&out),
            "--json",
        ],
    );
    // The service prints where it listens; the simulator sends there.
    let addr = id.listening_addr().to_string();
    let sim_cfg = s(&repo_file("configs/sim/vpu_measured.toml"));
    let sim =
        racecars_integration::start_fake_vpu(&addr, &["--duration", "120", "--config", &sim_cfg]);
    let _ = sim.listening_addr();
    let report = json(&id.finish(Duration::from_secs(150)));
    sim.terminate();
    let sim_report = json(&sim.finish(Duration::from_secs(10)));
    assert_eq!(sim_report["off_track_steps"], 0, "{sim_report}");
    let runs = report["runs"].as_array().expect("runs");
    assert_eq!(runs.len(), 1, "{report}");
    let csv = runs[0]["csv"].as_str().expect("csv").to_string();
    assert!(runs[0]["samples"].as_u64().unwrap_or(0) > 2000, "{report}");
    let fit = json(&run_ok(
        &[
            "identify",
            "fit",
            &csv,
            "--compare",
            "configs/cars/orca.toml",
            "--json",
        ],
        Duration::from_secs(60),
    ));
    let cm1 = fit["values"]
        .as_array()
        .and_then(|v| v.iter().find(|x| x["key"] == "drivetrain.cm1"))
        .cloned()
        .expect("cm1");
    // In real time the commands' and the frames' timing jitters (more on a loaded machine),
    // so this path is held to the fit's own word rather than to the lock-step goal: the true
    // C_m1 inside the reported 95 % interval, and the interval within 25 % of the value
    // (measured: -5.1 % with an interval of 16 % while the whole suite ran; within 5 % alone).
    let (v, ci) = (
        cm1["value"].as_f64().expect("value"),
        cm1["ci95"].as_f64().expect("ci"),
    );
    assert!((v - 0.287).abs() <= ci && ci < 0.25 * v, "{cm1}");
}

#[test]
fn identification_inputs_are_checked_by_file_and_line() {
    let dir = temp_dir("bad");
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, "t,x\n1,2\n").expect("write");
    let (ok, _, err) = run(&["identify", "fit", &s(&bad)], Duration::from_secs(30));
    assert!(!ok && err.contains("bad.csv:1"), "{err}");
    let short = dir.join("short.csv");
    let mut text = String::from("t_s,x_m,y_m,yaw_rad,steering_cmd_rad,duty_cmd\n");
    for k in 0..30 {
        text.push_str(&format!("{},0,0,0,0,0\n", k as f64 * 0.01));
    }
    text.push_str("0.1,0,nan,0,0,0\n");
    std::fs::write(&short, text).expect("write");
    let (ok, _, err) = run(&["identify", "fit", &s(&short)], Duration::from_secs(30));
    assert!(!ok && err.contains("short.csv:32"), "{err}");
    let (ok, _, err) = run(
        &["identify", "run", "--out", &s(&dir)],
        Duration::from_secs(30),
    );
    assert!(!ok && err.contains("--config"), "{err}");
}
