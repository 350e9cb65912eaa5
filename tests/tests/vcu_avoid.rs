//! Obstacle avoidance end to end in `vcu simulate` (lock-step, noise-free plant): the thesis's
//! scenes under configs/obstacles/ pass without contact and without a plant step off the track,
//! a blocked corridor stops the car before it with D = 0 and the car drives on once it is
//! cleared, and without avoidance the same scene ends in a collision (so the checks can fail).

use std::path::PathBuf;
use std::process::Command;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A fresh temporary folder for one test.
fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("racecars-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn vcu(args: &[&str]) -> std::process::Output {
    Command::new(racecars_integration::binary("vcu"))
        .args(args)
        .current_dir(repo())
        .output()
        .expect("run vcu")
}

fn simulate(args: &[&str]) -> serde_json::Value {
    let mut all = vec!["simulate"];
    all.extend_from_slice(args);
    all.push("--json");
    let out = vcu(&all);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON report")
}

/// Asserts a clean run: the laps, no contact, no plant step off the track, room kept.
fn assert_clean(v: &serde_json::Value, laps: u64, what: &str) {
    assert_eq!(v["completed_laps"], laps, "{what}: {v}");
    assert_eq!(v["collisions"], 0, "{what}: {v}");
    assert_eq!(v["off_track_steps"], 0, "{what}: {v}");
    let gap = v["min_gap_m"].as_f64().expect("min_gap_m");
    assert!(gap > 0.0, "{what}: bodies touched ({gap} m)");
    assert!(
        v["avoidance_steps"].as_u64().expect("avoidance_steps") > 0,
        "{what}: avoidance never acted"
    );
    assert_eq!(v["avoidance"]["plan_failures"], 0, "{what}: {v}");
}

#[test]
fn figure_5_2_both_obstacles_passed() {
    for preset in ["constant_low", "constant_mid"] {
        let v = simulate(&[
            "--preset",
            preset,
            "--laps",
            "1",
            "--obstacles",
            "configs/obstacles/figure_5_2.toml",
        ]);
        assert_clean(&v, 1, preset);
    }
}

#[test]
fn without_avoidance_the_same_scene_collides() {
    let v = simulate(&[
        "--preset",
        "constant_mid",
        "--laps",
        "1",
        "--obstacles",
        "configs/obstacles/race.toml",
        "--no-avoid",
        "--max-time",
        "12",
    ]);
    assert!(v["collisions"].as_u64().expect("collisions") > 0, "{v}");
    assert_eq!(v["min_gap_m"], 0.0);
    assert!(v["avoidance"].is_null());
}

#[test]
fn moving_obstacles_with_and_against_the_car() {
    for scene in ["moving_with", "moving_against"] {
        let v = simulate(&[
            "--preset",
            "constant_mid",
            "--laps",
            "2",
            "--obstacles",
            &format!("configs/obstacles/{scene}.toml"),
        ]);
        assert_clean(&v, 2, scene);
    }
}

/// The car on the racing line at 60 % pace is overtaken, not followed: stuck behind it, a lap
/// would take 1 / 0.6 of the plan's (28 s at 0.5 m/s); overtaking, about the plan's.
#[test]
fn the_racing_line_car_is_overtaken() {
    let v = simulate(&[
        "--preset",
        "constant_mid",
        "--speed",
        "0.5",
        "--planner",
        "configs/planner/race.toml",
        "--laps",
        "2",
        "--obstacles",
        "configs/obstacles/overtake.toml",
    ]);
    assert_clean(&v, 2, "overtake");
    assert_laps_below(&v, 0, 1.15);
}

/// Laps from `first` on take less than `factor` times the plan's lap (following the car at
/// 60 % pace would take 1 / 0.6 = 1.67 times).
fn assert_laps_below(v: &serde_json::Value, first: usize, factor: f64) {
    let plan = v["plan_lap_s"].as_f64().expect("plan lap");
    for lap in &v["laps"].as_array().expect("laps")[first..] {
        let t = lap["time_s"].as_f64().expect("time");
        assert!(
            t < factor * plan,
            "lap {t} s against the plan's {plan} s: followed, not overtaken"
        );
    }
}

