//! The new optimal path of thesis section 5.1.4 by dynamic programming (section 5.2).
//!
//! The path is one node per grid line, `q(1) ... q(K)`, from the car's position `q(0)` (not a
//! grid node: the car is where it is, heading where it heads). Its cost is eq 5.6, the sum of
//! the stage costs T(k) of eq 5.16:
//!
//! - T(1) = alpha * dpsi(heading, q(0)->q(1)) + beta * |q(1) - q(0)| + c(1, q(1))
//! - T(k) = alpha * dpsi(q(k-2)->q(k-1), q(k-1)->q(k)) + beta * |q(k) - q(k-1)| + c(k, q(k)),
//!
//! where dpsi is the heading change of eq 5.8, `arccos r` with r the cosine of the angle
//! between the two segments (eq 5.9 as corrected in docs/ERRATA.md: the denominator is the
//! product of the two segment lengths), computed as the difference of the two segments'
//! headings ([`heading_change`], the same angle), |.| the segment length of eq 5.14, and c(k, j) the
//! node's own cost: gamma times the deviation from the old path in nodes (eq 5.15, as an
//! absolute value) plus whatever the caller adds (the hysteresis term). Occupied nodes are out.
//! Between lines the path moves at most `window` nodes; a turn sharper than the line's
//! `max_turn` (what the car can drive at its speed there) costs `turn_weight` times the square
//! of the excess on top (beyond the thesis, whose cost does not know the speed: at race pace
//! its late swerves cannot be driven).
//!
//! T(k) depends on three consecutive nodes, so the state of the recursion is a node pair
//! (q(k-1), q(k)) and eq 5.20 becomes `J_k(i, j) = min_h J_(k-1)(h, i) + T_k(h, i, j)`: exact,
//! in O(K n W^2) for W = 2 window + 1 (O(N n^3) without a window; eq 5.17's count is that of
//! exhaustive search). The recursion runs forward from the known q(0); when a line cannot be
//! reached (every node occupied or out of reach) it stops there and the best path to the last
//! reachable line is returned with [`DpOutcome::Blocked`].

use racecars_track::Vec2;

/// What the caller gives the recursion. Lines are 1-based in the text, 0-based in the slices.
#[derive(Debug, Clone, Copy)]
pub struct DpProblem<'a> {
    /// q(0), the car's position.
    pub start: Vec2,
    /// The car's heading as a unit vector.
    pub heading: Vec2,
    /// Lines K.
    pub lines: usize,
    /// Nodes per line n (<= 32).
    pub nodes: usize,
    /// Node positions, line-major: `positions[k * nodes + j]`.
    pub positions: &'a [Vec2],
    /// Free nodes of each line as a bit mask (bit j set: node j is free).
    pub free: &'a [u32],
    /// c(k, j), line-major like `positions`.
    pub node_cost: &'a [f64],
    /// Largest node step between consecutive lines.
    pub window: usize,
    /// The heading change each line can take at the car's speed there, rad (`lines` entries:
    /// a_y,max / v^2 times the line spacing); a sharper turn costs `turn_weight` times the
    /// square of the excess, so that the path swerves early enough to be driven.
    pub max_turn: &'a [f64],
    /// Weight of a turn's excess over `max_turn`, per rad^2.
    pub turn_weight: f64,
    /// alpha of eq 5.16 (heading change, rad).
    pub angle_weight: f64,
    /// beta of eq 5.16 (segment length, m).
    pub distance_weight: f64,
}

/// How the recursion ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DpOutcome {
    /// A path through every line, with its cost V of eq 5.6.
    Solved {
        /// The path's cost.
        cost: f64,
    },
    /// Line `first_blocked` (0-based) could not be reached; the path fills lines
    /// `0..first_blocked` (none when it is 0).
    Blocked {
        /// The first line that no path reaches.
        first_blocked: usize,
    },
}

