//! The lateral slip model, thesis eq 2.35-2.45, with its low-speed treatment.

use nalgebra::{SMatrix, SVector};

use crate::dual::{Dual, Real};
use crate::ode::OdeModel;
use crate::params::{CarParams, CombinedSlip, Drivetrain, LowSpeed};
use crate::tyre::Pacejka;

/// State of [`DynamicModel`]: `[X, Y, phi, v_x, v_y, omega]`.
pub type DynamicState = SVector<f64, 6>;
/// Input of [`DynamicModel`]: `[delta, D]`.
pub type DynamicInput = SVector<f64, 2>;

/// Bicycle model with Pacejka lateral tyre forces (thesis eq 2.35-2.45), state
/// `[X, Y, phi, v_x, v_y, omega]` (body-frame velocities of the centre of gravity, yaw rate),
/// input `[delta, D]`:
///
/// ```text
/// X'     = v_x cos phi - v_y sin phi                                (2.35)
/// Y'     = v_x sin phi + v_y cos phi                                (2.36)
/// phi'   = omega                                                    (2.37)
/// v_x'   = (F_rx + F_fric - F_fy sin delta + m v_y omega) / m       (2.38)
/// v_y'   = (F_ry + F_fy cos delta - m v_x omega) / m                (2.39, corrected)
/// omega' = (F_fy l_f cos delta - F_ry l_r) / I_z                    (2.40, corrected)
/// F_fy = D_f sin(C_f atan(B_f alpha_f)),  F_ry = D_r sin(C_r atan(B_r alpha_r))   (2.41-2.42)
/// alpha_f = delta - atan((omega l_f + v_y) / v_x)                   (2.45)
/// alpha_r = atan((omega l_r - v_y) / v_x)                           (2.44)
/// ```
///
/// Errata followed (docs/ERRATA.md): eq 2.39 prints `- F_fx cos delta`, read `+ F_fy cos delta` (as
/// eq 2.4); eq 2.40 prints `F_fl`, read `F_fy`; eq 2.41-2.42 print `alpha_i`, read `alpha_f`
/// and `alpha_r`; eq 2.43's `F_rx` is a force (Table 2.1 times m), written here in ORCA's form
/// `F_rx = C_m1 D - C_m2 D v_x`, `F_fric = -C_r0 - C_r2 v_x^2`.
///
/// Low speed (see the crate documentation): below `blend_lo` the accelerations are those of
/// the no-slip model written in these states, above `blend_hi` those above, in between a C2
/// blend; the rolling resistance is `C_r0 tanh(v_x / eps)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DynamicModel {
    pub(crate) lf: f64,
    pub(crate) lr: f64,
    pub(crate) inv_l: f64,
    pub(crate) inv_m: f64,
    pub(crate) inv_iz: f64,
    pub(crate) drive: Drivetrain,
    pub(crate) front: Pacejka,
    pub(crate) rear: Pacejka,
    pub(crate) low: LowSpeed,
    pub(crate) inv_tau: f64,
    pub(crate) inv_blend_width: f64,
    /// `1 / F_x,max` of the friction ellipse, 0 for pure slip.
    pub(crate) inv_fx_max: f64,
}

impl DynamicModel {
    /// Number of states.
    pub const NX: usize = 6;
    /// Number of inputs.
    pub const NU: usize = 2;
    /// State index of X \[m\].
    pub const X: usize = 0;
    /// State index of Y \[m\].
    pub const Y: usize = 1;
    /// State index of the heading phi \[rad\].
    pub const PHI: usize = 2;
    /// State index of the longitudinal velocity v_x [m/s].
    pub const VX: usize = 3;
    /// State index of the lateral velocity v_y [m/s].
    pub const VY: usize = 4;
    /// State index of the yaw rate omega [rad/s].
    pub const OMEGA: usize = 5;
    /// Input index of the steering angle delta \[rad\].
    pub const STEERING: usize = 0;
    /// Input index of the duty cycle D [-].
    pub const DUTY: usize = 1;

    /// The model of a parameter set.
    pub fn new(p: &CarParams) -> Self {
        let c = &p.chassis;
        let low = p.low_speed;
        Self {
            lf: c.lf_m,
            lr: c.lr_m,
            inv_l: 1.0 / c.wheelbase_m(),
            inv_m: 1.0 / c.mass_kg,
            inv_iz: 1.0 / c.yaw_inertia_kgm2,
            drive: p.drivetrain,
            front: p.tyres.front,
            rear: p.tyres.rear,
            low,
            inv_tau: 1.0 / low.kinematic_tau_s,
            inv_blend_width: 1.0 / (low.blend_hi_mps - low.blend_lo_mps),
            inv_fx_max: match p.tyres.combined {
                CombinedSlip::Pure => 0.0,
                CombinedSlip::Ellipse {
                    longitudinal_peak_n,
                } => 1.0 / longitudinal_peak_n,
            },
        }
    }

