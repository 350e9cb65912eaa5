//! The settings of `vpu run` and `vpu eval`: one TOML file (`configs/vpu/default.toml`
//! shows every key). Unknown keys are errors; errors name the file and the key (the TOML
//! parser's message carries the line and column).
//!
//! **Paths.** A relative path in the file (`track`, `calibration`, `source.path`,
//! `source.scene`, `net.key_file`) is relative to the directory of the file itself, not to
//! the working directory, so a config works from anywhere: `configs/vpu/default.toml` says
//! `track = "../tracks/default.csv"`. Absolute paths are taken as they are. A camera's
//! `device` and a GStreamer `pipeline` are not file paths and are passed on unchanged.

use anyhow::{Context, Result, bail};
use racecars_vision::detect::{PipelineConfig, TargetConfig};
use racecars_vision::kalman::KalmanConfig;
use serde::Deserialize;
use std::net::{SocketAddr, ToSocketAddrs};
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
        /// Capture interval between frames, s. Unset: each frame is stamped with the file's
        /// own timestamp (OpenCV's CAP_PROP_POS_MSEC), or where the backend gives none with
        /// its index over the file's frame rate. Set: frame k is stamped k times this,
        /// whatever the file says.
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
    /// The VCU's estimate socket: `IP:PORT` or `HOST:PORT` (`localhost:7702`,
    /// `carpc.lab:7702`; `[v6]:PORT` for IPv6), resolved once at start-up by
    /// [`resolve_addr`].
    pub send_to: String,
    /// Further destinations of every estimate, the same forms (a race: one VCU per car).
    pub also_send_to: Vec<String>,
    /// Pre-shared key file (hex) for HMAC-SHA256 datagrams; CRC-32 without.
    pub key_file: Option<PathBuf>,
}