/// atan2 with an absolute error below 2e-5 rad (a minimax polynomial for atan on [-1, 1] and
/// the octant fix-ups), several times cheaper than `f64::atan2`.
#[inline]
pub fn atan2_fast(y: f64, x: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    let (ax, ay) = (x.abs(), y.abs());
    if ax == 0.0 && ay == 0.0 {
        return 0.0;
    }
    let swap = ay > ax;
    let z = if swap { ax / ay } else { ay / ax };
    let z2 = z * z;
    let mut r = z
        * (0.999_977_26
            + z2 * (-0.332_623_47
                + z2 * (0.193_543_46
                    + z2 * (-0.116_432_87 + z2 * (0.052_653_32 - z2 * 0.011_721_20)))));
    if swap {
        r = FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = PI - r;
    }
    if y < 0.0 { -r } else { r }
}

/// The heading change dpsi of eq 5.8 between two headings (rad), as an angle in [0, pi]: the
/// same number as `arccos r` of eq 5.9 (corrected), computed from the segments' headings so
/// that each segment's heading is found once, not once per pair.
#[inline]
pub fn heading_change(from: f64, to: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let mut d = (to - from).abs();
    if d > PI {
        d = TAU - d;
    }
    d
}

/// One segment: heading and length.
#[derive(Debug, Clone, Copy, Default)]
struct Segment {
    heading: f64,
    len: f64,
}

fn segment(a: Vec2, b: Vec2) -> Segment {
    let d = b - a;
    Segment {
        heading: atan2_fast(d.y, d.x),
        len: d.norm(),
    }
}

/// The recursion's buffers, sized once for the largest grid.
#[derive(Debug, Clone)]
pub struct Dp {
    max_lines: usize,
    max_nodes: usize,
    // J_k(i, d) with j = i + d - window, for line k >= 1 (0-based); index (k n + i) W + d.
    cost: Vec<f64>,
    back: Vec<u8>,
    seg: Vec<Segment>,
    first: Vec<f64>,
    first_seg: Vec<Segment>,
}

impl Dp {
    /// Buffers for up to `max_lines` lines of `max_nodes` nodes (any window).
    pub fn new(max_lines: usize, max_nodes: usize) -> Self {
        let max_nodes = max_nodes.clamp(1, 32);
        let w = 2 * max_nodes - 1;
        let size = max_lines * max_nodes * w;
        Dp {
            max_lines,
            max_nodes,
            cost: vec![f64::INFINITY; size],
            back: vec![0; size],
            seg: vec![Segment::default(); size],
            first: vec![f64::INFINITY; max_nodes],
            first_seg: vec![Segment::default(); max_nodes],
        }
    }

