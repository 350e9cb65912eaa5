//! The filter's settings: the `[estimator]` table of the VCU's config (every key optional).

use serde::{Deserialize, Serialize};

/// A setting that cannot be used.
#[derive(Debug, thiserror::Error)]
#[error("key `{key}`: {problem}")]
pub struct EstimatorError {
    /// Dotted key under the table, e.g. `position_std_m`.
    pub key: &'static str,
    /// What is wrong, with the value found.
    pub problem: String,
}

/// Settings of [`crate::Ekf`]. The defaults suit the VPU of this project at 30-100 frames/s
/// (see each field); a real camera with more noise wants `position_std_m` and `yaw_std_rad`
/// raised to its measured figures (`vpu eval`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EkfConfig {
    /// Noise of a pose's position, m (1 sigma). Default 0.5 mm: the VPU's 0.19 mm on its own
    /// camera, with room for a real lens's residual distortion.
    pub position_std_m: f64,
    /// Noise of a pose's heading, rad (1 sigma). Default 0.01 rad (the VPU: 0.0037).
    pub yaw_std_rad: f64,
    /// Process noise on X and Y, m/sqrt(s): kinematic model error (default 0.005).
    pub process_position_std_m: f64,
    /// Process noise on the heading, rad/sqrt(s) (default 0.01).
    pub process_yaw_std_rad: f64,
    /// Process noise on v_x and v_y, m/s^2/sqrt(s): force errors of the model (default 0.2).
    pub process_accel_std_mps2: f64,
    /// Process noise on omega, rad/s^2/sqrt(s) (default 1).
    pub process_yaw_accel_std_radps2: f64,
    /// Time from sending a command to the car acting on it, s: the link and the receiver
    /// (default 0: `racecars-sim`'s plant without `input_delay_s`; a Bluetooth link is a few ms).
    pub input_delay_s: f64,
    /// Initial uncertainty of v_x and v_y, m/s (default 0.5).
    pub initial_speed_std_mps: f64,
    /// Initial uncertainty of omega, rad/s (default 3).
    pub initial_yaw_rate_std_radps: f64,
    /// Largest RK4 substep, s (default 0.002).
    pub substep_s: f64,
    /// Mahalanobis distance squared over which a pose is an outlier (default 100: the
    /// chi-square of 3 degrees of freedom passes this with probability below 1e-20, so only a
    /// fault gets there).
    pub gate: f64,
    /// Outliers in a row after which the filter restarts from the next pose (default 5).
    pub reset_after_outliers: u32,
    /// Gap between poses over which the filter restarts, s (default 0.5).
    pub max_gap_s: f64,
}

impl Default for EkfConfig {
    fn default() -> Self {
        EkfConfig {
            position_std_m: 0.0005,
            yaw_std_rad: 0.01,
            process_position_std_m: 0.005,
            process_yaw_std_rad: 0.01,
            process_accel_std_mps2: 0.2,
            process_yaw_accel_std_radps2: 1.0,
            input_delay_s: 0.0,
            initial_speed_std_mps: 0.5,
            initial_yaw_rate_std_radps: 3.0,
            substep_s: 0.002,
            gate: 100.0,
            reset_after_outliers: 5,
            max_gap_s: 0.5,
        }
    }
}

impl EkfConfig {
    /// Every value usable: the first that is not, by key.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        let positive = [
            ("position_std_m", self.position_std_m),
            ("yaw_std_rad", self.yaw_std_rad),
            ("process_position_std_m", self.process_position_std_m),
            ("process_yaw_std_rad", self.process_yaw_std_rad),
            ("process_accel_std_mps2", self.process_accel_std_mps2),
            (
                "process_yaw_accel_std_radps2",
                self.process_yaw_accel_std_radps2,
            ),
            ("initial_speed_std_mps", self.initial_speed_std_mps),
            (
                "initial_yaw_rate_std_radps",
                self.initial_yaw_rate_std_radps,
            ),
            ("gate", self.gate),
            ("max_gap_s", self.max_gap_s),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(EstimatorError {
                    key,
                    problem: format!("must be a finite number > 0, found {v}"),
                });
            }
        }
        if !(self.input_delay_s.is_finite() && (0.0..=0.2).contains(&self.input_delay_s)) {
            return Err(EstimatorError {
                key: "input_delay_s",
                problem: format!("must be in [0, 0.2] s, found {}", self.input_delay_s),
            });
        }
        if !(self.substep_s.is_finite() && self.substep_s > 1e-5 && self.substep_s <= 0.01) {
            return Err(EstimatorError {
                key: "substep_s",
                problem: format!("must be in (1e-5, 0.01] s, found {}", self.substep_s),
            });
        }
        if self.reset_after_outliers == 0 {
            return Err(EstimatorError {
                key: "reset_after_outliers",
                problem: "must be at least 1".into(),
            });
        }
        Ok(())
    }
}
