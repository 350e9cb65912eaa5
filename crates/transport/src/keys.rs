//! The Zenoh key expressions the services agree on, one function per kind of datagram:
//!
//! | key                                   | from                         | to                      |
//! |---------------------------------------|------------------------------|-------------------------|
//! | `<prefix>/<track>/estimates`          | VPU (or the simulator's fake VPU) | every VCU          |
//! | `<prefix>/<track>/truth`              | simulator                    | VPU (synthetic camera)  |
//! | `<prefix>/<track>/car/<id>/command`   | the VCU of car `id`          | simulator or car link   |
//! | `<prefix>/<track>/reply/<endpoint id>`| any receiver (challenges)    | the endpoint that sent  |
//!
//! `<track>` is one key chunk: not empty, and none of `/ * $ ? #` (they separate chunks or
//! are Zenoh's wildcards and reserved characters), so that a track name can never widen a
//! subscription to other tracks' keys. The prefix is one or more such chunks separated by
//! `/`. The functions are plain strings and need no `zenoh` feature.

use std::fmt;

use crate::ReplyTo;

/// A track name or key prefix that is not a valid key chunk.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeyError {
    /// What was checked: "track name" or "key prefix".
    pub what: &'static str,
    /// The value refused.
    pub value: String,
    /// Why.
    pub reason: &'static str,
}

impl fmt::Display for KeyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "invalid {} {:?} for a Zenoh key expression: {}",
            self.what, self.value, self.reason
        )
    }
}

impl std::error::Error for KeyError {}

impl From<KeyError> for std::io::Error {
    fn from(e: KeyError) -> Self {
        std::io::Error::new(std::io::ErrorKind::InvalidInput, e.to_string())
    }
}

/// Check that `chunk` is one valid key chunk.
fn check_chunk(what: &'static str, value: &str, chunk: &str) -> Result<(), KeyError> {
    let err = |reason| KeyError {
        what,
        value: value.to_string(),
        reason,
    };
    if chunk.is_empty() {
        return Err(err("empty (or an empty chunk between '/')"));
    }
    if let Some(c) = chunk
        .chars()
        .find(|c| matches!(c, '/' | '*' | '$' | '?' | '#'))
    {
        return Err(err(match c {
            '/' => "contains '/' (a track is one key chunk)",
            '*' => "contains '*' (a Zenoh wildcard)",
            '$' => "contains '$' (reserved by Zenoh)",
            '?' => "contains '?' (reserved by Zenoh)",
            _ => "contains '#' (reserved by Zenoh)",
        }));
    }
    if chunk.chars().any(char::is_control) {
        return Err(err("contains a control character"));
    }
    Ok(())
}

/// The key expressions of one track under one prefix, validated once.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    /// `<prefix>/<track>`.
    base: String,
}

impl Keys {
    /// The keys of `track` under `prefix` (e.g. `"racecars"`, or `"lab/racecars"`).
    pub fn new(prefix: &str, track: &str) -> Result<Self, KeyError> {
        if prefix.is_empty() {
            return Err(KeyError {
                what: "key prefix",
                value: String::new(),
                reason: "empty",
            });
        }
        for chunk in prefix.split('/') {
            check_chunk("key prefix", prefix, chunk)?;
        }
        check_chunk("track name", track, track)?;
        Ok(Keys {
            base: format!("{prefix}/{track}"),
        })
    }

    /// `<prefix>/<track>/estimates`: the state estimates (VPU -> VCUs).
    pub fn estimates(&self) -> String {
        format!("{}/estimates", self.base)
    }

    /// `<prefix>/<track>/truth`: the simulator's true poses (simulator -> VPU).
    pub fn truth(&self) -> String {
        format!("{}/truth", self.base)
    }

    /// `<prefix>/<track>/car/<car>/command`: car `car`'s commands (its VCU -> the simulator
    /// or the car link).
    pub fn command(&self, car: u32) -> String {
        format!("{}/car/{car}/command", self.base)
    }

    /// `<prefix>/<track>/reply/<16 hex digits>`: answers to the endpoint `to` (the protocol's
    /// challenges).
    pub fn reply(&self, to: ReplyTo) -> String {
        format!("{}/reply/{to}", self.base)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_the_documented_ones() {
        let k = Keys::new("racecars", "thesis").unwrap();
        assert_eq!(k.estimates(), "racecars/thesis/estimates");
        assert_eq!(k.truth(), "racecars/thesis/truth");
        assert_eq!(k.command(3), "racecars/thesis/car/3/command");
        assert_eq!(
            k.reply(ReplyTo(0xab)),
            "racecars/thesis/reply/00000000000000ab"
        );
        let k = Keys::new("lab/racecars", "oval-2").unwrap();
        assert_eq!(k.estimates(), "lab/racecars/oval-2/estimates");
    }

    #[test]
    fn bad_tracks_and_prefixes_are_refused_by_name() {
        for (track, why) in [
            ("", "empty"),
            ("a/b", "'/'"),
            ("*", "wildcard"),
            ("t**", "wildcard"),
            ("$x", "'$'"),
            ("t?", "'?'"),
            ("t#", "'#'"),
        ] {
            let e = Keys::new("racecars", track).unwrap_err();
            assert_eq!(e.what, "track name");
            let msg = e.to_string();
            assert!(msg.contains("track name") && msg.contains(why), "{msg}");
        }
        for prefix in ["", "a//b", "/a", "a/", "r*"] {
            let e = Keys::new(prefix, "thesis").unwrap_err();
            assert_eq!(e.what, "key prefix", "{prefix:?}");
        }
    }
}
