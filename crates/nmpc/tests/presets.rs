//! The shipped presets load with the thesis's values, and bad files are refused with the
//! file and the key named.

use racecars_closed_loop::configs;
use racecars_nmpc::{
    ActuatorReference, ConfigError, KinematicNmpc, Preset, SlipNmpc, SpeedProfile,
};

#[test]
fn every_shipped_preset_loads_and_builds_for_both_cars() {
    let dir = configs().join("controllers");
    let mut names = Vec::new();
    for entry in std::fs::read_dir(&dir).expect("configs/controllers") {
        let path = entry.expect("entry").path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        let p = Preset::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            Some(p.name.as_str()),
            path.file_stem().and_then(|s| s.to_str()),
            "name matches the file"
        );
        for car in [
            racecars_model::CarParams::thesis(),
            racecars_model::CarParams::orca(),
        ] {
            SlipNmpc::new(&car, &p).unwrap_or_else(|e| panic!("{e}"));
            KinematicNmpc::new(&car, &p).unwrap_or_else(|e| panic!("{e}"));
        }
        names.push(p.name.clone());
    }
    names.sort();
    assert_eq!(
        names,
        [
            "best_lap",
            "constant_high",
            "constant_low",
            "constant_mid",
            "constant_short",
            "min_time",
            "optimal_low",
            "optimal_mid",
            "race"
        ]
    );
    let p = Preset::from_file(dir.join("min_time.toml")).unwrap();
    assert_eq!(p.speed, SpeedProfile::MinTime);
}

#[test]
fn presets_carry_the_thesis_tables() {
    let load =
        |n: &str| Preset::from_file(configs().join(format!("controllers/{n}.toml"))).unwrap();
    // Table 4.14 (constant, low) and 4.13: N = 40, 0.5 m/s.
    let p = load("constant_low");
    assert_eq!(p.horizon, 40);
    assert_eq!(p.sample_time_s, 0.01);
    assert_eq!(p.q, [9.0, 9.0, 1e-5, 4.0, 1e-6, 1e-5, 0.15, 1e-3]);
    assert_eq!(p.r, [1e-5, 1e-4]);
    assert_eq!(p.speed, SpeedProfile::Constant { target_mps: 0.5 });
    // Table 4.7 (optimal, intermediate): Q_vx = 0.4e-2, R_dD = 1e-6, N = 20.
    let p = load("optimal_mid");
    assert_eq!(p.horizon, 20);
    assert_eq!(p.q[1], 9.2);
    assert_eq!(p.q[3], 0.4e-2);
    assert_eq!(p.r, [1e-5, 1e-6]);
    assert_eq!(
        p.speed,
        SpeedProfile::Optimal {
            limit_mps: Some(1.45)
        }
    );
    // Table 4.22 (constant, high): R_d delta = 8e-3.
    let p = load("constant_high");
    assert_eq!(p.r, [8e-3, 1e-5]);
    assert_eq!(p.q[0], 14.0);
    // race: the car's own limit.
    let p = load("race");
    assert_eq!(p.speed, SpeedProfile::Optimal { limit_mps: None });
    assert_eq!(p.actuator_reference, ActuatorReference::Feedforward);
}

const GOOD: &str = r#"
name = "t"
source = "test"
N = 10
Ts = 0.01
[speed]
profile = "constant"
target_mps = 0.5
[weights]
Q = [1.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.1, 0.0]
R = [1e-3, 1e-3]
W = [1.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.1, 0.0]
"#;

fn err(text: &str) -> ConfigError {
    Preset::from_toml_str(text, "bad.toml").expect_err("must be refused")
}

#[test]
fn bad_files_name_the_file_and_the_key() {
    Preset::from_toml_str(GOOD, "good.toml").expect("the base file is good");
    let cases = [
        (GOOD.replace("N = 10", "N = 0"), "N", 4),
        (GOOD.replace("Ts = 0.01", "Ts = -0.01"), "Ts", 5),
        (
            GOOD.replace("R = [1e-3, 1e-3]", "R = [1e-3, 0.0]"),
            "weights.R",
            11,
        ),
        (
            GOOD.replace("Q = [1.0, 1.0, 0.0,", "Q = [1.0, 0.0,"),
            "weights.Q",
            10,
        ),
        (
            GOOD.replace("profile = \"constant\"", "profile = \"fast\""),
            "speed.profile",
            7,
        ),
        (
            GOOD.replace("target_mps = 0.5\n", ""),
            "speed.target_mps",
            7,
        ),
    ];
    for (text, key, line) in cases {
        match err(&text) {
            ConfigError::Invalid {
                file,
                key: k,
                line: l,
                ..
            } => {
                assert_eq!(file, "bad.toml");
                assert_eq!(k, key);
                assert_eq!(l, Some(line), "line of {key}");
            }
            other => panic!("{key}: {other:?}"),
        }
    }
    // Unknown keys (typos) and syntax errors: parse errors naming the file and the key.
    let e = err(&GOOD.replace("Ts = 0.01", "Ts = 0.01\nhorizon = 3"));
    let msg = e.to_string();
    assert!(
        msg.starts_with("bad.toml:") && msg.contains("horizon"),
        "{msg}"
    );
    let e = err(&GOOD.replace("[weights]", "[weights"));
    assert!(
        matches!(e, ConfigError::Parse { line: Some(_), .. }),
        "{e:?}"
    );
    let e = Preset::from_file("/nonexistent/preset.toml").expect_err("no file");
    assert!(e.to_string().contains("/nonexistent/preset.toml"), "{e}");
}

#[test]
fn presets_built_in_code_are_checked_too() {
    let mut p = Preset::from_toml_str(GOOD, "good.toml").unwrap();
    p.r[1] = -1.0;
    let car = racecars_model::CarParams::orca();
    match SlipNmpc::new(&car, &p) {
        Err(ConfigError::Invalid { key, .. }) => assert_eq!(key, "weights.R"),
        other => panic!("{other:?}"),
    }
}
