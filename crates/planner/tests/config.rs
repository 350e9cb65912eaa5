//! Planner files: the shipped default equals the built-in defaults; errors name the file,
//! the line and the key.

mod common;

use racecars_planner::{ConfigError, Lambda, PlannerConfig, SpeedMode};

#[test]
fn shipped_default_is_the_built_in_default() {
    let path = common::configs().join("planner/default.toml");
    let c = PlannerConfig::from_file(&path).expect("default.toml");
    assert_eq!(c, PlannerConfig::default());
}

#[test]
fn values_parse_and_errors_name_file_line_and_key() {
    let c = PlannerConfig::from_toml_str(
        "[geometry]\nlambda = \"auto\"\n[speed]\nmode = \"limit\"\nv_limit_mps = 2.5\n",
        "x.toml",
    )
    .expect("parses");
    assert_eq!(c.geometry.lambda, Lambda::Auto);
    assert_eq!(c.speed.mode, SpeedMode::Limit);
    assert_eq!(c.speed.v_limit_mps, Some(2.5));
    for (text, line, key) in [
        ("[geometry]\nlambda = 1.5\n", 2, "geometry.lambda"),
        ("[geometry]\n\nspacing_m = -0.1\n", 3, "geometry.spacing_m"),
        ("[horizon]\nsamples = 2\n", 2, "horizon.samples"),
        ("[speed]\nw_v = 0\n", 2, "speed.w_v"),
        ("[geometry]\nsolver = \"banded\"\n", 2, "geometry.solver"),
    ] {
        match PlannerConfig::from_toml_str(text, "cfg.toml") {
            Err(ConfigError::Invalid {
                file,
                line: l,
                key: k,
                ..
            }) => {
                assert_eq!(
                    (file.as_str(), l, k.as_str()),
                    ("cfg.toml", Some(line), key),
                    "{text}"
                );
            }
            other => panic!("{text}: expected Invalid, got {other:?}"),
        }
    }
    // An unknown key (a typo) is a parse error naming it.
    let e = PlannerConfig::from_toml_str("[speed]\nw_dV = 1.0\n", "cfg.toml").unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("cfg.toml") && msg.contains("w_dV"), "{msg}");
    let e = PlannerConfig::from_file("/nonexistent/planner.toml").unwrap_err();
    assert!(e.to_string().contains("/nonexistent/planner.toml"));
}
