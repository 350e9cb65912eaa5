//! Jacobians and RK4 sensitivities against central finite differences.
//!
//! Tolerance: 1e-6 of the largest entry of the same row (row scale). With step
//! h = 1e-6 (1 + |z|) the central difference has truncation error O(h^2 f''') and rounding error
//! O(1e-16 |f| / h) = O(1e-10 |f|); both sit well below 1e-6 of the row scale for these models,
//! so a wrong partial derivative (which is off by O(1) of its size) cannot pass.

use nalgebra::{SMatrix, SVector};
use racecars_model::{
    AugmentedModel, CarParams, DynamicModel, KinematicModel, OdeModel, rk4_step,
    rk4_step_with_sensitivities, rk4_substeps, rk4_substeps_with_sensitivities,
};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const REL_TOL: f64 = 1e-6;

fn params() -> [CarParams; 2] {
    [CarParams::thesis(), CarParams::orca()]
}

/// Central differences of `g` with respect to x and u.
fn fd<const NX: usize, const NU: usize, const NY: usize>(
    g: impl Fn(&SVector<f64, NX>, &SVector<f64, NU>) -> SVector<f64, NY>,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
) -> (SMatrix<f64, NY, NX>, SMatrix<f64, NY, NU>) {
    let mut a = SMatrix::<f64, NY, NX>::zeros();
    let mut b = SMatrix::<f64, NY, NU>::zeros();
    for j in 0..NX {
        let h = 1e-6 * (1.0 + x[j].abs());
        let (mut xp, mut xm) = (*x, *x);
        xp[j] += h;
        xm[j] -= h;
        a.set_column(j, &((g(&xp, u) - g(&xm, u)) / (2.0 * h)));
    }
    for j in 0..NU {
        let h = 1e-6 * (1.0 + u[j].abs());
        let (mut up, mut um) = (*u, *u);
        up[j] += h;
        um[j] -= h;
        b.set_column(j, &((g(x, &up) - g(x, &um)) / (2.0 * h)));
    }
    (a, b)
}

fn assert_close<const NY: usize, const NX: usize, const NU: usize>(
    what: &str,
    a: &SMatrix<f64, NY, NX>,
    b: &SMatrix<f64, NY, NU>,
    a_ref: &SMatrix<f64, NY, NX>,
    b_ref: &SMatrix<f64, NY, NU>,
) {
    for i in 0..NY {
        let scale = a.row(i).amax().max(b.row(i).amax()).max(1e-9);
        let tol = REL_TOL * scale;
        for j in 0..NX {
            let e = (a[(i, j)] - a_ref[(i, j)]).abs();
            assert!(
                e <= tol,
                "{what}: A[{i},{j}] = {} vs fd {} (row scale {scale})",
                a[(i, j)],
                a_ref[(i, j)]
            );
        }
        for j in 0..NU {
            let e = (b[(i, j)] - b_ref[(i, j)]).abs();
            assert!(
                e <= tol,
                "{what}: B[{i},{j}] = {} vs fd {} (row scale {scale})",
                b[(i, j)],
                b_ref[(i, j)]
            );
        }
    }
}

/// A random dynamic state and input: speeds from reversing through the low-speed blend up to
/// 3.5 m/s, side slip and yaw rates beyond what the car reaches, inputs over their ranges.
fn random_dynamic(rng: &mut StdRng, p: &CarParams) -> (SVector<f64, 6>, SVector<f64, 2>) {
    let x = SVector::from([
        rng.random_range(-2.0..2.0),
        rng.random_range(-2.0..2.0),
        rng.random_range(-4.0..4.0),
        rng.random_range(-0.3..3.5),
        rng.random_range(-0.5..0.5),
        rng.random_range(-8.0..8.0),
    ]);
    let u = SVector::from([
        rng.random_range(p.limits.steering_rad.lo..p.limits.steering_rad.hi),
        rng.random_range(p.limits.duty_cycle.lo..p.limits.duty_cycle.hi),
    ]);
    (x, u)
}

