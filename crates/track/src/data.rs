//! The track as a file describes it: centre points with widths, before any
//! spline is fitted.

use crate::Vec2;
use crate::error::{Locator, Side, TrackError, TrackWarning};

/// Centre-line points in driving order with the distance to each border
/// along the normal (TUM racetrack-database convention), closed implicitly
/// (the last point is not a copy of the first).
#[derive(Debug, Clone, PartialEq)]
pub struct TrackData {
    /// Name used in messages (usually the file name).
    pub name: String,
    /// Centre points, metres.
    pub points: Vec<Vec2>,
    /// Distance from the centre to the right border (`w_tr_right_m`), metres.
    pub width_right: Vec<f64>,
    /// Distance from the centre to the left border (`w_tr_left_m`), metres.
    pub width_left: Vec<f64>,
    /// Where each point came from, for messages.
    pub origins: Vec<Locator>,
}

/// Consecutive points closer than this fraction of the median spacing count
/// as repeated: a spline through them would need an arbitrarily sharp turn.
const REPEATED_FRACTION: f64 = 1e-3;

impl TrackData {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when there are no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Where point `i` came from (its index if the origins are missing).
    pub fn origin(&self, i: usize) -> Locator {
        self.origins.get(i).copied().unwrap_or(Locator::Index(i))
    }

    /// Checks what can be checked on the points alone, and drops a last point
    /// that repeats the first (with a warning): the arrays have equal lengths,
    /// at least 4 points, finite coordinates, positive widths, no point
    /// repeating the one before it.
    pub fn check(&mut self) -> Result<Vec<TrackWarning>, TrackError> {
        let file = || self.name.clone();
        let n = self.points.len();
        if self.width_right.len() != n || self.width_left.len() != n {
            return Err(TrackError::Degenerate {
                file: file(),
                message: format!(
                    "{} points but {} right and {} left widths",
                    n,
                    self.width_right.len(),
                    self.width_left.len()
                ),
            });
        }
        if self.origins.len() != n {
            self.origins = (0..n).map(Locator::Index).collect();
        }
        for i in 0..n {
            let p = self.points[i];
            if !(p.x.is_finite() && p.y.is_finite()) {
                return Err(TrackError::Degenerate {
                    file: file(),
                    message: format!("{}: the point is not finite", self.origin(i)),
                });
            }
            for (side, w) in [
                (Side::Right, self.width_right[i]),
                (Side::Left, self.width_left[i]),
            ] {
                // `!(w > 0)` also catches NaN.
                if !(w > 0.0 && w.is_finite()) {
                    return Err(TrackError::NonPositiveWidth {
                        file: file(),
                        at: self.origin(i),
                        side,
                        value: w,
                    });
                }
            }
        }
        let mut warnings = Vec::new();
        if n >= 2 {
            let spacing = median_spacing(&self.points);
            let last = n - 1;
            if (self.points[last] - self.points[0]).norm() <= REPEATED_FRACTION * spacing {
                warnings.push(TrackWarning::ClosingPointDropped {
                    at: self.origin(last),
                });
                self.points.pop();
                self.width_right.pop();
                self.width_left.pop();
                self.origins.pop();
            }
        }
        let n = self.points.len();
        if n < 4 {
            return Err(TrackError::TooFewPoints {
                file: file(),
                count: n,
            });
        }
        let spacing = median_spacing(&self.points);
        for i in 1..n {
            if (self.points[i] - self.points[i - 1]).norm() <= REPEATED_FRACTION * spacing {
                return Err(TrackError::RepeatedPoint {
                    file: file(),
                    at: self.origin(i),
                    previous: self.origin(i - 1),
                });
            }
        }
        Ok(warnings)
    }
}

/// Median distance between consecutive points (cyclic).
fn median_spacing(points: &[Vec2]) -> f64 {
    let n = points.len();
    let mut d: Vec<f64> = (0..n)
        .map(|i| (points[(i + 1) % n] - points[i]).norm())
        .collect();
    d.sort_by(f64::total_cmp);
    d[n / 2]
}
