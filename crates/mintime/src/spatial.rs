//! The car's model in the spatial domain: the independent variable is the centre line's arc
//! length s, the state the car's pose relative to the centre line and its velocities.
//!
//! ```text
//! state  x = [n, mu, v_x, v_y, omega, delta, D]      input u = [d delta/dt, dD/dt]
//! n      lateral offset of the centre of gravity from the centre line, positive LEFT [m]
//! mu     heading of the car relative to the centre line's tangent [rad]
//!
//! s_dot  = (v_x cos mu - v_y sin mu) / (1 - n kappa(s))        (progress along the centre line)
//! dn/ds  = (v_x sin mu + v_y cos mu) / s_dot
//! dmu/ds = omega / s_dot - kappa(s)
//! d[v_x, v_y, omega]/ds = DynamicModel::rhs(..)[3..6] / s_dot   (thesis eq 2.38-2.45, with the
//!                                                             car file's combined-slip option)
//! d[delta, D]/ds = u / s_dot                                  (eq 3.38-3.39)
//! dt/ds  = 1 / s_dot                                          (the objective)
//! ```
//!
//! One interval `[s_k, s_k + h]` is one classical RK4 step in s with the track's curvature at
//! the stage points `s_k`, `s_k + h/2`, `s_k + h` and the input held; the time is integrated as
//! a ninth state, so the interval's time `T_k` has the same fourth-order accuracy. Generic
//! over [`Real`], so one code gives values (`f64`) and exact Jacobians ([`Dual`]).

use racecars_model::{Dual, DynamicModel, Real};

/// Number of states.
pub const NX: usize = 7;
/// Number of inputs.
pub const NU: usize = 2;
/// Variables of one node: states then inputs.
pub const NZ: usize = NX + NU;

/// State indices.
pub const N: usize = 0;
/// Relative heading.
pub const MU: usize = 1;
/// Longitudinal velocity.
pub const VX: usize = 2;
/// Lateral velocity.
pub const VY: usize = 3;
/// Yaw rate.
pub const OMEGA: usize = 4;
/// Steering angle.
pub const DELTA: usize = 5;
/// Duty cycle.
pub const DUTY: usize = 6;
/// Input index of the steering rate (in a node's variables: `NX + 0`).
pub const DDELTA: usize = 7;
/// Input index of the duty rate.
pub const DDUTY: usize = 8;

/// `dx/ds` and `dt/ds` at curvature `kappa`.
#[inline(always)]
pub fn derivative<T: Real>(m: &DynamicModel, x: &[T; NX], u: &[T; NU], kappa: f64) -> ([T; NX], T) {
    let (n, mu, vx, vy, w, delta, duty) = (x[0], x[1], x[2], x[3], x[4], x[5], x[6]);
    let (smu, cmu) = (mu.sin(), mu.cos());
    let sdot = (vx * cmu - vy * smu) / (T::cst(1.0) - n * kappa);
    let inv = T::cst(1.0) / sdot;
    let d = m.rhs(T::cst(0.0), vx, vy, w, delta, duty);
    (
        [
            (vx * smu + vy * cmu) * inv,
            w * inv - kappa,
            d[3] * inv,
            d[4] * inv,
            d[5] * inv,
            u[0] * inv,
            u[1] * inv,
        ],
        inv,
    )
}

/// One RK4 step of length `h` from `x` with input `u`, curvature `k0`, `km`, `k1` at the start,
/// middle and end: the state at the end and the time taken.
#[inline(always)]
pub fn step<T: Real>(
    m: &DynamicModel,
    x: &[T; NX],
    u: &[T; NU],
    h: f64,
    k: [f64; 3],
) -> ([T; NX], T) {
    let add = |a: &[T; NX], b: &[T; NX], c: f64| -> [T; NX] {
        let mut o = *a;
        for i in 0..NX {
            o[i] = a[i] + b[i] * c;
        }
        o
    };
    let (d1, t1) = derivative(m, x, u, k[0]);
    let (d2, t2) = derivative(m, &add(x, &d1, 0.5 * h), u, k[1]);
    let (d3, t3) = derivative(m, &add(x, &d2, 0.5 * h), u, k[1]);
    let (d4, t4) = derivative(m, &add(x, &d3, h), u, k[2]);
    let mut out = *x;
    for i in 0..NX {
        out[i] = x[i] + (d1[i] + (d2[i] + d3[i]) * 2.0 + d4[i]) * (h / 6.0);
    }
    (out, (t1 + (t2 + t3) * 2.0 + t4) * (h / 6.0))
}

/// Seeds a node's 9 variables as dual numbers.
#[inline(always)]
pub fn seed(z: &[f64; NZ]) -> ([Dual<NZ>; NX], [Dual<NZ>; NU]) {
    let mut x = [Dual::var(0.0, 0); NX];
    for i in 0..NX {
        x[i] = Dual::var(z[i], i);
    }
    (x, [Dual::var(z[NX], NX), Dual::var(z[NX + 1], NX + 1)])
}

#[cfg(test)]
mod tests {
    use super::*;
    use racecars_model::CarParams;

    /// The spatial step's Jacobian (dual numbers) against central differences of the f64 step
    /// (1e-6 of the row's largest entry, as the model crate's derivative tests).
    #[test]
    fn step_jacobian_matches_differences() {
        let m = DynamicModel::new(&CarParams::orca());
        let z = [0.03, 0.1, 2.0, -0.1, 3.0, 0.12, 0.6, 2.0, -1.0];
        let k = [2.0, 2.5, 3.0];
        let (x, u) = seed(&z);
        let (xd, td) = step(&m, &x, &u, 0.04, k);
        let f = |z: &[f64; NZ]| {
            let x: [f64; NX] = core::array::from_fn(|i| z[i]);
            let (o, t) = step(&m, &x, &[z[7], z[8]], 0.04, k);
            let mut r = [0.0; 8];
            r[..7].copy_from_slice(&o);
            r[7] = t;
            r
        };
        for j in 0..NZ {
            let h = 1e-6 * (1.0 + z[j].abs());
            let (mut zp, mut zm) = (z, z);
            zp[j] += h;
            zm[j] -= h;
            let (fp, fm) = (f(&zp), f(&zm));
            for i in 0..8 {
                let exact = if i < 7 { xd[i].du[j] } else { td.du[j] };
                let row = if i < 7 { &xd[i].du } else { &td.du };
                let scale = row.iter().fold(1e-9f64, |a, v| a.max(v.abs()));
                let d = (fp[i] - fm[i]) / (2.0 * h);
                assert!(
                    (d - exact).abs() <= 1e-6 * scale,
                    "({i},{j}) {exact} vs {d}"
                );
            }
        }
    }

    /// On a straight at constant speed with no slip, an interval of 0.04 m at 2 m/s takes
    /// 0.02 s and changes nothing else (to rounding).
    #[test]
    fn straight_line_time() {
        let p = CarParams::orca();
        let m = DynamicModel::new(&p);
        let v = 2.0;
        let duty = p.duty_for_speed(v).unwrap();
        let x = [0.0, 0.0, v, 0.0, 0.0, 0.0, duty];
        let (o, t) = step(&m, &x, &[0.0, 0.0], 0.04, [0.0; 3]);
        assert!((t - 0.02).abs() < 1e-12, "{t}");
        for i in 0..NX {
            assert!((o[i] - x[i]).abs() < 1e-9, "{i}: {} vs {}", o[i], x[i]);
        }
    }
}