#[test]
fn kinematic_jacobians_match_finite_differences() {
    let mut rng = StdRng::seed_from_u64(11);
    for p in params() {
        let m = KinematicModel::new(&p);
        for _ in 0..500 {
            let (xd, u) = random_dynamic(&mut rng, &p);
            let x = SVector::from([xd[0], xd[1], xd[2], xd[3]]);
            let (a, b) = m.jacobians(&x, &u);
            let (ar, br) = fd(|x, u| m.f(x, u), &x, &u);
            assert_close(
                &format!("{} kinematic at {x:?} {u:?}", p.name),
                &a,
                &b,
                &ar,
                &br,
            );
        }
    }
}

#[test]
fn dynamic_jacobians_match_finite_differences() {
    let mut rng = StdRng::seed_from_u64(12);
    for p in params() {
        let m = DynamicModel::new(&p);
        for _ in 0..1000 {
            let (x, u) = random_dynamic(&mut rng, &p);
            let (a, b) = m.jacobians(&x, &u);
            let (ar, br) = fd(|x, u| m.f(x, u), &x, &u);
            assert_close(
                &format!("{} dynamic at {x:?} {u:?}", p.name),
                &a,
                &b,
                &ar,
                &br,
            );
        }
    }
}

/// Just inside and outside both ends of the low-speed blend, where branches switch: the
/// Jacobians there must still be those of f (the blend is C2, so the differences converge).
#[test]
fn dynamic_jacobians_match_near_the_blend_ends() {
    for p in params() {
        let m = DynamicModel::new(&p);
        let ls = p.low_speed;
        for v0 in [ls.blend_lo_mps, ls.blend_hi_mps] {
            for dv in [-1e-3, -1e-4, 1e-4, 1e-3] {
                let x = SVector::from([0.1, -0.2, 0.3, v0 + dv, 0.02, 1.5]);
                let u = SVector::from([0.25, 0.4]);
                let (a, b) = m.jacobians(&x, &u);
                let (ar, br) = fd(|x, u| m.f(x, u), &x, &u);
                assert_close(
                    &format!("{} blend end at v = {}", p.name, v0 + dv),
                    &a,
                    &b,
                    &ar,
                    &br,
                );
            }
        }
    }
}

#[test]
fn augmented_jacobians_match_finite_differences() {
    let mut rng = StdRng::seed_from_u64(13);
    for p in params() {
        let m = AugmentedModel::new(&p);
        for _ in 0..500 {
            let (xd, ud) = random_dynamic(&mut rng, &p);
            let x = AugmentedModel::join(&xd, &ud);
            let u = SVector::from([rng.random_range(-15.0..15.0), rng.random_range(-15.0..15.0)]);
            let (a, b) = m.jacobians(&x, &u);
            let (ar, br) = fd(|x, u| m.f(x, u), &x, &u);
            assert_close(
                &format!("{} augmented at {x:?} {u:?}", p.name),
                &a,
                &b,
                &ar,
                &br,
            );
        }
    }
}

/// The augmented model is the dynamic model with (delta, D) as states: same derivatives.
#[test]
fn augmented_model_extends_the_dynamic_model() {
    let mut rng = StdRng::seed_from_u64(14);
    for p in params() {
        let (dm, am) = (DynamicModel::new(&p), AugmentedModel::new(&p));
        for _ in 0..100 {
            let (xd, ud) = random_dynamic(&mut rng, &p);
            let rates = SVector::from([0.7, -0.3]);
            let fa = am.f(&AugmentedModel::join(&xd, &ud), &rates);
            let fd = dm.f(&xd, &ud);
            for i in 0..6 {
                assert_eq!(fa[i], fd[i], "state {i}");
            }
            assert_eq!(
                (fa[AugmentedModel::STEERING], fa[AugmentedModel::DUTY]),
                (0.7, -0.3)
            );
        }
    }
}

/// f from the Jacobian pass is the same computation as f: equal to rounding (1e-15 relative;
/// in practice bit-identical), so an NMPC may use either.
#[test]
fn f_from_the_jacobian_pass_equals_f() {
    let mut rng = StdRng::seed_from_u64(15);
    for p in params() {
        let m = DynamicModel::new(&p);
        for _ in 0..200 {
            let (x, u) = random_dynamic(&mut rng, &p);
            let (f1, _, _) = m.f_and_jacobians(&x, &u);
            let f2 = m.f(&x, &u);
            assert!((f1 - f2).amax() <= 1e-15 * f2.amax().max(1.0));
        }
    }
}

