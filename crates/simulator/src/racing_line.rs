//! A racing line for obstacle cars to drive: offset from the centre line and speed as functions
//! of the centre line's arc length, from the points of a planned raceline.

use nalgebra::Vector2;
use racecars_track::Track;

/// Offset and speed along the track, sampled at increasing arc lengths over one lap.
#[derive(Debug, Clone, PartialEq)]
pub struct RacingLine {
    s: Vec<f64>,
    offset: Vec<f64>,
    speed: Vec<f64>,
    length: f64,
}

impl RacingLine {
    /// From raceline points (x, y, speed) in driving order on `track` (the rows of
    /// `vcu plan --out`, or a plan's vertices). Each point is projected on the centre line.
    pub fn from_points(track: &Track, points: &[(f64, f64, f64)]) -> Result<Self, String> {
        if points.len() < 4 {
            return Err(format!(
                "{} raceline points, at least 4 are needed",
                points.len()
            ));
        }
        let mut rows: Vec<(f64, f64, f64)> = Vec::with_capacity(points.len());
        let mut hint = None;
        for (i, &(x, y, v)) in points.iter().enumerate() {
            if !(x.is_finite() && y.is_finite() && v.is_finite() && v >= 0.0) {
                return Err(format!(
                    "raceline point {i}: ({x}, {y}, {v}) is not a finite position and speed >= 0"
                ));
            }
            let pr = track.project(Vector2::new(x, y), hint);
            hint = Some(pr.s);
            rows.push((track.wrap(pr.s), pr.offset, v));
        }
        rows.sort_by(|a, b| a.0.total_cmp(&b.0));
        rows.dedup_by(|a, b| (a.0 - b.0).abs() < 1e-9);
        Ok(RacingLine {
            s: rows.iter().map(|r| r.0).collect(),
            offset: rows.iter().map(|r| r.1).collect(),
            speed: rows.iter().map(|r| r.2).collect(),
            length: track.length(),
        })
    }

    /// (offset right of the centre line, speed) at arc length `s`, linear between samples and
    /// across the start line.
    pub fn at(&self, s: f64) -> (f64, f64) {
        let s = s.rem_euclid(self.length);
        let n = self.s.len();
        let i = self.s.partition_point(|&x| x <= s);
        let (a, b) = if i == 0 || i == n {
            (n - 1, 0)
        } else {
            (i - 1, i)
        };
        let (sa, mut sb) = (self.s[a], self.s[b]);
        let mut u = s;
        if b <= a {
            sb += self.length;
            if u < sa {
                u += self.length;
            }
        }
        let f = if sb > sa {
            ((u - sa) / (sb - sa)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (
            self.offset[a] + f * (self.offset[b] - self.offset[a]),
            self.speed[a] + f * (self.speed[b] - self.speed[a]),
        )
    }
}
