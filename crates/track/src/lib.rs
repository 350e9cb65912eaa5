//! Track geometry for the RaceCars testbed (thesis section 3.2, eq 3.14-3.20).
//!
//! A track is a closed centre line r0(s) with a unit normal n0(s) pointing to
//! the RIGHT of the driving direction (docs/ERRATA.md) and the distances
//! w_right(s), w_left(s) from the centre to the two borders, as in the TUM
//! racetrack-database format. The lateral position alpha in [0, 1] runs from
//! the right border (alpha = 0) to the left border (alpha = 1).
//!
//! - [`io`]: TUM CSV read/write, ORCA JSON import, [`from_file`].
//! - [`Track`]: arc-length queries, samples, projection, figures.
//! - [`LapCounter`]: lap progress across the start line.
//! - [`smoothing`]: how a centre line whose interpolating spline would fold
//!   is smoothed, and what it moved.
//!
//! # Conventions
//! - s: arc length of the fitted spline from the first data point, metres,
//!   wrapped modulo the length L by every query (see [`Track`] for how the
//!   knots are placed at the true arc length).
//! - n0(s): unit normal pointing to the right of the driving direction;
//!   curvature positive when turning left (counter-clockwise).
//! - Borders r0 + w_right n0 (right) and r0 - w_left n0 (left); a point at
//!   lateral position alpha is r_right + alpha (r_left - r_right) (eq
//!   3.17-3.20 as corrected in docs/ERRATA.md); a projection's offset is along
//!   n0, positive to the right.
//!
//! # Measured figures (default options, `examples/track_figures.rs`)
//! | track | length | polyline | min radius | smoothing: points moved, max / mean | s vs arc length (max drift) |
//! | --- | --- | --- | --- | --- | --- |
//! | configs default.csv | 9.2455 m | 9.2449 m | 0.4175 m | none | 2.0e-7 m |
//! | configs orca.csv | 17.8482 m | 17.8425 m | 0.169 m | 34 of 489, 0.49 mm / 0.006 mm | 5.3e-8 m |
//! | TUM Spielberg | 4315.907 m | 4315.447 m | 6.07 m | none | 5.5e-5 m |
//! | TUM Norisring | 2296.312 m | 2295.750 m | 8.46 m | none | 4.5e-5 m |
//! | TUM Monza | 5790.694 m | 5790.202 m | 8.67 m | none | 6.8e-5 m |
//!
//! Projection of random points r0(s) + offset n0(s) (|offset| up to 80 % of
//! the width) recovers s to 1.8e-10 m on ORCA, 9e-11 m on the default track
//! and 6e-8 m on Monza, the offset to 1e-12 m or better, with or without a
//! hint (`tests/projection.rs`).
#![warn(missing_docs)]
// Index loops mirror the equations (banded factorisation, per-knot sums).
#![allow(clippy::needless_range_loop)]

mod checks;
mod data;
mod error;
mod geometry;
pub mod io;
mod lap;
mod options;
mod projection;
pub mod smoothing;
mod spline;
mod track;

/// A 2-D vector or point, metres.
pub type Vec2 = nalgebra::Vector2<f64>;

pub use data::TrackData;
pub use error::{Locator, Side, TrackError, TrackWarning};
pub use io::{
    from_file, from_file_with, parse_orca_json, parse_tum_csv, read_track_data, write_tum_csv,
};
pub use lap::LapCounter;
pub use options::{SmoothingMode, TrackOptions};
pub use projection::Projection;
pub use smoothing::SmoothingReport;
pub use track::{ArcLengthAccuracy, Direction, LoadedTrack, Track, TrackSample, TrackSummary};
