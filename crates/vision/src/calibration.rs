//! Pixel -> track calibration (thesis section 1.2.3: "the center point is
//! converted in world coordinates using matrices defined during calibration").
//!
//! The track is a plane seen by the camera, so pixels and track coordinates
//! are related by a homography `H` (3x3, up to scale): `[x, y, 1]^T ~ H [u, v, 1]^T`.
//! It is estimated from at least 4 marker correspondences by the normalised
//! direct linear transform (Hartley): both point sets are translated to their
//! centroid and scaled to a mean distance of sqrt(2), the 2n x 9 DLT system is
//! solved by SVD (the right singular vector of the smallest singular value),
//! and the normalisation is undone.
//!
//! Two refinements the thesis does not have (its camera looked straight down
//! through a low-distortion lens, and it accepted the error):
//! - **Radial lens distortion** ([`Distortion`], Brown's two-term model about
//!   the principal point): pixels are undistorted before the homography. With
//!   the principal point and focal length known (the camera's data sheet),
//!   [`Calibration::estimate`] finds `k1` from 6 or more markers by a
//!   one-dimensional golden-section search that minimises the homography's
//!   residual (a straight-line-preserving map fits only undistorted points).
//! - **Roof-height parallax**: the camera sees the top of the car, `h` above
//!   the track, not its footprint. A point at height `h` that the plane's
//!   homography puts at `p'` is really at `c + (p' - c) (z_c - h) / z_c`,
//!   where `c` and `z_c` are the camera's nadir point and height
//!   (`camera_position_m`, measured or known). Without it, a 3 cm roof 1.5 m
//!   from the nadir of a camera 2 m up is off by 2.2 cm.
//!
//! The thesis gives no equation for this step; the methods are the standard ones.
//!
//! File format (TOML), written by [`Calibration::to_toml_string`]:
//! ```toml
//! matrix = [[h11, h12, h13], [h21, h22, h23], [h31, h32, h33]]
//! camera_position_m = [x, y, z]      # optional: parallax correction
//! [distortion]                       # optional: radial undistortion first
//! k1 = -0.05
//! k2 = 0.0
//! centre = [639.5, 511.5]
//! focal_px = 1500.0
//! [[points]]
//! pixel = [u, v]                     # as seen (distorted)
//! track = [x, y]
//! ```

use nalgebra::{DMatrix, Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::path::Path;
use thiserror::Error;

/// One marker: where it is in the image and on the track.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Correspondence {
    /// Image coordinates (u right, v down), pixels.
    pub pixel: [f64; 2],
    /// Track coordinates, metres.
    pub track: [f64; 2],
}

/// Which side of a correspondence an error is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Space {
    /// The image side.
    Pixel,
    /// The track side.
    Track,
}

impl std::fmt::Display for Space {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Space::Pixel => "pixel",
            Space::Track => "track",
        })
    }
}

/// Why a set of correspondences or a matrix gives no homography. Point
/// indices are 0-based positions in the slice given.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum CalibrationError {
    /// Fewer than 4 correspondences.
    #[error("calibration needs at least 4 points, got {count}")]
    TooFewPoints {
        /// How many were given.
        count: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("point {index}: {space} coordinates are not finite")]
    NonFinite {
        /// Offending point.
        index: usize,
        /// Which side.
        space: Space,
    },
    /// Two points coincide.
    #[error("point {index}: {space} coordinates duplicate point {first}")]
    Duplicate {
        /// The later of the two.
        index: usize,
        /// The earlier one it repeats.
        first: usize,
        /// Which side.
        space: Space,
    },
    /// With exactly 4 points, three of them lie on one line.
    #[error("points {indices:?}: {space} coordinates are collinear")]
    Collinear {
        /// The three points.
        indices: [usize; 3],
        /// Which side.
        space: Space,
    },
    /// More than 4 points, but they do not fix a unique homography (all on a
    /// line, or no 4 of them in general position).
    #[error("the {count} points do not determine a unique homography (rank deficient)")]
    Degenerate {
        /// How many points were given.
        count: usize,
    },
    /// The matrix is not finite or not invertible.
    #[error("homography matrix is singular or not finite")]
    Singular,
}

/// A pixel -> track homography and its inverse.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Homography {
    h: Matrix3<f64>,
    inv: Matrix3<f64>,
}

/// Relative tolerance for duplicates and collinearity, in normalised
/// coordinates (mean distance sqrt(2) from the centroid): 1e-9 is far above
/// rounding and far below any real marker layout.
const DEGENERACY_TOL: f64 = 1e-9;

impl Homography {
    /// From a matrix (any scale); refuses a singular or non-finite one. The
    /// matrix is rescaled so that h33 = 1 when h33 is not near zero.
    pub fn from_matrix(h: Matrix3<f64>) -> Result<Self, CalibrationError> {
        if h.iter().any(|v| !v.is_finite()) {
            return Err(CalibrationError::Singular);
        }
        let norm = h.norm();
        if norm == 0.0 {
            return Err(CalibrationError::Singular);
        }
        let h = if h[(2, 2)].abs() > 1e-12 * norm {
            h / h[(2, 2)]
        } else {
            h / norm
        };
        // Relative determinant test: |det| against the product of column norms.
        let scale: f64 = (0..3).map(|j| h.column(j).norm()).product();
        if h.determinant().abs() <= 1e-12 * scale {
            return Err(CalibrationError::Singular);
        }
        let inv = h.try_inverse().ok_or(CalibrationError::Singular)?;
        Ok(Self { h, inv })
    }

