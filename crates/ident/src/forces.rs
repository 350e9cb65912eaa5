//! Axle forces from a logged run (thesis eq 2.46-2.47, generalised).
//!
//! The thesis assumes steady state: eq 2.4 and 2.5 set to zero give
//! `F_fy cos(delta) = m v_x omega l_r / l` (eq 2.46, which prints `F_fy = ... / cos(delta)`
//! with the cosine on the other side: the same) and `F_ry = m v_x omega l_f / l` (eq 2.47).
//! Here the inertial terms are kept: with the body-frame lateral acceleration
//! `a_y = dv_y/dt + v_x omega` and the yaw acceleration `domega/dt`,
//!
//! - `F_fy cos(delta) = (l_r m a_y + I_z domega/dt) / l`,
//! - `F_ry = (l_f m a_y - I_z domega/dt) / l`,
//! - `F_rx = m a_x + F_fy sin(delta)` with `a_x = dv_x/dt - v_y omega` (eq 2.3),
//!
//! which are eq 2.46-2.47 exactly when the state is steady, and stay right when it is not,
//! so a sample need not be perfectly steady to be used. A sample is *quasi-steady* when
//! `|dv_y/dt| <= 0.2 m/s^2` and `|domega/dt| <= 2 rad/s^2`; the lateral fit uses only those,
//! as the thesis does (transients carry the servo's and the camera's timing errors).
//!
//! The second derivatives of noisy poses are noisy (the yaw acceleration from 0.0037 rad of
//! heading noise over a 0.1 s window: several rad/s^2), and choosing samples by a noisy
//! value biases what is chosen (the noise of the term that passes the test is truncated).
//! So the test uses `dv_y/dt` and `domega/dt` smoothed over a window [`STEADY_WINDOW`] times
//! wider, several times less noisy; the yaw acceleration in the forces is that smoothed one
//! too (its term `I_z domega/dt` is a few percent of the forces, and near zero where the fit
//! looks). The rest stays on the narrow window: over the wide one a cubic misses a 4 rad/s
//! arc's acceleration by about 2 %, which biases the forces more than the noise does. Slip
//! angles are eq 2.44-2.45. The steering is the servo's: the logged commands passed through
//! the car file's rate limit, delayed by the link's input delay.

use crate::signals::{derivatives, unwrap};

/// One logged sample: a pose at its capture time and the command in force then.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LogSample {
    /// Capture time, s.
    pub t: f64,
    /// X, m.
    pub x: f64,
    /// Y, m.
    pub y: f64,
    /// Heading, rad.
    pub yaw: f64,
    /// The last steering command sent before `t`, rad.
    pub steering_cmd: f64,
    /// The last duty cycle sent before `t`.
    pub duty_cmd: f64,
}

/// What the mechanical parameters (Table 2.2: weighed and measured, not fitted) are.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mechanics {
    /// m, kg.
    pub mass_kg: f64,
    /// I_z, kg m^2.
    pub yaw_inertia_kgm2: f64,
    /// l_f, m.
    pub lf_m: f64,
    /// l_r, m.
    pub lr_m: f64,
    /// The servo's rate, rad/s.
    pub steering_rate_radps: f64,
    /// Command to actuator delay, s.
    pub input_delay_s: f64,
}

/// Derived quantities of one sample.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ForceSample {
    /// Time, s.
    pub t: f64,
    /// v_x, v_y (m/s), omega (rad/s).
    pub vx: f64,
    /// Body-frame lateral velocity, m/s.
    pub vy: f64,
    /// Yaw rate, rad/s.
    pub omega: f64,
    /// Body-frame accelerations a_x, a_y (m/s^2, with the rotation terms), domega/dt.
    pub ax: f64,
    /// See `ax`.
    pub ay: f64,
    /// Yaw acceleration, rad/s^2.
    pub domega: f64,
    /// dv_y/dt, m/s^2.
    pub dvy: f64,
    /// The servo's angle, rad.
    pub steering: f64,
    /// Duty cycle.
    pub duty: f64,
    /// Slip angles (eq 2.44-2.45), rad.
    pub alpha_f: f64,
    /// See `alpha_f`.
    pub alpha_r: f64,
    /// Lateral axle forces, N.
    pub f_fy: f64,
    /// See `f_fy`.
    pub f_ry: f64,
    /// Longitudinal rear force, N.
    pub f_rx: f64,
    /// Quasi-steady (see the module docs; `dvy` and `domega` are the wide window's).
    pub steady: bool,
    /// The duty cycle did not change by more than [`DUTY_STEADY`] within the smoothing
    /// window: the smoothed acceleration is that of this duty cycle (a step blurs it).
    pub duty_steady: bool,
}

