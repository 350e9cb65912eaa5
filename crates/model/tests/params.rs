//! Loading car parameter files: the shipped ones load, every kind of bad value is rejected with
//! an error that names the file, the key and the line.

use std::path::PathBuf;

use racecars_model::{
    CarParams, DrivetrainUnits, KinematicInput, KinematicModel, KinematicState, OdeModel,
    ParamError,
};

fn config(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs/cars")
        .join(name)
}

#[test]
fn shipped_files_load() {
    let thesis = CarParams::from_file(config("thesis.toml")).expect("thesis.toml loads");
    let orca = CarParams::from_file(config("orca.toml")).expect("orca.toml loads");
    assert_eq!(thesis, CarParams::thesis());
    assert_eq!(orca, CarParams::orca());

    assert_eq!(thesis.chassis.mass_kg, 0.0467);
    assert_eq!(thesis.drivetrain.units_in_file, DrivetrainUnits::PerMass);
    assert_eq!((thesis.kinematic.c1, thesis.kinematic.c2), (0.5, 17.06));
    assert_eq!(
        (thesis.limits.steering_rad.lo, thesis.limits.steering_rad.hi),
        (-0.4, 0.4)
    );
    assert_eq!(
        (thesis.limits.duty_cycle.lo, thesis.limits.duty_cycle.hi),
        (0.0, 1.0)
    );

    assert_eq!(orca.drivetrain.units_in_file, DrivetrainUnits::Newton);
    assert_eq!(orca.drivetrain.cm1, 0.287);
    assert_eq!(
        (orca.limits.steering_rad.lo, orca.limits.steering_rad.hi),
        (-0.35, 0.35)
    );
    assert_eq!(
        (orca.limits.duty_cycle.lo, orca.limits.duty_cycle.hi),
        (-0.1, 1.0)
    );
    // No [kinematic] table: derived from the geometry.
    let l = orca.chassis.wheelbase_m();
    assert!((orca.kinematic.c1 - orca.chassis.lr_m / l).abs() < 1e-15);
    assert!((orca.kinematic.c2 - 1.0 / l).abs() < 1e-12);
}

/// Table 2.1 is per unit mass: after conversion to forces, the no-slip model's acceleration at
/// rest with D = 1 is Table 2.1's C_m1 = 12.0 m/s^2 again (rolling resistance is 0 at rest),
/// and at 1 m/s straight it is the printed bracket (12 - 2.17) - 0.6 - 0.1 (to 1e-9: the
/// tanh smoothing is 1 - 2e-17 at 1 m/s).
#[test]
fn per_mass_units_give_the_printed_accelerations() {
    let p = CarParams::thesis();
    let m = KinematicModel::new(&p);
    let a0 = m.f(&KinematicState::zeros(), &KinematicInput::from([0.0, 1.0]))[KinematicModel::V];
    assert!((a0 - 12.0).abs() < 1e-12, "{a0}");
    let x = KinematicState::from([0.0, 0.0, 0.0, 1.0]);
    let a1 = m.f(&x, &KinematicInput::from([0.0, 1.0]))[KinematicModel::V];
    assert!((a1 - (12.0 - 2.17 - 0.6 - 0.1)).abs() < 1e-9, "{a1}");
}

/// Replaces the first line of `text` that starts with `key =` by `line` (or removes it).
fn edit(text: &str, key: &str, line: Option<&str>) -> (String, usize) {
    let mut out = Vec::new();
    let mut at = 0;
    for (i, l) in text.lines().enumerate() {
        if at == 0 && l.trim_start().starts_with(&format!("{key} =")) {
            at = i + 1;
            if let Some(r) = line {
                out.push(r.to_owned());
            }
        } else {
            out.push(l.to_owned());
        }
    }
    assert!(at > 0, "no line `{key} =`");
    (out.join("\n"), at)
}

fn invalid(text: &str) -> ParamError {
    CarParams::from_toml_str(text, "configs/cars/bad.toml").expect_err("must be rejected")
}

