//! The track: centre line, normal, curvature, widths and borders as functions
//! of the arc length s (thesis section 3.2, eq 3.14-3.20).

use crate::Vec2;
use crate::checks::{find_overlap, scan_folds};
use crate::data::TrackData;
use crate::error::{Locator, Side, TrackError, TrackWarning};
use crate::geometry::{Curve, Eval, right_normal};
use crate::options::{SmoothingMode, TrackOptions};
use crate::smoothing::{self, SmoothingReport};

/// Driving direction around the track.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Clockwise (negative signed area, x right and y up).
    Clockwise,
    /// Counter-clockwise (positive signed area).
    CounterClockwise,
}

impl Direction {
    /// "cw" or "ccw".
    pub fn short(self) -> &'static str {
        match self {
            Direction::Clockwise => "cw",
            Direction::CounterClockwise => "ccw",
        }
    }
}

/// How well the spline parameter s equals the true arc length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArcLengthAccuracy {
    /// Largest |(arc length from the segment start) - (s - knot)| over all
    /// segments (16 samples each), metres: s is exact at the knots, this is
    /// the drift in between.
    pub max_error: f64,
    /// Largest | |dr/ds| - 1 |.
    pub max_speed_deviation: f64,
    /// Knot-moving iterations used.
    pub iterations: usize,
}

/// Figures of a track, computed once at construction from 8 samples per
/// spline segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackSummary {
    /// Centre-line length, metres.
    pub length: f64,
    /// Number of data points (spline knots).
    pub points: usize,
    /// Smallest centre-line radius of curvature, metres.
    pub min_radius: f64,
    /// Where it is.
    pub s_min_radius: f64,
    /// Smallest total width w_right + w_left, metres.
    pub width_min: f64,
    /// Largest total width, metres.
    pub width_max: f64,
    /// Driving direction.
    pub direction: Direction,
    /// Signed area enclosed by the centre line, m^2 (positive: ccw).
    pub signed_area: f64,
    /// Worst |kappa| w on the inside of a turn.
    pub worst_fold_ratio: f64,
}

/// Everything about the track at one arc length, for the planner's grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackSample {
    /// Arc length, metres, in [0, length).
    pub s: f64,
    /// Centre point r0(s) (eq 3.14).
    pub position: Vec2,
    /// Unit tangent (driving direction).
    pub tangent: Vec2,
    /// Unit normal n0(s) pointing to the right (eq 3.15, docs/ERRATA.md).
    pub normal: Vec2,
    /// Signed curvature, 1/m, positive turning left.
    pub curvature: f64,
    /// Distance from the centre to the right border, metres.
    pub width_right: f64,
    /// Distance from the centre to the left border, metres.
    pub width_left: f64,
}

impl TrackSample {
    /// Right border r0 + w_r n0 (eq 3.17 with the right width).
    pub fn border_right(&self) -> Vec2 {
        self.position + self.width_right * self.normal
    }

    /// Left border r0 - w_l n0 (eq 3.18 with the left width).
    pub fn border_left(&self) -> Vec2 {
        self.position - self.width_left * self.normal
    }

    /// r = r_right + alpha (r_left - r_right) (eq 3.19-3.20; alpha = 0 on the
    /// right border, 1 on the left).
    pub fn point_at(&self, alpha: f64) -> Vec2 {
        self.position
            + (self.width_right - alpha * (self.width_right + self.width_left)) * self.normal
    }
}

/// A track together with what was noticed while building it.
#[derive(Debug, Clone)]
pub struct LoadedTrack {
    /// The track.
    pub track: Track,
    /// Warnings (none of them stops the track from being used).
    pub warnings: Vec<TrackWarning>,
}

/// A closed track parametrised by arc length.
///
/// # How s is defined
/// The centre line is a periodic C2 cubic spline in (x, y) through the data
/// points (or through locally smoothed points, see [`crate::smoothing`]),
/// with one knot per data point. The knots are placed at the *true* arc
/// length of the spline: starting from chord lengths, each knot spacing is
/// replaced by the arc length of its segment (two 8-point Gauss-Legendre
/// panels of |r'|) and the spline is refitted, until spacing and arc length
/// agree to 1e-13 of the length (3-8 rounds). So s is the arc length at every
/// knot. Inside a segment a cubic cannot keep |r'| = 1 exactly (the deviation
/// grows like (h kappa)^2: 2 % on 5 m spacing in a 6 m corner), so after the
/// checks every segment whose |r'| strays from 1 by more than 2.5e-5 is split
/// into up to 32 pieces (sampled from the curve and refitted the same way).
/// The measured drift of s from the true arc length is in
/// [`ArcLengthAccuracy`] (see the crate documentation for the figures).
/// s = 0 is the first data point; every query wraps s modulo the length.
///
/// The widths are periodic cubic splines on the same knots. All queries are
/// allocation-free: a binary search for the segment, then polynomials.
#[derive(Debug, Clone)]
pub struct Track {
    name: String,
    curve: Curve,
    /// Where each data point came from.
    origins: Vec<Locator>,
    /// Arc length of each data point.
    data_s: Vec<f64>,
    summary: TrackSummary,
    smoothing: SmoothingReport,
    accuracy: ArcLengthAccuracy,
    /// Half-length of the local search window of [`Track::project`].
    pub(crate) window: f64,
}

