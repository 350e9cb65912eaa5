//! The fitted centre line: a periodic C2 cubic spline in x, y and both widths,
//! parametrised by arc length (section 3.2, eq 3.14-3.16).

use crate::Vec2;
use crate::spline::{self, Cubic, NotPositiveDefinite};

/// One spline segment, from knot i to knot i + 1; local parameter t in [0, h].
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Segment {
    pub x: Cubic,
    pub y: Cubic,
    pub wr: Cubic,
    pub wl: Cubic,
}

/// Everything the spline gives at one parameter value.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Eval {
    pub r: Vec2,
    pub d1: Vec2,
    pub d2: Vec2,
    pub wr: f64,
    pub wl: f64,
}

impl Eval {
    /// Signed curvature (eq 3.26 with a sign): (x'y'' - y'x'') / |r'|^3,
    /// positive when the centre line turns left (counter-clockwise).
    #[inline]
    pub(crate) fn curvature(&self) -> f64 {
        let speed = self.d1.norm();
        (self.d1.x * self.d2.y - self.d1.y * self.d2.x) / (speed * speed * speed)
    }

    /// Unit tangent.
    #[inline]
    pub(crate) fn tangent(&self) -> Vec2 {
        self.d1 / self.d1.norm()
    }
}

/// Right-pointing unit normal of a unit tangent (docs/ERRATA.md: n0 points to the
/// right of the driving direction).
#[inline]
pub(crate) fn right_normal(t: Vec2) -> Vec2 {
    Vec2::new(t.y, -t.x)
}

/// A closed spline with knots at (very nearly) arc-length positions.
#[derive(Debug, Clone)]
pub(crate) struct Curve {
    /// Knot positions, `knots[0] = 0`, `knots[n] = length`.
    pub knots: Vec<f64>,
    pub segments: Vec<Segment>,
}

/// Outcome of the arc-length reparametrisation.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Reparam {
    pub iterations: usize,
}

impl Curve {
    pub(crate) fn len(&self) -> f64 {
        self.knots[self.segments.len()]
    }

    /// Segment index holding `s` (already wrapped into [0, length)).
    #[inline]
    pub(crate) fn segment_of(&self, s: f64) -> usize {
        let n = self.segments.len();
        // knots is sorted; partition_point gives the first knot > s.
        self.knots.partition_point(|&k| k <= s).clamp(1, n) - 1
    }

    /// Evaluates at an arc length already wrapped into [0, length).
    #[inline]
    pub(crate) fn eval_wrapped(&self, s: f64) -> Eval {
        let i = self.segment_of(s);
        self.eval_in(i, s - self.knots[i])
    }

    /// Evaluates segment i at local parameter t.
    #[inline]
    pub(crate) fn eval_in(&self, i: usize, t: f64) -> Eval {
        let g = &self.segments[i];
        Eval {
            r: Vec2::new(g.x.value(t), g.y.value(t)),
            d1: Vec2::new(g.x.d1(t), g.y.d1(t)),
            d2: Vec2::new(g.x.d2(t), g.y.d2(t)),
            wr: g.wr.value(t),
            wl: g.wl.value(t),
        }
    }

    /// Knot position i (the start of segment i).
    #[inline]
    pub(crate) fn knot_point(&self, i: usize) -> Vec2 {
        let g = &self.segments[i];
        Vec2::new(g.x.a, g.y.a)
    }

    /// Speed |r'(t)| on segment i.
    #[inline]
    fn speed(&self, i: usize, t: f64) -> f64 {
        let g = &self.segments[i];
        g.x.d1(t).hypot(g.y.d1(t))
    }

    /// Arc length of segment i from its start to local parameter t.
    pub(crate) fn arc_length(&self, i: usize, t: f64) -> f64 {
        // Two Gauss panels: 16 evaluations of a smooth speed, far below the
        // 1e-10 m scale that matters here.
        let m = 0.5 * t;
        spline::gauss(0.0, m, |u| self.speed(i, u)) + spline::gauss(m, t, |u| self.speed(i, u))
    }

    /// Fits the periodic interpolating spline through `points` (with widths)
    /// and moves the knots until each knot spacing equals the arc length of
    /// its segment, so that the parameter is the arc length at every knot.
    pub(crate) fn fit_arc_length(
        points: &[Vec2],
        width_right: &[f64],
        width_left: &[f64],
    ) -> Result<(Self, Reparam), NotPositiveDefinite> {
        let n = points.len();
        let xs: Vec<f64> = points.iter().map(|p| p.x).collect();
        let ys: Vec<f64> = points.iter().map(|p| p.y).collect();
        // Start from the chord lengths.
        let mut h: Vec<f64> = (0..n)
            .map(|i| (points[(i + 1) % n] - points[i]).norm())
            .collect();
        let mut iterations = 0;
        let mut pieces = spline::interpolate(&h, &[&xs, &ys])?;
        let mut curve = Curve::assemble(&h, &pieces[0], &pieces[1], None);
        while iterations < 50 {
            iterations += 1;
            let arcs: Vec<f64> = (0..n).map(|i| curve.arc_length(i, h[i])).collect();
            let mismatch = arcs
                .iter()
                .zip(&h)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            let total: f64 = arcs.iter().sum();
            h = arcs;
            pieces = spline::interpolate(&h, &[&xs, &ys])?;
            curve = Curve::assemble(&h, &pieces[0], &pieces[1], None);
            if mismatch <= 1e-13 * total {
                break;
            }
        }
        let widths = spline::interpolate(&h, &[width_right, width_left])?;
        let curve = Curve::assemble(&h, &pieces[0], &pieces[1], Some((&widths[0], &widths[1])));
        Ok((curve, Reparam { iterations }))
    }