    /// Weight of the slip model in the accelerations at speed `vx` (0 = kinematic, 1 = slip
    /// model): the quintic smoothstep `6t^5 - 15t^4 + 10t^3` of
    /// `t = (vx - blend_lo) / (blend_hi - blend_lo)` clamped to [0, 1]; C2 in `vx`.
    #[inline]
    pub fn blend_weight(&self, vx: f64) -> f64 {
        self.blend(vx)
    }

    #[inline(always)]
    fn blend<T: Real>(&self, vx: T) -> T {
        let t = (vx - self.low.blend_lo_mps) * self.inv_blend_width;
        let tr = t.re();
        if tr <= 0.0 {
            T::cst(0.0)
        } else if tr >= 1.0 {
            T::cst(1.0)
        } else {
            t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
        }
    }

    /// Slip angles `(alpha_f, alpha_r)` \[rad\] (eq 2.44-2.45), with `v_x` floored at
    /// `blend_lo` (where the model no longer uses them) so that they stay finite at rest.
    pub fn slip_angles(&self, x: &DynamicState, u: &DynamicInput) -> (f64, f64) {
        let vx = x[Self::VX].max(self.low.blend_lo_mps);
        self.slip_angles_of(vx, x[Self::VY], x[Self::OMEGA], u[Self::STEERING])
    }

    /// Eq 2.44-2.45, generic over [`Real`], for `v_x > 0` (no floor): `(alpha_f, alpha_r)`.
    #[inline(always)]
    pub fn slip_angles_of<T: Real>(&self, vx: T, vy: T, w: T, delta: T) -> (T, T) {
        let inv_vx = T::cst(1.0) / vx;
        (
            delta - ((w * self.lf + vy) * inv_vx).atan(),
            ((w * self.lr - vy) * inv_vx).atan(),
        )
    }

    /// Lateral tyre forces `(F_fy, F_ry)` \[N\] at the [`Self::slip_angles`] (the rear one
    /// reduced by the friction ellipse with combined slip).
    pub fn tyre_forces(&self, x: &DynamicState, u: &DynamicInput) -> (f64, f64) {
        let (af, ar) = self.slip_angles(x, u);
        let vx = x[Self::VX].max(self.low.blend_lo_mps);
        let (_, grip) = self.rear_drive(vx, u[Self::DUTY]);
        (self.front.force(af), self.rear.force(ar) * grip)
    }

    /// True when the rear axle's forces share a friction ellipse ([`CombinedSlip::Ellipse`]).
    pub fn combined_slip(&self) -> bool {
        self.inv_fx_max > 0.0
    }

    /// The rear axle's longitudinal force \[N\] (motor force, after the friction ellipse's
    /// saturation with combined slip; rolling resistance and drag not included) and the factor
    /// `sqrt(1 - (F_rx / F_x,max)^2)` on its lateral force (1 for pure slip), see
    /// [`CombinedSlip::Ellipse`].
    #[inline(always)]
    pub fn rear_drive<T: Real>(&self, vx: T, duty: T) -> (T, T) {
        let d = &self.drive;
        let motor = duty * d.cm1 - duty * vx * d.cm2;
        if self.inv_fx_max == 0.0 {
            return (motor, T::cst(1.0));
        }
        let z = motor * self.inv_fx_max;
        let z2 = z * z;
        let root = (z2 * z2 + 1.0).sqrt();
        // (F_rx / F_x,max)^2 = z^2 / sqrt(1 + z^4) < 1.
        let ratio2 = z2 / root;
        (
            z / root.sqrt() * (1.0 / self.inv_fx_max),
            (T::cst(1.0) - ratio2).sqrt(),
        )
    }

