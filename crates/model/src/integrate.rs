//! Fixed-step explicit Runge-Kutta 4 with exact sensitivities (no allocation).

use nalgebra::{SMatrix, SVector};

use crate::ode::OdeModel;

/// One classical RK4 step of length `dt` with `u` held constant.
#[inline]
pub fn rk4_step<M, const NX: usize, const NU: usize>(
    model: &M,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    dt: f64,
) -> SVector<f64, NX>
where
    M: OdeModel<NX, NU> + ?Sized,
{
    let h2 = 0.5 * dt;
    let k1 = model.f(x, u);
    let k2 = model.f(&(x + k1 * h2), u);
    let k3 = model.f(&(x + k2 * h2), u);
    let k4 = model.f(&(x + k3 * dt), u);
    x + (k1 + (k2 + k3) * 2.0 + k4) * (dt / 6.0)
}

/// One RK4 step and its exact sensitivities `A = d x_next / d x`, `B = d x_next / d u`.
///
/// The variational equations are propagated through the four stages: with stage states
/// `x_1 = x`, `x_2 = x + dt/2 k_1`, `x_3 = x + dt/2 k_2`, `x_4 = x + dt k_3` and
/// `k_i = f(x_i, u)`, `dk_i/dx = A_i S_i` and `dk_i/du = A_i T_i + B_i` where `S_i = dx_i/dx`,
/// `T_i = dx_i/du` and `A_i`, `B_i` are the model Jacobians at stage i. The result is the
/// derivative of [`rk4_step`] itself (not of the exact flow), to rounding.
#[inline]
pub fn rk4_step_with_sensitivities<M, const NX: usize, const NU: usize>(
    model: &M,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    dt: f64,
) -> (SVector<f64, NX>, SMatrix<f64, NX, NX>, SMatrix<f64, NX, NU>)
where
    M: OdeModel<NX, NU> + ?Sized,
{
    let h2 = 0.5 * dt;
    let eye = SMatrix::<f64, NX, NX>::identity();

    // Stage 1: S_1 = I, T_1 = 0.
    let (k1, a1, b1) = model.f_and_jacobians(x, u);
    let kx1 = a1;
    let ku1 = b1;

    // Stage 2.
    let (k2, a2, b2) = model.f_and_jacobians(&(x + k1 * h2), u);
    let kx2 = a2 * (eye + kx1 * h2);
    let ku2 = a2 * (ku1 * h2) + b2;

    // Stage 3.
    let (k3, a3, b3) = model.f_and_jacobians(&(x + k2 * h2), u);
    let kx3 = a3 * (eye + kx2 * h2);
    let ku3 = a3 * (ku2 * h2) + b3;

    // Stage 4.
    let (k4, a4, b4) = model.f_and_jacobians(&(x + k3 * dt), u);
    let kx4 = a4 * (eye + kx3 * dt);
    let ku4 = a4 * (ku3 * dt) + b4;

    let w = dt / 6.0;
    let x_next = x + (k1 + (k2 + k3) * 2.0 + k4) * w;
    let a = eye + (kx1 + (kx2 + kx3) * 2.0 + kx4) * w;
    let b = (ku1 + (ku2 + ku3) * 2.0 + ku4) * w;
    (x_next, a, b)
}

/// Integrates over `dt` in `n` equal RK4 substeps (`n = 0` is taken as 1) with `u` held.
#[inline]
pub fn rk4_substeps<M, const NX: usize, const NU: usize>(
    model: &M,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    dt: f64,
    n: usize,
) -> SVector<f64, NX>
where
    M: OdeModel<NX, NU> + ?Sized,
{
    let n = n.max(1);
    let h = dt / n as f64;
    let mut xk = *x;
    for _ in 0..n {
        xk = rk4_step(model, &xk, u, h);
    }
    xk
}

/// [`rk4_substeps`] with the sensitivities of the whole interval, chained through the substeps:
/// `A = A_n ... A_1`, `B = sum_k A_n ... A_(k+1) B_k`.
#[inline]
pub fn rk4_substeps_with_sensitivities<M, const NX: usize, const NU: usize>(
    model: &M,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    dt: f64,
    n: usize,
) -> (SVector<f64, NX>, SMatrix<f64, NX, NX>, SMatrix<f64, NX, NU>)
where
    M: OdeModel<NX, NU> + ?Sized,
{
    let n = n.max(1);
    let h = dt / n as f64;
    let (mut xk, mut a, mut b) = rk4_step_with_sensitivities(model, x, u, h);
    for _ in 1..n {
        let (xn, ak, bk) = rk4_step_with_sensitivities(model, &xk, u, h);
        xk = xn;
        b = ak * b + bk;
        a = ak * a;
    }
    (xk, a, b)
}
