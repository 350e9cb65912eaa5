//! State estimation in the VCU: an extended Kalman filter (EKF) on the dynamic bicycle model
//! (thesis eq 2.35-2.45, [`racecars_model::DynamicModel`]), the filter the thesis's outlook asks
//! for.
//!
//! The VPU's linear filter knows no commands: it differentiates the heading for the yaw rate.
//! The VCU knows every command it sent, so here the VPU's *poses* (X, Y, heading) are fused with
//! the model driven by those commands, and the velocities (v_x, v_y, omega) come from the model
//! and the poses together. Pure computation: times are seconds on one clock the caller chooses
//! (the VCU's own), no I/O, no allocation after [`Ekf::new`].
//!
//! # Model
//! - State `x = [X, Y, phi, v_x, v_y, omega]` (eq 2.34), propagated with RK4
//!   ([`racecars_model::rk4_step_with_sensitivities`]) in substeps of at most
//!   [`EkfConfig::substep_s`]; the discrete Jacobian `F` is the exact derivative of the RK4 step.
//! - Covariance `P+ = F P F' + Q h`, `Q = diag(q_pos^2, q_pos^2, q_yaw^2, q_ax^2, q_ay^2,
//!   q_wdot^2)`: white accelerations standing for what the model does not know (parameter
//!   error, bumps, combined slip).
//! - Inputs: each command takes effect [`EkfConfig::input_delay_s`] after it was sent (the link
//!   and the car's receiver); the steering follows it at the car's servo rate
//!   (`limits.steering_rate_radps`), the duty cycle at once, as `racecars-sim`'s plant does.
//! - Measurement: the pose, `z = [X, Y, phi] + v`, `R = diag(sigma_p^2, sigma_p^2,
//!   sigma_phi^2)`; the heading innovation is wrapped to (-pi, pi]. The update is the Joseph
//!   form and `P` is symmetrised after each step, so it stays symmetric positive definite.
//!
//! # Latency and order
//! A pose is of the moment its frame was exposed (`t_capture`, on the caller's clock), which is
//! in the past when it arrives. The filter keeps the posterior of each of the last
//! [`HISTORY`] poses it fused. A pose newer than the last is fused after propagating to its
//! time (the usual case, O(1)); an older one (a frame that arrived out of order) is fused where
//! it belongs and the poses after it are fused again on top, so the result is the one an
//! in-order arrival gives. A pose older than the whole history is refused and counted
//! ([`EkfCounters::too_old`]). [`Ekf::state_at`] predicts the last posterior to the present
//! under the commands sent meanwhile: this replaces the pass-through filter's latency
//! compensation.
//!
//! # Faults
//! - A pose whose Mahalanobis distance is over [`EkfConfig::gate`] is refused as an outlier; a
//!   run of [`EkfConfig::reset_after_outliers`] of them means the car was moved or the filter
//!   lost it: it restarts from the next pose.
//! - A gap of more than [`EkfConfig::max_gap_s`] between poses (the car unseen) restarts it too.
//! - A non-finite input is refused; a non-finite result (never seen, but checked) restarts it.
//!   The filter never returns NaN.

use nalgebra::{SMatrix, SVector};
use racecars_model::{CarParams, DynamicInput, DynamicModel, DynamicState};

mod config;
pub use config::{EkfConfig, EstimatorError};

/// Posteriors kept for out-of-order poses (at 100 frames/s: the last 0.64 s).
pub const HISTORY: usize = 64;
/// Commands kept (at 100 Hz: the last 2.56 s).
pub const COMMANDS: usize = 256;
/// The longest prediction [`Ekf::state_at`] makes, s (the VCU's watchdog stops the car long
/// before).
pub const MAX_PREDICTION_S: f64 = 0.25;

type Mat6 = SMatrix<f64, 6, 6>;
type Mat3 = SMatrix<f64, 3, 3>;
type Mat36 = SMatrix<f64, 3, 6>;

/// A pose measurement: where the camera saw the car.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// X, m.
    pub x: f64,
    /// Y, m.
    pub y: f64,
    /// Heading, rad (any branch).
    pub yaw: f64,
}

/// What the filter knows of the car at one time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// The time it is of, s.
    pub t: f64,
    /// `[X, Y, phi, v_x, v_y, omega]`; phi in (-pi, pi].
    pub state: [f64; 6],
    /// The steering angle the filter believes the servo has reached, rad.
    pub steering: f64,
    /// The duty cycle in force.
    pub duty_cycle: f64,
    /// Standard deviations of the state's six components (from P's diagonal).
    pub std: [f64; 6],
}

