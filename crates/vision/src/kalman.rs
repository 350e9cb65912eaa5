//! Linear Kalman filter of thesis section 1.2.3 (eq 1.1-1.8).
//!
//! State (eq 1.2) `z = [x, v_x, y, v_y, theta, omega]` in the track (world)
//! frame; a constant-velocity model per axis with the accelerations
//! `w = [a_x, a_y, omega_dot]` as noise. Measurement `[x, y, theta]` (eq 1.7).
//!
//! What is coded differently from the printed thesis (docs/ERRATA.md and plain
//! Kalman filtering):
//! - Q (eq 1.5) is `B diag(var a_x, var a_y, var omega_dot) B^T`: the inner
//!   matrix is diagonal and 3x3 (one entry per noise input), not the printed
//!   2x2 with a stray 1.
//! - R (eq 1.7) is `diag(var x, var y, var theta)`, without the stray 1.
//! - The gain (eq 1.6) is the optimal `G = P C^T (C P C^T + R)^-1` with the
//!   predicted P; the printed `P C^T R^-1` equals it only with the *updated* P,
//!   which is not yet known at that point.
//! - The update (eq 1.8) is `z + G (y - C z)` with the measurement `y`, and the
//!   covariance update, which the thesis leaves out, is the Joseph form
//!   `(I - G C) P (I - G C)^T + G R G^T` (stays symmetric, positive).
//! - A and B (eq 1.1, 1.3) carry the frame interval `dt` of each step, so a
//!   late or dropped frame is predicted over its true interval.
//! - Heading wrap-around: the heading innovation is wrapped to (-pi, pi], and
//!   the state's heading is wrapped after every predict and update.
//!
//! All matrices are fixed-size (`nalgebra::SMatrix`): no allocation per frame.

use nalgebra::{Matrix3, Matrix6, Matrix6x3, SMatrix, Vector3, Vector6};
use thiserror::Error;

use crate::heading::wrap_angle;

/// Indices into the state vector (eq 1.2).
pub mod index {
    /// x position, m.
    pub const X: usize = 0;
    /// World-frame x velocity, m/s.
    pub const VX: usize = 1;
    /// y position, m.
    pub const Y: usize = 2;
    /// World-frame y velocity, m/s.
    pub const VY: usize = 3;
    /// Heading, rad.
    pub const THETA: usize = 4;
    /// Yaw rate, rad/s.
    pub const OMEGA: usize = 5;
}
use index::*;

/// Output matrix C (eq 1.7): picks x, y, theta out of the state.
type OutputMatrix = SMatrix<f64, 3, 6>;

/// Variances of the filter (eq 1.5, 1.7) and its track-keeping limits.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KalmanConfig {
    /// var(a_x), (m/s^2)^2: process noise of eq 1.5.
    pub var_accel_x: f64,
    /// var(a_y), (m/s^2)^2: process noise of eq 1.5.
    pub var_accel_y: f64,
    /// var(omega_dot), (rad/s^2)^2: process noise of eq 1.5.
    pub var_yaw_accel: f64,
    /// var(x_mes), m^2: measurement noise of eq 1.7.
    pub var_meas_x: f64,
    /// var(y_mes), m^2: measurement noise of eq 1.7.
    pub var_meas_y: f64,
    /// var(theta_mes), rad^2: measurement noise of eq 1.7.
    pub var_meas_theta: f64,
    /// Initial variance of v_x and v_y at the first measurement, (m/s)^2.
    pub var_initial_velocity: f64,
    /// Initial variance of omega at the first measurement, (rad/s)^2.
    pub var_initial_yaw_rate: f64,
    /// Frames without a measurement that are still predicted
    /// ([`TrackStatus::Coasting`]); one more and the track is
    /// [`TrackStatus::Lost`].
    pub max_coast_frames: u32,
}