#[test]
fn every_bad_value_names_its_key_and_line() {
    let base = racecars_model::THESIS_TOML;
    let orca = racecars_model::ORCA_TOML;
    let cases: &[(&str, &str, &str, &str)] = &[
        // (file, key in file, replacement line, dotted key expected in the error)
        (base, "mass_kg", "mass_kg = -1", "chassis.mass_kg"),
        (base, "mass_kg", "mass_kg = 0", "chassis.mass_kg"),
        (
            base,
            "yaw_inertia_kgm2",
            "yaw_inertia_kgm2 = nan",
            "chassis.yaw_inertia_kgm2",
        ),
        (base, "lf_m", "lf_m = inf", "chassis.lf_m"),
        (base, "lr_m", "lr_m = -0.03", "chassis.lr_m"),
        (base, "cm1", "cm1 = -12", "drivetrain.cm1"),
        (base, "cm1", "cm1 = 0.05", "drivetrain.cm1"), // below cr0: the car cannot move
        (base, "cm2", "cm2 = 0", "drivetrain.cm2"),
        (base, "cr0", "cr0 = -inf", "drivetrain.cr0"),
        (base, "cr2", "cr2 = -0.6", "drivetrain.cr2"),
        (base, "bf", "bf = 0", "tyres.bf"),
        (base, "cf", "cf = 2.5", "tyres.cf"),
        (base, "df", "df = -1", "tyres.df"),
        (base, "br", "br = nan", "tyres.br"),
        (base, "cr", "cr = -0.01", "tyres.cr"),
        (base, "dr", "dr = 0", "tyres.dr"),
        (base, "c1", "c1 = 1.5", "kinematic.c1"),
        (base, "c2", "c2 = -17", "kinematic.c2"),
        (
            base,
            "steering_rad",
            "steering_rad = [0.4, -0.4]",
            "limits.steering_rad",
        ),
        (
            base,
            "steering_rad",
            "steering_rad = [0.1, 0.4]",
            "limits.steering_rad",
        ),
        (
            base,
            "steering_rad",
            "steering_rad = [-2.0, 2.0]",
            "limits.steering_rad",
        ),
        (
            base,
            "steering_rad",
            "steering_rad = [-0.4, nan]",
            "limits.steering_rad",
        ),
        (
            base,
            "steering_rad",
            "steering_rad = [-0.4, 0.3, 0.4]",
            "limits.steering_rad",
        ),
        (
            base,
            "steering_rad",
            "steering_rad = [0.4]",
            "limits.steering_rad",
        ),
        (
            base,
            "duty_cycle",
            "duty_cycle = [0.2, 1.0]",
            "limits.duty_cycle",
        ),
        (
            base,
            "duty_cycle",
            "duty_cycle = [0.0, 1.5]",
            "limits.duty_cycle",
        ),
        (
            base,
            "duty_cycle",
            "duty_cycle = [1.0, 0.0]",
            "limits.duty_cycle",
        ),
        (
            base,
            "steering_rate_radps",
            "steering_rate_radps = 0",
            "limits.steering_rate_radps",
        ),
        (
            base,
            "duty_rate_per_s",
            "duty_rate_per_s = -15",
            "limits.duty_rate_per_s",
        ),
        (base, "length_m", "length_m = 0", "body.length_m"),
        (orca, "width_m", "width_m = -0.03", "body.width_m"),
        (orca, "dr", "dr = inf", "tyres.dr"),
    ];
    for &(text, key, line, dotted) in cases {
        let (bad, at) = edit(text, key, Some(line));
        match invalid(&bad) {
            ParamError::Invalid {
                file,
                line: l,
                key: k,
                problem,
            } => {
                assert_eq!(file, "configs/cars/bad.toml");
                assert_eq!(k, dotted, "`{line}`: {problem}");
                assert_eq!(l, Some(at), "`{line}`: reported line");
            }
            e => panic!("`{line}`: expected an invalid-value error, got {e}"),
        }
    }
}

#[test]
fn error_message_reads_file_line_key_problem() {
    let (bad, at) = edit(racecars_model::THESIS_TOML, "df", Some("df = -1"));
    let msg = invalid(&bad).to_string();
    assert_eq!(
        msg,
        format!("configs/cars/bad.toml:{at}: key `tyres.df`: must be > 0, got -1")
    );
}

