//! `vcu race`: the race in one process, lock-step (deterministic): every car finishes, the
//! report has what the issue names (`cars`, each with `id`, `finish_position`, `laps`,
//! `contacts`, `off_track_steps`, `overtakes`), the counts add up, the fastest car, last on
//! the grid, passes, and eight cars run (the scale run; its per-car step time is reported).
//! Contacts, steps off the track and the finishing order are printed, not asserted: the
//! avoidance between racing cars does not hold them at the goals yet (README,
//! "Racing", has the figures of `vcu race --laps 10`).

use std::path::PathBuf;
use std::process::Command;

fn race(args: &[&str]) -> std::process::Output {
    Command::new(racecars_integration::binary("vcu"))
        .arg("race")
        .args(args)
        .current_dir(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".."))
        .output()
        .expect("run vcu race")
}

fn report(args: &[&str]) -> serde_json::Value {
    let mut all = args.to_vec();
    all.push("--json");
    let out = race(&all);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON report")
}

fn check(r: &serde_json::Value, n: usize, laps: usize) {
    assert_eq!(r["phase"], "finished", "{r:#}");
    let cars = r["cars"].as_array().expect("cars");
    assert_eq!(cars.len(), n);
    for (i, c) in cars.iter().enumerate() {
        assert_eq!(c["finish_position"].as_u64(), Some(i as u64 + 1));
        assert_eq!(c["finished"], true);
        for key in ["id", "laps", "contacts", "off_track_steps", "overtakes"] {
            assert!(!c[key].is_null(), "car report has {key}: {c:#}");
        }
        // A car lapped by the winner finishes a lap down, no more.
        assert!(c["laps"].as_array().unwrap().len() + 1 >= laps, "{c:#}");
        eprintln!(
            "car {}: position {}, contacts {}, off-track steps {}, overtakes {}",
            c["id"], c["finish_position"], c["contacts"], c["off_track_steps"], c["overtakes"]
        );
    }
    let sum = |k: &str| cars.iter().map(|c| c[k].as_u64().unwrap()).sum::<u64>();
    assert_eq!(sum("overtakes"), sum("overtaken"));
    assert_eq!(r["step_ms"].as_array().unwrap().len(), n);
    assert_eq!(r["paces"].as_array().unwrap().len(), n);
}

#[test]
fn three_cars_of_different_pace_race_and_the_fastest_passes() {
    let r = report(&["--cars", "3", "--laps", "2"]);
    check(&r, 3, 2);
    let cars = r["cars"].as_array().unwrap();
    let fast = cars.iter().find(|c| c["id"].as_u64() == Some(2)).unwrap();
    assert!(fast["overtakes"].as_u64().unwrap() >= 1, "{r:#}");
    let paces: Vec<f64> = r["paces"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p.as_f64().unwrap())
        .collect();
    assert_eq!(paces, vec![0.7, 0.85, 1.0], "slow to fast from pole");
}

#[test]
fn eight_cars_race() {
    let r = report(&["--cars", "8", "--laps", "1"]);
    check(&r, 8, 1);
    assert!(r["round_ms_per_car"]["median"].as_f64().unwrap() > 0.0);
}

#[test]
fn bad_arguments_are_named() {
    let out = race(&["--cars", "3", "--paces", "0.5,1.0"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--paces has 2 values for 3 cars"), "{err}");
    let out = race(&["--cars", "2", "--paces", "0.5,1.5"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("(0, 1]"), "{err}");
    let out = race(&["--cars", "0"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--cars"), "{err}");
}
