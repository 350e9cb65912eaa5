//! Errors and warnings from reading and checking a track.

use std::fmt;

/// Where a track point came from in its file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Locator {
    /// 1-based line number in the file, counting header, comment and blank
    /// lines (CSV files): what an editor shows.
    Line(usize),
    /// 0-based index into the point arrays (ORCA JSON files).
    Index(usize),
}

impl fmt::Display for Locator {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Locator::Line(l) => write!(f, "line {l}"),
            Locator::Index(i) => write!(f, "point index {i}"),
        }
    }
}

/// A side of the track, relative to the driving direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Right of the driving direction (alpha = 0, along the normal n0).
    Right,
    /// Left of the driving direction (alpha = 1).
    Left,
}

impl fmt::Display for Side {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Side::Right => "right",
            Side::Left => "left",
        })
    }
}

/// Why a track could not be read or built. Every variant names the file
/// (`file`, the source name given to the parser) and, where one is to blame,
/// the row ([`Locator`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrackError {
    /// The file could not be read.
    #[error("{file}: cannot read the file: {message}")]
    Io {
        /// File name.
        file: String,
        /// The operating system's message.
        message: String,
    },
    /// The file name has no extension this crate reads.
    #[error("{file}: unknown track format (expected a .csv or .json file)")]
    UnknownFormat {
        /// File name.
        file: String,
    },
    /// A CSV field is not a finite number.
    #[error("{file}, line {line}, column {column}: {text:?} is not a finite number")]
    NotANumber {
        /// File name.
        file: String,
        /// 1-based line in the file.
        line: usize,
        /// 1-based column (field) number.
        column: usize,
        /// The offending field.
        text: String,
    },
    /// A CSV row has the wrong number of fields.
    #[error("{file}, line {line}: {found} columns, expected {expected}")]
    ColumnCount {
        /// File name.
        file: String,
        /// 1-based line in the file.
        line: usize,
        /// Number of fields found.
        found: usize,
        /// What was expected, in words.
        expected: String,
    },
    /// A width is zero or negative.
    #[error("{file}, {at}: {side} width {value} m is not positive")]
    NonPositiveWidth {
        /// File name.
        file: String,
        /// The row.
        at: Locator,
        /// Which width.
        side: Side,
        /// Its value in metres.
        value: f64,
    },
    /// A point repeats the one before it.
    #[error("{file}, {at}: the point repeats the previous one ({previous})")]
    RepeatedPoint {
        /// File name.
        file: String,
        /// The repeated point.
        at: Locator,
        /// The point it repeats.
        previous: Locator,
    },
    /// Fewer than four points.
    #[error("{file}: {count} points, a closed track needs at least 4")]
    TooFewPoints {
        /// File name.
        file: String,
        /// Number of points found.
        count: usize,
    },
    /// The JSON text is malformed or misses a key.
    #[error("{file}: {message}")]
    Json {
        /// File name.
        file: String,
        /// What is wrong (with the JSON line and column, or the key).
        message: String,
    },
    /// ORCA JSON: a border point is not on the side of the centre line that
    /// the rest of its array is on.
    #[error(
        "{file}, {at}: the border arrays are not on opposite sides of the centre line here \
         (the {array} array is on the {side}, elsewhere on the other side)"
    )]
    BorderSide {
        /// File name.
        file: String,
        /// The point.
        at: Locator,
        /// The array name ("X_i" or "X_o").
        array: &'static str,
        /// The side it is on at this point.
        side: Side,
    },
    /// The geometry could not be fitted (degenerate data).
    #[error("{file}: the centre-line spline cannot be fitted: {message}")]
    Degenerate {
        /// File name.
        file: String,
        /// What failed.
        message: String,
    },
    /// A border folds over itself on the inside of a turn: there the distance
    /// from the centre line to the border exceeds the radius of curvature,
    /// |kappa| w clearly above 1.
    #[error(
        "{file}, {at} (s = {s:.3} m): the {side} border folds: |curvature| x width = {ratio:.3} \
         (radius {radius:.4} m, width {width:.4} m), and smoothing that moves the centre line by \
         at most {moved:.4} m does not remove it"
    )]
    BorderFolds {
        /// File name.
        file: String,
        /// Nearest data row.
        at: Locator,
        /// Arc length of the worst point.
        s: f64,
        /// The folding border.
        side: Side,
        /// |kappa| w at the worst point.
        ratio: f64,
        /// Centre-line radius there.
        radius: f64,
        /// Width on that side there.
        width: f64,
        /// Largest centre-line displacement the smoothing was allowed, metres
        /// (0 with smoothing off).
        moved: f64,
    },
    /// Two parts of the track that are apart along the centre line overlap.
    #[error(
        "{file}: the track overlaps itself: the {side_a} border near {at_a} (s = {s_a:.3} m) \
         crosses the {side_b} border near {at_b} (s = {s_b:.3} m)"
    )]
    Overlap {
        /// File name.
        file: String,
        /// Nearest data row of the first part.
        at_a: Locator,
        /// Arc length of the first part.
        s_a: f64,
        /// Border of the first part.
        side_a: Side,
        /// Nearest data row of the second part.
        at_b: Locator,
        /// Arc length of the second part.
        s_b: f64,
        /// Border of the second part.
        side_b: Side,
    },
}

/// Something worth knowing about a track that does not stop it being used.
#[derive(Debug, Clone, PartialEq)]
pub enum TrackWarning {
    /// A border only touches itself on the inside of a turn: |kappa| w is
    /// about 1 (the border shrinks to a point there).
    BorderTouches {
        /// Nearest data row.
        at: Locator,
        /// Arc length of the worst point of this turn.
        s: f64,
        /// The border.
        side: Side,
        /// |kappa| w at the worst point.
        ratio: f64,
    },
    /// The last point repeated the first (the format closes the loop
    /// implicitly) and was dropped.
    ClosingPointDropped {
        /// The dropped row.
        at: Locator,
    },
    /// The centre line was smoothed to keep the borders from folding; the
    /// widths were adjusted so that the borders stay where the data has them.
    CentreLineSmoothed {
        /// Smoothing length in metres (see [`crate::SmoothingReport`]).
        smoothing_length: f64,
        /// Largest displacement of a data point, metres.
        max_displacement: f64,
        /// Mean displacement, metres.
        mean_displacement: f64,
    },
}

impl fmt::Display for TrackWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TrackWarning::BorderTouches { at, s, side, ratio } => write!(
                f,
                "{at} (s = {s:.3} m): the {side} border touches itself (|curvature| x width = \
                 {ratio:.3}); it shrinks to a point here"
            ),
            TrackWarning::ClosingPointDropped { at } => write!(
                f,
                "{at}: the last point repeats the first one and was dropped (the loop closes \
                 implicitly)"
            ),
            TrackWarning::CentreLineSmoothed {
                smoothing_length,
                max_displacement,
                mean_displacement,
            } => write!(
                f,
                "centre line smoothed (smoothing length {smoothing_length:.4} m): points moved \
                 by up to {:.2} mm (mean {:.2} mm), widths adjusted to keep the borders",
                max_displacement * 1e3,
                mean_displacement * 1e3
            ),
        }
    }
}