/// See [`ForceSample::duty_steady`].
pub const DUTY_STEADY: f64 = 0.02;

/// Limits of a quasi-steady sample.
pub const STEADY_DVY: f64 = 0.2;
/// See [`STEADY_DVY`].
pub const STEADY_DOMEGA: f64 = 2.0;
/// The steadiness test's window, in smoothing windows.
pub const STEADY_WINDOW: f64 = 3.0;
/// Slower than this a sample is not used, m/s: slip angles are ill-defined near rest, and the
/// model blends into its kinematic branch below 0.5 m/s (`[low_speed]`).
pub const MIN_SPEED: f64 = 0.6;

/// The forces of a run (samples in time order). `half_window_s`: the smoothing window's half
/// width (0.05 s suits 100 frames/s; more for a slower camera).
pub fn forces(log: &[LogSample], m: &Mechanics, half_window_s: f64) -> Vec<ForceSample> {
    if log.len() < 5 {
        return Vec::new();
    }
    let t: Vec<f64> = log.iter().map(|s| s.t).collect();
    let xs: Vec<f64> = log.iter().map(|s| s.x).collect();
    let ys: Vec<f64> = log.iter().map(|s| s.y).collect();
    let yaw = unwrap(&log.iter().map(|s| s.yaw).collect::<Vec<_>>());
    let dx = derivatives(&t, &xs, half_window_s);
    let dy = derivatives(&t, &ys, half_window_s);
    let dp = derivatives(&t, &yaw, half_window_s);
    let wide = STEADY_WINDOW * half_window_s;
    let (dxw, dyw, dpw) = (
        derivatives(&t, &xs, wide),
        derivatives(&t, &ys, wide),
        derivatives(&t, &yaw, wide),
    );
    let steering = servo(log, m);
    let duty: Vec<f64> = log
        .iter()
        .map(|s| duty_at(log, s.t - m.input_delay_s))
        .collect();
    let l = m.lf_m + m.lr_m;
    let mut out = Vec::with_capacity(log.len());
    for i in 0..log.len() {
        let (Some(dx), Some(dy), Some(dp)) = (dx[i], dy[i], dp[i]) else {
            continue;
        };
        let (sp, cp) = dp[0].sin_cos();
        let vx = cp * dx[1] + sp * dy[1];
        let vy = -sp * dx[1] + cp * dy[1];
        let omega = dp[1];
        let ax = cp * dx[2] + sp * dy[2];
        let ay = -sp * dx[2] + cp * dy[2];
        // The steadiness test and the yaw acceleration from the wide window.
        let Some((domega, dvy)) = (match (dxw[i], dyw[i], dpw[i]) {
            (Some(dx), Some(dy), Some(dp)) => {
                let (sp, cp) = dp[0].sin_cos();
                let vxw = cp * dx[1] + sp * dy[1];
                let ayw = -sp * dx[2] + cp * dy[2];
                Some((dp[2], ayw - vxw * dp[1]))
            }
            _ => None,
        }) else {
            continue;
        };
        let delta = steering[i];
        let ffy_cos = (m.lr_m * m.mass_kg * ay + m.yaw_inertia_kgm2 * domega) / l;
        let f_fy = ffy_cos / delta.cos();
        let f_ry = (m.lf_m * m.mass_kg * ay - m.yaw_inertia_kgm2 * domega) / l;
        let f_rx = m.mass_kg * ax + f_fy * delta.sin();
        let v = vx.max(1e-6);
        let (lo, hi) = (
            t.partition_point(|&x| x < t[i] - half_window_s),
            t.partition_point(|&x| x <= t[i] + half_window_s),
        );
        let (dmin, dmax) = duty[lo..hi]
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &d| {
                (a.min(d), b.max(d))
            });
        out.push(ForceSample {
            t: t[i],
            vx,
            vy,
            omega,
            ax,
            ay,
            domega,
            dvy,
            steering: delta,
            duty: duty[i],
            alpha_f: delta - ((omega * m.lf_m + vy) / v).atan(),
            alpha_r: ((omega * m.lr_m - vy) / v).atan(),
            f_fy,
            f_ry,
            f_rx,
            steady: dvy.abs() <= STEADY_DVY && domega.abs() <= STEADY_DOMEGA && vx >= MIN_SPEED,
            duty_steady: dmax - dmin <= DUTY_STEADY,
        });
    }
    out
}