    /// Replaces the width channels by periodic interpolation of the given
    /// knot values on the current knots.
    pub(crate) fn set_widths(
        &mut self,
        width_right: &[f64],
        width_left: &[f64],
    ) -> Result<(), NotPositiveDefinite> {
        let n = self.segments.len();
        let h: Vec<f64> = (0..n).map(|i| self.knots[i + 1] - self.knots[i]).collect();
        let w = spline::interpolate(&h, &[width_right, width_left])?;
        for (i, g) in self.segments.iter_mut().enumerate() {
            g.wr = w[0][i];
            g.wl = w[1][i];
        }
        Ok(())
    }

    fn assemble(h: &[f64], x: &[Cubic], y: &[Cubic], w: Option<(&[Cubic], &[Cubic])>) -> Self {
        let n = h.len();
        let mut knots = Vec::with_capacity(n + 1);
        let mut acc = 0.0;
        knots.push(0.0);
        for hi in h {
            acc += hi;
            knots.push(acc);
        }
        let segments = (0..n)
            .map(|i| Segment {
                x: x[i],
                y: y[i],
                wr: w.map(|w| w.0[i]).unwrap_or_default(),
                wl: w.map(|w| w.1[i]).unwrap_or_default(),
            })
            .collect();
        Curve { knots, segments }
    }

    /// Largest | |r'| - 1 | on segment i (16 samples).
    fn speed_deviation(&self, i: usize) -> f64 {
        let h = self.knots[i + 1] - self.knots[i];
        (0..=16)
            .map(|k| (self.speed(i, h * k as f64 / 16.0) - 1.0).abs())
            .fold(0.0, f64::max)
    }

    /// A cubic segment cannot have unit speed unless it is straight: with
    /// knots at arc length, |r'| - 1 grows like (h kappa)^2 (2 % at 5 m
    /// spacing in a 6 m radius corner of the TUM tracks). Segments whose
    /// speed deviates by more than `tolerance` are split into k pieces
    /// (deviation / k^2 <= tolerance, k <= 32) by sampling the curve at equal
    /// steps and refitting with arc-length knots. The new curve passes
    /// through the samples, so its shape differs from the old one only by the
    /// interpolation error of a cubic through points of a cubic (far below a
    /// micrometre here). Returns None when no segment needs it; otherwise
    /// the new curve and, for each old knot, the index of its new knot.
    pub(crate) fn densified(
        &self,
        tolerance: f64,
    ) -> Result<Option<(Curve, Reparam, Vec<usize>)>, NotPositiveDefinite> {
        let n = self.segments.len();
        let pieces: Vec<usize> = (0..n)
            .map(|i| {
                let k = (self.speed_deviation(i) / tolerance).sqrt().ceil();
                if k.is_finite() {
                    (k as usize).clamp(1, 32)
                } else {
                    32
                }
            })
            .collect();
        if pieces.iter().all(|&k| k == 1) {
            return Ok(None);
        }
        let total: usize = pieces.iter().sum();
        let mut points = Vec::with_capacity(total);
        let mut wr = Vec::with_capacity(total);
        let mut wl = Vec::with_capacity(total);
        let mut index = Vec::with_capacity(n);
        for (i, &k) in pieces.iter().enumerate() {
            index.push(points.len());
            let h = self.knots[i + 1] - self.knots[i];
            for j in 0..k {
                let e = self.eval_in(i, h * j as f64 / k as f64);
                points.push(e.r);
                wr.push(e.wr);
                wl.push(e.wl);
            }
        }
        let (curve, reparam) = Curve::fit_arc_length(&points, &wr, &wl)?;
        Ok(Some((curve, reparam, index)))
    }

    /// Largest deviation of the parameter from the true arc length inside a
    /// segment (it is exact at the knots by construction), and the largest
    /// deviation of the speed |dr/ds| from 1, sampled at 16 points a segment
    /// (the segment end included, so the knot mismatch is covered too).
    pub(crate) fn arc_length_error(&self) -> (f64, f64) {
        let mut worst_s: f64 = 0.0;
        let mut worst_speed: f64 = 0.0;
        for i in 0..self.segments.len() {
            let h = self.knots[i + 1] - self.knots[i];
            for k in 1..=16 {
                let t = h * k as f64 / 16.0;
                worst_s = worst_s.max((self.arc_length(i, t) - t).abs());
                worst_speed = worst_speed.max((self.speed(i, t) - 1.0).abs());
            }
            worst_speed = worst_speed.max((self.speed(i, 0.0) - 1.0).abs());
        }
        (worst_s, worst_speed)
    }
}
