//! The real-time iteration NMPC (thesis section 3.1.6 and 3.3): direct multiple shooting,
//! Gauss-Newton Hessian, RK4 with exact sensitivities, one SQP iteration per sample, split
//! into a preparation and a feedback phase.

use std::f64::consts::TAU;
use std::time::{Duration, Instant};

use nalgebra::{SMatrix, SVector};
use racecars_model::{Bounds, CarParams, rk4_substeps, rk4_substeps_with_sensitivities};

use crate::config::{ActuatorReference, ConfigError, Preset, TrackRows};
use crate::model::{KinematicTracking, Measurement, SlipModel, TrackingModel};
use crate::qp::{LqProblem, QpOutcome, QpStatus, RiccatiIpm};
use crate::reference::{Reference, StageBorder};

/// General rows per stage of the NMPC's QP: the track's border slab.
pub const NG: usize = 1;

/// What the car is told: steering angle \[rad\] and duty cycle, always finite and inside the
/// car's bounds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Command {
    /// Steering angle \[rad\], positive left.
    pub steering: f64,
    /// Duty cycle \[-\].
    pub duty_cycle: f64,
}

/// How a control step ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepStatus {
    /// The QP was solved and its first input applied.
    Solved,
    /// The QP failed (or the state or the result was not finite): the shifted previous
    /// solution is applied, for the `step`-th consecutive sample (`step <= k`).
    Fallback {
        /// Consecutive failed samples, 1-based.
        step: u32,
    },
    /// More than `k` consecutive failures (or no plan at all): the motor is cut (D = 0) and
    /// the steering held. The VCU must report this.
    Stopped,
}

/// Wall-clock times of one control step's two phases.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Timings {
    /// Preparation phase (shift, linearisation, QP set-up), before the state arrives.
    pub preparation: Duration,
    /// Feedback phase (embed the state, solve the QP, form the command).
    pub feedback: Duration,
}

impl Timings {
    /// Preparation plus feedback.
    pub fn total(&self) -> Duration {
        self.preparation + self.feedback
    }
}

/// The outcome of one control step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepReport {
    /// How the step ended.
    pub status: StepStatus,
    /// The command to send (finite, inside the car's bounds).
    pub command: Command,
    /// The first input of the plan `[d delta / dt, dD / dt]` (of the fallback plan when
    /// not solved).
    pub rates: [f64; 2],
    /// How the QP ended (`None`: not run, the state was not finite or there was no plan).
    pub qp_status: Option<QpStatus>,
    /// Interior-point iterations of the QP.
    pub qp_iterations: u32,
    /// The largest violation of a border row the solved plan accepts over its horizon \[m\]
    /// (its soft slack; 0: the plan keeps the body inside the borders and margins).
    pub border_slack_m: f64,
    /// Phase times.
    pub timings: Timings,
}

/// Why a reference was refused by [`Nmpc::prepare`] (the previous one, shifted, is used).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ReferenceError {
    /// The buffer is for another horizon.
    #[error("reference for horizon {found}, the controller's is {expected}")]
    WrongHorizon {
        /// The controller's N.
        expected: usize,
        /// The reference's N.
        found: usize,
    },
    /// A value is NaN or infinite.
    #[error("reference has a non-finite value")]
    NonFinite,
}

