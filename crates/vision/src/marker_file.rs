//! The markers file of `vpu calibrate`: each marker's track position and its pixel (exact, or
//! a hint near which the marker is looked for in an image), the kind of marker, and the
//! lens and camera position the calibration may use.
//!
//! ```toml
//! kind = "cross"            # disc (default) | cross | checker: every marker's kind
//! polarity = "dark"         # crosses: auto (default) | dark | bright strokes
//! corner_window_px = 5      # checker corners: cornerSubPix half window, px (default 5)
//! focal_px = 1480.0         # optional, with `principal`: the lens (k1 estimated, >= 6 markers)
//! principal = [639.5, 511.5]
//! camera_position_m = [1.0, 0.4, 2.0]   # optional: parallax correction
//! [[markers]]
//! track = [0.0, 0.0]
//! pixel = [412.3, 655.0]
//! name = "A1"               # optional: how errors name it (else markers[i])
//! kind = "checker"          # optional: this marker's kind, overriding the file's
//! ```
//!
//! Every bad key or value is an error naming the file, the line and the key.

use serde::{Deserialize, Deserializer};
use thiserror::Error;

use crate::calibration::{Correspondence, Distortion};
use crate::markers::{FindOptions, MarkerKind, Polarity, Target};
use crate::toml_error::ParseError;

/// One marker of a markers file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkerEntry {
    /// Track coordinates, metres.
    #[serde(deserialize_with = "finite_pair")]
    pub track: [f64; 2],
    /// Pixel, exact or a hint.
    #[serde(deserialize_with = "finite_pair")]
    pub pixel: [f64; 2],
    /// Name for messages.
    #[serde(default)]
    pub name: Option<String>,
    /// Kind, overriding the file's.
    #[serde(default)]
    pub kind: Option<MarkerKind>,
}

/// A parsed markers file (see the module documentation).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkersFile {
    /// The markers' kind unless a marker says otherwise.
    #[serde(default)]
    pub kind: MarkerKind,
    /// Crosses: dark or light strokes.
    #[serde(default)]
    pub polarity: Polarity,
    /// Checker corners: `cornerSubPix`'s half window, px.
    #[serde(default = "default_corner_window", deserialize_with = "window_px")]
    pub corner_window_px: i32,
    /// Lens focal length, px (with `principal`).
    #[serde(default, deserialize_with = "focal")]
    pub focal_px: Option<f64>,
    /// Lens principal point, px (with `focal_px`).
    #[serde(default, deserialize_with = "opt_finite_pair")]
    pub principal: Option<[f64; 2]>,
    /// The camera's centre, track metres, z > 0.
    #[serde(default, deserialize_with = "camera_position")]
    pub camera_position_m: Option<[f64; 3]>,
    /// The markers.
    pub markers: Vec<MarkerEntry>,
    /// File name, for messages.
    #[serde(skip)]
    pub file: String,
}

fn default_corner_window() -> i32 {
    5
}

fn window_px<'de, D: Deserializer<'de>>(d: D) -> Result<i32, D::Error> {
    let v = i64::deserialize(d)?;
    if !(2..=50).contains(&v) {
        return Err(serde::de::Error::custom(format!(
            "must be 2 to 50 pixels, got {v}"
        )));
    }
    Ok(v as i32)
}

fn focal<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    let v = f64::deserialize(d)?;
    if !(v.is_finite() && v > 0.0) {
        return Err(serde::de::Error::custom(format!(
            "must be finite and > 0, got {v}"
        )));
    }
    Ok(Some(v))
}

fn finite_pair<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 2], D::Error> {
    let v = <[f64; 2]>::deserialize(d)?;
    if !v.iter().all(|x| x.is_finite()) {
        return Err(serde::de::Error::custom(format!(
            "coordinates must be finite, got {v:?}"
        )));
    }
    Ok(v)
}

fn opt_finite_pair<'de, D: Deserializer<'de>>(d: D) -> Result<Option<[f64; 2]>, D::Error> {
    finite_pair(d).map(Some)
}

fn camera_position<'de, D: Deserializer<'de>>(d: D) -> Result<Option<[f64; 3]>, D::Error> {
    let v = <[f64; 3]>::deserialize(d)?;
    if !(v.iter().all(|x| x.is_finite()) && v[2] > 0.0) {
        return Err(serde::de::Error::custom(format!(
            "must be finite with z > 0 (above the track), got {v:?}"
        )));
    }
    Ok(Some(v))
}