/// Counts of what the filter did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EkfCounters {
    /// Poses fused.
    pub fused: u64,
    /// Poses fused out of order (older than the newest fused one).
    pub reordered: u64,
    /// Poses refused: older than the history.
    pub too_old: u64,
    /// Poses refused: the same capture time as one fused already.
    pub duplicates: u64,
    /// Poses refused as outliers (Mahalanobis gate).
    pub outliers: u64,
    /// Poses or commands refused: not finite.
    pub non_finite: u64,
    /// Restarts (first pose, gap, outlier run, non-finite result).
    pub restarts: u64,
}

/// One fused pose and the posterior after it.
#[derive(Clone, Copy, Debug)]
struct Node {
    t: f64,
    z: Pose,
    x: DynamicState,
    p: Mat6,
    /// The servo's angle at `t`.
    steering: f64,
}

/// A command as it acts on the car: from `t` on (sent time plus the input delay).
#[derive(Clone, Copy, Debug)]
struct Cmd {
    t: f64,
    steering: f64,
    duty: f64,
}

/// The extended Kalman filter. See the crate documentation.
pub struct Ekf {
    cfg: EkfConfig,
    model: DynamicModel,
    steering_rate: f64,
    steering_bounds: (f64, f64),
    duty_bounds: (f64, f64),
    q: SVector<f64, 6>,
    r: Mat3,
    history: Vec<Node>,
    replay: Vec<Pose>,
    replay_t: Vec<f64>,
    commands: Vec<Cmd>,
    outlier_run: u32,
    counters: EkfCounters,
}

/// `a` wrapped to (-pi, pi].
pub fn wrap_pi(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w <= -PI { w + TAU } else { w }
}

impl Ekf {
    /// A filter for `car` (the model it propagates and the servo's rate), not yet started.
    pub fn new(car: &CarParams, cfg: EkfConfig) -> Self {
        let q = SVector::<f64, 6>::from([
            cfg.process_position_std_m.powi(2),
            cfg.process_position_std_m.powi(2),
            cfg.process_yaw_std_rad.powi(2),
            cfg.process_accel_std_mps2.powi(2),
            cfg.process_accel_std_mps2.powi(2),
            cfg.process_yaw_accel_std_radps2.powi(2),
        ]);
        let r = Mat3::from_diagonal(&nalgebra::Vector3::new(
            cfg.position_std_m.powi(2),
            cfg.position_std_m.powi(2),
            cfg.yaw_std_rad.powi(2),
        ));
        let lim = &car.limits;
        Ekf {
            cfg,
            model: DynamicModel::new(car),
            steering_rate: lim.steering_rate_radps,
            steering_bounds: (lim.steering_rad.lo, lim.steering_rad.hi),
            duty_bounds: (lim.duty_cycle.lo, lim.duty_cycle.hi),
            q,
            r,
            history: Vec::with_capacity(HISTORY),
            replay: Vec::with_capacity(HISTORY),
            replay_t: Vec::with_capacity(HISTORY),
            commands: Vec::with_capacity(COMMANDS),
            outlier_run: 0,
            counters: EkfCounters::default(),
        }
    }

    /// The settings.
    pub fn config(&self) -> &EkfConfig {
        &self.cfg
    }

    /// What the filter did so far.
    pub fn counters(&self) -> EkfCounters {
        self.counters
    }

    /// Whether a pose has been fused since the last restart.
    pub fn started(&self) -> bool {
        !self.history.is_empty()
    }

    /// Forget everything but the settings (the car was stopped and may be moved).
    pub fn reset(&mut self) {
        self.history.clear();
        self.commands.clear();
        self.outlier_run = 0;
    }

    /// A command sent at `t_sent` (clamped into the car's bounds, as the car does). Commands
    /// must come in time order; an older one than the last is ignored, as is a non-finite one.
    pub fn on_command(&mut self, t_sent: f64, steering: f64, duty_cycle: f64) {
        if !(t_sent.is_finite() && steering.is_finite() && duty_cycle.is_finite()) {
            self.counters.non_finite += 1;
            return;
        }
        let t = t_sent + self.cfg.input_delay_s;
        if self.commands.last().is_some_and(|c| t < c.t) {
            return;
        }
        if self.commands.len() == COMMANDS {
            self.commands.remove(0);
        }
        self.commands.push(Cmd {
            t,
            steering: steering.clamp(self.steering_bounds.0, self.steering_bounds.1),
            duty: duty_cycle.clamp(self.duty_bounds.0, self.duty_bounds.1),
        });
    }

    /// The command in force at `t` (before the first one: the first one's, or rest).
    fn command_at(&self, t: f64) -> (f64, f64) {
        let i = self.commands.partition_point(|c| c.t <= t);
        match i {
            0 => self
                .commands
                .first()
                .map_or((0.0, 0.0), |c| (c.steering, 0.0)),
            _ => {
                let c = &self.commands[i - 1];
                (c.steering, c.duty)
            }
        }
    }

