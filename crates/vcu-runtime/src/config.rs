//! The settings of `vcu run`: one TOML file (see `configs/vcu/default.toml` for every key).
//!
//! Unknown keys are errors; every error names the file, and the key (with its line, from the
//! TOML parser) or the section the checked value came from.
//!
//! **Paths.** A relative path in the file (`track`, `car`, `preset` when it is a file,
//! `planner`, `key_file`, `avoidance.config`) is relative to the directory of the file itself,
//! not to the working directory: `configs/vcu/default.toml` says
//! `track = "../tracks/default.csv"`. Absolute paths are taken as they are. A preset *name*
//! (`preset = "race"`) and the defaults looked up when a key is absent
//! (`configs/planner/<preset>.toml`, `configs/avoid/default.toml`) are found as every `vcu`
//! command finds them, under the working directory; `link.serial.path` is a device, taken
//! as it is.

use crate::realtime::RealtimeConfig;
use anyhow::{Context, Result, bail};
use racecars_protocol::carlink::Calibration;
use serde::Deserialize;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

/// When a control step runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LoopMode {
    /// The VCU's own clock at 1/Ts (100 Hz for Ts = 10 ms).
    Clock,
    /// One step per arriving estimate (the thesis ran at the camera rate); when none arrives
    /// for Ts, a step runs anyway so the watchdog can stop the car.
    Estimates,
}

/// The tracker's model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelChoice {
    /// The lateral-slip model (8 states).
    Slip,
    /// The no-slip baseline.
    Kinematic,
}

/// The estimate socket.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetConfig {
    /// Where StateEstimates arrive (port 0: any free port, printed on stderr).
    pub listen: SocketAddr,
    /// SO_RCVBUF, bytes (the kernel may double or cap it).
    pub recv_buffer_bytes: usize,
    /// SO_REUSEADDR on the estimate socket.
    pub reuse_address: bool,
    /// IP TOS byte of the VCU's outgoing datagrams (DSCP << 2; 0xB8 is DSCP EF), optional.
    pub tos: Option<u32>,
    /// Senders the duplicate filter remembers.
    pub max_senders: usize,
}

impl Default for NetConfig {
    fn default() -> Self {
        NetConfig {
            listen: SocketAddr::from(([127, 0, 0, 1], 7702)),
            recv_buffer_bytes: 1 << 18,
            reuse_address: true,
            tos: None,
            max_senders: 8,
        }
    }
}

/// `[link.sim]`: Commands over UDP to `racecars-sim`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimLinkConfig {
    /// Where the simulator's command socket is.
    pub send_to: SocketAddr,
    /// Send to the source address of the estimates instead (the simulator sends its
    /// estimates from its command socket): for ephemeral ports.
    pub reply_to_sender: bool,
}

impl Default for SimLinkConfig {
    fn default() -> Self {
        SimLinkConfig {
            send_to: SocketAddr::from(([127, 0, 0, 1], 7701)),
            reply_to_sender: false,
        }
    }
}

/// `[link.serial]`: the car's radio module on a tty.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SerialLinkConfig {
    /// The tty, e.g. /dev/rfcomm0.
    pub path: PathBuf,
    /// Baud rate.
    pub baud: u32,
    /// First wait before reopening a port that went away, s (doubled per failure).
    pub backoff_min_s: f64,
    /// Longest wait between reopening attempts, s.
    pub backoff_max_s: f64,
    /// Counts of the frame (protocol::carlink).
    pub calibration: Calibration,
    /// Start even when the port cannot be opened, and keep trying with the backoff (false:
    /// a port that cannot be opened at start is an error).
    pub reconnect: bool,
}

impl Default for SerialLinkConfig {
    fn default() -> Self {
        SerialLinkConfig {
            path: PathBuf::from("/dev/rfcomm0"),
            baud: 115_200,
            backoff_min_s: 0.05,
            backoff_max_s: 2.0,
            calibration: Calibration::default(),
            reconnect: false,
        }
    }
}