/// What is wrong with a markers file or its markers.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MarkersError {
    /// Not TOML, or a key or value the schema refuses.
    #[error(transparent)]
    Parse(#[from] ParseError),
    /// Keys that must come together or not at all.
    #[error("{file}{}: {message}", line.map(|l| format!(":{l}")).unwrap_or_default())]
    Keys {
        /// File name.
        file: String,
        /// Line of the key that is there, when one is.
        line: Option<usize>,
        /// What is wrong, naming the keys.
        message: String,
    },
    /// A marker was not found near its hint.
    #[error(
        "{file}: {marker}: no {kind} found within {search_px} px of its pixel [{:.1}, {:.1}] \
         (move the pixel onto the marker, raise --search-px, or check its kind)",
        hint[0], hint[1]
    )]
    NotFound {
        /// File name.
        file: String,
        /// `markers[i]`, with the name when there is one.
        marker: String,
        /// What was looked for.
        kind: MarkerKind,
        /// The hint.
        hint: [f64; 2],
        /// The search window's half side.
        search_px: i32,
    },
}

/// 1-based line of the first line that sets top-level `key` (`key =` at a line's start).
fn line_of(text: &str, key: &str) -> Option<usize> {
    text.lines()
        .position(|l| {
            l.trim_start()
                .strip_prefix(key)
                .is_some_and(|rest| rest.trim_start().starts_with('='))
        })
        .map(|i| i + 1)
}

impl MarkersFile {
    /// Parses `text`; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, MarkersError> {
        let mut parsed: MarkersFile =
            toml::from_str(text).map_err(|e| ParseError::new(file, text, &e))?;
        parsed.file = file.to_owned();
        if parsed.focal_px.is_some() != parsed.principal.is_some() {
            let there = if parsed.focal_px.is_some() {
                "focal_px"
            } else {
                "principal"
            };
            return Err(MarkersError::Keys {
                file: file.to_owned(),
                line: line_of(text, there),
                message: format!(
                    "`{there}` without `{}`: give both `focal_px` and `principal` (the lens), or neither",
                    if there == "focal_px" {
                        "principal"
                    } else {
                        "focal_px"
                    }
                ),
            });
        }
        Ok(parsed)
    }

    /// The lens, when `focal_px` and `principal` are given.
    pub fn lens(&self) -> Option<Distortion> {
        Some(Distortion::lens(self.principal?, self.focal_px?))
    }

    /// The kind of marker `i`.
    pub fn kind_of(&self, i: usize) -> MarkerKind {
        self.markers[i].kind.unwrap_or(self.kind)
    }

    /// `markers[i]`, with its name when it has one.
    pub fn marker_name(&self, i: usize) -> String {
        match &self.markers[i].name {
            Some(n) => format!("markers[{i}] ({n:?})"),
            None => format!("markers[{i}]"),
        }
    }

    /// The markers as targets for [`crate::markers::find_targets`].
    pub fn targets(&self) -> Vec<Target> {
        (0..self.markers.len())
            .map(|i| Target {
                hint: self.markers[i].pixel,
                kind: self.kind_of(i),
            })
            .collect()
    }

    /// How to look for this file's markers with a search window of half side `search_px`;
    /// discs of 6 px^2 up to the window's area.
    pub fn find_options(&self, search_px: i32) -> FindOptions {
        let half = search_px.max(3);
        FindOptions {
            search_half_px: half,
            disc_area_px: [6.0, 4.0 * (half as f64).powi(2)],
            polarity: self.polarity,
            corner_half_px: self.corner_window_px,
        }
    }

    /// The correspondences of the markers found (`found[i]` for `markers[i]`) with their
    /// indices in the file. A marker not found is an error naming it, unless `skip_missing`
    /// (then it is left out and listed in [`Found::missing`]).
    pub fn correspondences(
        &self,
        found: &[Option<[f64; 2]>],
        search_px: i32,
        skip_missing: bool,
    ) -> Result<Found, MarkersError> {
        let (mut points, mut index, mut missing) = (Vec::new(), Vec::new(), Vec::new());
        for (i, (m, f)) in self.markers.iter().zip(found).enumerate() {
            match f {
                Some(pixel) => {
                    points.push(Correspondence {
                        pixel: *pixel,
                        track: m.track,
                    });
                    index.push(i);
                }
                None if skip_missing => missing.push(i),
                None => {
                    return Err(MarkersError::NotFound {
                        file: self.file.clone(),
                        marker: self.marker_name(i),
                        kind: self.kind_of(i),
                        hint: m.pixel,
                        search_px,
                    });
                }
            }
        }
        Ok(Found {
            points,
            index,
            missing,
        })
    }
}

