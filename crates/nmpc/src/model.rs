//! The models the tracker can run on, and how the references and measurements map onto their
//! states: the lateral-slip model of the thesis (eq 3.31-3.44) and the no-slip baseline
//! (eq 2.16-2.19), both with the steering angle and duty cycle appended as states whose
//! rates are the inputs.

use nalgebra::{SMatrix, SVector};
use racecars_model::{AugmentedModel, CarParams, KinematicModel, OdeModel};

use crate::config::ActuatorReference;
use crate::reference::StageReference;

/// A measured (or estimated) state of the car: what a camera and a Kalman filter deliver.
/// The actuator states (steering, duty cycle) are not measured: the tracker uses the values
/// it commanded.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Measurement {
    /// X of the centre of gravity \[m\].
    pub x: f64,
    /// Y \[m\].
    pub y: f64,
    /// Heading \[rad\] (any branch: it is unwrapped against the prediction).
    pub yaw: f64,
    /// Body-frame longitudinal velocity \[m/s\].
    pub vx: f64,
    /// Body-frame lateral velocity \[m/s\].
    pub vy: f64,
    /// Yaw rate \[rad/s\].
    pub yaw_rate: f64,
}

/// A model the NMPC tracks with: an ODE with `NX` states whose first three are `X`, `Y`,
/// `phi` and whose last two are the steering angle and the duty cycle, with inputs
/// `[d delta / dt, dD / dt]`.
pub trait TrackingModel<const NX: usize>: OdeModel<NX, 2> + Clone {
    /// `"slip"` or `"kinematic"`.
    const NAME: &'static str;
    /// State index of the speed along the body axis (`v_x`, or `v`).
    const SPEED: usize;

    /// The reference state of one stage: position and heading of the path, speed, and the
    /// steady-state values of the other states for the path's curvature.
    fn reference_state(&self, r: &StageReference, actuators: ActuatorReference)
    -> SVector<f64, NX>;

    /// The model state for a measurement and the actuator state `(steering, duty)`.
    fn state_from(&self, m: &Measurement, actuators: (f64, f64)) -> SVector<f64, NX>;

    /// This model's weights from the preset's eight, which are on
    /// `[X, Y, phi, v_x, v_y, omega, delta, D]`.
    fn weights(q: &[f64; 8]) -> [f64; NX];
}

/// The thesis's NMPC model (eq 3.31-3.44): [`AugmentedModel`], states
/// `[X, Y, phi, v_x, v_y, omega, delta, D]`.
#[derive(Clone, Debug, PartialEq)]
pub struct SlipModel {
    model: AugmentedModel,
    lr: f64,
    wheelbase: f64,
    car: CarParams,
}

impl SlipModel {
    /// The model of a parameter set.
    pub fn new(car: &CarParams) -> Self {
        Self {
            model: AugmentedModel::new(car),
            lr: car.chassis.lr_m,
            wheelbase: car.chassis.wheelbase_m(),
            car: car.clone(),
        }
    }
}

impl OdeModel<8, 2> for SlipModel {
    #[inline]
    fn f(&self, x: &SVector<f64, 8>, u: &SVector<f64, 2>) -> SVector<f64, 8> {
        self.model.f(x, u)
    }

    #[inline]
    fn f_and_jacobians(
        &self,
        x: &SVector<f64, 8>,
        u: &SVector<f64, 2>,
    ) -> (SVector<f64, 8>, SMatrix<f64, 8, 8>, SMatrix<f64, 8, 2>) {
        self.model.f_and_jacobians(x, u)
    }
}

impl TrackingModel<8> for SlipModel {
    const NAME: &'static str = "slip";
    const SPEED: usize = AugmentedModel::VX;

    /// `omega_r = v kappa`, `v_y,r = l_r omega_r` (the no-slip value: the rear axle moves
    /// along itself), heading `phi_r = phi_path - atan(v_y,r / v)` (the body points inside
    /// the path by the slip angle of the centre of gravity); feedforward actuators
    /// `delta_r = atan(l kappa)` and `D_r` = the duty cycle that holds `v` on a straight.
    fn reference_state(&self, r: &StageReference, actuators: ActuatorReference) -> SVector<f64, 8> {
        if let Some([phi, vx, vy, omega, delta, duty]) = r.full {
            // A dynamic optimum's state (the minimum-time plan): tracked as it is.
            return SVector::from([r.x, r.y, phi, vx, vy, omega, delta, duty]);
        }
        let omega = r.v * r.kappa;
        let vy = self.lr * omega;
        let beta = if r.v.abs() > 1e-3 {
            (vy / r.v).atan()
        } else {
            0.0
        };
        let (delta, duty) = match actuators {
            ActuatorReference::Zero => (0.0, 0.0),
            ActuatorReference::Feedforward => (
                (self.wheelbase * r.kappa).atan(),
                self.car.duty_for_speed(r.v.max(0.0)).unwrap_or(0.0),
            ),
        };
        SVector::from([r.x, r.y, r.phi - beta, r.v, vy, omega, delta, duty])
    }