impl Default for NetConfig {
    fn default() -> Self {
        Self {
            send_to: "127.0.0.1:7702".to_string(),
            also_send_to: Vec::new(),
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
    /// Parses `text`; `source` names the file in errors. Relative paths are left as they
    /// are here: [`VpuConfig::from_file`] makes them relative to the file's directory.
    pub fn from_toml_str(text: &str, source: &str) -> Result<Self> {
        let c: VpuConfig = toml::from_str(text).with_context(|| format!("config {source}"))?;
        check_host_port(&c.net.send_to)
            .with_context(|| format!("config {source}: key `net.send_to`"))?;
        for (i, a) in c.net.also_send_to.iter().enumerate() {
            check_host_port(a)
                .with_context(|| format!("config {source}: key `net.also_send_to[{i}]`"))?;
        }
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

    /// Reads and parses a file; its relative paths are then relative to its directory.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading config {}", path.display()))?;
        let mut c = Self::from_toml_str(&text, &path.display().to_string())?;
        c.resolve_paths(config_dir(path));
        Ok(c)
    }

    /// Every relative path of the file made relative to `dir` (absolute ones stay).
    pub fn resolve_paths(&mut self, dir: &Path) {
        let fix = |p: &mut PathBuf| *p = relative_to(dir, p);
        fix(&mut self.track);
        if let Some(p) = self.calibration.as_mut() {
            fix(p);
        }
        if let Some(p) = self.net.key_file.as_mut() {
            fix(p);
        }
        match &mut self.source {
            SourceConfig::File { path, .. } | SourceConfig::Dir { path, .. } => fix(path),
            SourceConfig::Synthetic { scene: Some(p), .. } => fix(p),
            SourceConfig::Synthetic { scene: None, .. }
            | SourceConfig::Camera { .. }
            | SourceConfig::Gstreamer { .. } => {}
        }
    }
}

/// The directory a config file's relative paths are relative to (`.` for a bare name).
pub fn config_dir(file: &Path) -> &Path {
    match file.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

/// `path` as seen from the working directory when it was written relative to `dir`.
pub fn relative_to(dir: &Path, path: &Path) -> PathBuf {
    if path.is_absolute() || dir == Path::new(".") {
        path.to_path_buf()
    } else {
        dir.join(path)
    }
}

/// `HOST:PORT` with a port number and a host (or an IP address with its port).
fn check_host_port(text: &str) -> Result<()> {
    if text.parse::<SocketAddr>().is_ok() {
        return Ok(());
    }
    let Some((host, port)) = text.rsplit_once(':') else {
        bail!("`{text}` is not HOST:PORT (e.g. \"127.0.0.1:7702\" or \"localhost:7702\")");
    };
    if host.is_empty() || port.parse::<u16>().is_err() {
        bail!("`{text}` is not HOST:PORT (e.g. \"127.0.0.1:7702\" or \"localhost:7702\")");
    }
    Ok(())
}

/// Resolves `HOST:PORT` (or `IP:PORT`) once; `key` (the flag or the config key the text
/// came from) is named in the error. Of a name's addresses the first IPv4 one is taken
/// (the VCU listens on an IPv4 address by default, and `localhost` often lists `::1`
/// first), else the first.
pub fn resolve_addr(text: &str, key: &str) -> Result<SocketAddr> {
    check_host_port(text).with_context(|| key.to_string())?;
    if let Ok(a) = text.parse::<SocketAddr>() {
        return Ok(a);
    }
    let addrs: Vec<SocketAddr> = text
        .to_socket_addrs()
        .with_context(|| format!("{key} = {text}: cannot resolve the host name"))?
        .collect();
    addrs
        .iter()
        .find(|a| a.is_ipv4())
        .or(addrs.first())
        .copied()
        .with_context(|| format!("{key} = {text}: the host name has no address"))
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

    #[test]
    fn relative_paths_are_relative_to_the_config_file() {
        let text = format!(
            "calibration = \"cal/c.toml\"\n{}",
            MINIMAL.replace("configs/tracks/default.csv", "/abs/track.csv")
        )
        .replace(
            "kind = \"synthetic\"",
            "kind = \"synthetic\"\nscene = \"../vision/scene.toml\"",
        )
        .replace("[source]", "[net]\nkey_file = \"key.hex\"\n[source]");
        let mut c = VpuConfig::from_toml_str(&text, "t.toml").expect("valid");
        c.resolve_paths(Path::new("/srv/cfg"));
        assert_eq!(c.track, Path::new("/abs/track.csv"), "absolute stays");
        assert_eq!(
            c.calibration.as_deref(),
            Some(Path::new("/srv/cfg/cal/c.toml"))
        );
        assert_eq!(
            c.net.key_file.as_deref(),
            Some(Path::new("/srv/cfg/key.hex"))
        );
        let SourceConfig::Synthetic { scene, .. } = &c.source else {
            panic!("synthetic");
        };
        assert_eq!(
            scene.as_deref(),
            Some(Path::new("/srv/cfg/../vision/scene.toml"))
        );
        for kind in ["file", "dir"] {
            let t = text.replace(
                "kind = \"synthetic\"\nscene = \"../vision/scene.toml\"",
                &format!("kind = \"{kind}\"\npath = \"rec/run\""),
            );
            let mut c = VpuConfig::from_toml_str(&t, "t.toml").expect("valid");
            c.resolve_paths(Path::new("/srv/cfg"));
            let (SourceConfig::File { path, .. } | SourceConfig::Dir { path, .. }) = &c.source
            else {
                panic!("{kind}");
            };
            assert_eq!(path, Path::new("/srv/cfg/rec/run"), "{kind}");
        }
        assert_eq!(config_dir(Path::new("vpu.toml")), Path::new("."));
        assert_eq!(
            relative_to(Path::new("."), Path::new("a.csv")),
            Path::new("a.csv")
        );
    }

    /// The shipped configs name their files from their own directory: they load, and the
    /// files they name exist, whatever the working directory (cargo test runs in vpu/).
    #[test]
    fn shipped_configs_name_existing_files_from_any_working_directory() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/vpu");
        for name in ["default.toml", "obstacles.toml"] {
            let c = VpuConfig::from_file(&dir.join(name)).expect(name);
            assert!(c.track.is_file(), "{name}: {}", c.track.display());
            if let SourceConfig::Synthetic { scene: Some(s), .. } = &c.source {
                assert!(s.is_file(), "{name}: {}", s.display());
            }
        }
    }

    #[test]
    fn send_to_takes_host_names_and_names_its_key() {
        let a = resolve_addr("localhost:7702", "--send-to").expect("localhost");
        assert_eq!(a, SocketAddr::from(([127, 0, 0, 1], 7702)), "IPv4 first");
        let a = resolve_addr("127.0.0.1:9", "net.send_to").expect("ip");
        assert_eq!(a, SocketAddr::from(([127, 0, 0, 1], 9)));
        let a = resolve_addr("[::1]:9", "net.send_to").expect("ipv6");
        assert!(a.is_ipv6());
        for bad in ["localhost", "localhost:port", ":7702", "localhost:70000"] {
            let e = format!("{:#}", resolve_addr(bad, "--send-to").unwrap_err());
            assert!(
                e.contains("--send-to") && e.contains("HOST:PORT"),
                "{bad}: {e}"
            );
        }
        // RFC 2606: .invalid never resolves.
        let e = format!(
            "{:#}",
            resolve_addr("no-such-host.invalid:7702", "--send-to").unwrap_err()
        );
        assert!(e.contains("--send-to = no-such-host.invalid:7702"), "{e}");
        // In the file: a malformed value is named with its key when the file is read.
        let text = format!("{MINIMAL}[net]\nsend_to = \"carpc.lab\"\n");
        let e = format!(
            "{:#}",
            VpuConfig::from_toml_str(&text, "t.toml").unwrap_err()
        );
        assert!(e.contains("net.send_to"), "{e}");
        let text = format!("{MINIMAL}[net]\nsend_to = \"carpc.lab:7702\"\n");
        let c = VpuConfig::from_toml_str(&text, "t.toml").expect("a host name is valid");
        assert_eq!(c.net.send_to, "carpc.lab:7702");
    }
}