    /// Solves `p`, writing the path's node per line into `path[..lines]` (entries past a
    /// blockage are left as they were). Panics if `p` is larger than the buffers or its slices
    /// are shorter than `lines * nodes`: both are the caller's defects, not input.
    pub fn solve(&mut self, p: &DpProblem, path: &mut [usize]) -> DpOutcome {
        let (kk, n) = (p.lines, p.nodes);
        assert!(
            kk <= self.max_lines && n <= self.max_nodes && n >= 1,
            "grid too large"
        );
        assert!(p.positions.len() >= kk * n && p.free.len() >= kk && p.node_cost.len() >= kk * n);
        assert!(path.len() >= kk && p.max_turn.len() >= kk);
        if kk == 0 {
            return DpOutcome::Solved { cost: 0.0 };
        }
        let w = p.window.min(n - 1);
        let ww = 2 * w + 1;
        let (aw, bw) = (p.angle_weight, p.distance_weight);
        let tw = p.turn_weight;
        let turn_cost = |turn: f64, limit: f64| {
            let x = (turn - limit).max(0.0);
            aw * turn + tw * x * x
        };

        let free = |k: usize, j: usize| p.free[k] & (1u32 << j) != 0;
        // Line 1 (index 0), from the car.
        let mut any = false;
        let car_heading = atan2_fast(p.heading.y, p.heading.x);
        for j in 0..n {
            let sg = segment(p.start, p.positions[j]);
            self.first_seg[j] = sg;
            self.first[j] = if free(0, j) {
                any = true;
                turn_cost(heading_change(car_heading, sg.heading), p.max_turn[0])
                    + bw * sg.len
                    + p.node_cost[j]
            } else {
                f64::INFINITY
            };
        }
        if !any {
            return DpOutcome::Blocked { first_blocked: 0 };
        }
        let idx = |k: usize, i: usize, d: usize| (k * n + i) * ww + d;
        let mut last = 0;
        for k in 1..kk {
            // Segments from line k-1 to line k.
            for i in 0..n {
                for d in 0..ww {
                    let j = i + d;
                    if j < w || j - w >= n {
                        continue;
                    }
                    let j = j - w;
                    self.seg[idx(k, i, d)] =
                        segment(p.positions[(k - 1) * n + i], p.positions[k * n + j]);
                }
            }
            let mut reached = false;
            for i in 0..n {
                for d in 0..ww {
                    let id = idx(k, i, d);
                    self.cost[id] = f64::INFINITY;
                    let jj = i + d;
                    if jj < w || jj - w >= n {
                        continue;
                    }
                    let j = jj - w;
                    if !free(k, j) || !free(k - 1, i) {
                        continue;
                    }
                    let sg = self.seg[id];
                    let stage = bw * sg.len + p.node_cost[k * n + j];
                    let limit = p.max_turn[k];
                    let (best, arg) = if k == 1 {
                        let prev = self.first_seg[i];
                        let turn = heading_change(prev.heading, sg.heading);
                        (self.first[i] + turn_cost(turn, limit), i)
                    } else {
                        let mut best = f64::INFINITY;
                        let mut arg = 0;
                        let h_lo = i.saturating_sub(w);
                        let h_hi = (i + w).min(n - 1);
                        for h in h_lo..=h_hi {
                            // State (h, i) at line k-1: d' = i - h + w.
                            let pid = idx(k - 1, h, i + w - h);
                            let c = self.cost[pid];
                            if c == f64::INFINITY {
                                continue;
                            }
                            let prev = self.seg[pid];
                            let v = c + turn_cost(heading_change(prev.heading, sg.heading), limit);
                            if v < best {
                                best = v;
                                arg = h;
                            }
                        }
                        (best, arg)
                    };
                    if best < f64::INFINITY {
                        self.cost[id] = best + stage;
                        self.back[id] = arg as u8;
                        reached = true;
                    }
                }
            }
            if !reached {
                self.backtrack(k - 1, n, w, path);
                return DpOutcome::Blocked { first_blocked: k };
            }
            last = k;
        }
        let cost = self.backtrack(last, n, w, path);
        DpOutcome::Solved { cost }
    }

    /// Writes the best path ending at line `k` into `path[..=k]`; returns its cost.
    fn backtrack(&self, k: usize, n: usize, w: usize, path: &mut [usize]) -> f64 {
        let ww = 2 * w + 1;
        if k == 0 {
            let (mut best, mut arg) = (f64::INFINITY, 0);
            for (j, &c) in self.first[..n].iter().enumerate() {
                if c < best {
                    best = c;
                    arg = j;
                }
            }
            path[0] = arg;
            return best;
        }
        let idx = |k: usize, i: usize, d: usize| (k * n + i) * ww + d;
        let (mut best, mut bi, mut bd) = (f64::INFINITY, 0, 0);
        for i in 0..n {
            for d in 0..ww {
                let c = self.cost[idx(k, i, d)];
                if c < best {
                    best = c;
                    bi = i;
                    bd = d;
                }
            }
        }
        let (mut i, mut j) = (bi, bi + bd - w);
        let mut line = k;
        loop {
            path[line] = j;
            path[line - 1] = i;
            if line == 1 {
                break;
            }
            let h = self.back[idx(line, i, j + w - i)] as usize;
            j = i;
            i = h;
            line -= 1;
        }
        best
    }
}
