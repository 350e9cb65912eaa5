//! Geometric checks on a fitted track: borders that fold on the inside of a
//! turn, and parts of the corridor that overlap.

use crate::Vec2;
use crate::error::Side;
use crate::geometry::{Curve, right_normal};

/// Samples per spline segment for the fold scan and the figures.
const FOLD_SAMPLES: usize = 8;

/// The inner border at one point: ratio = |kappa| w on the inside of the turn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct FoldPoint {
    pub s: f64,
    /// Data point (knot) nearest to s.
    pub knot: usize,
    pub side: Side,
    pub ratio: f64,
    pub radius: f64,
    pub width: f64,
}

/// What a scan of the whole track found.
#[derive(Debug, Clone)]
pub(crate) struct FoldScan {
    /// The point with the largest ratio.
    pub worst: FoldPoint,
    /// The worst point of each stretch where the ratio is at or above the
    /// touch threshold (one per turn).
    pub touching: Vec<FoldPoint>,
    pub min_radius: f64,
    pub s_min_radius: f64,
    pub width_min: f64,
    pub width_max: f64,
    /// Worst ratio over the two segments next to each knot.
    pub knot_ratio: Vec<f64>,
}

/// Scans the track at [`FOLD_SAMPLES`] points per segment. The border on the
/// inside of a turn, r0 -/+ w n0, has the speed 1 - |kappa| w along s (plus
/// the width change along n0): where |kappa| w > 1 it runs backwards, i.e. it
/// folds; |kappa| w = 1 is a border that shrinks to a point.
pub(crate) fn scan_folds(curve: &Curve, touch_ratio: f64) -> FoldScan {
    let n = curve.segments.len();
    let mut worst = FoldPoint {
        s: 0.0,
        knot: 0,
        side: Side::Left,
        ratio: f64::NEG_INFINITY,
        radius: f64::INFINITY,
        width: 0.0,
    };
    let mut touching: Vec<FoldPoint> = Vec::new();
    let mut in_region = false;
    let mut first_region_at_start = false;
    let mut min_radius = f64::INFINITY;
    let mut s_min_radius = 0.0;
    let mut width_min = f64::INFINITY;
    let mut width_max = f64::NEG_INFINITY;
    let mut segment_ratio = vec![f64::NEG_INFINITY; n];
    for i in 0..n {
        let h = curve.knots[i + 1] - curve.knots[i];
        for k in 0..FOLD_SAMPLES {
            let t = h * k as f64 / FOLD_SAMPLES as f64;
            let e = curve.eval_in(i, t);
            let kappa = e.curvature();
            let (side, width) = if kappa >= 0.0 {
                (Side::Left, e.wl)
            } else {
                (Side::Right, e.wr)
            };
            let radius = 1.0 / kappa.abs();
            let ratio = kappa.abs() * width;
            let s = curve.knots[i] + t;
            let knot = if 2.0 * t < h { i } else { (i + 1) % n };
            let here = FoldPoint {
                s,
                knot,
                side,
                ratio,
                radius,
                width,
            };
            if ratio > worst.ratio {
                worst = here;
            }
            segment_ratio[i] = segment_ratio[i].max(ratio);
            if radius < min_radius {
                min_radius = radius;
                s_min_radius = s;
            }
            width_min = width_min.min(e.wr + e.wl);
            width_max = width_max.max(e.wr + e.wl);
            if ratio >= touch_ratio {
                match touching.last_mut() {
                    Some(last) if in_region && last.side == side => {
                        if ratio > last.ratio {
                            *last = here;
                        }
                    }
                    _ => {
                        if touching.is_empty() && i == 0 && k == 0 {
                            first_region_at_start = true;
                        }
                        touching.push(here);
                    }
                }
                in_region = true;
            } else {
                in_region = false;
            }
        }
    }
    // A stretch running across the start line was counted twice.
    if in_region && first_region_at_start && touching.len() > 1 {
        let first = touching[0];
        let last = touching.len() - 1;
        if touching[last].side == first.side {
            if first.ratio > touching[last].ratio {
                touching[last] = first;
            }
            touching.remove(0);
        }
    }
    FoldScan {
        worst,
        touching,
        min_radius,
        s_min_radius,
        width_min,
        width_max,
        knot_ratio: (0..n)
            .map(|i| segment_ratio[i].max(segment_ratio[(i + n - 1) % n]))
            .collect(),
    }
}

