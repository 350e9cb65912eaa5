//! `vcu track-info` as a user runs it: JSON keys and values on the shipped
//! tracks, the table, and a non-zero exit with the error (file and row) on
//! stderr for malformed, missing and invalid files.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn vcu(args: &[&str]) -> Output {
    Command::new(racecars_integration::binary("vcu"))
        .args(args)
        .output()
        .expect("vcu runs")
}

fn tracks() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/tracks"))
}

/// A file in the test scratch directory.
fn scratch(name: &str, text: &str) -> PathBuf {
    let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    std::fs::write(&path, text).expect("write scratch file");
    path
}

fn json_of(out: &Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("not JSON ({e}): {}", String::from_utf8_lossy(&out.stdout)))
}

#[test]
fn json_report_of_the_shipped_tracks() {
    // (file, length from the track crate's figures, direction, warnings?)
    for (file, length, direction, warns) in [
        ("default.csv", 9.2455, "ccw", false),
        ("orca.csv", 17.8482, "ccw", true),
    ] {
        let path = tracks().join(file);
        let out = vcu(&[
            "track-info",
            "--track",
            path.to_str().expect("utf-8"),
            "--json",
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v = json_of(&out);
        for key in [
            "length_m",
            "min_radius_m",
            "direction",
            "valid",
            "width_min_m",
            "width_max_m",
            "points",
            "warnings",
        ] {
            assert!(v.get(key).is_some(), "{file}: no key {key} in {v}");
        }
        // Length to 0.1 mm (printed with 4 decimals in the track README).
        let l = v["length_m"].as_f64().expect("number");
        assert!((l - length).abs() < 1e-4, "{file}: {l}");
        assert_eq!(v["direction"], direction);
        assert_eq!(v["valid"], true);
        assert!(v["points"].as_u64().expect("count") > 300);
        let w_min = v["width_min_m"].as_f64().expect("number");
        let w_max = v["width_max_m"].as_f64().expect("number");
        assert!(
            w_min > 0.35 && w_max < 0.40 && w_min <= w_max,
            "{w_min} {w_max}"
        );
        let r = v["min_radius_m"].as_f64().expect("number");
        assert!(r > 0.15 && r < 0.45, "{r}");
        let warnings = v["warnings"].as_array().expect("list");
        assert_eq!(!warnings.is_empty(), warns, "{file}: {warnings:?}");
        assert!(warnings.iter().all(serde_json::Value::is_string));
    }
}

#[test]
fn table_report_names_the_figures() {
    let path = tracks().join("orca.csv");
    let out = vcu(&["track-info", "--track", path.to_str().expect("utf-8")]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for word in [
        "length",
        "min radius",
        "width",
        "counter-clockwise",
        "valid        yes",
        "touches",
    ] {
        assert!(text.contains(word), "no {word:?} in\n{text}");
    }
}

#[test]
fn malformed_file_exits_non_zero_naming_file_and_line() {
    let text =
        "# x_m,y_m,w_tr_right_m,w_tr_left_m\n0,0,0.2,0.2\n1,0,0.2,0.2\n1,1,zero,0.2\n0,1,0.2,0.2\n";
    let path = scratch("vcu_malformed.csv", text);
    for json in [false, true] {
        let mut args = vec!["track-info", "--track", path.to_str().expect("utf-8")];
        if json {
            args.push("--json");
        }
        let out = vcu(&args);
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("vcu_malformed.csv") && err.contains("line 4"),
            "{err}"
        );
        assert!(out.stdout.is_empty(), "nothing on stdout for a parse error");
    }
}

#[test]
fn missing_file_and_unknown_format_exit_non_zero() {
    let out = vcu(&["track-info", "--track", "/does/not/exist.csv"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/does/not/exist.csv"));
    let out = vcu(&["track-info", "--track", "track.txt", "--json"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown track format"));
    // No --track at all: clap's usage error.
    let out = vcu(&["track-info"]);
    assert!(!out.status.success());
}

#[test]
fn invalid_track_reports_valid_false_and_exits_non_zero() {
    // A figure-eight: the data parses but the corridor crosses itself.
    let mut text = String::from("# x_m,y_m,w_tr_right_m,w_tr_left_m\n");
    for i in 0..120 {
        let t = std::f64::consts::TAU * i as f64 / 120.0;
        text += &format!("{:.6},{:.6},0.1,0.1\n", 2.0 * t.sin(), (2.0 * t).sin());
    }
    let path = scratch("vcu_eight.csv", &text);
    let out = vcu(&[
        "track-info",
        "--track",
        path.to_str().expect("utf-8"),
        "--json",
    ]);
    assert!(!out.status.success());
    let v = json_of(&out);
    assert_eq!(v["valid"], false);
    assert!(
        v["error"]
            .as_str()
            .expect("error text")
            .contains("overlaps")
    );
    assert!(v["length_m"].is_null());
    assert_eq!(v["points"], 120);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("vcu_eight.csv") && err.contains("overlaps"),
        "{err}"
    );
}

/// The peer tracks in tests/data/peers/ with the figures of its README (polyline lengths,
/// shoelace direction). The spline's length exceeds the polyline's by a fraction of a per mille
/// on these (the track crate measures +0.01 to +0.03 %), so 0.1 % is the tolerance.
#[test]
fn json_report_of_the_anchor_tracks() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/data/peers");
    for (file, length, direction) in [
        ("tumftm_Spielberg.csv", 4315.0, "cw"),
        ("tumftm_Norisring.csv", 2296.0, "ccw"),
        ("tumftm_Monza.csv", 5790.0, "cw"),
        ("liniger_orca_1to43.csv", 17.84, "ccw"),
        ("tumftm_gro_berlin_2018.csv", 2327.0, "ccw"),
    ] {
        let path = dir.join(file);
        let out = vcu(&[
            "track-info",
            "--track",
            path.to_str().expect("utf-8"),
            "--json",
        ]);
        assert!(
            out.status.success(),
            "{file}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v = json_of(&out);
        let l = v["length_m"].as_f64().expect("number");
        assert!(
            (l - length).abs() < 1e-3 * length,
            "{file}: length {l} vs {length}"
        );
        assert_eq!(v["direction"], direction, "{file}");
        assert_eq!(v["valid"], true, "{file}");
    }
}