    /// Normalised DLT from `points` (see the module documentation). Refuses
    /// fewer than 4 points, non-finite values, duplicates, three collinear
    /// points when only 4 are given, and rank-deficient larger sets.
    pub fn estimate(points: &[Correspondence]) -> Result<Self, CalibrationError> {
        let n = points.len();
        if n < 4 {
            return Err(CalibrationError::TooFewPoints { count: n });
        }
        for (i, p) in points.iter().enumerate() {
            if p.pixel.iter().any(|v| !v.is_finite()) {
                return Err(CalibrationError::NonFinite {
                    index: i,
                    space: Space::Pixel,
                });
            }
            if p.track.iter().any(|v| !v.is_finite()) {
                return Err(CalibrationError::NonFinite {
                    index: i,
                    space: Space::Track,
                });
            }
        }
        let (tp, pix) = normalise(points.iter().map(|p| p.pixel), n);
        let (tt, trk) = normalise(points.iter().map(|p| p.track), n);
        for (space, pts) in [(Space::Pixel, &pix), (Space::Track, &trk)] {
            check_points(pts, space)?;
        }
        // DLT rows (row-major h): for (u, v) -> (x, y),
        //   [-u, -v, -1, 0, 0, 0, x u, x v, x] and [0, 0, 0, -u, -v, -1, y u, y v, y].
        // Padded with zero rows to at least 9 so the SVD returns the full V.
        let rows = (2 * n).max(9);
        let mut a = DMatrix::<f64>::zeros(rows, 9);
        for i in 0..n {
            let [u, v] = pix[i];
            let [x, y] = trk[i];
            let r = 2 * i;
            for (j, val) in [-u, -v, -1.0, 0.0, 0.0, 0.0, x * u, x * v, x]
                .into_iter()
                .enumerate()
            {
                a[(r, j)] = val;
            }
            for (j, val) in [0.0, 0.0, 0.0, -u, -v, -1.0, y * u, y * v, y]
                .into_iter()
                .enumerate()
            {
                a[(r + 1, j)] = val;
            }
        }
        let svd = a.svd(false, true);
        let v_t = svd
            .v_t
            .as_ref()
            .ok_or(CalibrationError::Degenerate { count: n })?;
        let sv = &svd.singular_values;
        let mut order: Vec<usize> = (0..sv.len()).collect();
        order.sort_by(|&i, &j| sv[i].total_cmp(&sv[j]));
        let (smallest, second) = (order[0], order[1]);
        let largest = sv.max();
        // A second (near-)null direction means the points do not fix H.
        if largest.is_nan() || largest <= 0.0 || sv[second] <= 1e-10 * largest {
            return Err(CalibrationError::Degenerate { count: n });
        }
        let h = v_t.row(smallest);
        let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
        let tt_inv = tt.try_inverse().ok_or(CalibrationError::Singular)?;
        Self::from_matrix(tt_inv * hn * tp)
    }

    /// The matrix (h33 = 1 where possible).
    pub fn matrix(&self) -> &Matrix3<f64> {
        &self.h
    }

    /// Track coordinates of a pixel; `None` when the pixel maps to infinity
    /// (on the horizon line of the plane) or is not finite.
    pub fn apply(&self, pixel: [f64; 2]) -> Option<[f64; 2]> {
        project(&self.h, pixel)
    }

    /// Pixel of a track point (the inverse map); `None` as for [`Self::apply`].
    pub fn apply_inverse(&self, track: [f64; 2]) -> Option<[f64; 2]> {
        project(&self.inv, track)
    }

    /// The track -> pixel homography.
    pub fn inverse(&self) -> Homography {
        Homography {
            h: self.inv,
            inv: self.h,
        }
    }

