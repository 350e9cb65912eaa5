//! `vcu bench nmpc --json` as a user runs it (a short run: the figures themselves need a
//! release build and the full run).

use std::path::PathBuf;
use std::process::Command;

fn configs() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../configs"))
}

#[test]
fn bench_nmpc_json_has_a_row_per_model_horizon_and_border_setting() {
    let c = configs();
    let out = Command::new(racecars_integration::binary("vcu"))
        .args([
            "bench",
            "nmpc",
            "--json",
            "--steps",
            "60",
            "--horizons",
            "20,25",
        ])
        .arg("--track")
        .arg(c.join("tracks/default.csv"))
        .arg("--car")
        .arg(c.join("cars/orca.toml"))
        .arg("--preset")
        .arg(c.join("controllers/constant_mid.toml"))
        .output()
        .expect("vcu runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let rows = v["rows"].as_array().expect("rows");
    let keys: Vec<(String, u64, bool)> = rows
        .iter()
        .map(|r| {
            (
                r["model"].as_str().unwrap().to_string(),
                r["N"].as_u64().unwrap(),
                r["borders"].as_bool().unwrap(),
            )
        })
        .collect();
    // Every model and horizon with the track's border rows off, then on.
    let mut want = Vec::new();
    for model in ["slip", "kinematic"] {
        for n in [20, 25] {
            for borders in [false, true] {
                want.push((model.to_string(), n, borders));
            }
        }
    }
    assert_eq!(keys, want);
    for r in rows {
        for key in [
            "median_ms",
            "p99_ms",
            "max_ms",
            "cpu_median_ms",
            "cpu_p99_ms",
        ] {
            let x = r[key].as_f64().unwrap_or(f64::NAN);
            assert!(x.is_finite() && x > 0.0, "{key}: {x}");
        }
        assert!(r["median_ms"].as_f64() <= r["p99_ms"].as_f64());
        assert!(r["p99_ms"].as_f64() <= r["max_ms"].as_f64());
        assert_eq!(r["steps"].as_u64(), Some(60));
        assert_eq!(r["not_solved"].as_u64(), Some(0), "every QP solved");
        assert_eq!(r["off_track_steps"].as_u64(), Some(0));
        // On the centre line at 1 m/s no plan needs to leave the borders.
        assert_eq!(r["border_slack_steps"].as_u64(), Some(0));
    }
}

#[test]
fn bench_nmpc_names_a_missing_file() {
    let out = Command::new(racecars_integration::binary("vcu"))
        .args([
            "bench",
            "nmpc",
            "--preset",
            "/nonexistent/p.toml",
            "--steps",
            "5",
        ])
        .arg("--track")
        .arg(configs().join("tracks/default.csv"))
        .arg("--car")
        .arg(configs().join("cars/orca.toml"))
        .output()
        .expect("vcu runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/p.toml"), "{err}");
}