/// Segments whose speed |dr/ds| deviates from 1 by more than this are split
/// (see [`Track`]).
const SPEED_TOLERANCE: f64 = 2.5e-5;

impl Track {
    /// Builds a track from data with the default options.
    pub fn from_data(data: TrackData) -> Result<LoadedTrack, TrackError> {
        Self::build(data, &TrackOptions::default())
    }

    /// Checks the data, fits the centre line (smoothing it only where the
    /// borders would fold, see [`crate::smoothing`]), and checks the result:
    /// a border that folds (|kappa| w above `fold_ratio`) or a corridor that
    /// overlaps itself is an error; a border that touches (|kappa| w at or
    /// above `touch_ratio`) is a warning. Finally segments whose parameter
    /// strays from the arc length are split (see [`Track`]).
    pub fn build(mut data: TrackData, options: &TrackOptions) -> Result<LoadedTrack, TrackError> {
        let mut warnings = data.check()?;
        let name = data.name.clone();
        let singular = |name: &str| TrackError::Degenerate {
            file: name.to_string(),
            message: "the spline system is singular (points too close together?)".into(),
        };
        let fitted = smoothing::fit(&data, options).map_err(|_| singular(&name))?;
        let scan = fitted.scan;
        let report = fitted.report;
        let length = fitted.curve.len();
        if !(length.is_finite() && length > 0.0) {
            return Err(TrackError::Degenerate {
                file: name,
                message: format!("the centre line has length {length}"),
            });
        }
        let w = scan.worst;
        if w.ratio > options.fold_ratio || !w.ratio.is_finite() {
            let narrowest = data
                .width_right
                .iter()
                .zip(&data.width_left)
                .map(|(a, b)| a + b)
                .fold(f64::INFINITY, f64::min);
            return Err(TrackError::BorderFolds {
                file: name,
                at: data.origin(w.knot),
                s: w.s,
                side: w.side,
                ratio: w.ratio,
                radius: w.radius,
                width: w.width,
                moved: match options.smoothing {
                    SmoothingMode::Auto => options.max_shift_fraction * narrowest,
                    _ => report.max_displacement,
                },
            });
        }
        if report.smoothing_length > 0.0 {
            warnings.push(TrackWarning::CentreLineSmoothed {
                smoothing_length: report.smoothing_length,
                max_displacement: report.max_displacement,
                mean_displacement: report.mean_displacement,
            });
        }
        for t in &scan.touching {
            warnings.push(TrackWarning::BorderTouches {
                at: data.origin(t.knot),
                s: t.s,
                side: t.side,
                ratio: t.ratio,
            });
        }
        let n_data = fitted.curve.segments.len();
        let signed_area = 0.5
            * (0..n_data)
                .map(|i| {
                    let a = fitted.curve.knot_point(i);
                    let b = fitted.curve.knot_point((i + 1) % n_data);
                    a.x * b.y - a.y * b.x
                })
                .sum::<f64>();
        let mut spacing: Vec<f64> = (0..n_data)
            .map(|i| fitted.curve.knots[i + 1] - fitted.curve.knots[i])
            .collect();
        spacing.sort_by(f64::total_cmp);
        let median_h = spacing[n_data / 2];
        let max_h = spacing[n_data - 1];

        // Split segments whose parameter strays from the arc length.
        let (curve, reparam, data_s) = match fitted
            .curve
            .densified(SPEED_TOLERANCE)
            .map_err(|_| singular(&name))?
        {
            Some((curve, reparam, index)) => {
                let data_s = index.iter().map(|&k| curve.knots[k]).collect();
                (curve, reparam, data_s)
            }
            None => {
                let data_s = fitted.curve.knots[..n_data].to_vec();
                (fitted.curve, fitted.reparam, data_s)
            }
        };
        let length = curve.len();
        let mut track = Track {
            name,
            curve,
            origins: data.origins,
            data_s,
            summary: TrackSummary {
                length,
                points: n_data,
                min_radius: scan.min_radius,
                s_min_radius: scan.s_min_radius,
                width_min: scan.width_min,
                width_max: scan.width_max,
                direction: if signed_area >= 0.0 {
                    Direction::CounterClockwise
                } else {
                    Direction::Clockwise
                },
                signed_area,
                worst_fold_ratio: w.ratio,
            },
            smoothing: report,
            accuracy: ArcLengthAccuracy {
                max_error: 0.0,
                max_speed_deviation: 0.0,
                iterations: reparam.iterations,
            },
            window: (2.0 * scan.width_max).max(4.0 * max_h).min(0.25 * length),
        };
        let (max_error, max_speed_deviation) = track.curve.arc_length_error();
        track.accuracy.max_error = max_error;
        track.accuracy.max_speed_deviation = max_speed_deviation;

        if options.check_overlap {
            let ds = (0.5 * median_h).min(0.25 * scan.width_min);
            // Border pieces nearer than this along s are neighbours: at a
            // hairpin whose centre radius equals the half-width the inner
            // border of the whole turn (pi w of s) collapses to one point.
            let near = std::f64::consts::PI * scan.width_max + 2.0 * ds;
            if let Some(hit) = find_overlap(&track.curve, ds, near.min(0.25 * length)) {
                let (at_a, at_b) = (track.row_at(hit.s_a), track.row_at(hit.s_b));
                return Err(TrackError::Overlap {
                    file: track.name,
                    at_a,
                    s_a: hit.s_a,
                    side_a: hit.side_a,
                    at_b,
                    s_b: hit.s_b,
                    side_b: hit.side_b,
                });
            }
        }
        Ok(LoadedTrack { track, warnings })
    }