/// A straight piece of one border, between two samples.
#[derive(Debug, Clone, Copy)]
struct Piece {
    a: Vec2,
    b: Vec2,
    s: f64,
    side: Side,
    x_min: f64,
    x_max: f64,
}

/// Where two parts of the corridor overlap.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct OverlapHit {
    pub s_a: f64,
    pub side_a: Side,
    pub s_b: f64,
    pub side_b: Side,
}

/// Periodic distance between two arc lengths.
fn cyclic_gap(a: f64, b: f64, length: f64) -> f64 {
    let d = (a - b).abs() % length;
    d.min(length - d)
}

/// Orientation of c relative to the line a -> b (twice the signed area).
fn orient(a: Vec2, b: Vec2, c: Vec2) -> f64 {
    (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x)
}

/// True when the segments cross at a point inside both (touching does not
/// count: a border that only touches is reported by the fold scan).
fn crosses(p: &Piece, q: &Piece) -> bool {
    let o1 = orient(p.a, p.b, q.a);
    let o2 = orient(p.a, p.b, q.b);
    let o3 = orient(q.a, q.b, p.a);
    let o4 = orient(q.a, q.b, p.b);
    o1 * o2 < 0.0 && o3 * o4 < 0.0
}

/// Largest number of samples per border of [`find_overlap`].
pub(crate) const MAX_OVERLAP_SAMPLES: usize = 200_000;

/// Looks for two border pieces that cross although they are at least
/// `window` apart along the centre line: the corridor then overlaps itself
/// (a figure-eight, or two parts of the track drawn on top of each other).
/// The borders are sampled at `spacing`; pieces nearer than `window` in s are
/// left to the fold scan.
pub(crate) fn find_overlap(curve: &Curve, spacing: f64, window: f64) -> Option<OverlapHit> {
    let length = curve.len();
    // At most MAX_OVERLAP_SAMPLES per border: a degenerate file (a width of a micrometre on a
    // long track; found by fuzzing) asked for billions of samples. Real tracks are far below
    // the cap (the default track: 640; a 5 km TUM track at 0.5 m: 10 000); where it binds,
    // the scan is coarser than `spacing`.
    let m = (length / spacing)
        .ceil()
        .clamp(8.0, MAX_OVERLAP_SAMPLES as f64) as usize;
    let mut right = Vec::with_capacity(m);
    let mut left = Vec::with_capacity(m);
    for k in 0..m {
        let s = length * k as f64 / m as f64;
        let e = curve.eval_wrapped(s);
        let n0 = right_normal(e.tangent());
        right.push((e.r + e.wr * n0, s));
        left.push((e.r - e.wl * n0, s));
    }
    let mut pieces = Vec::with_capacity(2 * m);
    for (border, side) in [(&right, Side::Right), (&left, Side::Left)] {
        for k in 0..m {
            let (a, sa) = border[k];
            let (b, _) = border[(k + 1) % m];
            pieces.push(Piece {
                a,
                b,
                s: sa + 0.5 * length / m as f64,
                side,
                x_min: a.x.min(b.x),
                x_max: a.x.max(b.x),
            });
        }
    }
    // Sweep and prune along x.
    pieces.sort_by(|p, q| p.x_min.total_cmp(&q.x_min));
    for (i, p) in pieces.iter().enumerate() {
        let (y_min, y_max) = (p.a.y.min(p.b.y), p.a.y.max(p.b.y));
        for q in &pieces[i + 1..] {
            if q.x_min > p.x_max {
                break;
            }
            if q.a.y.max(q.b.y) < y_min || q.a.y.min(q.b.y) > y_max {
                continue;
            }
            if cyclic_gap(p.s, q.s, length) < window {
                continue;
            }
            if crosses(p, q) {
                let (a, b) = if p.s <= q.s { (p, q) } else { (q, p) };
                return Some(OverlapHit {
                    s_a: a.s,
                    side_a: a.side,
                    s_b: b.s,
                    side_b: b.side,
                });
            }
        }
    }
    None
}