    /// Reprojection errors of `points` in track metres: `|H pixel - track|`.
    /// A point that maps to infinity counts as an infinite error.
    pub fn reprojection(&self, points: &[Correspondence]) -> ReprojectionReport {
        let errors: Vec<f64> = points
            .iter()
            .map(|p| match self.apply(p.pixel) {
                Some([x, y]) => ((x - p.track[0]).powi(2) + (y - p.track[1]).powi(2)).sqrt(),
                None => f64::INFINITY,
            })
            .collect();
        let rms = if errors.is_empty() {
            0.0
        } else {
            (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt()
        };
        let (worst_index, max) =
            errors
                .iter()
                .copied()
                .enumerate()
                .fold(
                    (0, 0.0),
                    |(bi, bm), (i, e)| if e > bm { (i, e) } else { (bi, bm) },
                );
        ReprojectionReport {
            errors,
            rms,
            max,
            worst_index,
        }
    }
}

/// Reprojection errors of a calibration on its points.
#[derive(Debug, Clone, PartialEq)]
pub struct ReprojectionReport {
    /// Per point, track metres, in the order given.
    pub errors: Vec<f64>,
    /// Root mean square of `errors`, m (0 with no points).
    pub rms: f64,
    /// Largest error, m (0 with no points).
    pub max: f64,
    /// Index of the largest error.
    pub worst_index: usize,
}

fn project(h: &Matrix3<f64>, p: [f64; 2]) -> Option<[f64; 2]> {
    let q = h * Vector3::new(p[0], p[1], 1.0);
    let scale = q[0].abs().max(q[1].abs());
    if !q.iter().all(|v| v.is_finite()) || q[2].abs() <= 1e-12 * scale || q[2] == 0.0 {
        return None;
    }
    Some([q[0] / q[2], q[1] / q[2]])
}

/// Hartley normalisation: returns T and the normalised points.
fn normalise(
    pts: impl Iterator<Item = [f64; 2]> + Clone,
    n: usize,
) -> (Matrix3<f64>, Vec<[f64; 2]>) {
    let (sx, sy) = pts
        .clone()
        .fold((0.0, 0.0), |(a, b), p| (a + p[0], b + p[1]));
    let (cx, cy) = (sx / n as f64, sy / n as f64);
    let mean_dist = pts
        .clone()
        .map(|p| ((p[0] - cx).powi(2) + (p[1] - cy).powi(2)).sqrt())
        .sum::<f64>()
        / n as f64;
    // All points equal: leave the scale at 1; the duplicate check reports it.
    let s = if mean_dist > 0.0 {
        std::f64::consts::SQRT_2 / mean_dist
    } else {
        1.0
    };
    let t = Matrix3::new(s, 0.0, -s * cx, 0.0, s, -s * cy, 0.0, 0.0, 1.0);
    let out = pts.map(|p| [s * (p[0] - cx), s * (p[1] - cy)]).collect();
    (t, out)
}

/// Duplicates in any set; collinear triples when exactly 4 points are given.
fn check_points(pts: &[[f64; 2]], space: Space) -> Result<(), CalibrationError> {
    for i in 0..pts.len() {
        for first in 0..i {
            let d =
                ((pts[i][0] - pts[first][0]).powi(2) + (pts[i][1] - pts[first][1]).powi(2)).sqrt();
            if d <= DEGENERACY_TOL {
                return Err(CalibrationError::Duplicate {
                    index: i,
                    first,
                    space,
                });
            }
        }
    }
    if pts.len() == 4 {
        for (a, b, c) in [(0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)] {
            let (p, q, r) = (pts[a], pts[b], pts[c]);
            let cross = (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]);
            let lq = ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt();
            let lr = ((r[0] - p[0]).powi(2) + (r[1] - p[1]).powi(2)).sqrt();
            // |sin| of the angle at p below 1e-6 rad: on one line for any purpose.
            if cross.abs() <= 1e-6 * lq * lr {
                return Err(CalibrationError::Collinear {
                    indices: [a, b, c],
                    space,
                });
            }
        }
    }
    Ok(())
}

/// Radial lens distortion, Brown's model with two terms: an ideal (pinhole)
/// point at normalised coordinates `x = (u - c) / f` is seen at
/// `x (1 + k1 r^2 + k2 r^4)`, `r = |x|`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Distortion {
    /// Second-order coefficient (negative: barrel).
    pub k1: f64,
    /// Fourth-order coefficient.
    #[serde(default)]
    pub k2: f64,
    /// Principal point, pixels.
    pub centre: [f64; 2],
    /// Focal length, pixels.
    pub focal_px: f64,
}

impl Distortion {
    /// The lens of a camera without coefficients yet: the principal point and
    /// focal length that [`Calibration::estimate`] needs.
    pub fn lens(centre: [f64; 2], focal_px: f64) -> Self {
        Self {
            k1: 0.0,
            k2: 0.0,
            centre,
            focal_px,
        }
    }

    /// Where an ideal pixel is seen.
    pub fn distort(&self, ideal: [f64; 2]) -> [f64; 2] {
        let x = (ideal[0] - self.centre[0]) / self.focal_px;
        let y = (ideal[1] - self.centre[1]) / self.focal_px;
        let r2 = x * x + y * y;
        let g = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
        [
            self.centre[0] + self.focal_px * x * g,
            self.centre[1] + self.focal_px * y * g,
        ]
    }

    /// The ideal pixel of a seen one: Newton's method on the radius,
    /// `r (1 + k1 r^2 + k2 r^4) = r_seen`, from `r = r_seen` (a few rounds to 1e-15 for any
    /// lens whose map is monotonic out to the point; where it is not, the last iterate).
    pub fn undistort(&self, seen: [f64; 2]) -> [f64; 2] {
        let xd = (seen[0] - self.centre[0]) / self.focal_px;
        let yd = (seen[1] - self.centre[1]) / self.focal_px;
        let rd = xd.hypot(yd);
        if !(rd.is_finite() && rd > 0.0) {
            return seen;
        }
        let mut r = rd;
        for _ in 0..50 {
            let r2 = r * r;
            let f = r * (1.0 + self.k1 * r2 + self.k2 * r2 * r2) - rd;
            let df = 1.0 + 3.0 * self.k1 * r2 + 5.0 * self.k2 * r2 * r2;
            if !(df.is_finite() && df > 1e-9) {
                break;
            }
            let step = f / df;
            r -= step;
            if step.abs() < 1e-15 * rd.max(1.0) {
                break;
            }
        }
        let k = if r.is_finite() && r > 0.0 {
            r / rd
        } else {
            1.0
        };
        [
            self.centre[0] + self.focal_px * xd * k,
            self.centre[1] + self.focal_px * yd * k,
        ]
    }

