//! The friction-ellipse option of the rear axle (`[tyres] combined_slip = "ellipse"`).

use nalgebra::SVector;
use racecars_model::{CarParams, CombinedSlip, DynamicModel, OdeModel, ParamError};

fn with_tyres_line(extra: &str) -> String {
    racecars_model::ORCA_TOML.replace("dr = 0.1737", &format!("dr = 0.1737\n{extra}"))
}

fn ellipse_orca() -> CarParams {
    CarParams::from_toml_str(
        &with_tyres_line("combined_slip = \"ellipse\""),
        "orca_ellipse.toml",
    )
    .expect("valid")
}

/// A grid of states and inputs over the car's range, forward and sliding.
fn grid(mut f: impl FnMut(SVector<f64, 6>, SVector<f64, 2>)) {
    for vx in [0.6, 1.0, 2.0, 3.5] {
        for vy in [-0.6, -0.1, 0.0, 0.2, 0.8] {
            for w in [-8.0, -1.0, 0.0, 3.0, 10.0] {
                for delta in [-0.35, 0.0, 0.2] {
                    for duty in [-0.1, 0.0, 0.3, 0.7, 1.0] {
                        f(
                            SVector::from([0.1, -0.2, 0.3, vx, vy, w]),
                            SVector::from([delta, duty]),
                        );
                    }
                }
            }
        }
    }
}

/// The rear axle's force never leaves the ellipse: (F_rx / F_x,max)^2 + (F_ry / D_r)^2 <= 1
/// (1e-12 for rounding), and the peak lateral force with no drive force is the pure one.
#[test]
fn rear_forces_stay_inside_the_ellipse() {
    let p = ellipse_orca();
    let m = DynamicModel::new(&p);
    assert!(m.combined_slip());
    let CombinedSlip::Ellipse {
        longitudinal_peak_n,
    } = p.tyres.combined
    else {
        panic!("not an ellipse");
    };
    assert_eq!(longitudinal_peak_n, p.tyres.rear.peak_force());
    let mut worst: f64 = 0.0;
    grid(|x, u| {
        let (fx, _) = m.rear_drive(x[3], u[1]);
        let (_, fry) = m.tyre_forces(&x, &u);
        let r = (fx / longitudinal_peak_n).powi(2) + (fry / p.tyres.rear.d).powi(2);
        worst = worst.max(r);
        assert!(r <= 1.0 + 1e-12, "x {x:?} u {u:?}: {r}");
    });
    assert!(worst > 0.9, "the grid reaches the ellipse ({worst})");
    // No drive force: the lateral force is the pure model's.
    let pure = DynamicModel::new(&CarParams::orca());
    let x = SVector::from([0.0, 0.0, 0.0, 2.0, -0.3, 4.0]);
    let u = SVector::from([0.1, 0.0]);
    assert_eq!(m.tyre_forces(&x, &u), pure.tyre_forces(&x, &u));
    assert_eq!(m.f(&x, &u), pure.f(&x, &u));
}

/// Full throttle at 1 m/s: the motor's 0.2325 N is 1.34 times the rear peak; the tyre
/// transmits 0.93 of its peak and keeps sqrt(1 - 0.873) = 0.356 of its lateral force
/// (hand-computed from the formula in the docs). A small drive force is nearly unchanged.
#[test]
fn drive_force_saturates_and_takes_lateral_grip() {
    let p = ellipse_orca();
    let m = DynamicModel::new(&p);
    let peak = p.tyres.rear.peak_force();
    let (fx, grip) = m.rear_drive(1.0, 1.0);
    let z: f64 = (0.287 - 0.0545) / peak;
    let expect = z / (1.0 + z.powi(4)).powf(0.25);
    assert!((fx / peak - expect).abs() < 1e-12);
    assert!((fx / peak - 0.934).abs() < 2e-3, "{}", fx / peak);
    assert!((grip - 0.356).abs() < 2e-3, "{grip}");
    // Half the peak: the saturation takes 1.5 %.
    let duty = 0.5 * peak / (0.287 - 0.0545 * 2.0);
    let (fx, grip) = m.rear_drive(2.0, duty);
    assert!(
        (fx / (0.5 * peak) - 1.0).abs() < 0.016,
        "{}",
        fx / (0.5 * peak)
    );
    assert!(grip > 0.85 && grip < 0.9, "{grip}");
}

/// Exact Jacobians of the combined model against central differences (tolerance as
/// tests/derivatives.rs: 1e-6 of the row's largest entry).
#[test]
fn jacobians_of_the_combined_model_are_exact() {
    let m = DynamicModel::new(&ellipse_orca());
    grid(|x, u| {
        let (_, a, b) = m.f_and_jacobians(&x, &u);
        for i in 0..6 {
            let scale = a.row(i).amax().max(b.row(i).amax()).max(1e-9);
            for j in 0..8 {
                let h = 1e-6 * (1.0 + if j < 6 { x[j].abs() } else { u[j - 6].abs() });
                let (mut xp, mut xm, mut up, mut um) = (x, x, u, u);
                if j < 6 {
                    xp[j] += h;
                    xm[j] -= h;
                } else {
                    up[j - 6] += h;
                    um[j - 6] -= h;
                }
                let d = (m.f(&xp, &up)[i] - m.f(&xm, &um)[i]) / (2.0 * h);
                let exact = if j < 6 { a[(i, j)] } else { b[(i, j - 6)] };
                assert!(
                    (d - exact).abs() <= 1e-6 * scale,
                    "row {i} col {j} at x {x:?} u {u:?}: {exact} vs {d}"
                );
            }
        }
    });
}

#[test]
fn bad_settings_name_the_key() {
    let bad = |extra: &str| -> ParamError {
        CarParams::from_toml_str(&with_tyres_line(extra), "configs/cars/bad.toml")
            .expect_err("must be rejected")
    };
    for (extra, key) in [
        ("combined_slip = \"circle\"", "tyres.combined_slip"),
        (
            "combined_slip = \"ellipse\"\nlongitudinal_peak_ratio = 0",
            "tyres.longitudinal_peak_ratio",
        ),
        (
            "longitudinal_peak_ratio = 1.2",
            "tyres.longitudinal_peak_ratio",
        ),
    ] {
        match bad(extra) {
            ParamError::Invalid { key: k, line, .. } => {
                assert_eq!(k, key, "{extra}");
                assert!(line.is_some_and(|l| l > 30), "{extra}: line {line:?}");
            }
            e => panic!("{extra}: {e}"),
        }
    }
    // The default is the thesis's pure-slip model.
    assert_eq!(CarParams::orca().tyres.combined, CombinedSlip::Pure);
    let p = CarParams::from_toml_str(
        &with_tyres_line("combined_slip = \"ellipse\"\nlongitudinal_peak_ratio = 1.2"),
        "x.toml",
    )
    .unwrap();
    assert_eq!(
        p.tyres.combined,
        CombinedSlip::Ellipse {
            longitudinal_peak_n: 1.2 * 0.1737
        }
    );
}