    /// Derivatives of `[X, Y, phi, v_x, v_y, omega]` given the steering angle and duty cycle,
    /// generic over [`Real`] (`f64`, or [`crate::Dual`] for exact derivatives). Shared with
    /// [`crate::AugmentedModel`], where delta and D are states, and with the minimum-time
    /// planner's spatial model (the velocities do not depend on X, Y, phi).
    #[inline(always)]
    pub fn rhs<T: Real>(&self, phi: T, vx: T, vy: T, w: T, delta: T, duty: T) -> [T; 6] {
        let (sp, cp) = (phi.sin(), phi.cos());
        let xdot = vx * cp - vy * sp;
        let ydot = vx * sp + vy * cp;
        let (drive, grip) = self.rear_drive(vx, duty);
        let fx = drive
            - (vx / self.low.rolling_eps_mps).tanh() * self.drive.cr0
            - vx * vx.abs() * self.drive.cr2;
        let blend = self.blend(vx);
        let b = blend.re();

        // Kinematic branch: no-slip values omega* = v_x tan(delta) / l (the front axle moves
        // along the wheel, the rear axle has no lateral velocity: both slip angles are 0) and
        // v_y* = l_r omega*. The accelerations follow their change with v_x and relax onto them
        // with time constant tau.
        let (vxdot, vydot, wdot) = if b < 1.0 {
            let k = delta.tan() * self.inv_l;
            let ax = fx * self.inv_m;
            let w_star = vx * k;
            let wdot_kin = k * ax + (w_star - w) * self.inv_tau;
            let vydot_kin = (k * ax) * self.lr + (w_star * self.lr - vy) * self.inv_tau;
            if b <= 0.0 {
                (ax, vydot_kin, wdot_kin)
            } else {
                let (vxd, vyd, wd) = self.slip_accelerations(vx, vy, w, delta, fx, grip);
                (
                    ax + (vxd - ax) * blend,
                    vydot_kin + (vyd - vydot_kin) * blend,
                    wdot_kin + (wd - wdot_kin) * blend,
                )
            }
        } else {
            self.slip_accelerations(vx, vy, w, delta, fx, grip)
        };
        [xdot, ydot, w, vxdot, vydot, wdot]
    }

    /// Eq 2.38-2.45 (corrected), the rear lateral force times `grip` (combined slip). Only
    /// called where `v_x > blend_lo > 0`.
    #[inline(always)]
    fn slip_accelerations<T: Real>(
        &self,
        vx: T,
        vy: T,
        w: T,
        delta: T,
        fx: T,
        grip: T,
    ) -> (T, T, T) {
        let (alpha_f, alpha_r) = self.slip_angles_of(vx, vy, w, delta);
        let ffy = self.front.force_generic(alpha_f);
        let fry = self.rear.force_generic(alpha_r) * grip;
        let (sd, cd) = (delta.sin(), delta.cos());
        let ffy_cd = ffy * cd;
        (
            (fx - ffy * sd) * self.inv_m + vy * w,
            (fry + ffy_cd) * self.inv_m - vx * w,
            (ffy_cd * self.lf - fry * self.lr) * self.inv_iz,
        )
    }

    /// Jacobian pass shared with the augmented model: seeds phi, v_x, v_y, omega, delta, D.
    #[inline(always)]
    pub(crate) fn rhs_dual(
        &self,
        phi: f64,
        vx: f64,
        vy: f64,
        w: f64,
        delta: f64,
        duty: f64,
    ) -> [Dual<6>; 6] {
        type D6 = Dual<6>;
        self.rhs(
            D6::var(phi, 0),
            D6::var(vx, 1),
            D6::var(vy, 2),
            D6::var(w, 3),
            D6::var(delta, 4),
            D6::var(duty, 5),
        )
    }
}

impl OdeModel<6, 2> for DynamicModel {
    #[inline]
    fn f(&self, x: &DynamicState, u: &DynamicInput) -> DynamicState {
        SVector::from(self.rhs(x[2], x[3], x[4], x[5], u[0], u[1]))
    }

    #[inline]
    fn f_and_jacobians(
        &self,
        x: &DynamicState,
        u: &DynamicInput,
    ) -> (DynamicState, SMatrix<f64, 6, 6>, SMatrix<f64, 6, 2>) {
        let out = self.rhs_dual(x[2], x[3], x[4], x[5], u[0], u[1]);
        let mut f = SVector::zeros();
        let mut a = SMatrix::zeros();
        let mut b = SMatrix::zeros();
        for (i, o) in out.iter().enumerate() {
            f[i] = o.re;
            for j in 0..4 {
                a[(i, 2 + j)] = o.du[j];
            }
            b[(i, 0)] = o.du[4];
            b[(i, 1)] = o.du[5];
        }
        (f, a, b)
    }
}