    fn check(&self) -> Result<(), &'static str> {
        let finite = [
            self.k1,
            self.k2,
            self.centre[0],
            self.centre[1],
            self.focal_px,
        ]
        .iter()
        .all(|v| v.is_finite());
        if !finite {
            return Err("values must be finite");
        }
        if self.focal_px <= 0.0 {
            return Err("focal_px must be > 0");
        }
        Ok(())
    }
}

/// A homography with the points it was computed from, and the optional lens
/// and camera position: what the calibration file holds.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// The (undistorted) pixel -> track-plane map.
    pub homography: Homography,
    /// The marker correspondences (may be empty in a hand-written file).
    pub points: Vec<Correspondence>,
    /// Lens distortion, undone before the homography.
    pub distortion: Option<Distortion>,
    /// Camera centre in track metres (z up), for the parallax correction.
    pub camera_position: Option<[f64; 3]>,
}

/// Errors loading or storing a calibration file; each names the file.
#[derive(Debug, Error)]
pub enum FileError {
    /// The file could not be read or written.
    #[error("{file}: {source}")]
    Io {
        /// File name.
        file: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// Not valid TOML or not the expected schema.
    #[error(transparent)]
    Parse(#[from] crate::toml_error::ParseError),
    /// The `distortion` or `camera_position_m` table holds unusable values.
    #[error("{file}: key `{key}`: {message}")]
    Lens {
        /// File name.
        file: String,
        /// The key.
        key: String,
        /// What is wrong.
        message: &'static str,
    },
    /// A key holds a value the calibration cannot use.
    #[error("{file}: key `{key}`: {source}")]
    Value {
        /// File name.
        file: String,
        /// The key, e.g. `matrix` or `points[2].pixel`.
        key: String,
        /// What is wrong with it.
        source: CalibrationError,
    },
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    matrix: [[f64; 3]; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    camera_position_m: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    distortion: Option<Distortion>,
    #[serde(default)]
    points: Vec<Correspondence>,
}

/// Golden-section search bounds for `k1`: wider than any lens a table-top
/// camera would use (|k1| 0.6 bends a corner ray by a third).
const K1_SEARCH: (f64, f64) = (-0.6, 0.6);

impl Calibration {
    /// Estimates the homography from `points` ([`Homography::estimate`]) and keeps them.
    pub fn from_points(points: Vec<Correspondence>) -> Result<Self, CalibrationError> {
        let homography = Homography::estimate(&points)?;
        Ok(Self {
            homography,
            points,
            distortion: None,
            camera_position: None,
        })
    }

    /// Estimates the homography, and with a `lens` (principal point and focal
    /// length; its `k1`, `k2` are ignored) and at least 6 points also the
    /// radial coefficient `k1` (see the module documentation; `k2` stays 0).
    /// With a lens and 4 or 5 points the lens is kept with `k1 = 0`: too few
    /// points to tell distortion from perspective.
    pub fn estimate(
        points: Vec<Correspondence>,
        lens: Option<Distortion>,
        camera_position: Option<[f64; 3]>,
    ) -> Result<Self, CalibrationError> {
        let Some(lens) = lens else {
            let mut c = Self::from_points(points)?;
            c.camera_position = camera_position;
            return Ok(c);
        };
        // Validates the points first (names the bad one).
        Homography::estimate(&points)?;
        let fit = |k1: f64| -> Option<(f64, Homography)> {
            let d = Distortion { k1, ..lens };
            let ideal: Vec<Correspondence> = points
                .iter()
                .map(|p| Correspondence {
                    pixel: d.undistort(p.pixel),
                    track: p.track,
                })
                .collect();
            let h = Homography::estimate(&ideal).ok()?;
            Some((h.reprojection(&ideal).rms, h))
        };
        let mut k1 = 0.0;
        if points.len() >= 6 {
            let cost = |k: f64| fit(k).map_or(f64::INFINITY, |(r, _)| r);
            let (mut a, mut b) = K1_SEARCH;
            let g = (5f64.sqrt() - 1.0) / 2.0;
            let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
            let (mut fc, mut fd) = (cost(c), cost(d));
            // 60 rounds shrink the bracket by 0.618^60 ~ 3e-13.
            for _ in 0..60 {
                if fc < fd {
                    (b, d, fd) = (d, c, fc);
                    c = b - g * (b - a);
                    fc = cost(c);
                } else {
                    (a, c, fc) = (c, d, fd);
                    d = a + g * (b - a);
                    fd = cost(d);
                }
            }
            k1 = 0.5 * (a + b);
        }
        let (_, homography) = fit(k1).ok_or(CalibrationError::Degenerate {
            count: points.len(),
        })?;
        Ok(Self {
            homography,
            points,
            distortion: Some(Distortion {
                k1,
                k2: 0.0,
                ..lens
            }),
            camera_position,
        })
    }

    /// Track coordinates of what a pixel shows at `height` metres above the
    /// track: undistort, homography, parallax (module documentation). Without
    /// a camera position the height is ignored. `None` for a pixel on the
    /// plane's horizon or a height at or above the camera.
    pub fn pixel_to_track(&self, pixel: [f64; 2], height: f64) -> Option<[f64; 2]> {
        let ideal = self.distortion.map_or(pixel, |d| d.undistort(pixel));
        let p = self.homography.apply(ideal)?;
        match self.camera_position {
            Some(c) if height != 0.0 => {
                if height >= c[2] {
                    return None;
                }
                let k = (c[2] - height) / c[2];
                Some([c[0] + (p[0] - c[0]) * k, c[1] + (p[1] - c[1]) * k])
            }
            _ => Some(p),
        }
    }

    /// The pixel where a track point at `height` is seen (the inverse of
    /// [`Self::pixel_to_track`]).
    pub fn track_to_pixel(&self, track: [f64; 2], height: f64) -> Option<[f64; 2]> {
        let p = match self.camera_position {
            Some(c) if height != 0.0 => {
                if height >= c[2] {
                    return None;
                }
                let k = c[2] / (c[2] - height);
                [c[0] + (track[0] - c[0]) * k, c[1] + (track[1] - c[1]) * k]
            }
            _ => track,
        };
        let ideal = self.homography.apply_inverse(p)?;
        Some(self.distortion.map_or(ideal, |d| d.distort(ideal)))
    }

    /// Reprojection errors on the stored points (track plane, metres), lens included.
    pub fn report(&self) -> ReprojectionReport {
        match self.distortion {
            None => self.homography.reprojection(&self.points),
            Some(d) => {
                let ideal: Vec<Correspondence> = self
                    .points
                    .iter()
                    .map(|p| Correspondence {
                        pixel: d.undistort(p.pixel),
                        track: p.track,
                    })
                    .collect();
                self.homography.reprojection(&ideal)
            }
        }
    }

    /// Parses a calibration file; `file` names it in errors. The stored matrix
    /// is used as is (not re-estimated); a singular or non-finite matrix and
    /// non-finite point coordinates are refused with their key.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, FileError> {
        let raw: RawFile = toml::from_str(text)
            .map_err(|e| FileError::Parse(crate::toml_error::ParseError::new(file, text, &e)))?;
        let value_err = |key: String, source| FileError::Value {
            file: file.to_owned(),
            key,
            source,
        };
        let m = raw.matrix;
        let h = Matrix3::new(
            m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
        );
        let homography = Homography::from_matrix(h).map_err(|e| value_err("matrix".into(), e))?;
        let lens_err = |key: &str, message| FileError::Lens {
            file: file.to_owned(),
            key: key.to_owned(),
            message,
        };
        if let Some(d) = &raw.distortion {
            d.check().map_err(|m| lens_err("distortion", m))?;
        }
        if let Some(c) = raw.camera_position_m {
            if c.iter().any(|v| !v.is_finite()) {
                return Err(lens_err("camera_position_m", "values must be finite"));
            }
            if c[2] <= 0.0 {
                return Err(lens_err(
                    "camera_position_m",
                    "the camera must be above the track (z > 0)",
                ));
            }
        }
        for (i, p) in raw.points.iter().enumerate() {
            for (space, xy, name) in [
                (Space::Pixel, p.pixel, "pixel"),
                (Space::Track, p.track, "track"),
            ] {
                if xy.iter().any(|v| !v.is_finite()) {
                    return Err(value_err(
                        format!("points[{i}].{name}"),
                        CalibrationError::NonFinite { index: i, space },
                    ));
                }
            }
        }
        Ok(Self {
            homography,
            points: raw.points,
            distortion: raw.distortion,
            camera_position: raw.camera_position_m,
        })
    }

    /// The file text (see the module documentation for the format).
    pub fn to_toml_string(&self) -> String {
        let h = self.homography.matrix();
        let raw = RawFile {
            matrix: [
                [h[(0, 0)], h[(0, 1)], h[(0, 2)]],
                [h[(1, 0)], h[(1, 1)], h[(1, 2)]],
                [h[(2, 0)], h[(2, 1)], h[(2, 2)]],
            ],
            camera_position_m: self.camera_position,
            distortion: self.distortion,
            points: self.points.clone(),
        };
        let body = toml::to_string(&raw).unwrap_or_default();
        format!("# pixel -> track homography: [x, y, 1] ~ matrix [u, v, 1]\n{body}")
    }

    /// Reads and parses a calibration file.
    pub fn from_file(path: &Path) -> Result<Self, FileError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| FileError::Io {
            file: file.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &file)
    }

    /// Writes the calibration file.
    pub fn to_file(&self, path: &Path) -> Result<(), FileError> {
        std::fs::write(path, self.to_toml_string()).map_err(|source| FileError::Io {
            file: path.display().to_string(),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plausible camera: 1280x1024 image over a ~3 x 2.4 m track, slightly
    /// tilted (small perspective terms), 180-degree flip of the v axis.
    fn truth() -> Homography {
        Homography::from_matrix(Matrix3::new(
            2.3e-3, 1.0e-4, -1.2, 5.0e-5, -2.3e-3, 1.1, 2.0e-5, -1.5e-5, 1.0,
        ))
        .expect("invertible")
    }

    fn grid(h: &Homography, nu: usize, nv: usize) -> Vec<Correspondence> {
        let mut out = Vec::new();
        for i in 0..nu {
            for j in 0..nv {
                let pixel = [
                    60.0 + 1160.0 * i as f64 / (nu - 1) as f64,
                    50.0 + 920.0 * j as f64 / (nv - 1) as f64,
                ];
                let track = h.apply(pixel).expect("finite");
                out.push(Correspondence { pixel, track });
            }
        }
        out
    }

    /// (max, rms) of the 2-D distance between `a` and `b` over a 9x7 pixel grid.
    fn map_errors(a: &Homography, b: &Homography) -> (f64, f64) {
        let pts = grid(b, 9, 7);
        let errs: Vec<f64> = pts
            .iter()
            .map(|p| {
                let q = a.apply(p.pixel).expect("finite");
                ((q[0] - p.track[0]).powi(2) + (q[1] - p.track[1]).powi(2)).sqrt()
            })
            .collect();
        let max = errs.iter().copied().fold(0.0, f64::max);
        let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
        (max, rms)
    }

    #[test]
    fn recovers_a_known_homography_from_exact_points() {
        let h = truth();
        for (nu, nv) in [(2, 2), (3, 3), (5, 4)] {
            let pts = grid(&h, nu, nv);
            let est = Homography::estimate(&pts).expect("well-posed");
            // Exact data: the matrix agrees to 1e-9 relative (rounding through
            // an SVD of a normalised, well-conditioned system), and the map
            // over a denser grid to 1e-9 m.
            let rel = (est.matrix() - h.matrix()).norm() / h.matrix().norm();
            assert!(rel < 1e-9, "{nu}x{nv}: relative matrix error {rel}");
            let (e, _) = map_errors(&est, &h);
            assert!(e < 1e-9, "{nu}x{nv}: map error {e} m");
            assert!(est.reprojection(&pts).max < 1e-9);
            // apply_inverse undoes apply.
            let p = [333.0, 444.0];
            let back = est
                .apply_inverse(est.apply(p).expect("finite"))
                .expect("finite");
            assert!((back[0] - p[0]).abs() < 1e-6 && (back[1] - p[1]).abs() < 1e-6);
            let inv = est.inverse();
            assert_eq!(
                inv.apply(est.apply(p).expect("finite")),
                est.apply_inverse(est.apply(p).expect("finite"))
            );
        }
    }

    #[test]
    fn noisy_points_give_a_map_within_the_noise() {
        let h = truth();
        let mut pts = grid(&h, 6, 5); // 30 markers
        // Seeded uniform noise of +-1 px (sigma 0.577 px) on the pixels.
        let mut seed: u64 = 42;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0
        };
        for p in &mut pts {
            p.pixel[0] += next();
            p.pixel[1] += next();
        }
        let est = Homography::estimate(&pts).expect("well-posed");
        // One pixel is about 2.3 mm on the track: sigma about 1.3 mm per axis
        // on one marker. A fit to 30 markers must be better than one marker:
        // the true map is reproduced within 1.3 mm everywhere on the grid.
        let (e_max, e_rms) = map_errors(&est, &h);
        let report = est.reprojection(&pts);
        eprintln!(
            "noisy: map error over a 9x7 grid rms {:.3} mm max {:.3} mm; reprojection rms {:.3} mm max {:.3} mm (point {})",
            e_rms * 1e3,
            e_max * 1e3,
            report.rms * 1e3,
            report.max * 1e3,
            report.worst_index
        );
        // The fit must beat a single marker, whose 2-D error is about 1.9 mm
        // (0.577 px per axis at ~2.3 mm/px): map RMS below half of it (30
        // markers average the noise: about 0.7 mm expected), and no grid point,
        // corners included, worse than one marker's sigma.
        assert!(e_rms < 0.95e-3, "map rms {e_rms} m");
        assert!(e_max < 1.9e-3, "map max {e_max} m");
        // Reprojection RMS is the residual noise: 2-D sigma ~1.9 mm, minus the
        // 8 fitted parameters of 60 equations: between 1 and 2.5 mm.
        assert!(
            report.rms > 1.0e-3 && report.rms < 2.5e-3,
            "rms {}",
            report.rms
        );
        assert_eq!(report.errors.len(), 30);
    }

    #[test]
    fn degenerate_sets_are_refused_with_the_point_index() {
        let h = truth();
        let good = grid(&h, 2, 2);
        assert_eq!(
            Homography::estimate(&good[..3]),
            Err(CalibrationError::TooFewPoints { count: 3 })
        );

        let mut bad = good.clone();
        bad[2].pixel[1] = f64::NAN;
        assert_eq!(
            Homography::estimate(&bad),
            Err(CalibrationError::NonFinite {
                index: 2,
                space: Space::Pixel
            })
        );
        let mut bad = good.clone();
        bad[3].track[0] = f64::INFINITY;
        assert_eq!(
            Homography::estimate(&bad),
            Err(CalibrationError::NonFinite {
                index: 3,
                space: Space::Track
            })
        );

        let mut bad = grid(&h, 3, 2);
        bad[4] = bad[1];
        assert_eq!(
            Homography::estimate(&bad),
            Err(CalibrationError::Duplicate {
                index: 4,
                first: 1,
                space: Space::Pixel
            })
        );
        let mut bad = grid(&h, 3, 2);
        bad[5].track = bad[0].track;
        assert_eq!(
            Homography::estimate(&bad),
            Err(CalibrationError::Duplicate {
                index: 5,
                first: 0,
                space: Space::Track
            })
        );

        // Four points, 0, 1, 3 on one pixel line.
        let mut bad = good.clone();
        bad[3].pixel = [
            2.0 * bad[1].pixel[0] - bad[0].pixel[0],
            2.0 * bad[1].pixel[1] - bad[0].pixel[1],
        ];
        bad[3].track = h.apply(bad[3].pixel).expect("finite");
        assert_eq!(
            Homography::estimate(&bad),
            Err(CalibrationError::Collinear {
                indices: [0, 1, 3],
                space: Space::Pixel
            })
        );
        // Four points whose track side has 1, 2, 3 collinear.
        let mut bad = good.clone();
        bad[3].track = [
            0.5 * (bad[1].track[0] + bad[2].track[0]),
            0.5 * (bad[1].track[1] + bad[2].track[1]),
        ];
        assert_eq!(
            Homography::estimate(&bad),
            Err(CalibrationError::Collinear {
                indices: [1, 2, 3],
                space: Space::Track
            })
        );

        // Six points all on one line: no unique homography.
        let line: Vec<Correspondence> = (0..6)
            .map(|i| {
                let pixel = [100.0 + 50.0 * i as f64, 200.0 + 30.0 * i as f64];
                Correspondence {
                    pixel,
                    track: h.apply(pixel).expect("finite"),
                }
            })
            .collect();
        assert_eq!(
            Homography::estimate(&line),
            Err(CalibrationError::Degenerate { count: 6 })
        );

        assert_eq!(
            Homography::from_matrix(Matrix3::zeros()),
            Err(CalibrationError::Singular)
        );
        let rank2 = Matrix3::new(1.0, 2.0, 3.0, 2.0, 4.0, 6.0, 0.0, 0.0, 1.0);
        assert_eq!(
            Homography::from_matrix(rank2),
            Err(CalibrationError::Singular)
        );
    }

    #[test]
    fn toml_round_trip_and_file_errors() {
        let cal = Calibration::from_points(grid(&truth(), 3, 3)).expect("well-posed");
        let text = cal.to_toml_string();
        let back = Calibration::from_toml_str(&text, "cal.toml").expect("own output parses");
        // TOML writes f64 with round-trip precision: the matrix comes back exact.
        assert_eq!(back.homography.matrix(), cal.homography.matrix());
        assert_eq!(back.points, cal.points);
        assert!(back.report().max < 1e-9);

        // Wrong shape: the parser names the key and the line.
        let err = Calibration::from_toml_str("matrix = [[1.0, 0.0], [0.0, 1.0]]\n", "a.toml")
            .expect_err("2x2 refused")
            .to_string();
        assert!(
            err.starts_with("a.toml:1:") && err.contains("matrix"),
            "{err}"
        );
        // Unknown key.
        let err = Calibration::from_toml_str(&format!("{text}\nscale = 2.0\n"), "b.toml")
            .expect_err("unknown key refused")
            .to_string();
        assert!(err.starts_with("b.toml") && err.contains("scale"), "{err}");
        // Singular matrix.
        let err = Calibration::from_toml_str(
            "matrix = [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]]\n",
            "c.toml",
        )
        .expect_err("singular refused");
        assert!(
            matches!(&err, FileError::Value { key, source: CalibrationError::Singular, .. } if key == "matrix"),
            "{err}"
        );
        // Non-finite point coordinate (TOML has nan literals).
        let t = "matrix = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\n\
                 [[points]]\npixel = [0.0, 0.0]\ntrack = [0.0, 0.0]\n\
                 [[points]]\npixel = [1.0, 0.0]\ntrack = [nan, 0.0]\n";
        let err = Calibration::from_toml_str(t, "d.toml")
            .expect_err("nan refused")
            .to_string();
        assert!(
            err.starts_with("d.toml") && err.contains("points[1].track"),
            "{err}"
        );
        // Missing file names the path.
        let err = Calibration::from_file(Path::new("/nonexistent/cal.toml"))
            .expect_err("missing file")
            .to_string();
        assert!(err.starts_with("/nonexistent/cal.toml"), "{err}");
    }

    #[test]
    fn distortion_round_trips_and_k1_is_estimated() {
        let lens = Distortion {
            k1: -0.08,
            k2: 0.01,
            centre: [640.0, 512.0],
            focal_px: 900.0,
        };
        // A strong barrel lens too: k1 r^2 = -0.3 at an ideal point 1000 px out (the map is
        // still monotonic there: d/dr r (1 + k1 r^2) = 1 - 0.9 > 0); ideal -> seen -> ideal.
        let strong = Distortion {
            k1: -0.3,
            k2: 0.0,
            centre: [640.0, 512.0],
            focal_px: 1000.0,
        };
        for p in [[1640.0, 512.0], [640.0, 1512.0], [1200.0, 1100.0]] {
            let back = strong.undistort(strong.distort(p));
            assert!(
                (back[0] - p[0]).abs() < 1e-9 && (back[1] - p[1]).abs() < 1e-9,
                "{p:?}: {back:?}"
            );
        }
        for p in [[0.0, 0.0], [1279.0, 1023.0], [640.0, 512.0], [100.0, 900.0]] {
            let back = lens.distort(lens.undistort(p));
            // Fixed-point iteration to 1e-14 in normalised units: ~1e-11 px.
            assert!(
                (back[0] - p[0]).abs() < 1e-9 && (back[1] - p[1]).abs() < 1e-9,
                "{p:?}"
            );
        }
        // Markers seen through the true homography and a k1 = -0.08 lens: the estimate
        // recovers k1 (k2 = 0 here: the estimate fits k1 only).
        let h = truth();
        let lens = Distortion { k2: 0.0, ..lens };
        let pts: Vec<Correspondence> = grid(&h, 6, 5)
            .into_iter()
            .map(|c| Correspondence {
                pixel: lens.distort(c.pixel),
                track: c.track,
            })
            .collect();
        let cal = Calibration::estimate(
            pts.clone(),
            Some(Distortion::lens(lens.centre, 900.0)),
            None,
        )
        .expect("calibration");
        let k1 = cal.distortion.expect("lens").k1;
        // Noise-free points: the search's bracket and the DLT's rounding leave ~1e-9.
        assert!((k1 + 0.08).abs() < 1e-6, "k1 {k1}");
        assert!(cal.report().rms < 1e-9, "rms {}", cal.report().rms);
        // Without the lens the same points leave a residual: distortion is really modelled.
        let plain = Calibration::from_points(pts).expect("plain");
        assert!(
            plain.report().rms > 1e-4,
            "plain rms {}",
            plain.report().rms
        );
    }

    #[test]
    fn parallax_correction_inverts_and_the_file_keeps_lens_and_camera() {
        let mut cal = Calibration::from_points(grid(&truth(), 3, 3)).expect("calibration");
        cal.camera_position = Some([0.5, 0.2, 2.0]);
        cal.distortion = Some(Distortion {
            k1: -0.05,
            k2: 0.0,
            centre: [640.0, 512.0],
            focal_px: 800.0,
        });
        for (p, h) in [([0.3, -0.4], 0.03), ([-1.0, 0.8], 0.05), ([0.5, 0.2], 0.03)] {
            let px = cal.track_to_pixel(p, h).expect("in view");
            let back = cal.pixel_to_track(px, h).expect("maps");
            assert!((back[0] - p[0]).abs() < 1e-9 && (back[1] - p[1]).abs() < 1e-9);
            // Seen at roof height, the point's plane position is pushed away from the nadir
            // by h / (z - h) of its distance (the correction undoes exactly that).
            let on_plane = cal.pixel_to_track(px, 0.0).expect("maps");
            let d = ((p[0] - 0.5f64).hypot(p[1] - 0.2)) * h / (2.0 - h);
            let got = (on_plane[0] - p[0]).hypot(on_plane[1] - p[1]);
            assert!((got - d).abs() < 1e-9, "{got} vs {d}");
        }
        assert_eq!(
            cal.track_to_pixel([0.0, 0.0], 2.5),
            None,
            "above the camera"
        );
        let text = cal.to_toml_string();
        let back = Calibration::from_toml_str(&text, "e.toml").expect("round trip");
        assert_eq!(back.camera_position, cal.camera_position);
        assert_eq!(back.distortion, cal.distortion);
        let bad = text.replace(
            "camera_position_m = [0.5, 0.2, 2.0]",
            "camera_position_m = [0.5, 0.2, -2.0]",
        );
        let err = Calibration::from_toml_str(&bad, "f.toml")
            .expect_err("below the table")
            .to_string();
        assert!(
            err.starts_with("f.toml") && err.contains("camera_position_m"),
            "{err}"
        );
        let bad = text.replace("focal_px = 800.0", "focal_px = 0.0");
        let err = Calibration::from_toml_str(&bad, "g.toml")
            .expect_err("zero focal")
            .to_string();
        assert!(
            err.contains("distortion") && err.contains("focal_px"),
            "{err}"
        );
    }
}