    /// Name of the source (file name).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Centre-line length L, metres.
    pub fn length(&self) -> f64 {
        self.summary.length
    }

    /// Figures computed at construction.
    pub fn summary(&self) -> &TrackSummary {
        &self.summary
    }

    /// What smoothing did.
    pub fn smoothing(&self) -> &SmoothingReport {
        &self.smoothing
    }

    /// How closely s is the arc length.
    pub fn arc_length_accuracy(&self) -> &ArcLengthAccuracy {
        &self.accuracy
    }

    /// Driving direction.
    pub fn direction(&self) -> Direction {
        self.summary.direction
    }

    /// Number of data points.
    pub fn data_points(&self) -> usize {
        self.data_s.len()
    }

    /// Arc length of data point i (wrapped: i modulo the count), metres.
    pub fn data_point_s(&self, i: usize) -> f64 {
        self.data_s[i % self.data_s.len()]
    }

    /// The data row nearest to s along the track (for messages).
    pub fn row_at(&self, s: f64) -> Locator {
        let s = self.wrap(s);
        let n = self.data_s.len();
        let i = self.data_s.partition_point(|&k| k <= s).clamp(1, n) - 1;
        let next = (i + 1) % n;
        let end = if next == 0 {
            self.length()
        } else {
            self.data_s[next]
        };
        let nearest = if s - self.data_s[i] <= end - s {
            i
        } else {
            next
        };
        self.origins[nearest]
    }

    /// Number of spline segments after splitting (the knots the projection
    /// scans).
    pub fn segment_count(&self) -> usize {
        self.curve.segments.len()
    }

    /// s wrapped into [0, L).
    #[inline]
    pub fn wrap(&self, s: f64) -> f64 {
        let l = self.summary.length;
        let r = s.rem_euclid(l);
        // rem_euclid of a tiny negative number can round up to l itself.
        if r >= l { 0.0 } else { r }
    }

    /// Signed distance along the track from `s_from` to `s_to`, wrapped into
    /// [-L/2, L/2).
    pub fn delta_s(&self, s_from: f64, s_to: f64) -> f64 {
        let l = self.summary.length;
        (s_to - s_from + 0.5 * l).rem_euclid(l) - 0.5 * l
    }

    #[inline]
    pub(crate) fn eval(&self, s: f64) -> Eval {
        self.curve.eval_wrapped(self.wrap(s))
    }

    #[inline]
    pub(crate) fn curve(&self) -> &Curve {
        &self.curve
    }

    /// Centre point r0(s) (eq 3.14).
    pub fn position(&self, s: f64) -> Vec2 {
        self.eval(s).r
    }

    /// Unit tangent (driving direction) at s.
    pub fn tangent(&self, s: f64) -> Vec2 {
        self.eval(s).tangent()
    }

    /// Unit normal n0(s) (eq 3.15), pointing to the RIGHT of the driving
    /// direction (docs/ERRATA.md; the thesis's eq 3.17/3.18 read this way).
    pub fn normal(&self, s: f64) -> Vec2 {
        right_normal(self.tangent(s))
    }

    /// Signed curvature at s, 1/m: positive when turning left
    /// (counter-clockwise). kappa = (x'y'' - y'x'') / |r'|^3, eq 3.26 with a sign.
    pub fn curvature(&self, s: f64) -> f64 {
        self.eval(s).curvature()
    }

