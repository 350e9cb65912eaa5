//! `vcu plan` as a user runs it: the JSON keys, the raceline CSV, and errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn vcu(args: &[&str]) -> Output {
    Command::new(racecars_integration::binary("vcu"))
        .args(args)
        .output()
        .expect("vcu runs")
}

/// IPOPT's lap time for a track and car of `tests/data/mintime/ipopt_reference.json`.
fn ipopt_reference(track: &str, car: &str) -> f64 {
    let p =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/data/mintime/ipopt_reference.json");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).expect("the reference")).expect("JSON");
    v["cases"]
        .as_array()
        .expect("cases")
        .iter()
        .find(|c| c["track"] == track && c["car"] == car)
        .and_then(|c| c["ipopt_lap_s"].as_f64())
        .unwrap_or_else(|| panic!("no reference for {track} with {car}"))
}

fn configs() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../configs"))
}

fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

#[test]
fn plan_prints_json_and_writes_the_raceline() {
    let track = configs().join("tracks/default.csv");
    let car = configs().join("cars/orca.toml");
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("raceline.csv");
    let o = vcu(&[
        "plan",
        "--track",
        path(&track),
        "--car",
        path(&car),
        "--lambda",
        "0.5",
        "--out",
        path(&out),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    for key in [
        "length_m",
        "lap_time_s",
        "max_kappa_radpm",
        "solve_ms",
        "lambda",
    ] {
        assert!(
            v[key].as_f64().is_some_and(f64::is_finite),
            "{key}: {}",
            v[key]
        );
    }
    assert_eq!(v["lambda"].as_f64(), Some(0.5));
    let text = std::fs::read_to_string(&out).expect("raceline written");
    let mut lines = text.lines().filter(|l| !l.is_empty());
    let comments: Vec<&str> = lines.by_ref().take(3).collect();
    assert!(comments[1].contains("x axis"), "{}", comments[1]);
    assert_eq!(
        comments[2],
        "# s_m,x_m,y_m,psi_rad,kappa_radpm,vx_mps,ax_mps2"
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|f| f.parse().expect("number")).collect())
        .collect();
    assert_eq!(rows.len() as u64, v["points"].as_u64().expect("points"));
    assert!(rows.iter().all(|r| r.len() == 7));
    // s_m runs along the raceline from 0; the last row is one segment short of the length.
    assert_eq!(rows[0][0], 0.0);
    let length = v["length_m"].as_f64().expect("length");
    assert!(rows.last().expect("rows")[0] < length);
}

#[test]
fn plan_errors_exit_non_zero_with_the_reason() {
    let track = configs().join("tracks/default.csv");
    let car = configs().join("cars/orca.toml");
    let o = vcu(&[
        "plan",
        "--track",
        path(&track),
        "--car",
        path(&car),
        "--lambda",
        "x",
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--lambda"));
    let o = vcu(&["plan", "--track", "/nonexistent.csv", "--car", path(&car)]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent.csv"));
    // A car as wide as the track: the corridor leaves no room.
    let wide = Path::new(env!("CARGO_TARGET_TMPDIR")).join("wide_car.toml");
    let text = std::fs::read_to_string(&car)
        .expect("car file")
        .replace("width_m = 0.03", "width_m = 0.5");
    std::fs::write(&wide, text).expect("write");
    let o = vcu(&["plan", "--track", path(&track), "--car", path(&wide)]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("no room"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// `vcu plan --method min-time`: the JSON keys the issue names, the optimum's nodes for `vcu
/// plot --optimum`, a warm start from them, and the options that only apply to it.
#[test]
fn min_time_plan_reports_nodes_and_warm_starts() {
    let track = configs().join("tracks/default.csv");
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"));
    let nodes = dir.join("min_time_nodes.csv");
    let o = vcu(&[
        "plan",
        "--track",
        path(&track),
        "--car",
        path(&configs().join("cars/thesis.toml")),
        "--method",
        "min-time",
        "--nodes-out",
        path(&nodes),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON only on stdout");
    assert_eq!(v["method"], "min-time");
    for key in ["iterations", "solve_s", "lap_time_s", "max_sideslip_rad"] {
        assert!(v[key].as_f64().is_some(), "no {key}: {v}");
    }
    assert_eq!(v["min_time"]["converged"], true, "{v}");
    // The thesis car's optimum on the default track against IPOPT's on the same problem
    // (tests/data/mintime: 5 digits). 2e-4 relative: the reference's rounding is 2e-6, and
    // the SQP stops once the lap is stable to 1e-6 s over 3 iterations; the goal is 0.5 %.
    let lap = v["lap_time_s"].as_f64().unwrap();
    let want = ipopt_reference("configs/tracks/default.csv", "configs/cars/thesis.toml");
    assert!(
        ((lap - want) / want).abs() <= 2e-4,
        "racecars {lap} s, IPOPT {want} s"
    );
    // Re-simulated in time, the optimum's inputs keep each interval within 0.1 mm.
    assert!(
        v["min_time"]["resimulation"]["interval_max_m"]
            .as_f64()
            .unwrap()
            < 1e-4
    );
    let text = std::fs::read_to_string(&nodes).expect("nodes");
    assert_eq!(
        text.lines().filter(|l| !l.starts_with('#')).count(),
        232,
        "header + 231 nodes"
    );
    // The ORCA car from the thesis car's optimum.
    let o = vcu(&[
        "plan",
        "--track",
        path(&track),
        "--car",
        path(&configs().join("cars/orca.toml")),
        "--method",
        "min-time",
        "--warm-start",
        path(&nodes),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let w: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    assert_eq!(w["min_time"]["warm_start"], path(&nodes));
    // Warm from another car's optimum the SQP ends at the same optimum as IPOPT's, within
    // 1e-3 relative (a warm start's stop test sees a different iterate history).
    let lap = w["lap_time_s"].as_f64().unwrap();
    let want = ipopt_reference("configs/tracks/default.csv", "configs/cars/orca.toml");
    assert!(
        ((lap - want) / want).abs() <= 1e-3,
        "racecars {lap} s, IPOPT {want} s"
    );
    // The plot of the optimum.
    let png = dir.join("min_time.png");
    let o = vcu(&[
        "plot",
        "--optimum",
        path(&nodes),
        "--track",
        path(&track),
        "--out",
        path(&png),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::metadata(&png).expect("png").len() > 10_000);
    // Options of the min-time method alone are refused with the quasi-steady one, and a file
    // that is not an optimum is named.
    let o = vcu(&[
        "plan",
        "--track",
        path(&track),
        "--car",
        path(&configs().join("cars/orca.toml")),
        "--nodes-out",
        path(&nodes),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--method min-time"));
    let bad = dir.join("not_nodes.csv");
    std::fs::write(&bad, "a,b\n1,2\n").unwrap();
    let o = vcu(&[
        "plan",
        "--track",
        path(&track),
        "--car",
        path(&configs().join("cars/orca.toml")),
        "--method",
        "min-time",
        "--warm-start",
        path(&bad),
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("not_nodes.csv:1") && e.contains("header"), "{e}");
}

/// `vcu bench min-time --json`: a row per car and start with the solve time's median and
/// maximum (no timing is asserted: speed is the benchmark's to report, not a test's).
#[test]
fn bench_min_time_reports_rows() {
    let o = Command::new(racecars_integration::binary("vcu"))
        .args([
            "bench",
            "min-time",
            "--runs",
            "1",
            "--cars",
            "configs/cars/thesis.toml",
            "--json",
        ])
        .current_dir(configs().join(".."))
        .output()
        .expect("vcu runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON only on stdout");
    let rows = v["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 1);
    assert_eq!(rows[0]["start"], "cold");
    assert_eq!(rows[0]["converged"], true);
    assert!(rows[0]["median_s"].as_f64().unwrap() > 0.0);
    assert_eq!(v["intervals"], 231);
}