/// The markers found in an image, as [`MarkersFile::correspondences`] gives them.
#[derive(Debug, Clone, PartialEq)]
pub struct Found {
    /// One per marker found.
    pub points: Vec<Correspondence>,
    /// `points[k]` is `markers[index[k]]`.
    pub index: Vec<usize>,
    /// Markers not found (left out), by index.
    pub missing: Vec<usize>,
}

#[cfg(test)]
mod tests {
    use super::*;

    const OLD: &str = "focal_px = 1480.0\nprincipal = [639.5, 511.5]\n\
                       [[markers]]\ntrack = [0.0, 0.0]\npixel = [412.3, 655.0]\n\
                       [[markers]]\ntrack = [1.0, 0.0]\npixel = [980.1, 650.2]\n";

    #[test]
    fn a_file_of_today_still_means_discs_and_kinds_mix() {
        let f = MarkersFile::from_toml_str(OLD, "old.toml").expect("parses");
        assert_eq!(f.kind, MarkerKind::Disc);
        assert_eq!(f.kind_of(1), MarkerKind::Disc);
        assert_eq!(f.corner_window_px, 5);
        assert_eq!(f.polarity, Polarity::Auto);
        assert!(f.lens().is_some());
        let mixed = format!("kind = \"cross\"\npolarity = \"bright\"\n{OLD}kind = \"checker\"\n");
        let f = MarkersFile::from_toml_str(&mixed, "mixed.toml").expect("parses");
        assert_eq!(f.kind_of(0), MarkerKind::Cross);
        assert_eq!(f.kind_of(1), MarkerKind::Checker);
        assert_eq!(f.polarity, Polarity::Bright);
        let t = f.targets();
        assert_eq!(
            (t[0].kind, t[1].kind, t[1].hint),
            (MarkerKind::Cross, MarkerKind::Checker, [980.1, 650.2])
        );
        assert_eq!(f.marker_name(0), "markers[0]");
    }

    #[test]
    fn every_bad_key_or_value_names_file_line_and_key() {
        // (text, the line, a word the message must hold)
        let cases: Vec<(String, usize, &str)> = vec![
            (format!("kind = \"circle\"\n{OLD}"), 1, "kind"),
            (format!("polarity = \"grey\"\n{OLD}"), 1, "polarity"),
            (
                format!("corner_window_px = 1\n{OLD}"),
                1,
                "corner_window_px",
            ),
            (
                format!("corner_window_px = 4.5\n{OLD}"),
                1,
                "corner_window_px",
            ),
            (format!("colour = \"red\"\n{OLD}"), 1, "colour"),
            (
                OLD.replace("focal_px = 1480.0", "focal_px = -3.0"),
                1,
                "focal_px",
            ),
            (
                OLD.replace("[639.5, 511.5]", "[639.5, nan]"),
                2,
                "principal",
            ),
            (
                format!("camera_position_m = [0.0, 0.0, -1.0]\n{OLD}"),
                1,
                "camera_position_m",
            ),
            (format!("{OLD}kind = \"square\"\n"), 9, "kind"),
            (format!("{OLD}size = 3\n"), 9, "size"),
            (
                OLD.replace("pixel = [980.1, 650.2]", "pixel = [980.1, inf]"),
                8,
                "pixel",
            ),
            (
                OLD.replace("track = [1.0, 0.0]", "track = [1.0]"),
                7,
                "track",
            ),
            (OLD.replace("focal_px = 1480.0\n", ""), 1, "principal"),
            (
                OLD.replace("principal = [639.5, 511.5]\n", ""),
                1,
                "focal_px",
            ),
        ];
        for (text, line, key) in cases {
            let err = MarkersFile::from_toml_str(&text, "bad.toml")
                .expect_err(&text)
                .to_string();
            assert!(
                err.starts_with(&format!("bad.toml:{line}:")) && err.contains(key),
                "{err}\n{text}"
            );
        }
    }
}