/// The NMPC tracker on a [`TrackingModel`] with `NX` states: the thesis's controller on the
/// lateral-slip model ([`SlipNmpc`]) and the no-slip baseline ([`KinematicNmpc`]).
///
/// The optimal control problem (eq 3.47, discretised by direct multiple shooting):
///
/// ```text
/// minimise   sum_(k<N) |xi_k - xi_r,k|^2_Q + |u_k|^2_R  +  |xi_N - xi_r,N|^2_W  + border slacks
/// subject to xi_0 = measured state,  xi_(k+1) = RK4(xi_k, u_k, Ts),
///            delta_L <= delta_k <= delta_U,  D_L <= D_k <= D_U        (eq 3.45-3.46)
///            |u_k| <= rate bounds
///            -right_k + e_r,k <= n_k' (p_k - c_k) <= left_k - e_l,k   (soft; not in the thesis)
/// ```
///
/// (weights as printed, without the factor 1/2 of the QP's convention).
///
/// The last row keeps the body inside the track ([`StageBorder`], filled by the caller at
/// each stage's predicted position): for `k = 1..=N` the border slab along the track's normal
/// `n_k`, shrunk by what the body needs at its predicted heading `phi_k` relative to the
/// border's tangent, `e = l/2 |sin theta| + w/2 |cos theta|` (the box's half extent along
/// `n`), plus the stage's margin, and on the outer side of a bend also by the sag of the
/// border over the body's half extent `e_t` along the tangent, `e_t^2 kappa_b / 2` (the
/// border's curvature `kappa_b = |kappa| / (1 + |kappa| w_out)`). The row is linear in `X, Y`
/// with `n` and `theta` taken at the linearisation point, and soft (preset `[track]`: an L1
/// penalty large enough to be exact, and an L2 one), so that a state already outside leaves
/// a feasible QP that steers back in. MPCC and acados' race_cars put the track into their
/// OCPs the same way; the thesis's NMPC had only the input bounds. One Gauss-Newton
/// SQP step per sample (real-time iteration, section 3.1.6): [`Nmpc::prepare`] shifts the
/// previous solution by one sample, integrates and linearises every stage around it and
/// builds the QP in the deviations; [`Nmpc::feedback`] fixes the deviation of the first
/// state, solves the QP with [`RiccatiIpm`], updates the trajectory and returns the command:
/// the steering and duty cycle the plan reaches at the end of the first sample
/// (`delta_0 + Ts u_0`, clamped into the car's bounds). Headings are unwrapped: the
/// measured heading onto the branch of the prediction, the reference's onto the prediction's
/// and then stage by stage.
///
/// Robustness: a QP that fails (or a non-finite state, reference or result) applies the
/// shifted previous solution for up to `k` samples ([`StepStatus::Fallback`]), then cuts
/// the motor ([`StepStatus::Stopped`]) and restarts the plan from the measured state; the
/// command is always finite and clamped. Nothing allocates after [`Nmpc::new`].
#[derive(Clone, Debug)]
pub struct Nmpc<M: TrackingModel<NX>, const NX: usize> {
    model: M,
    n: usize,
    ts: f64,
    substeps: usize,
    steering: Bounds,
    duty: Bounds,
    rate: [f64; 2],
    actuators: ActuatorReference,
    fallback_steps: u32,
    q: [f64; NX],
    w: [f64; NX],
    r: [f64; 2],
    /// Half length and half width of the car's body \[m\].
    half_body: (f64, f64),
    /// The border rows' settings (penalties scaled by the weights' scale).
    track: TrackRows,
    /// The normal quantile of the preset's violation probability (none: no uncertainty
    /// margin).
    z: Option<f64>,
    /// The state's standard deviations for the coming preparation (none: the preset's).
    state_std: Option<[f64; 6]>,
    /// Per stage: the position block `[S_xx, S_xy, S_yy]` of the propagated covariance.
    sigma_xy: Vec<[f64; 3]>,
    /// Per stage: the uncertainty margin of the border rows of the last preparation, m.
    margins: Vec<f64>,
    /// Linearisation trajectory, then (after feedback) the solution.
    xs: Vec<SVector<f64, NX>>,
    us: Vec<SVector<f64, 2>>,
    /// Reference states of the current QP.
    xref: Vec<SVector<f64, NX>>,
    reference: Reference,
    qp: LqProblem<NX, 2, NG>,
    solver: RiccatiIpm<NX, 2, NG>,
    has_reference: bool,
    initialised: bool,
    /// Whether the solver holds the factorisation of a solved QP of this plan (its gains
    /// feed the covariance's propagation).
    solved_once: bool,
    prepared: bool,
    failures: u32,
    command: Command,
    preparation: Duration,
    last_qp: Option<QpOutcome>,
}

/// The thesis's NMPC on the lateral-slip model (8 states).
pub type SlipNmpc = Nmpc<SlipModel, 8>;
/// The baseline NMPC on the no-slip model (6 states with the actuators).
pub type KinematicNmpc = Nmpc<KinematicTracking, 6>;

impl Nmpc<SlipModel, 8> {
    /// The slip-model controller for a car and a preset.
    pub fn new(car: &CarParams, preset: &Preset) -> Result<Self, ConfigError> {
        Self::with_model(SlipModel::new(car), car, preset)
    }
}

impl Nmpc<KinematicTracking, 6> {
    /// The no-slip baseline for a car and a preset.
    pub fn new(car: &CarParams, preset: &Preset) -> Result<Self, ConfigError> {
        Self::with_model(KinematicTracking::new(car), car, preset)
    }
}

