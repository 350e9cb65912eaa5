//! Projection of a world point onto the centre line: the (s, lateral offset)
//! coordinates the planner, the NMPC and the simulator use at 100 Hz.

use crate::Vec2;
use crate::track::Track;

/// A point in track coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    /// Arc length of the foot point on the centre line, in [0, L).
    pub s: f64,
    /// Signed lateral offset along the right normal n0(s): positive right
    /// of the centre line, so the corridor is -w_left(s) <= offset <=
    /// w_right(s).
    pub offset: f64,
    /// Distance from the point to the foot point (= |offset| at a proper
    /// foot point).
    pub distance: f64,
}

/// Squared distance from p to the chord a-b, and the chord parameter in [0, 1].
#[inline]
fn chord_distance(p: Vec2, a: Vec2, b: Vec2) -> (f64, f64) {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((a + t * ab - p).norm_squared(), t)
}

impl Track {
    /// Projects a world point onto the centre line.
    ///
    /// With `s_hint` (the previous s, as in a 100 Hz loop) the search looks
    /// only at the spline segments within a window of +-W around the hint,
    /// W = max(2 x the largest total width, 4 x the largest knot spacing),
    /// at most L/4 (0.74 m on the ORCA track, ~40 m on the TUM tracks). The
    /// nearest chord picks a segment, then a safeguarded Newton iteration on
    /// d/ds |r(s) - p|^2 = 0 over that segment and its two neighbours finds the
    /// foot point to ~1e-11 L. The local result is rejected, and a global
    /// search run, when the nearest chord is at the edge of the window (the
    /// point jumped further than W) or when the point lies outside the
    /// corridor by more than half the track width there; the global search
    /// compares all chords, refines the best one and the best one further
    /// than W away in s from it, and keeps the nearer. Without a hint only
    /// the global search runs. The window wraps across the start line, and
    /// the result is wrapped into [0, L).
    ///
    /// No allocation; the cost is one pass over the window's knots (local)
    /// or two passes over all knots (global) plus a few spline evaluations:
    /// measured 1-2.3 us with a hint and 7-25 us without on the shipped and
    /// TUM tracks (release build, 2-vCPU EPYC).
    pub fn project(&self, p: Vec2, s_hint: Option<f64>) -> Projection {
        match s_hint.filter(|s| s.is_finite()) {
            Some(hint) => match self.project_local(p, hint) {
                Some(local) if self.plausible(&local) => local,
                local => {
                    let global = self.project_global(p);
                    match local {
                        Some(l) if l.distance <= global.distance => l,
                        _ => global,
                    }
                }
            },
            None => self.project_global(p),
        }
    }

    /// True when the projection lies in the corridor or outside it by less
    /// than half the track width.
    fn plausible(&self, c: &Projection) -> bool {
        let e = self.eval(c.s);
        let margin = 0.5 * (e.wr + e.wl);
        c.offset <= e.wr + margin && c.offset >= -(e.wl + margin)
    }

    /// The projection found by searching the window around `hint`, or None
    /// when the nearest chord lies at the edge of the window.
    fn project_local(&self, p: Vec2, hint: f64) -> Option<Projection> {
        let curve = self.curve();
        let n = curve.segments.len();
        let hint = self.wrap(hint);
        let i0 = curve.segment_of(hint);
        let h = |i: usize| curve.knots[i + 1] - curve.knots[i];
        let mut back = 0;
        let mut reach = hint - curve.knots[i0];
        while reach < self.window && back + 1 < n {
            back += 1;
            reach += h((i0 + n - back) % n);
        }
        let mut fwd = 0;
        let mut reach = curve.knots[i0 + 1] - hint;
        while reach < self.window && back + fwd + 1 < n {
            fwd += 1;
            reach += h((i0 + fwd) % n);
        }
        let count = back + fwd + 1;
        let start = i0 + n - back;
        let mut best = (f64::INFINITY, 0, 0.0);
        for k in 0..count {
            let i = (start + k) % n;
            let (d2, t) = chord_distance(p, curve.knot_point(i), curve.knot_point((i + 1) % n));
            if d2 < best.0 {
                best = (d2, k, t);
            }
        }
        let (_, k, t) = best;
        if count < n && ((k == 0 && t == 0.0) || (k + 1 == count && t == 1.0)) {
            return None;
        }
        let seg = (start + k) % n;
        Some(self.refine_at(p, seg, t))
    }

