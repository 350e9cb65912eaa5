//! Simulator settings: plant, start, fake VPU, obstacles. Read from TOML
//! (`configs/sim/*.toml`); every key has a default, so an empty file is a valid one.

use serde::Deserialize;
use std::path::Path;

/// A settings error: the file and the key, or the line and column of a syntax error (the
/// workspace's one TOML error type).
pub use racecars_config::ConfigError;

/// Plant settings.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlantConfig {
    /// Integration rate of the vehicle model, Hz (at least 1000).
    pub rate_hz: f64,
    /// Dead time between a command's arrival and its effect on the actuators, s.
    pub input_delay_s: f64,
    /// Battery factor in (0, 1]: scales the motor's voltage term Cm1 (a flat battery gives
    /// less force at the same duty cycle); the back-EMF term Cm2 is the motor's own.
    pub battery: f64,
    /// Without a command for this long the car's receiver cuts the motor (D = 0), s.
    pub failsafe_timeout_s: f64,
}

impl Default for PlantConfig {
    fn default() -> Self {
        PlantConfig {
            rate_hz: 1000.0,
            input_delay_s: 0.0,
            battery: 1.0,
            failsafe_timeout_s: 0.2,
        }
    }
}

/// Where the controlled car starts.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StartConfig {
    /// Arc length on the centre line, m.
    pub s_m: f64,
    /// Offset to the right of the centre line, m.
    pub offset_m: f64,
    /// Heading relative to the track tangent, rad (positive to the left).
    pub heading_rad: f64,
    /// Initial forward speed, m/s.
    pub speed_mps: f64,
}

impl Default for StartConfig {
    fn default() -> Self {
        StartConfig {
            s_m: 0.0,
            offset_m: 0.0,
            heading_rad: 0.0,
            speed_mps: 0.0,
        }
    }
}

/// The fake VPU: what a camera and Kalman filter would deliver, made from the true state.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FakeVpuConfig {
    /// Estimates per second (100 by default; the thesis's camera ran at 40).
    pub rate_hz: f64,
    /// Capture-to-send latency, s.
    pub latency_s: f64,
    /// Probability that a frame is dropped (no estimate sent for it).
    pub dropout: f64,
    /// Noise standard deviation of X and Y, m.
    pub position_std_m: f64,
    /// Noise standard deviation of the yaw, rad.
    pub yaw_std_rad: f64,
    /// Noise standard deviation of v_x and v_y, m/s.
    pub velocity_std_mps: f64,
    /// Noise standard deviation of the yaw rate, rad/s.
    pub yaw_rate_std_radps: f64,
    /// Seed of the noise and dropouts.
    pub seed: u64,
}

impl Default for FakeVpuConfig {
    fn default() -> Self {
        FakeVpuConfig {
            rate_hz: 100.0,
            latency_s: 0.0,
            dropout: 0.0,
            position_std_m: 0.0,
            yaw_std_rad: 0.0,
            velocity_std_mps: 0.0,
            yaw_rate_std_radps: 0.0,
            seed: 1,
        }
    }
}

/// Several controlled cars: their grid, and the race director's rules (`racecars-sim
/// --cars N`, `--race-laps L`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RaceConfig {
    /// Distance along the track between two grid places, m (car k starts k times this
    /// behind car 0).
    pub grid_spacing_m: f64,
    /// Grid places alternate sides: this far right of the centre line for odd k, left for
    /// even k > 0, m.
    pub grid_offset_m: f64,
    /// The lights go out this long after every car has had a command (its VCU is up), s of
    /// simulation time; until then every car is held (D = 0).
    pub lights_s: f64,
    /// Time added to a car's race time per contact it caused (it was behind the other car,
    /// by race progress, when the contact began: it ran into it), s.
    pub penalty_per_contact_s: f64,
    /// After the winner finishes, the others finish when they next cross the line, or at
    /// most this long after the winner, s of simulation time.
    pub finish_window_s: f64,
}

impl Default for RaceConfig {
    fn default() -> Self {
        RaceConfig {
            grid_spacing_m: 0.25,
            grid_offset_m: 0.06,
            lights_s: 1.0,
            penalty_per_contact_s: 5.0,
            finish_window_s: 30.0,
        }
    }
}

/// The line an obstacle car drives along.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObstacleLine {
    /// At a constant offset from the centre line (`offset_m`), at `speed_mps`.
    #[default]
    Centre,
    /// The controlled car's racing line (given to the world by its caller: `vcu simulate`
    /// plans it, `racecars-sim --raceline FILE` reads it), at `pace` times the line's own
    /// speed profile.
    Racing,
}

