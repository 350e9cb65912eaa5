//! `vcu plan` as a user runs it: the JSON keys, the raceline CSV, and errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn vcu(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vcu"))
        .args(args)
        .output()
        .expect("vcu runs")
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