/// State of [`AugmentedModel`]: `[X, Y, phi, v_x, v_y, omega, delta, D]`.
pub type AugmentedState = SVector<f64, 8>;
/// Input of [`AugmentedModel`]: `[d delta / dt, dD / dt]`.
pub type AugmentedInput = SVector<f64, 2>;

/// The NMPC's model (thesis eq 3.31-3.44): the [`DynamicModel`] with the steering angle and
/// duty cycle as states and their rates as inputs. State `[X, Y, phi, v_x, v_y, omega, delta,
/// D]`, input `[d delta/dt, dD/dt]`:
///
/// ```text
/// [X, Y, phi, v_x, v_y, omega]' = DynamicModel::f([X, Y, phi, v_x, v_y, omega], [delta, D])
///                                                              (3.32-3.37, 3.40-3.44)
/// delta' = d delta/dt                                          (3.38)
/// D'     = dD/dt                                               (3.39)
/// ```
///
/// Errata followed (docs/ERRATA.md): as for the dynamic model (eq 3.36 `+ F_fy cos delta`, eq 3.37
/// `F_fy`, eq 3.40-3.41 `alpha_f`/`alpha_r`), and eq 3.43 prints `phi l_r`: read
/// `omega l_r`, omega the yaw rate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AugmentedModel {
    dynamic: DynamicModel,
}

impl AugmentedModel {
    /// Number of states.
    pub const NX: usize = 8;
    /// Number of inputs.
    pub const NU: usize = 2;
    /// State index of X \[m\].
    pub const X: usize = 0;
    /// State index of Y \[m\].
    pub const Y: usize = 1;
    /// State index of the heading phi \[rad\].
    pub const PHI: usize = 2;
    /// State index of v_x [m/s].
    pub const VX: usize = 3;
    /// State index of v_y [m/s].
    pub const VY: usize = 4;
    /// State index of the yaw rate omega [rad/s].
    pub const OMEGA: usize = 5;
    /// State index of the steering angle delta \[rad\].
    pub const STEERING: usize = 6;
    /// State index of the duty cycle D [-].
    pub const DUTY: usize = 7;
    /// Input index of the steering rate d delta / dt [rad/s].
    pub const STEERING_RATE: usize = 0;
    /// Input index of the duty-cycle rate dD / dt [1/s].
    pub const DUTY_RATE: usize = 1;

    /// The model of a parameter set.
    pub fn new(p: &CarParams) -> Self {
        Self {
            dynamic: DynamicModel::new(p),
        }
    }

    /// The underlying dynamic model.
    pub fn dynamic(&self) -> &DynamicModel {
        &self.dynamic
    }

    /// Splits an augmented state into the dynamic model's state and input.
    #[inline]
    pub fn split(x: &AugmentedState) -> (DynamicState, DynamicInput) {
        (
            x.fixed_rows::<6>(0).into_owned(),
            x.fixed_rows::<2>(6).into_owned(),
        )
    }

    /// Joins a dynamic state and its input `[delta, D]` into an augmented state.
    #[inline]
    pub fn join(x: &DynamicState, u: &DynamicInput) -> AugmentedState {
        let mut z = AugmentedState::zeros();
        z.fixed_rows_mut::<6>(0).copy_from(x);
        z.fixed_rows_mut::<2>(6).copy_from(u);
        z
    }
}

impl OdeModel<8, 2> for AugmentedModel {
    #[inline]
    fn f(&self, x: &AugmentedState, u: &AugmentedInput) -> AugmentedState {
        let d = self.dynamic.rhs(x[2], x[3], x[4], x[5], x[6], x[7]);
        SVector::from([d[0], d[1], d[2], d[3], d[4], d[5], u[0], u[1]])
    }

    #[inline]
    fn f_and_jacobians(
        &self,
        x: &AugmentedState,
        u: &AugmentedInput,
    ) -> (AugmentedState, SMatrix<f64, 8, 8>, SMatrix<f64, 8, 2>) {
        let out = self.dynamic.rhs_dual(x[2], x[3], x[4], x[5], x[6], x[7]);
        let mut f = SVector::zeros();
        let mut a = SMatrix::zeros();
        for (i, o) in out.iter().enumerate() {
            f[i] = o.re;
            for j in 0..6 {
                a[(i, 2 + j)] = o.du[j];
            }
        }
        f[6] = u[0];
        f[7] = u[1];
        let mut b = SMatrix::zeros();
        b[(6, 0)] = 1.0;
        b[(7, 1)] = 1.0;
        (f, a, b)
    }
}