/// Which car link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum LinkKind {
    /// UDP to the simulator.
    #[default]
    Sim,
    /// Serial frames to the car.
    Serial,
    /// Log only.
    DryRun,
}

/// `[link]`.
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct LinkConfig {
    /// Which link.
    pub kind: LinkKind,
    /// Its settings when `sim`.
    pub sim: SimLinkConfig,
    /// Its settings when `serial`.
    pub serial: SerialLinkConfig,
}

/// The whole file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Track file.
    pub track: PathBuf,
    /// Car parameter file.
    pub car: PathBuf,
    /// Controller preset: a name in configs/controllers/ or a file.
    pub preset: String,
    /// Planner settings; default as `vcu simulate`.
    #[serde(default)]
    pub planner: Option<PathBuf>,
    /// Tracker model.
    #[serde(default = "default_model")]
    pub model: ModelChoice,
    /// Pre-shared key file (hex) for HMAC-SHA256 datagrams; CRC-32 without.
    #[serde(default)]
    pub key_file: Option<PathBuf>,
    /// An estimate is stale this long after its arrival, s.
    #[serde(default = "default_stale")]
    pub stale_after_s: f64,
    /// When steps run.
    #[serde(rename = "loop", default = "default_loop")]
    pub loop_mode: LoopMode,
    /// Stop after this many laps (none: run until a signal).
    #[serde(default)]
    pub laps: Option<u32>,
    /// Stop after this much wall time, s (none: no limit).
    #[serde(default)]
    pub duration_s: Option<f64>,
    /// Which car this VCU drives: it takes only the estimates whose `car_id` is this one, and
    /// every other car in them is an obstacle (a race; one car alone is car 0).
    #[serde(default)]
    pub car_id: u32,
    /// Drive at this fraction of the car's speed limit, in (0, 1] (a race of cars of
    /// different pace): the plan's speed at every point is scaled by it (a_y,max by its
    /// square and V_limit by it). None: the preset's own profile.
    #[serde(default)]
    pub pace: Option<f64>,
    /// The estimate socket.
    #[serde(default)]
    pub net: NetConfig,
    /// The car link.
    #[serde(default)]
    pub link: LinkConfig,
    /// Real-time flags (all off by default).
    #[serde(default)]
    pub realtime: RealtimeConfig,
    /// Obstacle avoidance (thesis Chapter 5) of the obstacles the estimates carry.
    #[serde(default)]
    pub avoidance: AvoidanceConfig,
    /// The state estimator.
    #[serde(default)]
    pub estimator: EstimatorConfig,
}

/// Which state estimator the VCU runs (`crate::estimator`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum EstimatorKind {
    /// The EKF on the dynamic model, fusing the VPU's poses with the commands sent.
    #[default]
    Ekf,
    /// The VPU's estimate as it is, predicted over its latency.
    Vpu,
}

/// `[estimator]`: `kind`, and the EKF's settings in `[estimator.ekf]` (every key optional;
/// `racecars_estimation::EkfConfig` documents them and their defaults).
#[derive(Debug, Clone, Copy, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorConfig {
    /// Which one.
    pub kind: EstimatorKind,
    /// The EKF's settings (used when `kind = "ekf"`).
    pub ekf: racecars_estimation::EkfConfig,
}

impl EstimatorConfig {
    /// The EKF's settings when it is the EKF.
    pub fn ekf(&self) -> Option<racecars_estimation::EkfConfig> {
        (self.kind == EstimatorKind::Ekf).then_some(self.ekf)
    }
}

/// `[avoidance]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AvoidanceConfig {
    /// Avoid the obstacles of the estimates (on by default).
    pub enabled: bool,
    /// Settings file (default: configs/avoid/default.toml when it exists, else built in).
    pub config: Option<PathBuf>,
}

impl Default for AvoidanceConfig {
    fn default() -> Self {
        AvoidanceConfig {
            enabled: true,
            config: None,
        }
    }
}

