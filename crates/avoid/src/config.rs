//! `[avoidance]` settings (TOML, `configs/avoid/default.toml` lists every key with its default).

use serde::Deserialize;
use std::path::Path;

/// A settings error: the file and the key, or the line and column of a syntax error (the
/// workspace's one TOML error type).
pub use racecars_config::ConfigError;

/// How obstacles are predicted over the horizon.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Prediction {
    /// The thesis's assumption (section 5.1.1): the current position repeated over the horizon.
    Static,
    /// Beyond the thesis: each obstacle moves along the track at its estimated speed (its
    /// offset from the centre line kept), and line k is occupied where the obstacle is when
    /// the controlled car reaches line k.
    AlongTrack,
}

/// The avoidance settings.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AvoidConfig {
    /// Threat radius d-bar of eq 5.1, m (the thesis: 3 m).
    pub threat_radius_m: f64,
    /// Grid lines N (eq 5.2): across the track at `line_spacing_m` apart from the car on.
    pub lines: usize,
    /// Nodes per line n, equally spaced across the corridor (2..=32).
    pub nodes: usize,
    /// Distance between grid lines along the centre line, m. Lines x spacing should reach the
    /// end of the planner's horizon, or the horizon's end is not narrowed.
    pub line_spacing_m: f64,
    /// alpha of eq 5.16: weight of the heading change (eq 5.8, rad).
    pub angle_weight: f64,
    /// beta of eq 5.16: weight of the segment length (eq 5.14, m).
    pub distance_weight: f64,
    /// gamma of eq 5.16: weight of the deviation from the old path (eq 5.15, in nodes).
    pub deviation_weight: f64,
    /// Beyond the thesis: weight of the deviation from the previous step's new path (nodes),
    /// so that a near-tie does not flip the side from one step to the next.
    pub hysteresis_weight: f64,
    /// Beyond the thesis: cost of a node next to an occupied one on its line (in the units of
    /// `deviation_weight` x nodes), so that the path keeps clear of obstacles' edges and takes
    /// the wide side rather than squeeze through a gap one node wide.
    pub clearance_weight: f64,
    /// Clearance kept between the car's body and an obstacle's, beyond the half lengths and
    /// half widths, m.
    pub margin_m: f64,
    /// Largest heading of a grid segment against the track's direction, deg: bounds how many
    /// nodes the path may move between lines (the car's own turning limit).
    pub max_path_angle_deg: f64,
    /// Lateral acceleration the path may ask for, as a fraction of the car's limit (the
    /// planner's a_y,max): a turn between lines sharper than that allows at the car's speed
    /// costs `turn_weight` times the square of the excess (rad^2).
    pub turn_accel_scale: f64,
    /// See `turn_accel_scale`.
    pub turn_weight: f64,
    /// Heading of the car against an obstacle's that the grown box allows for, deg: a car that
    /// swerves past at an angle reaches further sideways than half its width (its half extent
    /// across is `l/2 sin a + w/2 cos a`).
    pub heading_allowance_deg: f64,
    /// Obstacle motion over the horizon.
    pub prediction: Prediction,
    /// Uncertainty of a predicted obstacle's arrival, s: the predicted box is stretched along
    /// the track by its speed times this plus `time_growth` times the prediction time.
    pub time_margin_s: f64,
    /// See `time_margin_s` (dimensionless).
    pub time_growth: f64,
    /// Acceleration assumed when timing the car's arrival at the lines, m/s^2.
    pub accel_mps2: f64,
    /// Lateral acceleration of the horizon plans made while a threat is about, as a fraction
    /// of the planner's a_y,max: a swerve planned at the tyres' limit leaves the tracker no
    /// room for its error beside an obstacle (1: as the global plan).
    pub plan_a_y_scale: f64,
    /// Racing: a faster car alongside (overlapping along the track, closing) is let by: the
    /// car lifts off (D = 0, a blockage at its own place moving at the other car's speed)
    /// until the other is ahead, instead of racing it into the next corner side by side,
    /// where the one outside is squeezed off the track. False: drive on beside it (the
    /// default).
    pub yield_to_faster: bool,
}