/// `a` moved by whole turns to within half a turn of `target`.
#[inline]
fn unwrap_near(a: f64, target: f64) -> f64 {
    a - TAU * ((a - target) / TAU).round()
}

impl<M: TrackingModel<NX>, const NX: usize> Nmpc<M, NX> {
    const PHI: usize = 2;
    const STEERING: usize = NX - 2;
    const DUTY: usize = NX - 1;

    /// A controller on `model` (built for `car`) with `preset`'s horizon, weights and
    /// bounds; the input bounds are the car's (`limits.steering_rad`, `limits.duty_cycle`),
    /// the rate bounds the preset's or else the car's.
    pub fn with_model(model: M, car: &CarParams, preset: &Preset) -> Result<Self, ConfigError> {
        preset.validate()?;
        let bad = |key: &str, problem: String| ConfigError::Invalid {
            file: format!("car `{}`", car.name),
            line: None,
            key: key.to_string(),
            problem,
        };
        let lim = &car.limits;
        if !(lim.steering_rad.lo < lim.steering_rad.hi && lim.steering_rad.lo.is_finite()) {
            return Err(bad(
                "limits.steering_rad",
                format!("{:?}", lim.steering_rad),
            ));
        }
        if !(lim.duty_cycle.lo <= 0.0 && 0.0 < lim.duty_cycle.hi) {
            return Err(bad(
                "limits.duty_cycle",
                format!("{:?} must contain 0 (the fallback's D)", lim.duty_cycle),
            ));
        }
        let rate = match preset.rates {
            Some(r) => [r.steering_radps, r.duty_per_s],
            None => [lim.steering_rate_radps, lim.duty_rate_per_s],
        };
        if !rate.iter().all(|r| r.is_finite() && *r > 0.0) {
            return Err(bad(
                "limits.*_rate",
                format!("rates {rate:?} must be positive"),
            ));
        }
        let n = preset.horizon;
        let ts = preset.sample_time_s;
        let scale = preset.weight_scale;
        let q = M::weights(&preset.q).map(|v| v * scale);
        let w = M::weights(&preset.w).map(|v| v * scale);
        let r = preset.r.map(|v| v * scale);
        // The model crate's RK4 is stable for 10 ms steps at every speed (its docs).
        let substeps = (ts / 0.01 - 1e-9).ceil().max(1.0) as usize;
        let mut qp = LqProblem::<NX, 2, NG>::new(n);
        let mut track = preset.track;
        track.soft_l1 *= scale;
        track.soft_l2 *= scale;
        let body = &car.body;
        for st in &mut qp.stages {
            st.q = SVector::from(q);
            st.r = SVector::from(r);
        }
        qp.terminal.q = SVector::from(w);
        let mut nmpc = Self {
            model,
            n,
            ts,
            substeps,
            steering: lim.steering_rad,
            duty: lim.duty_cycle,
            rate,
            actuators: preset.actuator_reference,
            fallback_steps: preset.fallback_steps,
            q,
            w,
            r,
            half_body: (0.5 * body.length_m, 0.5 * body.width_m),
            z: track
                .violation_probability
                .map(crate::config::normal_upper_quantile),
            track,
            state_std: None,
            sigma_xy: vec![[0.0; 3]; n + 1],
            margins: vec![0.0; n + 1],
            xs: vec![SVector::zeros(); n + 1],
            us: vec![SVector::zeros(); n],
            xref: vec![SVector::zeros(); n + 1],
            reference: Reference::new(n),
            qp,
            solver: RiccatiIpm::new(n, preset.qp),
            has_reference: false,
            initialised: false,
            solved_once: false,
            prepared: false,
            failures: 0,
            command: Command::default(),
            preparation: Duration::ZERO,
            last_qp: None,
        };
        nmpc.command.duty_cycle = nmpc.duty.clamp(0.0);
        Ok(nmpc)
    }

    /// The horizon N.
    pub fn horizon(&self) -> usize {
        self.n
    }

    /// The sample time Ts \[s\].
    pub fn sample_time(&self) -> f64 {
        self.ts
    }

    /// The model.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// The last command issued (the actuator state the next measurement is combined with).
    pub fn last_command(&self) -> Command {
        self.command
    }