fn default_model() -> ModelChoice {
    ModelChoice::Slip
}
fn default_stale() -> f64 {
    0.1
}
fn default_loop() -> LoopMode {
    LoopMode::Clock
}

impl RunConfig {
    /// Parse and check `text`, read from `source` (named in errors). Relative paths are left
    /// as they are here: [`RunConfig::from_file`] makes them relative to the file's directory.
    pub fn from_toml_str(text: &str, source: &str) -> Result<RunConfig> {
        let c: RunConfig = toml::from_str(text).with_context(|| format!("config {source}"))?;
        let bad = |key: &str, why: &str| -> Result<RunConfig> {
            bail!("config {source}: key `{key}`: {why}")
        };
        if !(c.stale_after_s.is_finite() && c.stale_after_s > 0.0 && c.stale_after_s <= 10.0) {
            return bad("stale_after_s", "must be in (0, 10] s");
        }
        if c.laps == Some(0) {
            return bad("laps", "must be at least 1");
        }
        if let Some(d) = c.duration_s
            && !(d.is_finite() && d > 0.0)
        {
            return bad("duration_s", "must be a positive number of seconds");
        }
        if let Some(p) = c.pace
            && !(p.is_finite() && p > 0.0 && p <= 1.0)
        {
            return bad("pace", "must be in (0, 1]");
        }
        if c.net.max_senders == 0 {
            return bad("net.max_senders", "must be at least 1");
        }
        if c.net.tos.is_some_and(|t| t > 255) {
            return bad("net.tos", "is one byte (0..=255)");
        }
        if c.realtime.sched_fifo_priority.is_some_and(|p| p <= 0) {
            return bad(
                "realtime.sched_fifo_priority",
                "must be a positive SCHED_FIFO priority (1..=99 on Linux)",
            );
        }
        if c.realtime.nice.is_some_and(|n| !(-20..=19).contains(&n)) {
            return bad("realtime.nice", "must be a nice value in -20..=19");
        }
        let s = &c.link.serial;
        if s.baud == 0 {
            return bad("link.serial.baud", "must be positive");
        }
        if !(s.backoff_min_s.is_finite() && s.backoff_min_s > 0.0) {
            return bad("link.serial.backoff_min_s", "must be positive");
        }
        if !(s.backoff_max_s.is_finite() && s.backoff_max_s >= s.backoff_min_s) {
            return bad("link.serial.backoff_max_s", "must be >= backoff_min_s");
        }
        if let Err((key, why)) = s.calibration.validate() {
            return bad(&format!("link.serial.calibration.{key}"), &why);
        }
        if let Err(e) = c.estimator.ekf.validate() {
            return bad(&format!("estimator.ekf.{}", e.key), &e.problem);
        }
        Ok(c)
    }

    /// Read and check a file; its relative paths are then relative to its directory.
    pub fn from_file(path: &Path) -> Result<RunConfig> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading config {}", path.display()))?;
        let mut c = Self::from_toml_str(&text, &path.display().to_string())?;
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        c.resolve_paths(dir);
        Ok(c)
    }

    /// Every relative path of the file made relative to `dir` (absolute ones, and a preset
    /// given by name, stay).
    pub fn resolve_paths(&mut self, dir: &Path) {
        let fix = |p: &mut PathBuf| {
            if !p.is_absolute() && dir != Path::new(".") {
                *p = dir.join(&*p);
            }
        };
        fix(&mut self.track);
        fix(&mut self.car);
        for p in [
            self.planner.as_mut(),
            self.key_file.as_mut(),
            self.avoidance.config.as_mut(),
        ]
        .into_iter()
        .flatten()
        {
            fix(p);
        }
        if is_preset_file(&self.preset) {
            let mut p = PathBuf::from(&self.preset);
            fix(&mut p);
            self.preset = p.display().to_string();
        }
    }
}

/// A preset given as a file (a name with an extension or a directory), not by name: the rule
/// of `vcu simulate`'s `preset_path`.
pub fn is_preset_file(preset: &str) -> bool {
    let p = Path::new(preset);
    p.extension().is_some() || p.components().count() > 1
}