    /// The next command change strictly after `t`, if any before `until`.
    fn next_change(&self, t: f64, until: f64) -> f64 {
        let i = self.commands.partition_point(|c| c.t <= t);
        match self.commands.get(i) {
            Some(c) if c.t < until => c.t,
            _ => until,
        }
    }

    /// Propagate `(x, P, steering)` from `t0` to `t1 >= t0` under the commands; `p` is `None`
    /// for the mean only.
    fn propagate(
        &self,
        t0: f64,
        t1: f64,
        x: &mut DynamicState,
        mut p: Option<&mut Mat6>,
        steering: &mut f64,
    ) {
        let mut t = t0;
        let hmax = self.cfg.substep_s;
        while t < t1 {
            let seg_end = self.next_change(t, t1);
            let (target, duty) = self.command_at(t);
            let span = seg_end - t;
            let n = (span / hmax).ceil().max(1.0) as usize;
            let h = span / n as f64;
            for _ in 0..n {
                // The servo moves at its rate towards the target over the substep; the model
                // takes the substep's mean angle.
                let turn =
                    (target - *steering).clamp(-self.steering_rate * h, self.steering_rate * h);
                let mid = *steering + 0.5 * turn;
                let u = DynamicInput::new(mid, duty);
                match p.as_deref_mut() {
                    Some(p) => {
                        let (xn, f, _) =
                            racecars_model::rk4_step_with_sensitivities(&self.model, x, &u, h);
                        *p = f * *p * f.transpose() + Mat6::from_diagonal(&(self.q * h));
                        *x = xn;
                    }
                    None => *x = racecars_model::rk4_step(&self.model, x, &u, h),
                }
                *steering += turn;
            }
            t = seg_end;
        }
    }

    fn initial(&self, t: f64, z: Pose, velocity: Option<[f64; 3]>) -> Node {
        let v = velocity
            .filter(|v| v.iter().all(|c| c.is_finite()))
            .unwrap_or([0.0; 3]);
        let c = &self.cfg;
        let p = Mat6::from_diagonal(&SVector::<f64, 6>::from([
            c.position_std_m.powi(2).max(1e-8),
            c.position_std_m.powi(2).max(1e-8),
            c.yaw_std_rad.powi(2).max(1e-8),
            c.initial_speed_std_mps.powi(2),
            c.initial_speed_std_mps.powi(2),
            c.initial_yaw_rate_std_radps.powi(2),
        ]));
        Node {
            t,
            z,
            x: DynamicState::from([z.x, z.y, z.yaw, v[0], v[1], v[2]]),
            p,
            steering: self.command_at(t).0,
        }
    }

    /// Fuse a pose exposed at `t_capture`. `velocity` (`[v_x, v_y, omega]`, the VPU's) is only
    /// used to start the filter. Returns whether the pose was fused.
    pub fn on_pose(&mut self, t_capture: f64, z: Pose, velocity: Option<[f64; 3]>) -> bool {
        if !(t_capture.is_finite() && z.x.is_finite() && z.y.is_finite() && z.yaw.is_finite()) {
            self.counters.non_finite += 1;
            return false;
        }
        let Some(last) = self.history.last().copied() else {
            self.restart(t_capture, z, velocity);
            return true;
        };
        if t_capture - last.t > self.cfg.max_gap_s {
            self.restart(t_capture, z, velocity);
            return true;
        }
        if t_capture > last.t {
            return self.fuse_after(last, t_capture, z, velocity, true);
        }
        // Out of order (or a repeat): find where it belongs.
        if self.history.iter().any(|n| n.t == t_capture) {
            self.counters.duplicates += 1;
            return false;
        }
        let i = self.history.partition_point(|n| n.t < t_capture);
        if i == 0 {
            self.counters.too_old += 1;
            return false;
        }
        // Take the later poses out, fuse this one, then fuse them again.
        self.replay.clear();
        self.replay_t.clear();
        for n in &self.history[i..] {
            self.replay.push(n.z);
            self.replay_t.push(n.t);
        }
        self.history.truncate(i);
        let base = self.history[i - 1];
        let ok = self.fuse_after(base, t_capture, z, None, true);
        self.counters.reordered += 1;
        for k in 0..self.replay.len() {
            let (t, zk) = (self.replay_t[k], self.replay[k]);
            let base = *self.history.last().expect("the base node was kept");
            // Counted once, when it first arrived.
            self.fuse_after(base, t, zk, None, false);
        }
        ok
    }