    /// The predicted state of stage `k = 0..=N`: after [`Self::feedback`] the plan of that
    /// sample (stage 0 is the measured state), after [`Self::prepare`] the shifted plan the
    /// QP is linearised around.
    pub fn predicted_state(&self, k: usize) -> &SVector<f64, NX> {
        &self.xs[k]
    }

    /// The planned input of stage `k = 0..N`.
    pub fn predicted_input(&self, k: usize) -> &SVector<f64, 2> {
        &self.us[k]
    }

    /// The reference state of stage `k` of the current QP (with the unwrapped heading).
    pub fn reference_state(&self, k: usize) -> &SVector<f64, NX> {
        &self.xref[k]
    }

    /// How the last feedback's QP ended (`None` if it did not run).
    pub fn last_qp_outcome(&self) -> Option<QpOutcome> {
        self.last_qp
    }

    /// The QP of the last preparation (for inspection and tests).
    pub fn qp(&self) -> &LqProblem<NX, 2, NG> {
        &self.qp
    }

    /// The QP solver (its settings can be changed, e.g. to inject failures in tests).
    pub fn solver_mut(&mut self) -> &mut RiccatiIpm<NX, 2, NG> {
        &mut self.solver
    }

    /// The border rows' settings in use (penalties scaled).
    pub fn track_rows(&self) -> &TrackRows {
        &self.track
    }

    /// The standard deviations of the state `[X, Y, phi, v_x, v_y, omega]` the next
    /// preparation starts its covariance from (the EKF's); `None`: the preset's
    /// `[track] state_std` (and no margin without one). Only used with a
    /// `violation_probability`.
    pub fn set_state_std(&mut self, std: Option<[f64; 6]>) {
        self.state_std = std.filter(|s| s.iter().all(|v| v.is_finite() && *v >= 0.0));
    }

    /// The uncertainty margin `z sqrt(n' Sigma_k n)` of stage `k`'s border rows in the last
    /// preparation, m (0 without one).
    pub fn uncertainty_margin(&self, k: usize) -> f64 {
        self.margins[k]
    }

    /// The position block `[S_xx, S_xy, S_yy]` of the covariance propagated to stage `k` in
    /// the last preparation, m^2 (0 without an uncertainty margin).
    pub fn position_covariance(&self, k: usize) -> [f64; 3] {
        self.sigma_xy[k]
    }

    /// The border row of the predicted state `x` at `b`: `(C row on X, Y, lo, hi)` of
    /// `lo <= n' (p - c) <= hi` with the body's room and the margin taken off (see the type's
    /// docs); lo > hi (a corridor narrower than the car) meets in the middle.
    fn border_row(&self, k: usize, x: &SVector<f64, NX>, b: &StageBorder) -> (f64, f64, f64) {
        let (hl, hw) = self.half_body;
        // The border's tangent t = (n_y, -n_x); theta the heading relative to it.
        let (sin_t, cos_t) = {
            let (sp, cp) = x[Self::PHI].sin_cos();
            // sin(phi - psi), cos(phi - psi) with psi the tangent's angle.
            let (st, ct) = (-b.nx, b.ny);
            (sp * ct - cp * st, cp * ct + sp * st)
        };
        let e_n = hl * sin_t.abs() + hw * cos_t.abs();
        let e_t = hl * cos_t.abs() + hw * sin_t.abs();
        let sag = |w_out: f64| {
            let k = b.kappa.abs();
            if w_out.is_finite() && k > 0.0 {
                0.5 * e_t * e_t * k / (1.0 + k * w_out)
            } else {
                0.0
            }
        };
        // Turning left (kappa > 0) the right border is the outer one.
        let (sag_l, sag_r) = if b.kappa > 0.0 {
            (0.0, sag(b.right))
        } else {
            (sag(b.left), 0.0)
        };
        let room = e_n + b.margin + self.track.margin_m + self.margins[k];
        let mut hi = b.left - room - sag_l;
        let mut lo = -(b.right - room - sag_r);
        if lo > hi {
            let mid = 0.5 * (lo + hi);
            (lo, hi) = (mid, mid);
        }
        let v = b.nx * (x[0] - b.x) + b.ny * (x[1] - b.y);
        (v, lo, hi)
    }