/// The command in force at `t` (the sample at or before it).
fn command_index(log: &[LogSample], t: f64) -> usize {
    log.partition_point(|s| s.t <= t).saturating_sub(1)
}

fn duty_at(log: &[LogSample], t: f64) -> f64 {
    log[command_index(log, t)].duty_cmd
}

/// The servo's angle at each sample: the delayed commands through the rate limit.
fn servo(log: &[LogSample], m: &Mechanics) -> Vec<f64> {
    let mut out = Vec::with_capacity(log.len());
    let mut angle = log[0].steering_cmd;
    let mut prev_t = log[0].t;
    for s in log {
        let target = log[command_index(log, s.t - m.input_delay_s)].steering_cmd;
        let turn = m.steering_rate_radps * (s.t - prev_t).max(0.0);
        angle += (target - angle).clamp(-turn, turn);
        prev_t = s.t;
        out.push(angle);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A steady circle: v = 1.5 m/s on R = 0.5 m, sideslip 0.05 rad, heading noise free.
    #[test]
    fn a_steady_circle_gives_eq_2_46_and_2_47() {
        let (v, r, beta) = (1.5f64, 0.5f64, 0.05f64);
        let w = v / r;
        let m = Mechanics {
            mass_kg: 0.041,
            yaw_inertia_kgm2: 27.8e-6,
            lf_m: 0.029,
            lr_m: 0.033,
            steering_rate_radps: 15.0,
            input_delay_s: 0.0,
        };
        let log: Vec<LogSample> = (0..200)
            .map(|k| {
                let t = k as f64 * 0.01;
                let th = w * t; // the velocity's direction
                LogSample {
                    t,
                    x: r * th.sin(),
                    y: r * (1.0 - th.cos()),
                    yaw: th - beta,
                    steering_cmd: 0.15,
                    duty_cmd: 0.3,
                }
            })
            .collect();
        let f = forces(&log, &m, 0.05);
        let mid = &f[100];
        let l = m.lf_m + m.lr_m;
        // Body frame: v_x = v cos(beta), v_y = v sin(beta); a_y = v omega (centripetal). A
        // cubic over +-50 ms misses a circular arc at 3 rad/s by about (omega h)^4 / 120 =
        // 4e-6 of the value; its second derivative by about (omega h)^2 / 20 = 0.1 %:
        // tolerances 1e-4 on velocities, 3e-4 N (0.3 %) on forces of 0.09 N.
        assert!((mid.vx - v * beta.cos()).abs() < 1e-4, "{mid:?}");
        assert!((mid.vy - v * beta.sin()).abs() < 1e-4, "{mid:?}");
        assert!((mid.omega - w).abs() < 1e-4);
        let fry = m.mass_kg * v * w * m.lf_m / l;
        let ffy = m.mass_kg * v * w * m.lr_m / (l * 0.15f64.cos());
        assert!(
            (mid.f_ry - fry * beta.cos()).abs() < 3e-4,
            "{} {}",
            mid.f_ry,
            fry
        );
        assert!(
            (mid.f_fy - ffy * beta.cos()).abs() < 3e-4,
            "{} {}",
            mid.f_fy,
            ffy
        );
        assert!(mid.steady && mid.duty_steady);
        assert!((mid.alpha_r - ((w * m.lr_m - mid.vy) / mid.vx).atan()).abs() < 1e-12);
    }
}