impl Default for KalmanConfig {
    /// Values for a 1:43 car seen at 40 Hz: accelerations up to about 10 m/s^2
    /// (docs/ERRATA.md: a_y often above 10 m/s^2), a few millimetres and about one
    /// degree of measurement noise, 5 frames (125 ms) of coasting.
    fn default() -> Self {
        Self {
            var_accel_x: 25.0,
            var_accel_y: 25.0,
            var_yaw_accel: 400.0,
            var_meas_x: 3e-3 * 3e-3,
            var_meas_y: 3e-3 * 3e-3,
            var_meas_theta: 1f64.to_radians().powi(2),
            var_initial_velocity: 4.0,
            var_initial_yaw_rate: 100.0,
            max_coast_frames: 5,
        }
    }
}

/// A setting the filter cannot use, found when the filter is built (a file's errors are
/// `racecars_config::ConfigError`).
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum SettingsError {
    /// A variance is not finite and positive (the name is the field's).
    #[error("kalman config: `{name}` must be finite and > 0, got {value}")]
    Variance {
        /// Field name.
        name: &'static str,
        /// Its value.
        value: f64,
    },
}

/// Bad input to one filter step.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum StepError {
    /// The frame interval is not finite and positive.
    #[error("kalman step: frame interval dt = {0} s must be finite and > 0")]
    Interval(f64),
    /// A measurement component is not finite.
    #[error("kalman step: measurement is not finite: {0:?}")]
    Measurement(Measurement),
}

/// One detection converted to track coordinates (eq 1.7's measured output).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
    /// Heading, rad (any branch; wrapped on use).
    pub theta: f64,
}

/// Where the filter stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackStatus {
    /// No measurement yet (or after [`KalmanFilter::reset`]).
    Uninitialised,
    /// The last frame had a measurement.
    Tracking,
    /// `n` consecutive frames without a measurement, predicted only
    /// (1 <= n <= `max_coast_frames`).
    Coasting(u32),
    /// More than `max_coast_frames` frames without a measurement: the state is
    /// no longer trusted; the next measurement starts a new track.
    Lost,
}

/// The filter's output for the VCU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Track status after this step.
    pub status: TrackStatus,
    /// x, m (world).
    pub x: f64,
    /// y, m (world).
    pub y: f64,
    /// Heading, rad, in (-pi, pi].
    pub theta: f64,
    /// Longitudinal velocity in the body frame, m/s: `cos(theta) v_x + sin(theta) v_y`.
    pub v_x_body: f64,
    /// Lateral velocity in the body frame (positive to the car's left), m/s:
    /// `-sin(theta) v_x + cos(theta) v_y`.
    pub v_y_body: f64,
    /// Yaw rate omega, rad/s.
    pub yaw_rate: f64,
    /// World-frame velocity `[v_x, v_y]`, m/s (the filter's own state).
    pub v_world: [f64; 2],
    /// Diagonal of P in state order `[x, v_x, y, v_y, theta, omega]` (world frame).
    pub variance: [f64; 6],
    /// Variances of `[v_x_body, v_y_body]`: the world velocity block of P
    /// rotated by -theta (the heading's own uncertainty is not propagated).
    pub variance_v_body: [f64; 2],
}

/// The linear Kalman filter (eq 1.1-1.8) with its track status.
#[derive(Debug, Clone)]
pub struct KalmanFilter {
    config: KalmanConfig,
    r: Matrix3<f64>,
    c: OutputMatrix,
    z: Vector6<f64>,
    p: Matrix6<f64>,
    status: TrackStatus,
}