    /// Sets the border row of stage `k` (`k = N`: the terminal stage; none at stage 0, whose
    /// state is fixed).
    fn set_border(&mut self, k: usize) {
        let b = self.reference.borders()[k];
        let on = self.track.enabled && b.is_bounded() && k > 0;
        let (cg, g_lo, g_hi, l1, l2) = if on {
            let (v, lo, hi) = self.border_row(k, &self.xs[k], &b);
            let mut cg = nalgebra::SMatrix::<f64, NG, NX>::zeros();
            cg[(0, 0)] = b.nx;
            cg[(0, 1)] = b.ny;
            (cg, lo - v, hi - v, self.track.soft_l1, self.track.soft_l2)
        } else {
            (
                nalgebra::SMatrix::zeros(),
                f64::NEG_INFINITY,
                f64::INFINITY,
                0.0,
                0.0,
            )
        };
        if k < self.n {
            let st = &mut self.qp.stages[k];
            st.cg = cg;
            (st.g_lo[0], st.g_hi[0], st.soft_l1[0], st.soft_l2[0]) = (g_lo, g_hi, l1, l2);
        } else {
            let t = &mut self.qp.terminal;
            t.cg = cg;
            (t.g_lo[0], t.g_hi[0], t.soft_l1[0], t.soft_l2[0]) = (g_lo, g_hi, l1, l2);
        }
    }

    /// Forgets the plan: the next preparation starts from its reference again.
    pub fn reset(&mut self) {
        self.initialised = false;
        self.solved_once = false;
        self.prepared = false;
        self.failures = 0;
    }

    /// Preparation phase, before the state of the coming sample arrives: takes the reference
    /// of that sample (stage k at `t_0 + k Ts`), shifts the previous solution by one sample,
    /// integrates and linearises every stage around it and builds the QP. A refused
    /// reference leaves the previous one in place, shifted by one sample.
    pub fn prepare(&mut self, reference: &Reference) -> Result<(), ReferenceError> {
        let t0 = Instant::now();
        let result = if reference.horizon() != self.n {
            Err(ReferenceError::WrongHorizon {
                expected: self.n,
                found: reference.horizon(),
            })
        } else if !reference.is_finite() {
            Err(ReferenceError::NonFinite)
        } else {
            self.reference
                .stages_mut()
                .copy_from_slice(reference.stages());
            self.reference
                .borders_mut()
                .copy_from_slice(reference.borders());
            self.has_reference = true;
            Ok(())
        };
        if result.is_err() {
            self.reference.shift();
        }
        if self.has_reference {
            self.prepare_qp();
            self.prepared = true;
        }
        self.preparation = t0.elapsed();
        result
    }