#[cfg(test)]
mod tests {
    use super::*;

    const MIN: &str = "track = \"t.csv\"\ncar = \"c.toml\"\npreset = \"constant_mid\"\n";

    #[test]
    fn defaults_of_a_minimal_file() {
        let c = RunConfig::from_toml_str(MIN, "min.toml").expect("valid");
        assert_eq!(c.stale_after_s, 0.1);
        assert_eq!(c.loop_mode, LoopMode::Clock);
        assert_eq!(c.net.listen, "127.0.0.1:7702".parse().unwrap());
        assert_eq!(c.link.kind, LinkKind::Sim);
        assert_eq!(c.link.sim.send_to, "127.0.0.1:7701".parse().unwrap());
        assert_eq!(c.realtime, RealtimeConfig::default(), "real time is opt-in");
    }

    /// The shipped configs/vcu/default.toml says what the defaults are: it must load, and its
    /// estimator settings must be the code's defaults.
    #[test]
    fn the_shipped_default_file_is_the_defaults() {
        let p =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/vcu/default.toml");
        let c = RunConfig::from_file(&p).expect("the shipped default config");
        assert_eq!(c.estimator.kind, EstimatorKind::default());
        assert_eq!(c.estimator.ekf, racecars_estimation::EkfConfig::default());
        assert_eq!(c.stale_after_s, default_stale());
    }

    #[test]
    fn realtime_section() {
        let c = RunConfig::from_toml_str(
            &format!("{MIN}[realtime]\nsched_fifo_priority = 80\ncpu = 1\nmlockall = true\n"),
            "rt.toml",
        )
        .expect("valid");
        assert_eq!(
            c.realtime,
            RealtimeConfig {
                sched_fifo_priority: Some(80),
                cpu: Some(1),
                mlockall: true,
                nice: None,
            }
        );
        let c = RunConfig::from_toml_str(&format!("{MIN}[realtime]\ncpu = 0\n"), "rt.toml")
            .expect("valid");
        assert_eq!(
            (c.realtime.cpu, c.realtime.sched_fifo_priority),
            (Some(0), None)
        );
        assert!(!c.realtime.mlockall);
        for (body, key) in [
            ("sched_fifo_priority = 0", "realtime.sched_fifo_priority"),
            ("cpu = -1", "cpu"),
            ("mlockall = 1", "mlockall"),
            ("priority = 5", "priority"),
        ] {
            let e = RunConfig::from_toml_str(&format!("{MIN}[realtime]\n{body}\n"), "rt.toml")
                .expect_err(body);
            let msg = format!("{e:#}");
            assert!(
                msg.contains("rt.toml") && msg.contains(key),
                "{body}: {msg}"
            );
        }
    }

    #[test]
    fn relative_paths_are_relative_to_the_config_file() {
        let text = "track = \"../tracks/t.csv\"\ncar = \"/abs/car.toml\"\npreset = \"race\"\n\
                    planner = \"p.toml\"\nkey_file = \"k.hex\"\n[avoidance]\nconfig = \"a/b.toml\"\n";
        let mut c = RunConfig::from_toml_str(text, "t.toml").expect("valid");
        c.resolve_paths(Path::new("/srv/vcu"));
        assert_eq!(c.track, Path::new("/srv/vcu/../tracks/t.csv"));
        assert_eq!(c.car, Path::new("/abs/car.toml"), "absolute stays");
        assert_eq!(c.preset, "race", "a name stays a name");
        assert_eq!(c.planner.as_deref(), Some(Path::new("/srv/vcu/p.toml")));
        assert_eq!(c.key_file.as_deref(), Some(Path::new("/srv/vcu/k.hex")));
        assert_eq!(
            c.avoidance.config.as_deref(),
            Some(Path::new("/srv/vcu/a/b.toml"))
        );
        let mut c = RunConfig::from_toml_str(&text.replace("\"race\"", "\"mine.toml\""), "t.toml")
            .expect("valid");
        c.resolve_paths(Path::new("/srv/vcu"));
        assert_eq!(c.preset, "/srv/vcu/mine.toml", "a preset file is a path");
        // The shipped file names existing files whatever the working directory (cargo test
        // runs in vcu/).
        let p =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/vcu/default.toml");
        let c = RunConfig::from_file(&p).expect("shipped");
        assert!(c.track.is_file() && c.car.is_file(), "{c:?}");
    }