#[test]
fn rk4_sensitivities_match_finite_differences_of_the_step() {
    let mut rng = StdRng::seed_from_u64(16);
    for p in params() {
        let (km, dm, am) = (
            KinematicModel::new(&p),
            DynamicModel::new(&p),
            AugmentedModel::new(&p),
        );
        for _ in 0..200 {
            let dt = rng.random_range(0.002..0.02);
            let (xd, ud) = random_dynamic(&mut rng, &p);
            // Keep the NMPC's step away from RK4's stability limit (|lambda| dt < 2.78), where
            // the step is still differentiable but amplifies finite-difference rounding.
            let xd = {
                let mut x = xd;
                x[3] = x[3].max(0.4);
                x
            };

            let (xn, a, b) = rk4_step_with_sensitivities(&dm, &xd, &ud, dt);
            assert!((xn - rk4_step(&dm, &xd, &ud, dt)).amax() <= 1e-14 * (1.0 + xn.amax()));
            let (ar, br) = fd(|x, u| rk4_step(&dm, x, u, dt), &xd, &ud);
            assert_close(&format!("{} rk4 dynamic", p.name), &a, &b, &ar, &br);

            let xk = SVector::from([xd[0], xd[1], xd[2], xd[3]]);
            let (_, a, b) = rk4_step_with_sensitivities(&km, &xk, &ud, dt);
            let (ar, br) = fd(|x, u| rk4_step(&km, x, u, dt), &xk, &ud);
            assert_close(&format!("{} rk4 kinematic", p.name), &a, &b, &ar, &br);

            let xa = AugmentedModel::join(&xd, &ud);
            let ua = SVector::from([rng.random_range(-15.0..15.0), rng.random_range(-15.0..15.0)]);
            let (_, a, b) = rk4_step_with_sensitivities(&am, &xa, &ua, dt);
            let (ar, br) = fd(|x, u| rk4_step(&am, x, u, dt), &xa, &ua);
            assert_close(&format!("{} rk4 augmented", p.name), &a, &b, &ar, &br);
        }
    }
}

#[test]
fn substep_sensitivities_match_finite_differences() {
    let mut rng = StdRng::seed_from_u64(17);
    for p in params() {
        let am = AugmentedModel::new(&p);
        for _ in 0..50 {
            let (xd, ud) = random_dynamic(&mut rng, &p);
            let xa = AugmentedModel::join(&xd, &ud);
            let ua = SVector::from([rng.random_range(-15.0..15.0), rng.random_range(-15.0..15.0)]);
            let (dt, n) = (0.03, 3);
            let (xn, a, b) = rk4_substeps_with_sensitivities(&am, &xa, &ua, dt, n);
            let xs = rk4_substeps(&am, &xa, &ua, dt, n);
            assert!((xn - xs).amax() <= 1e-14 * (1.0 + xs.amax()));
            let (ar, br) = fd(|x, u| rk4_substeps(&am, x, u, dt, n), &xa, &ua);
            assert_close(&format!("{} rk4 x3 augmented", p.name), &a, &b, &ar, &br);
        }
    }
}

/// The integrator itself: RK4 is fourth order, so halving the step on a smooth trajectory
/// divides the error by about 16 (asserted between 12 and 20).
#[test]
fn rk4_is_fourth_order() {
    let p = CarParams::orca();
    let m = DynamicModel::new(&p);
    let x0 = SVector::from([0.0, 0.0, 0.0, 1.5, 0.0, 0.0]);
    let u = SVector::from([0.2, 0.5]);
    let t = 0.2;
    let reference = rk4_substeps(&m, &x0, &u, t, 4000);
    let e1 = (rk4_substeps(&m, &x0, &u, t, 20) - reference).amax();
    let e2 = (rk4_substeps(&m, &x0, &u, t, 40) - reference).amax();
    let ratio = e1 / e2;
    assert!(
        (12.0..20.0).contains(&ratio),
        "error ratio {ratio} ({e1} / {e2})"
    );
}