impl Default for AvoidConfig {
    fn default() -> Self {
        AvoidConfig {
            threat_radius_m: 3.0,
            lines: 40,
            nodes: 14,
            line_spacing_m: 0.05,
            angle_weight: 0.5,
            distance_weight: 0.5,
            deviation_weight: 20.0,
            hysteresis_weight: 2.0,
            clearance_weight: 40.0,
            margin_m: 0.015,
            max_path_angle_deg: 45.0,
            heading_allowance_deg: 15.0,
            turn_accel_scale: 0.8,
            turn_weight: 8000.0,
            prediction: Prediction::AlongTrack,
            time_margin_s: 0.05,
            time_growth: 0.05,
            accel_mps2: 4.0,
            plan_a_y_scale: 1.0,
            yield_to_faster: false,
        }
    }
}

impl AvoidConfig {
    /// Parse and validate; `file` names the source in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, ConfigError> {
        let cfg: AvoidConfig = racecars_config::parse(text, file)?;
        cfg.validate(file)?;
        Ok(cfg)
    }

    /// Read, parse and validate a file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let (text, file) = racecars_config::read(path)?;
        Self::from_toml_str(&text, &file)
    }

    /// Check every value's range; the error names the key.
    pub fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let bad = |key: &str, reason: String| ConfigError::invalid(file, None, key, reason);
        let check = |key: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(bad(key, format!("must be in [{lo}, {hi}], got {v}")))
            }
        };
        check("threat_radius_m", self.threat_radius_m, 0.0, 1000.0)?;
        if !(2..=1000).contains(&self.lines) {
            return Err(bad(
                "lines",
                format!("must be in [2, 1000], got {}", self.lines),
            ));
        }
        if !(2..=32).contains(&self.nodes) {
            return Err(bad(
                "nodes",
                format!("must be in [2, 32], got {}", self.nodes),
            ));
        }
        check("line_spacing_m", self.line_spacing_m, 0.005, 10.0)?;
        check("angle_weight", self.angle_weight, 0.0, 1e6)?;
        check("distance_weight", self.distance_weight, 0.0, 1e6)?;
        check("deviation_weight", self.deviation_weight, 0.0, 1e6)?;
        check("hysteresis_weight", self.hysteresis_weight, 0.0, 1e6)?;
        check("clearance_weight", self.clearance_weight, 0.0, 1e6)?;
        check("margin_m", self.margin_m, 0.0, 1.0)?;
        check("max_path_angle_deg", self.max_path_angle_deg, 1.0, 89.0)?;
        check(
            "heading_allowance_deg",
            self.heading_allowance_deg,
            0.0,
            89.0,
        )?;
        check("time_margin_s", self.time_margin_s, 0.0, 10.0)?;
        check("time_growth", self.time_growth, 0.0, 10.0)?;
        check("accel_mps2", self.accel_mps2, 0.01, 100.0)?;
        check("turn_accel_scale", self.turn_accel_scale, 0.01, 10.0)?;
        check("turn_weight", self.turn_weight, 0.0, 1e9)?;
        check("plan_a_y_scale", self.plan_a_y_scale, 0.1, 1.0)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_text_gives_the_defaults() {
        assert_eq!(
            AvoidConfig::from_toml_str("", "x.toml").unwrap(),
            AvoidConfig::default()
        );
    }

    #[test]
    fn errors_name_the_file_and_the_key_or_line() {
        let e = AvoidConfig::from_toml_str("nodes = 40\n", "a.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("a.toml") && e.contains("`nodes`"), "{e}");
        let e = AvoidConfig::from_toml_str("margin_m = -1\n", "b.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("b.toml") && e.contains("margin_m"), "{e}");
        let e = AvoidConfig::from_toml_str("\nnodez = 3\n", "c.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("c.toml") && e.contains("nodez"), "{e}");
        let e = AvoidConfig::from_toml_str("\n\nlines = = 3\n", "d.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("d.toml:3:"), "{e}");
        let e = AvoidConfig::from_toml_str("prediction = \"psychic\"\n", "e.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("e.toml") && e.contains("psychic"), "{e}");
    }
}