    /// Shift, reference states, linearisation, QP data.
    fn prepare_qp(&mut self) {
        let n = self.n;
        if !self.initialised {
            // First plan: the reference itself (multiple shooting accepts an infeasible
            // initial trajectory), actuators clamped, no input.
            for k in 0..=n {
                let mut x = self
                    .model
                    .reference_state(&self.reference.stages()[k], self.actuators);
                if k > 0 {
                    x[Self::PHI] = unwrap_near(x[Self::PHI], self.xs[k - 1][Self::PHI]);
                }
                x[Self::STEERING] = self.steering.clamp(x[Self::STEERING]);
                x[Self::DUTY] = self.duty.clamp(x[Self::DUTY]);
                self.xs[k] = x;
            }
            for u in &mut self.us {
                *u = SVector::zeros();
            }
            self.initialised = true;
        } else {
            self.xs.rotate_left(1);
            self.us.rotate_left(1);
            if n >= 2 {
                self.us[n - 1] = self.us[n - 2];
            }
            // xs[n] is recomputed below from xs[n - 1] and us[n - 1].
        }
        for k in 0..=n {
            let mut x = self
                .model
                .reference_state(&self.reference.stages()[k], self.actuators);
            let near = if k == 0 {
                self.xs[0][Self::PHI]
            } else {
                self.xref[k - 1][Self::PHI]
            };
            x[Self::PHI] = unwrap_near(x[Self::PHI], near);
            self.xref[k] = x;
        }
        let (slo, shi) = (self.steering.lo, self.steering.hi);
        let (dlo, dhi) = (self.duty.lo, self.duty.hi);
        // The uncertainty margin: the state's covariance from the estimate's standard
        // deviations (the first states of either model are X, Y, phi and the forward speed,
        // then v_y and omega for the slip model), propagated open loop along the plan,
        // Sigma_(k+1) = A_k Sigma_k A_k'.
        let std0 = self
            .state_std
            .or(self.track.state_std)
            .filter(|_| self.z.is_some());
        let mut sigma = SMatrix::<f64, NX, NX>::zeros();
        if let Some(sd) = std0 {
            for (i, s) in sd.iter().enumerate().take(NX.saturating_sub(2).min(6)) {
                sigma[(i, i)] = s * s;
            }
        }
        let z = self.z.unwrap_or(0.0);
        let record_sigma = |k: usize, sigma: &SMatrix<f64, NX, NX>, this: &mut Self| {
            this.sigma_xy[k] = [sigma[(0, 0)], sigma[(0, 1)], sigma[(1, 1)]];
            let b = this.reference.borders()[k];
            let var = b.nx * b.nx * sigma[(0, 0)]
                + 2.0 * b.nx * b.ny * sigma[(0, 1)]
                + b.ny * b.ny * sigma[(1, 1)];
            this.margins[k] = z * var.max(0.0).sqrt();
        };
        for k in 0..n {
            let (xn, a, b) = rk4_substeps_with_sensitivities(
                &self.model,
                &self.xs[k],
                &self.us[k],
                self.ts,
                self.substeps,
            );
            if k == n - 1 {
                // The new last stage: the shifted plan continued with its last input.
                self.xs[n] = xn;
            }
            if std0.is_some() {
                record_sigma(k, &sigma, self);
                // Closed loop: the plan is re-solved every sample, and the last solve's
                // Riccati gains (one stage on, as the plan was shifted) say how its input
                // answers a deviation, A_cl = A + B K.
                let gain = if self.solved_once {
                    self.solver.feedback_gain((k + 1).min(n - 1))
                } else {
                    SMatrix::zeros()
                };
                let a_cl = a + b * gain;
                sigma = a_cl * sigma * a_cl.transpose();
                let m = NX.saturating_sub(2).min(6);
                for (i, q) in self.track.process_std.iter().enumerate().take(m) {
                    sigma[(i, i)] += q * q * self.ts;
                }
                if k == n - 1 {
                    record_sigma(n, &sigma, self);
                }
            } else if k == 0 {
                self.margins.fill(0.0);
                self.sigma_xy.fill([0.0; 3]);
            }
            let xk = &self.xs[k];
            let uk = &self.us[k];
            let st = &mut self.qp.stages[k];
            st.a = a;
            st.b = b;
            st.c = xn - self.xs[k + 1];
            let dx = xk - self.xref[k];
            for i in 0..NX {
                st.q_lin[i] = self.q[i] * dx[i];
            }
            for j in 0..2 {
                st.r_lin[j] = self.r[j] * uk[j];
                st.u_lo[j] = -self.rate[j] - uk[j];
                st.u_hi[j] = self.rate[j] - uk[j];
            }
            if k > 0 {
                st.x_lo[Self::STEERING] = slo - xk[Self::STEERING];
                st.x_hi[Self::STEERING] = shi - xk[Self::STEERING];
                st.x_lo[Self::DUTY] = dlo - xk[Self::DUTY];
                st.x_hi[Self::DUTY] = dhi - xk[Self::DUTY];
            }
        }
        let xn = &self.xs[n];
        let t = &mut self.qp.terminal;
        let dx = xn - self.xref[n];
        for i in 0..NX {
            t.q_lin[i] = self.w[i] * dx[i];
        }
        t.x_lo[Self::STEERING] = slo - xn[Self::STEERING];
        t.x_hi[Self::STEERING] = shi - xn[Self::STEERING];
        t.x_lo[Self::DUTY] = dlo - xn[Self::DUTY];
        t.x_hi[Self::DUTY] = dhi - xn[Self::DUTY];
        for k in 0..=n {
            self.set_border(k);
        }
    }

    /// Feedback phase for a measurement: its state combined with the last command as the
    /// actuator state.
    pub fn feedback(&mut self, measured: &Measurement) -> StepReport {
        let x0 = self
            .model
            .state_from(measured, (self.command.steering, self.command.duty_cycle));
        self.feedback_state(&x0)
    }