    /// Start (or restart) from a known state `[X, Y, phi, v_x, v_y, omega]` at `t` with the
    /// given standard deviations (a prior from elsewhere: a start position, a previous run).
    /// Refused (false) when a value is not finite or a deviation not positive.
    pub fn start(&mut self, t: f64, state: [f64; 6], std: [f64; 6]) -> bool {
        if !(t.is_finite()
            && state.iter().all(|v| v.is_finite())
            && std.iter().all(|s| s.is_finite() && *s > 0.0))
        {
            self.counters.non_finite += 1;
            return false;
        }
        self.history.clear();
        self.outlier_run = 0;
        self.counters.restarts += 1;
        self.history.push(Node {
            t,
            z: Pose {
                x: state[0],
                y: state[1],
                yaw: state[2],
            },
            x: DynamicState::from(state),
            p: Mat6::from_diagonal(&SVector::<f64, 6>::from(std.map(|s| s * s))),
            steering: self.command_at(t).0,
        });
        true
    }

    fn restart(&mut self, t: f64, z: Pose, velocity: Option<[f64; 3]>) {
        self.history.clear();
        self.outlier_run = 0;
        self.counters.restarts += 1;
        self.counters.fused += 1;
        let n = self.initial(t, z, velocity);
        self.history.push(n);
    }

    /// Propagate `base` to `t > base.t`, update with `z`, push the posterior. `count`: a pose
    /// arriving (false: one fused again after an out-of-order one).
    fn fuse_after(
        &mut self,
        base: Node,
        t: f64,
        z: Pose,
        velocity: Option<[f64; 3]>,
        count: bool,
    ) -> bool {
        let mut x = base.x;
        let mut p = base.p;
        let mut steering = base.steering;
        self.propagate(base.t, t, &mut x, Some(&mut p), &mut steering);
        // Innovation.
        let y = nalgebra::Vector3::new(z.x - x[0], z.y - x[1], wrap_pi(z.yaw - x[2]));
        let h = Mat36::from_fn(|r, c| if r == c { 1.0 } else { 0.0 });
        let s = h * p * h.transpose() + self.r;
        let Some(s_inv) = s.try_inverse() else {
            self.restart(t, z, velocity);
            return true;
        };
        let d2 = (y.transpose() * s_inv * y)[0];
        // A NaN distance is an outlier too.
        if d2.is_nan() || d2 > self.cfg.gate {
            self.counters.outliers += u64::from(count);
            self.outlier_run += 1;
            if self.outlier_run >= self.cfg.reset_after_outliers {
                self.restart(t, z, velocity);
                return true;
            }
            return false;
        }
        self.outlier_run = 0;
        let k = p * h.transpose() * s_inv;
        x += k * y;
        let i_kh = Mat6::identity() - k * h;
        p = i_kh * p * i_kh.transpose() + k * self.r * k.transpose();
        p = (p + p.transpose()) * 0.5;
        if !(x.iter().all(|v| v.is_finite()) && p.iter().all(|v| v.is_finite())) {
            self.restart(t, z, velocity);
            return true;
        }
        if self.history.len() == HISTORY {
            self.history.remove(0);
        }
        self.history.push(Node {
            t,
            z,
            x,
            p,
            steering,
        });
        self.counters.fused += u64::from(count);
        true
    }

    /// The last posterior (at the newest fused pose's capture time), if started.
    pub fn posterior(&self) -> Option<Estimate> {
        self.history
            .last()
            .map(|n| self.estimate(n.t, &n.x, &n.p, n.steering))
    }

    fn estimate(&self, t: f64, x: &DynamicState, p: &Mat6, steering: f64) -> Estimate {
        let mut state: [f64; 6] = (*x).into();
        state[2] = wrap_pi(state[2]);
        let std = std::array::from_fn(|i| p[(i, i)].max(0.0).sqrt());
        Estimate {
            t,
            state,
            steering,
            duty_cycle: self.command_at(t).1,
            std,
        }
    }

    /// The state at `t` (the present, on the caller's clock): the last posterior predicted under
    /// the commands sent since (at most [`MAX_PREDICTION_S`] ahead). `None` before the first
    /// pose. A `t` before the last posterior gives the posterior.
    pub fn state_at(&self, t: f64) -> Option<Estimate> {
        let n = self.history.last()?;
        let t1 = if t.is_finite() {
            t.clamp(n.t, n.t + MAX_PREDICTION_S)
        } else {
            n.t
        };
        let mut x = n.x;
        let mut steering = n.steering;
        let mut p = n.p;
        self.propagate(n.t, t1, &mut x, Some(&mut p), &mut steering);
        if !(x.iter().all(|v| v.is_finite()) && p.iter().all(|v| v.is_finite())) {
            return self.posterior();
        }
        Some(self.estimate(t1, &x, &p, steering))
    }

    /// The covariance of the last posterior (for tests and diagnostics).
    pub fn covariance(&self) -> Option<[[f64; 6]; 6]> {
        self.history
            .last()
            .map(|n| std::array::from_fn(|r| std::array::from_fn(|c| n.p[(r, c)])))
    }
}

#[cfg(test)]
mod tests;