/// Another car on the track: parked, driving along the centre line at a set speed (negative:
/// against the driving direction), or driving the racing line at a fraction of its pace.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObstacleConfig {
    /// Starting arc length, m.
    pub s_m: f64,
    /// Offset to the right of the centre line, m (line "centre").
    pub offset_m: f64,
    /// Speed along the track, m/s (line "centre"; 0: parked; negative: towards the
    /// controlled car; the thesis used 0.25 m/s).
    pub speed_mps: f64,
    /// Which line it drives.
    pub line: ObstacleLine,
    /// Fraction of the racing line's speed (line "racing").
    pub pace: f64,
    /// Body length, m.
    pub length_m: f64,
    /// Body width, m.
    pub width_m: f64,
    /// Taken off the track at this simulation time, s (a cleared blockage); never by default.
    pub remove_at_s: Option<f64>,
}

impl Default for ObstacleConfig {
    fn default() -> Self {
        ObstacleConfig {
            s_m: 0.0,
            offset_m: 0.0,
            speed_mps: 0.0,
            line: ObstacleLine::Centre,
            pace: 1.0,
            length_m: 0.1,
            width_m: 0.05,
            remove_at_s: None,
        }
    }
}

/// An obstacle scene (`configs/obstacles/*.toml`): the `[[obstacles]]` of a simulator settings
/// file on their own, so that a scene can be put on any track, car and settings.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SceneConfig {
    /// What the scene is (free text, for the reports).
    pub description: String,
    /// The obstacle cars, at most `racecars_protocol::MAX_OBSTACLES`.
    pub obstacles: Vec<ObstacleConfig>,
}

impl SceneConfig {
    /// Parse and validate; `file` names the source in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, ConfigError> {
        let cfg: SceneConfig = parse(text, file)?;
        validate_obstacles(&cfg.obstacles, file)?;
        Ok(cfg)
    }

    /// Read, parse and validate a file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let (text, file) = read(path)?;
        Self::from_toml_str(&text, &file)
    }
}

use racecars_config::{parse, read};

fn range_check(file: &str, key: &str, v: f64, lo: f64, hi: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            file,
            None,
            key,
            format!("must be in [{lo}, {hi}], got {v}"),
        ))
    }
}

/// The obstacle list's checks, shared by settings and scene files; errors name the key.
fn validate_obstacles(obstacles: &[ObstacleConfig], file: &str) -> Result<(), ConfigError> {
    if obstacles.len() > racecars_protocol::MAX_OBSTACLES {
        return Err(ConfigError::invalid(
            file,
            None,
            "obstacles",
            format!(
                "at most {} obstacles, got {}",
                racecars_protocol::MAX_OBSTACLES,
                obstacles.len()
            ),
        ));
    }
    for (i, o) in obstacles.iter().enumerate() {
        let key = |k: &str| format!("obstacles[{i}].{k}");
        range_check(file, &key("s_m"), o.s_m, -1e6, 1e6)?;
        range_check(file, &key("offset_m"), o.offset_m, -10.0, 10.0)?;
        range_check(file, &key("speed_mps"), o.speed_mps, -20.0, 20.0)?;
        range_check(file, &key("pace"), o.pace, 0.01, 2.0)?;
        range_check(file, &key("length_m"), o.length_m, 0.001, 10.0)?;
        range_check(file, &key("width_m"), o.width_m, 0.001, 10.0)?;
        if let Some(t) = o.remove_at_s {
            range_check(file, &key("remove_at_s"), t, 0.0, 1e9)?;
        }
        if o.line == ObstacleLine::Racing && (o.speed_mps != 0.0 || o.offset_m != 0.0) {
            return Err(ConfigError::invalid(
                file,
                None,
                &key("line"),
                "a car on the racing line takes its offset and speed from the line \
                         (set `pace`), not from `offset_m` / `speed_mps`",
            ));
        }
    }
    Ok(())
}

/// All simulator settings.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// See [`PlantConfig`].
    pub plant: PlantConfig,
    /// See [`StartConfig`].
    pub start: StartConfig,
    /// See [`FakeVpuConfig`].
    pub fake_vpu: FakeVpuConfig,
    /// See [`ObstacleConfig`]; at most `racecars_protocol::MAX_OBSTACLES`.
    pub obstacles: Vec<ObstacleConfig>,
    /// See [`RaceConfig`].
    pub race: RaceConfig,
}