    /// Feedback phase for a full model state (actuator states included, clamped into the
    /// car's bounds). Without a [`Self::prepare`] since the last feedback the previous
    /// reference is used, shifted by one sample.
    pub fn feedback_state(&mut self, x0: &SVector<f64, NX>) -> StepReport {
        if !self.prepared && self.has_reference {
            let tp = Instant::now();
            self.reference.shift();
            self.prepare_qp();
            self.preparation = tp.elapsed();
        }
        let t_fb = Instant::now();
        let preparation = if self.has_reference {
            self.preparation
        } else {
            Duration::ZERO
        };
        let planned = self.has_reference;
        self.prepared = false;

        let finite = x0.iter().all(|v| v.is_finite());
        self.last_qp = None;
        let mut qp_status = None;
        let mut qp_iterations = 0;
        let mut border_slack_m = 0.0f64;
        let mut solved = None;
        if finite && planned {
            let mut x = *x0;
            x[Self::STEERING] = self.steering.clamp(x[Self::STEERING]);
            x[Self::DUTY] = self.duty.clamp(x[Self::DUTY]);
            x[Self::PHI] = unwrap_near(x[Self::PHI], self.xs[0][Self::PHI]);
            self.qp.x0 = x - self.xs[0];
            let out = self.solver.solve(&self.qp);
            self.last_qp = Some(out);
            qp_status = Some(out.status);
            qp_iterations = out.iterations;
            if out.status == QpStatus::Solved {
                for k in 0..=self.n {
                    let (lo, hi) = self.solver.soft_slacks(k);
                    border_slack_m = border_slack_m.max(lo[0]).max(hi[0]);
                }
                let u0 = self.us[0] + self.solver.u(0);
                let steering = x[Self::STEERING] + self.ts * u0[0];
                let duty = x[Self::DUTY] + self.ts * u0[1];
                if steering.is_finite() && duty.is_finite() && u0.iter().all(|v| v.is_finite()) {
                    solved = Some((steering, duty, u0));
                }
            }
        }
        let (status, rates) = match solved {
            Some((steering, duty, u0)) => {
                for k in 0..=self.n {
                    self.xs[k] += self.solver.x(k);
                }
                for k in 0..self.n {
                    self.us[k] += self.solver.u(k);
                }
                self.failures = 0;
                self.solved_once = true;
                self.command = Command {
                    steering: self.steering.clamp(steering),
                    duty_cycle: self.duty.clamp(duty),
                };
                (StepStatus::Solved, [u0[0], u0[1]])
            }
            None => {
                self.failures = self.failures.saturating_add(1);
                let next = self.xs.get(1).copied().unwrap_or_else(SVector::zeros);
                let plan_ok = self.initialised && next.iter().all(|v| v.is_finite());
                if planned && plan_ok && self.failures <= self.fallback_steps {
                    // The shifted previous solution: its actuator states one sample on.
                    self.command = Command {
                        steering: self.steering.clamp(next[Self::STEERING]),
                        duty_cycle: self.duty.clamp(next[Self::DUTY]),
                    };
                    let u = self.us[0];
                    (
                        StepStatus::Fallback {
                            step: self.failures,
                        },
                        [u[0], u[1]],
                    )
                } else {
                    let steering = if self.command.steering.is_finite() {
                        self.steering.clamp(self.command.steering)
                    } else {
                        0.0
                    };
                    self.command = Command {
                        steering,
                        duty_cycle: self.duty.clamp(0.0),
                    };
                    if finite && planned {
                        self.restart_from(x0);
                    }
                    (StepStatus::Stopped, [0.0, 0.0])
                }
            }
        };
        StepReport {
            status,
            command: self.command,
            rates,
            qp_status,
            qp_iterations,
            border_slack_m,
            timings: Timings {
                preparation,
                feedback: t_fb.elapsed(),
            },
        }
    }

    /// A new plan from `x0` with zero input rates and the motor off (after a stop).
    fn restart_from(&mut self, x0: &SVector<f64, NX>) {
        let mut x = *x0;
        x[Self::STEERING] = self.steering.clamp(x[Self::STEERING]);
        x[Self::DUTY] = self.duty.clamp(0.0);
        self.xs[0] = x;
        for k in 0..self.n {
            self.us[k] = SVector::zeros();
            let xn = rk4_substeps(
                &self.model,
                &self.xs[k],
                &self.us[k],
                self.ts,
                self.substeps,
            );
            self.xs[k + 1] = if xn.iter().all(|v| v.is_finite()) {
                xn
            } else {
                self.xs[k]
            };
        }
    }
}