/// At `race` too (ORCA car): passed within the track, and the flying laps far below the 1 / 0.6
/// of the plan's lap that following it would take (the car ahead laps at 60 % pace).
#[test]
fn the_racing_line_car_is_overtaken_at_race() {
    let v = race_scene("overtake", 3);
    assert_clean(&v, 3, "overtake at race");
    assert_laps_below(&v, 1, 1.2);
}

/// Parked cars 5 cm beside the centre line (one in the chicane, where the racing line runs
/// between it and the inner border) at `race`: passed every lap without contact.
#[test]
fn parked_cars_near_the_centre_line_at_race() {
    let v = race_scene("parked_near_centre", 3);
    assert_clean(&v, 3, "parked_near_centre at race");
}

/// `laps` laps at `race` (ORCA car) in `configs/obstacles/<scene>.toml`.
fn race_scene(scene: &str, laps: u32) -> serde_json::Value {
    simulate(&[
        "--preset",
        "race",
        "--laps",
        &laps.to_string(),
        "--obstacles",
        &format!("configs/obstacles/{scene}.toml"),
    ])
}

#[test]
fn a_blocked_corridor_stops_the_car_until_it_clears() {
    let dir = temp_dir("blocked");
    let trace = dir.join("trace.csv");
    let v = simulate(&[
        "--preset",
        "constant_mid",
        "--laps",
        "1",
        "--obstacles",
        "configs/obstacles/blocked.toml",
        "--trace",
        trace.to_str().expect("utf-8"),
    ]);
    let text = std::fs::read_to_string(&trace).expect("trace");
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(v["collisions"], 0, "{v}");
    assert_eq!(v["off_track_steps"], 0, "{v}");
    // The lap completes: the car drove on after the cars were taken away at 8 s.
    assert_eq!(v["completed_laps"], 1, "{v}");
    assert!(
        v["avoidance"]["stop_steps"].as_u64().expect("stop_steps") > 100,
        "{v}"
    );
    // The trace: columns t_s, x_m, ..., duty_cycle (12th), ..., avoid_stop (last).
    let header: Vec<&str> = text.lines().next().expect("header").split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).expect(n);
    let (ct, cx, cv, cd, cs) = (
        col("t_s"),
        col("x_m"),
        col("vx_mps"),
        col("duty_cycle"),
        col("avoid_stop"),
    );
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|f| f.parse().expect("number")).collect())
        .collect();
    // The boxes' rear is at 2.0 - 0.05 = 1.95 m on the straight (x = s); the ORCA car is
    // 0.06 m long: before 8 s its nose stays at least 1 cm short of them (its centre below
    // 1.91 m), and it comes to rest (below 2 cm/s) with D = 0.
    let mut rested = false;
    for r in rows.iter().filter(|r| r[ct] < 8.0) {
        assert!(r[cx] < 1.91, "t = {}: x = {}", r[ct], r[cx]);
        if r[cs] == 1.0 {
            assert_eq!(r[cd], 0.0, "t = {}: stopping with D = {}", r[ct], r[cd]);
        }
        rested |= r[cv].abs() < 0.02 && r[ct] > 3.0;
    }
    assert!(rested, "the car never came to rest before the blockage");
    // After 8 s it drives past where the cars stood.
    assert!(
        rows.iter().any(|r| r[ct] > 8.0 && r[cx] > 2.2),
        "the car did not drive on"
    );
}

