//! The services' shared transport options, to `#[command(flatten)]` into a service's clap
//! arguments: `--transport udp|zenoh` (default udp), `--zenoh-config FILE` and
//! `--zenoh-track NAME`, and [`TransportArgs::open`], which opens what they chose.
//!
//! A build without the `zenoh` feature parses the same options and refuses
//! `--transport zenoh` with an error that says how to build it in.

use std::io;
use std::path::{Path, PathBuf};

use crate::ZenohConfig;

/// Which transport carries a service's datagrams.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum TransportKind {
    /// UDP sockets at the addresses of the service's options (the default).
    #[default]
    Udp,
    /// Zenoh key expressions (needs a build with the cargo feature `zenoh`).
    Zenoh,
}

/// `--transport`, `--zenoh-config`, `--zenoh-track`. The default is the options' defaults
/// (UDP).
#[derive(Debug, Clone, clap::Args)]
pub struct TransportArgs {
    /// Which transport carries the datagrams: udp (the addresses of the other options) or
    /// zenoh (key expressions; the address options are then unused). zenoh needs a build
    /// with `--features zenoh`.
    #[arg(long, value_enum, default_value = "udp")]
    pub transport: TransportKind,
    /// Zenoh session settings (TOML: mode, connect, listen, multicast_scouting, prefix,
    /// queue; see crates/transport/README.md). Default: peer mode with multicast scouting.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// The `<track>` chunk of the Zenoh key expressions (`<prefix>/<track>/...`): the
    /// services of one race use the same.
    #[arg(long, value_name = "NAME", default_value = "default")]
    pub zenoh_track: String,
}

impl Default for TransportArgs {
    fn default() -> Self {
        TransportArgs {
            transport: TransportKind::Udp,
            zenoh_config: None,
            zenoh_track: "default".to_string(),
        }
    }
}

/// What [`TransportArgs::open`] opened.
#[derive(Debug)]
pub enum Wire {
    /// UDP: the service binds its sockets as before.
    Udp,
    /// An open Zenoh session and the keys of the track.
    #[cfg(feature = "zenoh")]
    Zenoh(crate::ZenohSession, crate::Keys),
}

/// Read a [`ZenohConfig`] from a TOML file; errors name the file.
pub fn read_zenoh_config(path: &Path) -> io::Result<ZenohConfig> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        io::Error::new(
            e.kind(),
            format!("--zenoh-config {}: reading it: {e}", path.display()),
        )
    })?;
    toml::from_str(&text).map_err(|e| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("--zenoh-config {}: {e}", path.display()),
        )
    })
}

impl TransportArgs {
    /// Whether Zenoh was asked for.
    pub fn is_zenoh(&self) -> bool {
        self.transport == TransportKind::Zenoh
    }

    /// The Zenoh configuration the options name (the defaults without `--zenoh-config`).
    pub fn zenoh_config(&self) -> io::Result<ZenohConfig> {
        match &self.zenoh_config {
            Some(p) => read_zenoh_config(p),
            None => Ok(ZenohConfig::default()),
        }
    }

    /// Open the chosen transport: nothing for UDP, the session and the track's keys for
    /// Zenoh. In a build without the `zenoh` feature, `--transport zenoh` is refused with
    /// an error saying to build with `--features zenoh` (`service` names the binary's
    /// package in it).
    pub fn open(&self, service: &str) -> io::Result<Wire> {
        match self.transport {
            TransportKind::Udp => Ok(Wire::Udp),
            TransportKind::Zenoh => self.open_zenoh(service),
        }
    }

    #[cfg(feature = "zenoh")]
    fn open_zenoh(&self, _service: &str) -> io::Result<Wire> {
        let cfg = self.zenoh_config()?;
        let session = crate::ZenohSession::open(&cfg)?;
        let keys = session.keys(&self.zenoh_track).map_err(|e| {
            io::Error::new(io::ErrorKind::InvalidInput, format!("--zenoh-track: {e}"))
        })?;
        Ok(Wire::Zenoh(session, keys))
    }

    #[cfg(not(feature = "zenoh"))]
    fn open_zenoh(&self, service: &str) -> io::Result<Wire> {
        // Still read the config, so that its mistakes are reported the same in every build.
        self.zenoh_config()?;
        Err(io::Error::new(
            io::ErrorKind::Unsupported,
            format!(
                "--transport zenoh: this binary was built without Zenoh; build it with \
                 `--features zenoh` (cargo build -p {service} --features zenoh)"
            ),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        t: TransportArgs,
    }

    #[test]
    fn udp_is_the_default_and_the_options_parse() {
        let c = Cli::parse_from(["x"]);
        assert_eq!(c.t.transport, TransportKind::Udp);
        assert_eq!(c.t.zenoh_track, TransportArgs::default().zenoh_track);
        assert!(matches!(c.t.open("x").unwrap(), Wire::Udp));
        let c = Cli::parse_from([
            "x",
            "--transport",
            "zenoh",
            "--zenoh-config",
            "a.toml",
            "--zenoh-track",
            "thesis",
        ]);
        assert!(c.t.is_zenoh());
        assert_eq!(c.t.zenoh_config.as_deref(), Some(Path::new("a.toml")));
        assert_eq!(c.t.zenoh_track, "thesis");
    }

    #[test]
    fn the_repository_zenoh_configs_read() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/zenoh");
        for name in ["loopback.toml", "loopback-sim.toml"] {
            let c = read_zenoh_config(&dir.join(name)).unwrap();
            assert!(!c.multicast_scouting, "{name}");
        }
        let e = read_zenoh_config(&dir.join("none.toml")).unwrap_err();
        assert!(e.to_string().contains("none.toml"), "{e}");
    }

    #[cfg(not(feature = "zenoh"))]
    #[test]
    fn without_the_feature_zenoh_is_refused_saying_how_to_build_it() {
        let c = Cli::parse_from(["x", "--transport", "zenoh"]);
        let e = c.t.open("racecars-sim").unwrap_err();
        let m = e.to_string();
        assert!(m.contains("--features zenoh"), "{m}");
        assert!(m.contains("racecars-sim"), "{m}");
    }
}
