//! The no-slip (kinematic) bicycle model, thesis eq 2.16-2.19.

use nalgebra::{SMatrix, SVector};

use crate::dual::{Dual, Real};
use crate::ode::OdeModel;
use crate::params::{CarParams, Drivetrain, longitudinal_force};

/// State of [`KinematicModel`]: `[X, Y, phi, v]`.
pub type KinematicState = SVector<f64, 4>;
/// Input of [`KinematicModel`]: `[delta, D]`.
pub type KinematicInput = SVector<f64, 2>;

/// No-slip bicycle model (thesis eq 2.16-2.19), state `[X, Y, phi, v]`, input `[delta, D]`:
///
/// ```text
/// X'   = v cos(phi + C1 delta)                                  (2.16)
/// Y'   = v sin(phi + C1 delta)                                  (2.17)
/// phi' = v delta C2                                             (2.18)
/// v'   = (F_rx + F_fric) / m - v |v| delta^2 C2 C1              (2.19)
/// ```
///
/// with `F_rx + F_fric` as in [`CarParams::longitudinal_force`] (forces in N; eq 2.19's
/// per-mass bracket times m, docs/ERRATA.md). `v` is the speed of the centre of gravity, whose
/// velocity points at `phi + C1 delta`. Two departures from the printed equation, both for low
/// and negative speeds: the rolling resistance is `C_r0 tanh(v / eps)` so that a car at rest
/// with D = 0 stays at rest, and `v^2` is written `v |v|` (identical for v >= 0) so that
/// reversing is decelerated too.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KinematicModel {
    c1: f64,
    c2: f64,
    inv_m: f64,
    drive: Drivetrain,
    rolling_eps: f64,
}

impl KinematicModel {
    /// Number of states.
    pub const NX: usize = 4;
    /// Number of inputs.
    pub const NU: usize = 2;
    /// State index of X \[m\].
    pub const X: usize = 0;
    /// State index of Y \[m\].
    pub const Y: usize = 1;
    /// State index of the heading phi \[rad\].
    pub const PHI: usize = 2;
    /// State index of the speed v [m/s].
    pub const V: usize = 3;
    /// Input index of the steering angle delta \[rad\].
    pub const STEERING: usize = 0;
    /// Input index of the duty cycle D [-].
    pub const DUTY: usize = 1;

    /// The model with the parameter set's `kinematic` constants (Table 2.1's C1, C2 when the
    /// file gives them).
    pub fn new(p: &CarParams) -> Self {
        Self {
            c1: p.kinematic.c1,
            c2: p.kinematic.c2,
            inv_m: 1.0 / p.chassis.mass_kg,
            drive: p.drivetrain,
            rolling_eps: p.low_speed.rolling_eps_mps,
        }
    }

    /// The model with C1 = l_r / l and C2 = 1 / l from the chassis geometry, ignoring any
    /// `[kinematic]` values in the file: the no-slip limit of [`crate::DynamicModel`].
    pub fn geometric(p: &CarParams) -> Self {
        let l = p.chassis.wheelbase_m();
        Self {
            c1: p.chassis.lr_m / l,
            c2: 1.0 / l,
            ..Self::new(p)
        }
    }

    /// C1 [-] and C2 [1/m] in use.
    pub fn constants(&self) -> (f64, f64) {
        (self.c1, self.c2)
    }

    #[inline(always)]
    fn rhs<T: Real>(&self, phi: T, v: T, delta: T, duty: T) -> [T; 4] {
        let heading = phi + delta * self.c1;
        let fx = longitudinal_force(&self.drive, self.rolling_eps, v, duty);
        [
            v * heading.cos(),
            v * heading.sin(),
            v * delta * self.c2,
            fx * self.inv_m - v * v.abs() * delta * delta * (self.c2 * self.c1),
        ]
    }
}

impl OdeModel<4, 2> for KinematicModel {
    #[inline]
    fn f(&self, x: &KinematicState, u: &KinematicInput) -> KinematicState {
        SVector::from(self.rhs(x[2], x[3], u[0], u[1]))
    }

    #[inline]
    fn f_and_jacobians(
        &self,
        x: &KinematicState,
        u: &KinematicInput,
    ) -> (KinematicState, SMatrix<f64, 4, 4>, SMatrix<f64, 4, 2>) {
        // Seeds: phi, v, delta, D (X and Y do not appear in f).
        type D4 = Dual<4>;
        let out = self.rhs(
            D4::var(x[2], 0),
            D4::var(x[3], 1),
            D4::var(u[0], 2),
            D4::var(u[1], 3),
        );
        let mut f = SVector::zeros();
        let mut a = SMatrix::zeros();
        let mut b = SMatrix::zeros();
        for (i, o) in out.iter().enumerate() {
            f[i] = o.re;
            a[(i, 2)] = o.du[0];
            a[(i, 3)] = o.du[1];
            b[(i, 0)] = o.du[2];
            b[(i, 1)] = o.du[3];
        }
        (f, a, b)
    }
}