    /// Distance from the centre to the right border, metres.
    pub fn width_right(&self, s: f64) -> f64 {
        self.eval(s).wr
    }

    /// Distance from the centre to the left border, metres.
    pub fn width_left(&self, s: f64) -> f64 {
        self.eval(s).wl
    }

    /// Total width w(s) = w_right + w_left (eq 3.16).
    pub fn width(&self, s: f64) -> f64 {
        let e = self.eval(s);
        e.wr + e.wl
    }

    /// Right border r0 + w_r n0 (eq 3.17; the thesis's w/2 becomes the right
    /// width of the TUM format).
    pub fn border_right(&self, s: f64) -> Vec2 {
        self.sample(s).border_right()
    }

    /// Left border r0 - w_l n0 (eq 3.18 with the left width).
    pub fn border_left(&self, s: f64) -> Vec2 {
        self.sample(s).border_left()
    }

    /// Point r(s) = r_right + alpha Delta, Delta = r_left - r_right
    /// = -(w_r + w_l) n0 (eq 3.19-3.20 as corrected: alpha = 0 is the right
    /// border, 1 the left; the thesis's Delta = w n0 has the wrong sign for a
    /// right-pointing n0).
    pub fn point_at(&self, s: f64, alpha: f64) -> Vec2 {
        self.sample(s).point_at(alpha)
    }

    /// Lateral offset along the right normal (positive right of the centre)
    /// of the point with lateral position alpha at s.
    pub fn offset_of_alpha(&self, s: f64, alpha: f64) -> f64 {
        let e = self.eval(s);
        e.wr - alpha * (e.wr + e.wl)
    }

    /// alpha of a lateral offset (inverse of [`Track::offset_of_alpha`]).
    pub fn alpha_of_offset(&self, s: f64, offset: f64) -> f64 {
        let e = self.eval(s);
        (e.wr - offset) / (e.wr + e.wl)
    }

    /// Everything at s in one evaluation.
    pub fn sample(&self, s: f64) -> TrackSample {
        let s = self.wrap(s);
        let e = self.curve.eval_wrapped(s);
        let tangent = e.tangent();
        TrackSample {
            s,
            position: e.r,
            tangent,
            normal: right_normal(tangent),
            curvature: e.curvature(),
            width_right: e.wr,
            width_left: e.wl,
        }
    }

    /// Samples at equal arc-length steps from s = 0: n = max(4, round(L /
    /// spacing)) samples at s_k = k L / n (the step is L / n, the nearest to
    /// `spacing` that closes the loop; s = L is not repeated).
    pub fn samples(&self, spacing: f64) -> Vec<TrackSample> {
        let mut out = Vec::new();
        self.samples_into(self.sample_count(spacing), &mut out);
        out
    }

    /// Number of samples [`Track::samples`] returns for a spacing.
    pub fn sample_count(&self, spacing: f64) -> usize {
        let n = (self.length() / spacing).round();
        if n.is_finite() && n >= 4.0 {
            n as usize
        } else {
            4
        }
    }

    /// `count` equally spaced samples into `out` (cleared first), without
    /// allocating when `out` has the capacity.
    pub fn samples_into(&self, count: usize, out: &mut Vec<TrackSample>) {
        out.clear();
        let l = self.length();
        out.extend((0..count).map(|k| self.sample(l * k as f64 / count as f64)));
    }

    /// Resamples the track into TUM data at about `spacing` (for writing a
    /// smoothed track back to CSV).
    pub fn to_data(&self, spacing: f64) -> TrackData {
        let samples = self.samples(spacing);
        TrackData {
            name: self.name.clone(),
            points: samples.iter().map(|s| s.position).collect(),
            width_right: samples.iter().map(|s| s.width_right).collect(),
            width_left: samples.iter().map(|s| s.width_left).collect(),
            origins: (0..samples.len()).map(Locator::Index).collect(),
        }
    }

    /// The border on the inside of the turn at s, and |kappa| w there.
    pub fn fold_ratio(&self, s: f64) -> (Side, f64) {
        let e = self.eval(s);
        let k = e.curvature();
        if k >= 0.0 {
            (Side::Left, k * e.wl)
        } else {
            (Side::Right, -k * e.wr)
        }
    }

    /// Rescans the built track at a custom touch threshold (the stretches
    /// where |kappa| w >= `touch_ratio`, worst point of each: side, s, ratio).
    pub fn touching(&self, touch_ratio: f64) -> Vec<(Side, f64, f64)> {
        scan_folds(&self.curve, touch_ratio)
            .touching
            .iter()
            .map(|t| (t.side, t.s, t.ratio))
            .collect()
    }
}