#[test]
fn bad_scene_files_name_the_file_and_key() {
    let dir = temp_dir("scene");
    let bad = dir.join("bad_scene.toml");
    std::fs::write(&bad, "[[obstacles]]\ns_m = 1.0\nwidth_m = -0.05\n").expect("write");
    let out = vcu(&[
        "simulate",
        "--laps",
        "1",
        "--obstacles",
        bad.to_str().expect("utf-8"),
    ]);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!out.status.success());
    assert!(
        err.contains("bad_scene.toml") && err.contains("obstacles[0].width_m"),
        "{err}"
    );
    std::fs::write(&bad, "[[obstacles]]\ns_m = 1.0\nspeed = 1\n").expect("write");
    let out = vcu(&[
        "simulate",
        "--laps",
        "1",
        "--obstacles",
        bad.to_str().expect("utf-8"),
    ]);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(!out.status.success());
    assert!(
        err.contains("bad_scene.toml") && err.contains("speed"),
        "unknown key named: {err}"
    );
    let out = vcu(&[
        "simulate",
        "--avoid-config",
        "configs/nope.toml",
        "--obstacles",
        "configs/obstacles/race.toml",
    ]);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(
        !out.status.success() && err.contains("configs/nope.toml"),
        "{err}"
    );
}

/// `vcu simulate --grid-out` writes the grid of the first step with an obstacle on it, and
/// `vcu plot --grid` draws it (Figures 5.3-5.6) with the obstacles along the driven path.
#[test]
fn the_grid_of_a_step_is_written_and_drawn() {
    let dir = temp_dir("grid");
    let (trace, grid, png) = (dir.join("t.csv"), dir.join("g.json"), dir.join("g.png"));
    let v = simulate(&[
        "--preset",
        "constant_mid",
        "--laps",
        "1",
        "--obstacles",
        "configs/obstacles/figure_5_2.toml",
        "--trace",
        trace.to_str().expect("utf-8"),
        "--grid-out",
        grid.to_str().expect("utf-8"),
    ]);
    assert_eq!(v["collisions"], 0);
    let g: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&grid).expect("grid file")).expect("JSON");
    // The default grid: 40 lines of 14 nodes, some occupied, a path through all 40 lines.
    let nodes = g["nodes"].as_array().expect("nodes");
    assert_eq!(nodes.len(), 40 * 14);
    assert!(nodes.iter().any(|n| n[2] == false), "no occupied node");
    assert_eq!(g["path"].as_array().expect("path").len(), 40);
    assert_eq!(g["obstacles"].as_array().expect("obstacles").len(), 2);
    assert!(!g["obstacle_track"].as_array().expect("track").is_empty());
    let out = vcu(&[
        "plot",
        "--trace",
        trace.to_str().expect("utf-8"),
        "--grid",
        grid.to_str().expect("utf-8"),
        "--out",
        png.to_str().expect("utf-8"),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bytes = std::fs::read(&png).expect("png");
    assert_eq!(&bytes[1..4], b"PNG");
    // Not a grid file: an error that names it.
    let out = vcu(&[
        "plot",
        "--trace",
        trace.to_str().expect("utf-8"),
        "--grid",
        trace.to_str().expect("utf-8"),
        "--out",
        png.to_str().expect("utf-8"),
    ]);
    let _ = std::fs::remove_dir_all(&dir);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!out.status.success() && err.contains("t.csv"), "{err}");
}

/// Tracks nothing was tuned on (`tests/data/tracks/`: the default track driven clockwise,
/// hairpins both ways, sweepers both ways) at constant_mid (1.0 m/s); the scenes' cars keep
/// their arc lengths and offsets, so they stand elsewhere on each.
#[test]
fn scenes_on_tracks_never_tuned_on() {
    for track in ["default_clockwise", "hairpins", "sweepers_cw"] {
        for scene in ["figure_5_2", "moving_against"] {
            let v = simulate(&[
                "--track",
                &format!("tests/data/tracks/{track}.csv"),
                "--preset",
                "constant_mid",
                "--laps",
                "1",
                "--obstacles",
                &format!("configs/obstacles/{scene}.toml"),
            ]);
            assert_clean(&v, 1, &format!("{scene} on {track}"));
        }
    }
}