    /// Projection by a search over the whole track.
    pub fn project_global(&self, p: Vec2) -> Projection {
        let curve = self.curve();
        let n = curve.segments.len();
        let l = self.length();
        let mut best = (f64::INFINITY, 0, 0.0);
        for i in 0..n {
            let (d2, t) = chord_distance(p, curve.knot_point(i), curve.knot_point((i + 1) % n));
            if d2 < best.0 {
                best = (d2, i, t);
            }
        }
        let first = self.refine_at(p, best.1, best.2);
        // The best chord far from the first one along s: two parts of the
        // track can both be near the point.
        let s1 = curve.knots[best.1];
        let mut second = (f64::INFINITY, usize::MAX, 0.0);
        for i in 0..n {
            let gap = (curve.knots[i] - s1).abs();
            if gap.min(l - gap) <= self.window {
                continue;
            }
            let (d2, t) = chord_distance(p, curve.knot_point(i), curve.knot_point((i + 1) % n));
            if d2 < second.0 {
                second = (d2, i, t);
            }
        }
        if second.1 != usize::MAX && second.0 < 4.0 * first.distance * first.distance {
            let other = self.refine_at(p, second.1, second.2);
            if other.distance < first.distance {
                return other;
            }
        }
        first
    }

    /// Refines the foot point near chord parameter t of segment `seg`, over
    /// the segment and its neighbours.
    fn refine_at(&self, p: Vec2, seg: usize, t: f64) -> Projection {
        let curve = self.curve();
        let n = curve.segments.len();
        let s0 = curve.knots[seg];
        let h0 = curve.knots[seg + 1] - s0;
        let prev = (seg + n - 1) % n;
        let next = (seg + 1) % n;
        let a = s0 - (curve.knots[prev + 1] - curve.knots[prev]);
        let b = s0 + h0 + (curve.knots[next + 1] - curve.knots[next]);
        let u = self.minimise_distance(p, a, b, s0 + t * h0);
        let s = self.wrap(u);
        let e = self.eval(s);
        let d = p - e.r;
        let n0 = crate::geometry::right_normal(e.tangent());
        Projection {
            s,
            offset: d.dot(&n0),
            distance: d.norm(),
        }
    }

    /// Minimises |r(u) - p|^2 over [a, b] (unwrapped u), starting at u0:
    /// safeguarded Newton on g(u) = (r - p) . r' when g changes sign over the
    /// bracket, golden-section search otherwise.
    fn minimise_distance(&self, p: Vec2, mut a: f64, mut b: f64, u0: f64) -> f64 {
        let tol = 1e-11 * self.length().max(1.0);
        let g = |u: f64| {
            let e = self.eval(u);
            (e.r - p).dot(&e.d1)
        };
        if !(g(a) < 0.0 && g(b) > 0.0) {
            return self.golden(p, a, b, tol);
        }
        let mut u = u0.clamp(a, b);
        for _ in 0..100 {
            let e = self.eval(u);
            let d = e.r - p;
            let gu = d.dot(&e.d1);
            if gu == 0.0 {
                return u;
            }
            if gu < 0.0 {
                a = u;
            } else {
                b = u;
            }
            let dg = e.d1.norm_squared() + d.dot(&e.d2);
            let newton = u - gu / dg;
            let next = if dg > 0.0 && newton > a && newton < b {
                newton
            } else {
                0.5 * (a + b)
            };
            let step = (next - u).abs();
            u = next;
            if step < tol || b - a < tol {
                break;
            }
        }
        u
    }

    /// Golden-section search for the nearest point on [a, b].
    fn golden(&self, p: Vec2, mut a: f64, mut b: f64, tol: f64) -> f64 {
        const INV_PHI: f64 = 0.618_033_988_749_894_8;
        let f = |u: f64| (self.eval(u).r - p).norm_squared();
        let mut c = b - INV_PHI * (b - a);
        let mut d = a + INV_PHI * (b - a);
        let (mut fc, mut fd) = (f(c), f(d));
        for _ in 0..200 {
            if b - a < tol {
                break;
            }
            if fc < fd {
                b = d;
                d = c;
                fd = fc;
                c = b - INV_PHI * (b - a);
                fc = f(c);
            } else {
                a = c;
                c = d;
                fc = fd;
                d = a + INV_PHI * (b - a);
                fd = f(d);
            }
        }
        0.5 * (a + b)
    }
}