#[test]
fn low_speed_table_is_optional_and_checked() {
    let extra = "\n[low_speed]\nblend_lo_mps = 0.2\nblend_hi_mps = 0.6\n";
    let p = CarParams::from_toml_str(&format!("{}{extra}", racecars_model::ORCA_TOML), "x")
        .expect("valid");
    assert_eq!(
        (p.low_speed.blend_lo_mps, p.low_speed.blend_hi_mps),
        (0.2, 0.6)
    );
    assert_eq!(
        p.low_speed.rolling_eps_mps,
        racecars_model::LowSpeed::default().rolling_eps_mps
    );

    let bad = format!(
        "{}\n[low_speed]\nblend_lo_mps = 0.2\nblend_hi_mps = 0.1\n",
        racecars_model::ORCA_TOML
    );
    match invalid(&bad) {
        ParamError::Invalid { key, line, .. } => {
            assert_eq!(key, "low_speed.blend_hi_mps");
            assert_eq!(line, Some(bad.lines().count()));
        }
        e => panic!("{e}"),
    }
    let bad = format!(
        "{}\n[low_speed]\nkinematic_tau_s = 0\n",
        racecars_model::ORCA_TOML
    );
    assert!(
        matches!(invalid(&bad), ParamError::Invalid { key, .. } if key == "low_speed.kinematic_tau_s")
    );
}

/// Unknown keys (typos), missing keys, wrong types, bad enum values and syntax errors are
/// parse errors that carry the line and the parser's message naming the key.
#[test]
fn parse_errors_name_the_line_and_key() {
    let base = racecars_model::THESIS_TOML;
    // (modified text, first and last line accepted, text expected in the message)
    let mut cases: Vec<(String, usize, usize, &str)> = Vec::new();

    let (t, at) = edit(base, "df", Some("dff = 5.003"));
    cases.push((t, at, at, "dff"));
    let (t, at) = edit(base, "mass_kg", Some("mass_kg = \"heavy\""));
    cases.push((t, at, at, "invalid type"));
    let (t, at) = edit(base, "units", Some("units = \"furlongs\""));
    cases.push((t, at, at, "furlongs"));
    let (t, at) = edit(base, "cr2", Some("cr2 = = 0.6"));
    cases.push((t, at, at, ""));
    // An unclosed array is noticed where the next token should have been a comma.
    let (t, at) = edit(base, "steering_rad", Some("steering_rad = [-0.4, 0.4"));
    cases.push((t, at, at + 1, "expected `,`"));
    // A missing key: the error points into the table that lacks it.
    let (t, _) = edit(base, "df", None);
    let tyres_line = t
        .lines()
        .position(|l| l.trim() == "[tyres]")
        .expect("table")
        + 1;
    let last = tyres_line
        + t.lines()
            .skip(tyres_line)
            .take_while(|l| !l.starts_with('['))
            .count();
    cases.push((t, tyres_line, last, "missing field `df`"));

    for (text, first, last, needle) in cases {
        match invalid(&text) {
            ParamError::Parse {
                file,
                line,
                column,
                message,
            } => {
                assert_eq!(file, "configs/cars/bad.toml");
                let line = line.expect("a line number");
                assert!(column.is_some());
                assert!(
                    (first..=last).contains(&line),
                    "line {line} not in {first}..={last}: {message}"
                );
                assert!(message.contains(needle), "`{needle}` not in `{message}`");
                let shown = ParamError::Parse {
                    file,
                    line: Some(line),
                    column,
                    message,
                }
                .to_string();
                assert!(
                    shown.starts_with(&format!("configs/cars/bad.toml:{line}:")),
                    "{shown}"
                );
            }
            e => panic!("expected a parse error, got {e}"),
        }
    }
}

#[test]
fn missing_file_names_the_path() {
    let e = CarParams::from_file(config("no_such_car.toml")).expect_err("missing");
    assert!(matches!(e, ParamError::Io { .. }));
    assert!(e.to_string().contains("no_such_car.toml"), "{e}");
}

/// Integers are accepted where numbers are expected (`mass_kg = 1` is a valid TOML integer).
#[test]
fn integers_are_numbers() {
    let (t, _) = edit(racecars_model::ORCA_TOML, "cm1", Some("cm1 = 1"));
    let p = CarParams::from_toml_str(&t, "x").expect("integer accepted");
    assert_eq!(p.drivetrain.cm1, 1.0);
}