    fn state_from(&self, m: &Measurement, (steering, duty): (f64, f64)) -> SVector<f64, 8> {
        SVector::from([m.x, m.y, m.yaw, m.vx, m.vy, m.yaw_rate, steering, duty])
    }

    fn weights(q: &[f64; 8]) -> [f64; 8] {
        *q
    }
}

/// The 4-state no-slip model of the thesis's previous controller (eq 2.16-2.19,
/// [`KinematicModel`]) with the steering angle and duty cycle appended as states, as for the
/// slip model, so that both are bounded and rate-limited alike: states
/// `[X, Y, phi, v, delta, D]`, inputs `[d delta / dt, dD / dt]`.
#[derive(Clone, Debug, PartialEq)]
pub struct KinematicTracking {
    model: KinematicModel,
    c1: f64,
    c2: f64,
    car: CarParams,
}

impl KinematicTracking {
    /// The model of a parameter set (Table 2.1's C1, C2 when the file gives them).
    pub fn new(car: &CarParams) -> Self {
        let model = KinematicModel::new(car);
        let (c1, c2) = model.constants();
        Self {
            model,
            c1,
            c2,
            car: car.clone(),
        }
    }
}

impl OdeModel<6, 2> for KinematicTracking {
    #[inline]
    fn f(&self, x: &SVector<f64, 6>, u: &SVector<f64, 2>) -> SVector<f64, 6> {
        let s = SVector::<f64, 4>::new(x[0], x[1], x[2], x[3]);
        let a = SVector::<f64, 2>::new(x[4], x[5]);
        let d = self.model.f(&s, &a);
        SVector::from([d[0], d[1], d[2], d[3], u[0], u[1]])
    }

    #[inline]
    fn f_and_jacobians(
        &self,
        x: &SVector<f64, 6>,
        u: &SVector<f64, 2>,
    ) -> (SVector<f64, 6>, SMatrix<f64, 6, 6>, SMatrix<f64, 6, 2>) {
        let s = SVector::<f64, 4>::new(x[0], x[1], x[2], x[3]);
        let a = SVector::<f64, 2>::new(x[4], x[5]);
        let (d, ja, jb) = self.model.f_and_jacobians(&s, &a);
        let f = SVector::from([d[0], d[1], d[2], d[3], u[0], u[1]]);
        let mut am = SMatrix::<f64, 6, 6>::zeros();
        am.fixed_view_mut::<4, 4>(0, 0).copy_from(&ja);
        am.fixed_view_mut::<4, 2>(0, 4).copy_from(&jb);
        let mut bm = SMatrix::<f64, 6, 2>::zeros();
        bm[(4, 0)] = 1.0;
        bm[(5, 1)] = 1.0;
        (f, am, bm)
    }
}

impl TrackingModel<6> for KinematicTracking {
    const NAME: &'static str = "kinematic";
    const SPEED: usize = KinematicModel::V;

    /// Feedforward steering `delta_r = kappa / C2` (eq 2.18 in a steady turn), heading
    /// `phi_r = phi_path - C1 delta_r` (the velocity points at `phi + C1 delta`, eq 2.16-2.17).
    fn reference_state(&self, r: &StageReference, actuators: ActuatorReference) -> SVector<f64, 6> {
        if let Some([phi, _, _, _, delta, duty]) = r.full {
            return SVector::from([r.x, r.y, phi, r.v, delta, duty]);
        }
        let steady = r.kappa / self.c2;
        let (delta, duty) = match actuators {
            ActuatorReference::Zero => (0.0, 0.0),
            ActuatorReference::Feedforward => {
                (steady, self.car.duty_for_speed(r.v.max(0.0)).unwrap_or(0.0))
            }
        };
        SVector::from([r.x, r.y, r.phi - self.c1 * steady, r.v, delta, duty])
    }

    /// `v` is the speed of the centre of gravity, signed by `v_x`.
    fn state_from(&self, m: &Measurement, (steering, duty): (f64, f64)) -> SVector<f64, 6> {
        let v = m.vx.hypot(m.vy).copysign(m.vx);
        SVector::from([m.x, m.y, m.yaw, v, steering, duty])
    }

    /// `[Q_X, Q_Y, Q_phi, Q_vx, Q_delta, Q_D]`.
    fn weights(q: &[f64; 8]) -> [f64; 6] {
        [q[0], q[1], q[2], q[3], q[6], q[7]]
    }
}
