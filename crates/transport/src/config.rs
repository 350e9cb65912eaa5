//! The Zenoh session's configuration, as a service's TOML config carries it (a `[zenoh]`
//! table, say). It is parsed whether or not the `zenoh` feature is built, so that a config
//! written for a Zenoh build reads the same everywhere and a build without the feature can
//! say what it lacks instead of "unknown key".
//!
//! ```toml
//! mode = "peer"                              # or "client" (then `connect` names a router)
//! connect = ["tcp/192.168.1.10:7447"]        # a zenohd router, or another peer
//! listen = ["tcp/0.0.0.0:7447"]              # empty: zenoh's default for the mode
//! multicast_scouting = true                  # find peers on the LAN by themselves
//! prefix = "racecars"                        # the first chunks of every key expression
//! queue = 64                                 # datagrams queued per endpoint
//! ```

use serde::Deserialize;

/// How the session joins the Zenoh network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Talks directly to the other peers it finds (multicast scouting) or is given
    /// (`connect`), and to routers: no infrastructure needed on a LAN.
    #[default]
    Peer,
    /// Talks only to one router (a `zenohd` given in `connect`, or scouted), which routes for
    /// it: for networks where multicast does not pass.
    Client,
}

impl Mode {
    /// The name zenoh's configuration uses.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
        }
    }
}

/// A Zenoh session's configuration (TOML, unknown keys refused; every key has a default).
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohConfig {
    /// `peer` (default) or `client`.
    pub mode: Mode,
    /// Endpoints to connect to at start, such as `"tcp/192.168.1.10:7447"` (a zenohd router
    /// or a peer). Default none.
    pub connect: Vec<String>,
    /// Endpoints to listen on, such as `"tcp/0.0.0.0:7447"`. Empty (the default): zenoh's
    /// default for the mode (a peer listens on a free TCP port of every interface; a client
    /// listens on none).
    pub listen: Vec<String>,
    /// Multicast scouting (UDP 224.0.0.224:7446): find the other peers and routers of the LAN
    /// with nothing configured. Default true; tests turn it off and give explicit endpoints,
    /// so that they are hermetic.
    pub multicast_scouting: bool,
    /// The first chunk(s) of every key expression (see [`crate::Keys`]). Default `racecars`.
    pub prefix: String,
    /// How many received datagrams an endpoint queues before dropping the oldest. Default 64.
    pub queue: usize,
}

impl Default for ZenohConfig {
    fn default() -> Self {
        ZenohConfig {
            mode: Mode::Peer,
            connect: Vec::new(),
            listen: Vec::new(),
            multicast_scouting: true,
            prefix: "racecars".to_string(),
            queue: 64,
        }
    }
}

impl ZenohConfig {
    /// A hermetic configuration for tests and benchmarks on one machine: peer mode, no
    /// scouting, listening on `listen` and connecting to `connect` (e.g.
    /// `tcp/127.0.0.1:<port>`).
    pub fn loopback(listen: &[&str], connect: &[&str]) -> Self {
        ZenohConfig {
            mode: Mode::Peer,
            connect: connect.iter().map(|s| s.to_string()).collect(),
            listen: listen.iter().map(|s| s.to_string()).collect(),
            multicast_scouting: false,
            ..ZenohConfig::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_table_is_the_defaults_and_every_key_reads() {
        let c: ZenohConfig = toml::from_str("").unwrap();
        assert_eq!(c, ZenohConfig::default());
        assert!(c.multicast_scouting);
        assert_eq!(
            (c.mode, c.prefix.as_str(), c.queue),
            (Mode::Peer, "racecars", 64)
        );
        let c: ZenohConfig = toml::from_str(
            r#"
            mode = "client"
            connect = ["tcp/192.168.1.10:7447"]
            listen = ["tcp/0.0.0.0:7447"]
            multicast_scouting = false
            prefix = "lab/racecars"
            queue = 8
            "#,
        )
        .unwrap();
        assert_eq!(c.mode, Mode::Client);
        assert_eq!(c.connect, ["tcp/192.168.1.10:7447"]);
        assert_eq!(c.listen, ["tcp/0.0.0.0:7447"]);
        assert!(!c.multicast_scouting);
        assert_eq!((c.prefix.as_str(), c.queue), ("lab/racecars", 8));
    }

    #[test]
    fn unknown_keys_and_modes_are_refused_by_name() {
        let e = toml::from_str::<ZenohConfig>("multicast = true").unwrap_err();
        assert!(e.to_string().contains("multicast"), "{e}");
        let e = toml::from_str::<ZenohConfig>(r#"mode = "router""#).unwrap_err();
        assert!(e.to_string().contains("router"), "{e}");
    }
}