    #[test]
    fn errors_name_file_and_key() {
        let e = RunConfig::from_toml_str(&format!("{MIN}stale_after_s = -1\n"), "a.toml")
            .expect_err("negative");
        let msg = format!("{e:#}");
        assert!(
            msg.contains("a.toml") && msg.contains("stale_after_s"),
            "{msg}"
        );
        let e = RunConfig::from_toml_str(&format!("{MIN}[link]\nknd = \"sim\"\n"), "b.toml")
            .expect_err("unknown key");
        let msg = format!("{e:#}");
        assert!(msg.contains("b.toml") && msg.contains("knd"), "{msg}");
        let e = RunConfig::from_toml_str(
            &format!("{MIN}[link.serial]\nbackoff_min_s = 1.0\nbackoff_max_s = 0.5\n"),
            "c.toml",
        )
        .expect_err("backoff");
        assert!(format!("{e:#}").contains("link.serial.backoff_max_s"));
        let e = RunConfig::from_toml_str(&format!("{MIN}loop = \"often\"\n"), "d.toml")
            .expect_err("loop mode");
        assert!(format!("{e:#}").contains("often"));
        let e = RunConfig::from_toml_str(
            &format!("{MIN}[estimator.ekf]\nyaw_std_rad = 0\n"),
            "e.toml",
        )
        .expect_err("zero noise");
        let msg = format!("{e:#}");
        assert!(
            msg.contains("e.toml") && msg.contains("estimator.ekf.yaw_std_rad"),
            "{msg}"
        );
        let e = RunConfig::from_toml_str(&format!("{MIN}[estimator]\nkind = \"ukf\"\n"), "f.toml")
            .expect_err("unknown kind");
        assert!(format!("{e:#}").contains("ukf"));
        let c = RunConfig::from_toml_str(&format!("{MIN}[estimator]\nkind = \"vpu\"\n"), "g.toml")
            .expect("vpu");
        assert!(c.estimator.ekf().is_none());
    }

    #[test]
    fn calibration_keys_are_optional_and_checked() {
        // One key given: the others keep their defaults (this once failed with
        // "missing field `steering_trim`").
        let c = RunConfig::from_toml_str(
            &format!("{MIN}[link.serial.calibration]\nsteering_counts_per_rad = -2400\n"),
            "cal.toml",
        )
        .expect("one key");
        let cal = c.link.serial.calibration;
        assert_eq!(cal.steering_counts_per_rad, -2400.0);
        assert_eq!(
            cal.throttle_counts_per_duty,
            Calibration::default().throttle_counts_per_duty
        );
        for (body, key) in [
            ("steering_counts_per_rad = 0", "steering_counts_per_rad"),
            ("throttle_counts_per_duty = 1e9", "throttle_counts_per_duty"),
            ("throttle_counts_per_duty = 0", "throttle_counts_per_duty"),
            ("steering_limit = 0", "steering_limit"),
            ("steering_trim = 5000", "steering_trim"),
            ("steering_trim = nan", "steering_trim"),
        ] {
            let e = RunConfig::from_toml_str(
                &format!("{MIN}[link.serial.calibration]\n{body}\n"),
                "cal.toml",
            )
            .expect_err(body);
            let msg = format!("{e:#}");
            assert!(
                msg.contains("cal.toml") && msg.contains(&format!("link.serial.calibration.{key}")),
                "{body}: {msg}"
            );
        }
    }
}