impl SimConfig {
    /// Parse and validate; `file` names the source in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, ConfigError> {
        let cfg: SimConfig = parse(text, file)?;
        cfg.validate(file)?;
        Ok(cfg)
    }

    /// Read, parse and validate a file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let (text, file) = read(path)?;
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
        let p = &self.plant;
        check("plant.rate_hz", p.rate_hz, 1000.0, 100_000.0)?;
        check("plant.input_delay_s", p.input_delay_s, 0.0, 1.0)?;
        if !(p.battery > 0.0 && p.battery <= 1.0) {
            return Err(bad(
                "plant.battery",
                format!("must be in (0, 1], got {}", p.battery),
            ));
        }
        check(
            "plant.failsafe_timeout_s",
            p.failsafe_timeout_s,
            0.001,
            60.0,
        )?;
        let s = &self.start;
        check("start.s_m", s.s_m, -1e6, 1e6)?;
        check("start.offset_m", s.offset_m, -10.0, 10.0)?;
        check(
            "start.heading_rad",
            s.heading_rad,
            -std::f64::consts::PI,
            std::f64::consts::PI,
        )?;
        check("start.speed_mps", s.speed_mps, 0.0, 20.0)?;
        let f = &self.fake_vpu;
        check("fake_vpu.rate_hz", f.rate_hz, 1.0, p.rate_hz)?;
        check("fake_vpu.latency_s", f.latency_s, 0.0, 1.0)?;
        check("fake_vpu.dropout", f.dropout, 0.0, 1.0)?;
        check("fake_vpu.position_std_m", f.position_std_m, 0.0, 1.0)?;
        check("fake_vpu.yaw_std_rad", f.yaw_std_rad, 0.0, 1.0)?;
        check("fake_vpu.velocity_std_mps", f.velocity_std_mps, 0.0, 10.0)?;
        check(
            "fake_vpu.yaw_rate_std_radps",
            f.yaw_rate_std_radps,
            0.0,
            10.0,
        )?;
        validate_obstacles(&self.obstacles, file)?;
        let r = &self.race;
        check("race.grid_spacing_m", r.grid_spacing_m, 0.01, 100.0)?;
        check("race.grid_offset_m", r.grid_offset_m, 0.0, 10.0)?;
        check("race.lights_s", r.lights_s, 0.0, 60.0)?;
        check(
            "race.penalty_per_contact_s",
            r.penalty_per_contact_s,
            0.0,
            3600.0,
        )?;
        check("race.finish_window_s", r.finish_window_s, 0.0, 3600.0)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_file_gives_the_defaults() {
        let c = SimConfig::from_toml_str("", "x.toml").unwrap();
        assert_eq!(c, SimConfig::default());
        assert_eq!(c.fake_vpu.rate_hz, 100.0);
    }

    #[test]
    fn errors_name_file_and_key_or_line() {
        let e = SimConfig::from_toml_str("[plant]\nbattery = 1.5\n", "a.toml").unwrap_err();
        let m = e.to_string();
        assert!(m.contains("a.toml") && m.contains("plant.battery"), "{m}");

        let e = SimConfig::from_toml_str("[[obstacles]]\nspeed_mps = -21\n", "b.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("obstacles[0].speed_mps"), "{e}");

        let e = SimConfig::from_toml_str("[plant]\nrate = 5\n", "c.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("c.toml") && e.contains("rate"),
            "unknown key named: {e}"
        );

        let e = SimConfig::from_toml_str("[plant]\n\nbattery = = 1\n", "d.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("d.toml:3:"), "syntax error names line: {e}");
    }

    #[test]
    fn scene_files_name_the_file_and_key() {
        let e = SceneConfig::from_toml_str("[[obstacles]]\nwidth_m = 0\n", "scene.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("scene.toml") && e.contains("obstacles[0].width_m"),
            "{e}"
        );
        let e = SceneConfig::from_toml_str(
            "[[obstacles]]\nline = \"racing\"\nspeed_mps = 1\n",
            "r.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("r.toml") && e.contains("obstacles[0].line"),
            "{e}"
        );
        let e = SceneConfig::from_toml_str("[[obstacles]]\nline = \"pit\"\n", "p.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("p.toml") && e.contains("pit"), "{e}");
        let ok = SceneConfig::from_toml_str(
            "[[obstacles]]\ns_m = 2\nspeed_mps = -0.25\nremove_at_s = 3\n",
            "ok.toml",
        )
        .expect("valid");
        assert_eq!(ok.obstacles[0].speed_mps, -0.25);
        assert_eq!(ok.obstacles[0].remove_at_s, Some(3.0));
    }
}
