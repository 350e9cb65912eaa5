//! The settings of `vpu run` and `vpu eval`: one TOML file (`configs/vpu/default.toml`
//! shows every key). Unknown keys are errors; errors name the file and the key (the TOML
//! parser's message carries the line and column).

use anyhow::{Context, Result, bail};
use racecars_vision::detect::{PipelineConfig, TargetConfig};
use racecars_vision::kalman::KalmanConfig;
use serde::Deserialize;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

/// Which camera backend OpenCV should use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Backend {
    /// Whatever OpenCV picks.
    #[default]
    Any,
    /// Video4Linux2.
    V4l2,
    /// Ximea's XIAPI (the thesis's camera), where the installed OpenCV has it.
    Xiapi,
}

/// A camera by index or by device path.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum Device {
    /// `/dev/video<N>` or the backend's N-th camera.
    Index(i32),
    /// A device path such as `/dev/video2`.
    Path(String),
}

/// Where frames come from.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SourceConfig {
    /// A camera (Appendix B's settings; each one optional: unset leaves the camera's own).
    Camera {
        /// Index or path.
        device: Device,
        /// Backend.
        #[serde(default)]
        backend: Backend,
        /// Frame size, pixels.
        width: Option<u32>,
        /// Frame size, pixels.
        height: Option<u32>,
        /// Frames per second.
        fps: Option<f64>,
        /// Exposure in the backend's unit (XIAPI: microseconds; V4L2: 100 us steps).
        exposure: Option<f64>,
        /// Gain in the backend's unit (XIAPI: dB).
        gain: Option<f64>,
        /// White balance temperature, K (turns automatic white balance off).
        white_balance_k: Option<f64>,
    },
    /// A GStreamer pipeline ending in `appsink`.
    Gstreamer {
        /// The pipeline string.
        pipeline: String,
    },
    /// A video file.
    File {
        /// Path.
        path: PathBuf,
        /// Capture interval between frames, s (default: the file's frame rate).
        frame_interval_s: Option<f64>,
    },
    /// A directory of images (PNG, JPEG, BMP, TIFF), in name order.
    Dir {
        /// Path.
        path: PathBuf,
        /// Capture interval between frames, s.
        #[serde(default = "default_interval")]
        frame_interval_s: f64,
    },
    /// Frames rendered from `racecars-sim --mode truth`.
    Synthetic {
        /// Scene file (configs/vision/scene.toml); defaults when absent.
        scene: Option<PathBuf>,
        /// Where the simulator's Truth datagrams arrive (port 0: any, printed on stderr).
        #[serde(default = "default_truth_listen")]
        listen: SocketAddr,
    },
}

fn default_interval() -> f64 {
    0.01
}

fn default_truth_listen() -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], 7704))
}

/// `[net]`: where the estimates go.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetConfig {
    /// The VCU's estimate socket.
    pub send_to: SocketAddr,
    /// Pre-shared key file (hex) for HMAC-SHA256 datagrams; CRC-32 without.
    pub key_file: Option<PathBuf>,
}

impl Default for NetConfig {
    fn default() -> Self {
        Self {
            send_to: SocketAddr::from(([127, 0, 0, 1], 7702)),
            key_file: None,
        }
    }
}

/// The whole file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VpuConfig {
    /// Track file (for the track mask and the first heading).
    pub track: PathBuf,
    /// Calibration file (`vpu calibrate` writes it). Optional for the synthetic source,
    /// which calibrates itself from a rendered marker image at start-up.
    pub calibration: Option<PathBuf>,
    /// Frame source.
    pub source: SourceConfig,
    /// Output.
    #[serde(default)]
    pub net: NetConfig,
    /// Pipeline settings.
    #[serde(default)]
    pub pipeline: PipelineConfig,
    /// Filter variances and coasting limit.
    #[serde(default)]
    pub kalman: KalmanConfig,
    /// The controlled car first or anywhere (exactly one `role = "car"`), then obstacles.
    pub targets: Vec<TargetConfig>,
}

impl VpuConfig {
    /// Parses `text`; `source` names the file in errors. Relative paths in the file are
    /// taken as they are (relative to the working directory, as the scripts run from the
    /// repository root).
    pub fn from_toml_str(text: &str, source: &str) -> Result<Self> {
        let c: VpuConfig = toml::from_str(text).with_context(|| format!("config {source}"))?;
        if let SourceConfig::Dir {
            frame_interval_s, ..
        } = &c.source
            && !(frame_interval_s.is_finite() && *frame_interval_s > 0.0)
        {
            bail!("config {source}: key `source.frame_interval_s` must be finite and > 0");
        }
        if let SourceConfig::File {
            frame_interval_s: Some(dt),
            ..
        } = &c.source
            && !(dt.is_finite() && *dt > 0.0)
        {
            bail!("config {source}: key `source.frame_interval_s` must be finite and > 0");
        }
        racecars_vision::detect::validate(&c.pipeline, &c.targets)
            .with_context(|| format!("config {source}"))?;
        racecars_vision::kalman::KalmanFilter::new(c.kalman)
            .with_context(|| format!("config {source}: [kalman]"))?;
        if c.calibration.is_none() && !matches!(c.source, SourceConfig::Synthetic { .. }) {
            bail!(
                "config {source}: key `calibration` is required for a camera, file or directory source (make one with `vpu calibrate`)"
            );
        }
        Ok(c)
    }

    /// Reads and parses a file.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading config {}", path.display()))?;
        Self::from_toml_str(&text, &path.display().to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
track = "configs/tracks/default.csv"
[source]
kind = "synthetic"
[[targets]]
name = "car"
hsv_min = [100, 120, 40]
hsv_max = [130, 255, 255]
length_m = 0.1
width_m = 0.05
"#;

    #[test]
    fn minimal_synthetic_config_parses_with_defaults() {
        let c = VpuConfig::from_toml_str(MINIMAL, "t.toml").expect("valid");
        assert!(matches!(c.source, SourceConfig::Synthetic { .. }));
        assert_eq!(c.pipeline, PipelineConfig::default());
        assert_eq!(c.targets.len(), 1);
    }

    #[test]
    fn unknown_key_is_named_with_its_line() {
        let text = MINIMAL.replace("width_m = 0.05", "width_m = 0.05\nwidht = 3");
        let e = format!(
            "{:#}",
            VpuConfig::from_toml_str(&text, "t.toml").unwrap_err()
        );
        assert!(e.contains("t.toml"), "{e}");
        assert!(e.contains("widht"), "{e}");
        assert!(e.contains("line 11"), "{e}");
    }

    #[test]
    fn camera_source_needs_a_calibration() {
        let text = MINIMAL.replace("kind = \"synthetic\"", "kind = \"camera\"\ndevice = 0");
        let e = format!(
            "{:#}",
            VpuConfig::from_toml_str(&text, "t.toml").unwrap_err()
        );
        assert!(e.contains("`calibration`"), "{e}");
        let text = format!("calibration = \"c.toml\"\n{text}");
        let c = VpuConfig::from_toml_str(&text, "t.toml").expect("valid");
        assert!(matches!(
            c.source,
            SourceConfig::Camera {
                device: Device::Index(0),
                ..
            }
        ));
    }
}