impl KalmanFilter {
    /// A filter with the given variances; refuses a variance that is not
    /// finite and positive.
    pub fn new(config: KalmanConfig) -> Result<Self, SettingsError> {
        let checks = [
            ("var_accel_x", config.var_accel_x),
            ("var_accel_y", config.var_accel_y),
            ("var_yaw_accel", config.var_yaw_accel),
            ("var_meas_x", config.var_meas_x),
            ("var_meas_y", config.var_meas_y),
            ("var_meas_theta", config.var_meas_theta),
            ("var_initial_velocity", config.var_initial_velocity),
            ("var_initial_yaw_rate", config.var_initial_yaw_rate),
        ];
        for (name, value) in checks {
            if !value.is_finite() || value <= 0.0 {
                return Err(SettingsError::Variance { name, value });
            }
        }
        // eq 1.7, diagonal (docs/ERRATA.md).
        let r = Matrix3::from_diagonal(&Vector3::new(
            config.var_meas_x,
            config.var_meas_y,
            config.var_meas_theta,
        ));
        let mut c = OutputMatrix::zeros();
        c[(0, X)] = 1.0;
        c[(1, Y)] = 1.0;
        c[(2, THETA)] = 1.0;
        Ok(Self {
            config,
            r,
            c,
            z: Vector6::zeros(),
            p: Matrix6::zeros(),
            status: TrackStatus::Uninitialised,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &KalmanConfig {
        &self.config
    }

    /// Current status.
    pub fn status(&self) -> TrackStatus {
        self.status
    }

    /// Forgets the track: the next measurement initialises it again.
    pub fn reset(&mut self) {
        self.status = TrackStatus::Uninitialised;
        self.z = Vector6::zeros();
        self.p = Matrix6::zeros();
    }

    /// One frame: predict over `dt` seconds since the previous frame (eq 1.1,
    /// 1.4), then update with the measurement if there is one (eq 1.6, 1.8),
    /// otherwise count the frame as missed (Coasting, then Lost).
    ///
    /// The first measurement (and the first after Lost) initialises the state
    /// at the measured pose with zero velocity and the configured initial
    /// variances; nothing is predicted before it.
    pub fn step(
        &mut self,
        dt: f64,
        measurement: Option<&Measurement>,
    ) -> Result<Estimate, StepError> {
        if !dt.is_finite() || dt <= 0.0 {
            return Err(StepError::Interval(dt));
        }
        if let Some(m) = measurement
            && !(m.x.is_finite() && m.y.is_finite() && m.theta.is_finite())
        {
            return Err(StepError::Measurement(*m));
        }
        match (self.status, measurement) {
            (TrackStatus::Uninitialised | TrackStatus::Lost, Some(m)) => self.initialise(m),
            (TrackStatus::Uninitialised | TrackStatus::Lost, None) => {}
            (_, Some(m)) => {
                self.predict(dt);
                self.update(m);
                self.status = TrackStatus::Tracking;
            }
            (status, None) => {
                let missed = match status {
                    TrackStatus::Coasting(n) => n.saturating_add(1),
                    _ => 1,
                };
                if missed > self.config.max_coast_frames {
                    self.status = TrackStatus::Lost;
                } else {
                    self.predict(dt);
                    self.status = TrackStatus::Coasting(missed);
                }
            }
        }
        Ok(self.estimate())
    }

    /// The current estimate (see [`Estimate`] for the body-frame transformation).
    pub fn estimate(&self) -> Estimate {
        let theta = self.z[THETA];
        let (s, c) = theta.sin_cos();
        let (vx, vy) = (self.z[VX], self.z[VY]);
        // Body velocity = R(-theta) v_world (rotation of the world velocity by -theta).
        let v_x_body = c * vx + s * vy;
        let v_y_body = -s * vx + c * vy;
        let (pxx, pyy, pxy) = (self.p[(VX, VX)], self.p[(VY, VY)], self.p[(VX, VY)]);
        let var_bx = c * c * pxx + s * s * pyy + 2.0 * c * s * pxy;
        let var_by = s * s * pxx + c * c * pyy - 2.0 * c * s * pxy;
        let d = self.p.diagonal();
        Estimate {
            status: self.status,
            x: self.z[X],
            y: self.z[Y],
            theta,
            v_x_body,
            v_y_body,
            yaw_rate: self.z[OMEGA],
            v_world: [vx, vy],
            variance: [d[0], d[1], d[2], d[3], d[4], d[5]],
            variance_v_body: [var_bx, var_by],
        }
    }

    /// The full state `[x, v_x, y, v_y, theta, omega]` (eq 1.2).
    pub fn state(&self) -> &Vector6<f64> {
        &self.z
    }

    /// The full covariance P.
    pub fn covariance(&self) -> &Matrix6<f64> {
        &self.p
    }

    fn initialise(&mut self, m: &Measurement) {
        self.z = Vector6::new(m.x, 0.0, m.y, 0.0, wrap_angle(m.theta), 0.0);
        self.p = Matrix6::from_diagonal(&Vector6::new(
            self.config.var_meas_x,
            self.config.var_initial_velocity,
            self.config.var_meas_y,
            self.config.var_initial_velocity,
            self.config.var_meas_theta,
            self.config.var_initial_yaw_rate,
        ));
        self.status = TrackStatus::Tracking;
    }

    /// eq 1.1 and 1.4 with the noise input matrix B of eq 1.3 for an interval
    /// `dt`: each axis is `[p, v]' = [[1, dt], [0, 1]] [p, v] + [dt^2/2, dt] a`.
    fn predict(&mut self, dt: f64) {
        let mut a = Matrix6::identity();
        a[(X, VX)] = dt;
        a[(Y, VY)] = dt;
        a[(THETA, OMEGA)] = dt;
        let mut b = Matrix6x3::zeros();
        let h = 0.5 * dt * dt;
        b[(X, 0)] = h;
        b[(VX, 0)] = dt;
        b[(Y, 1)] = h;
        b[(VY, 1)] = dt;
        b[(THETA, 2)] = h;
        b[(OMEGA, 2)] = dt;
        // eq 1.5, inner matrix diagonal (docs/ERRATA.md).
        let w = Matrix3::from_diagonal(&Vector3::new(
            self.config.var_accel_x,
            self.config.var_accel_y,
            self.config.var_yaw_accel,
        ));
        let q = b * w * b.transpose();
        // eq 1.1 (the noise has zero mean, so B w drops out of the estimate).
        self.z = a * self.z;
        self.z[THETA] = wrap_angle(self.z[THETA]);
        // eq 1.4
        self.p = a * self.p * a.transpose() + q;
    }

    /// eq 1.6 and 1.8 (corrected, see the module documentation).
    fn update(&mut self, m: &Measurement) {
        let c = &self.c;
        let predicted = c * self.z;
        let mut innovation = Vector3::new(m.x, m.y, m.theta) - predicted;
        innovation[2] = wrap_angle(innovation[2]);
        let s = c * self.p * c.transpose() + self.r;
        // S is symmetric positive definite (R > 0): Cholesky cannot fail for a
        // finite P; if rounding ever made it fail, skip the update rather than panic.
        let Some(chol) = s.cholesky() else {
            return;
        };
        // G = P C^T S^-1, computed as (S^-1 C P)^T.
        let gain: Matrix6x3<f64> = chol.solve(&(c * self.p)).transpose();
        self.z += gain * innovation;
        self.z[THETA] = wrap_angle(self.z[THETA]);
        let i_gc = Matrix6::identity() - gain * c;
        self.p = i_gc * self.p * i_gc.transpose() + gain * self.r * gain.transpose();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{PI, TAU};

    /// Seeded Gaussian noise (SplitMix64 + Box-Muller) so the tests are reproducible.
    struct Noise(u64);
    impl Noise {
        fn uniform(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        }
        fn gauss(&mut self) -> f64 {
            let (u1, u2) = (self.uniform(), self.uniform());
            (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
        }
    }

    const SIGMA_POS: f64 = 3e-3; // 3 mm, the accuracy goal
    const SIGMA_THETA: f64 = 0.02; // about 1.1 deg
    const DT: f64 = 0.025; // 40 Hz

    /// Process noise for the test manoeuvres: accelerations of about 2 m/s^2
    /// (the circle's centripetal 2 m/s^2) and no yaw acceleration.
    fn config() -> KalmanConfig {
        KalmanConfig {
            var_accel_x: 4.0,
            var_accel_y: 4.0,
            var_yaw_accel: 4.0,
            var_meas_x: SIGMA_POS * SIGMA_POS,
            var_meas_y: SIGMA_POS * SIGMA_POS,
            var_meas_theta: SIGMA_THETA * SIGMA_THETA,
            ..KalmanConfig::default()
        }
    }

    struct Run {
        pos_rms: f64,
        theta_rms: f64,
        v_body_rms: [f64; 2],
        v_body_err_max: [f64; 2],
        omega_rms: f64,
    }

    /// Drives `truth(t) -> (x, y, theta, v_x_body, v_y_body, omega)` for `n`
    /// frames with noisy measurements; errors are collected after `settle` frames.
    fn run(n: usize, settle: usize, seed: u64, truth: impl Fn(f64) -> [f64; 6]) -> Run {
        let mut kf = KalmanFilter::new(config()).expect("valid config");
        let mut noise = Noise(seed);
        let (mut se_pos, mut se_th, mut count) = (0.0, 0.0, 0usize);
        let mut v_err = [0.0f64; 2];
        let mut v_se = [0.0f64; 2];
        let mut om_se = 0.0f64;
        for k in 0..n {
            let t = k as f64 * DT;
            let [x, y, th, vbx, vby, om] = truth(t);
            let m = Measurement {
                x: x + SIGMA_POS * noise.gauss(),
                y: y + SIGMA_POS * noise.gauss(),
                theta: wrap_angle(th + SIGMA_THETA * noise.gauss()),
            };
            let e = kf.step(DT, Some(&m)).expect("finite input");
            assert_eq!(e.status, TrackStatus::Tracking);
            if k >= settle {
                se_pos += (e.x - x).powi(2) + (e.y - y).powi(2);
                se_th += wrap_angle(e.theta - th).powi(2);
                v_err[0] = v_err[0].max((e.v_x_body - vbx).abs());
                v_err[1] = v_err[1].max((e.v_y_body - vby).abs());
                v_se[0] += (e.v_x_body - vbx).powi(2);
                v_se[1] += (e.v_y_body - vby).powi(2);
                om_se += (e.yaw_rate - om).powi(2);
                count += 1;
            }
        }
        Run {
            pos_rms: (se_pos / (2 * count) as f64).sqrt(), // per axis
            theta_rms: (se_th / count as f64).sqrt(),
            v_body_rms: v_se.map(|v| (v / count as f64).sqrt()),
            v_body_err_max: v_err,
            omega_rms: (om_se / count as f64).sqrt(),
        }
    }

    #[test]
    fn tracks_a_straight() {
        // 1.5 m/s along a 30-degree line for 10 s.
        let dir: f64 = 30f64.to_radians();
        let v = 1.5;
        let r = run(400, 40, 1, |t| {
            [v * t * dir.cos(), v * t * dir.sin(), dir, v, 0.0, 0.0]
        });
        eprintln!(
            "straight: pos rms {:.2} mm, theta rms {:.3} deg, v_body rms {:.3?} max {:.3?} m/s, omega rms {:.3} rad/s",
            r.pos_rms * 1e3,
            r.theta_rms.to_degrees(),
            r.v_body_rms,
            r.v_body_err_max,
            r.omega_rms
        );
        // Filtering must beat a raw measurement, per axis.
        assert!(r.pos_rms < SIGMA_POS, "position rms {} m", r.pos_rms);
        assert!(r.theta_rms < SIGMA_THETA, "heading rms {} rad", r.theta_rms);
        // After 1 s (40 frames) the velocity has converged: RMS error below
        // 0.06 m/s (4 % of 1.5 m/s; 3 mm noise differentiated at 40 Hz through
        // a filter tuned for 2 m/s^2 gives about 0.04) and no frame off by more
        // than 0.2 m/s (five of those RMS).
        for i in 0..2 {
            assert!(r.v_body_rms[i] < 0.06, "{:?}", r.v_body_rms);
            assert!(r.v_body_err_max[i] < 0.2, "{:?}", r.v_body_err_max);
        }
        // Yaw rate 0 within 0.15 rad/s RMS (heading noise 0.02 rad at 40 Hz).
        assert!(r.omega_rms < 0.15, "omega rms {}", r.omega_rms);
    }

    #[test]
    fn tracks_a_circle() {
        // Radius 0.5 m at 1 m/s (2 rad/s, a_y = 2 m/s^2), counter-clockwise, 4 laps:
        // crosses the heading seam at pi eight times.
        let (radius, v) = (0.5, 1.0);
        let om = v / radius;
        let r = run((4.0 * TAU / om / DT) as usize, 40, 2, |t| {
            let phi = om * t;
            [
                radius * phi.cos(),
                radius * phi.sin(),
                wrap_angle(phi + PI / 2.0),
                v,
                0.0,
                om,
            ]
        });
        eprintln!(
            "circle: pos rms {:.2} mm, theta rms {:.3} deg, v_body rms {:.3?} max {:.3?} m/s, omega rms {:.3} rad/s",
            r.pos_rms * 1e3,
            r.theta_rms.to_degrees(),
            r.v_body_rms,
            r.v_body_err_max,
            r.omega_rms
        );
        assert!(r.pos_rms < SIGMA_POS, "position rms {} m", r.pos_rms);
        assert!(r.theta_rms < SIGMA_THETA, "heading rms {} rad", r.theta_rms);
        // Longitudinal as on the straight (0.06 m/s RMS). Laterally the
        // constant-velocity model lags the 2 m/s^2 centripetal acceleration,
        // a bias of about 0.1 m/s: 0.15 m/s RMS, 0.3 m/s max. A wrong body
        // rotation (sign or angle) would give errors of order 1 m/s.
        assert!(r.v_body_rms[0] < 0.06, "{:?}", r.v_body_rms);
        assert!(r.v_body_rms[1] < 0.15, "{:?}", r.v_body_rms);
        assert!(r.v_body_err_max[0] < 0.3, "{:?}", r.v_body_err_max);
        assert!(r.v_body_err_max[1] < 0.3, "{:?}", r.v_body_err_max);
        // Yaw rate 2 rad/s within 0.15 rad/s RMS.
        assert!(r.omega_rms < 0.15, "omega rms {}", r.omega_rms);
    }

    #[test]
    fn heading_across_the_seam_does_not_jump() {
        // Turning at 1 rad/s through theta = pi; noise-free measurements.
        let mut kf = KalmanFilter::new(config()).expect("valid config");
        let om = 1.0;
        let mut previous: Option<f64> = None;
        for k in 0..200 {
            let t = k as f64 * DT;
            let th = wrap_angle(PI - 1.0 + om * t);
            let m = Measurement {
                x: 0.0,
                y: 0.0,
                theta: th,
            };
            let e = kf.step(DT, Some(&m)).expect("finite input");
            assert!(e.theta > -PI && e.theta <= PI);
            if let Some(p) = previous {
                // One frame turns 0.025 rad; a jump would be about 2 pi.
                let step = wrap_angle(e.theta - p).abs();
                assert!(step < 0.1, "frame {k}: heading step {step}");
            }
            if k > 40 {
                // The yaw rate must not see the seam: within 0.05 rad/s of 1.
                assert!((e.yaw_rate - om).abs() < 0.05, "frame {k}: {}", e.yaw_rate);
            }
            previous = Some(e.theta);
        }
    }

    #[test]
    fn coasting_then_lost_then_reinitialised() {
        let cfg = KalmanConfig {
            max_coast_frames: 3,
            ..config()
        };
        let mut kf = KalmanFilter::new(cfg).expect("valid config");
        // 2 s straight at 1 m/s along x, noise-free.
        let mut e = kf.estimate();
        for k in 0..80 {
            let m = Measurement {
                x: k as f64 * DT,
                y: 0.0,
                theta: 0.0,
            };
            e = kf.step(DT, Some(&m)).expect("finite input");
        }
        let x_last = e.x;
        let var_before = e.variance[0];
        for n in 1..=3 {
            e = kf.step(DT, None).expect("finite dt");
            assert_eq!(e.status, TrackStatus::Coasting(n));
            // Predicted at ~1 m/s: within 5 mm of the constant-velocity path.
            assert!((e.x - (x_last + n as f64 * DT)).abs() < 5e-3, "{}", e.x);
            assert!(
                e.variance[0] > var_before,
                "variance must grow while coasting"
            );
        }
        e = kf.step(DT, None).expect("finite dt");
        assert_eq!(e.status, TrackStatus::Lost);
        assert_eq!(
            kf.step(DT, None).expect("finite dt").status,
            TrackStatus::Lost
        );
        // A new measurement starts a new track at it.
        let m = Measurement {
            x: 5.0,
            y: 1.0,
            theta: 3.0,
        };
        e = kf.step(DT, Some(&m)).expect("finite input");
        assert_eq!(e.status, TrackStatus::Tracking);
        assert_eq!((e.x, e.y, e.theta, e.v_x_body), (5.0, 1.0, 3.0, 0.0));
    }

    #[test]
    fn variable_dt_predicts_over_the_true_interval() {
        let mut kf = KalmanFilter::new(config()).expect("valid config");
        for k in 0..80 {
            let m = Measurement {
                x: k as f64 * DT,
                y: 0.0,
                theta: 0.0,
            };
            kf.step(DT, Some(&m)).expect("finite input");
        }
        let x0 = kf.estimate().x;
        // A frame 3 intervals late: predicted 75 mm ahead, not 25 mm.
        let e = kf.step(3.0 * DT, None).expect("finite dt");
        assert!((e.x - x0 - 3.0 * DT).abs() < 3e-3, "{}", e.x - x0);
    }

    #[test]
    fn body_frame_rotation() {
        // Car heading 90 deg, moving along world +y, sliding to world +x.
        // Body: forward = +y world, left = -x world. So v_x_body = 1, v_y_body = -0.2.
        let mut kf = KalmanFilter::new(config()).expect("valid config");
        for k in 0..200 {
            let t = k as f64 * DT;
            let m = Measurement {
                x: 0.2 * t,
                y: t,
                theta: PI / 2.0,
            };
            kf.step(DT, Some(&m)).expect("finite input");
        }
        let e = kf.estimate();
        // Noise-free constant velocity: converged to 1e-3 m/s after 5 s.
        assert!((e.v_x_body - 1.0).abs() < 1e-3, "{}", e.v_x_body);
        assert!((e.v_y_body + 0.2).abs() < 1e-3, "{}", e.v_y_body);
    }

    #[test]
    fn bad_input_is_refused() {
        let bad = KalmanConfig {
            var_meas_theta: -1.0,
            ..config()
        };
        assert!(matches!(
            KalmanFilter::new(bad),
            Err(SettingsError::Variance {
                name: "var_meas_theta",
                ..
            })
        ));
        let mut kf = KalmanFilter::new(config()).expect("valid config");
        assert_eq!(kf.step(0.0, None), Err(StepError::Interval(0.0)));
        let m = Measurement {
            x: f64::NAN,
            y: 0.0,
            theta: 0.0,
        };
        assert!(matches!(
            kf.step(DT, Some(&m)),
            Err(StepError::Measurement(_))
        ));
        assert_eq!(kf.status(), TrackStatus::Uninitialised);
    }
}
