//! The dynamic programme against exhaustive search (eq 5.17's count) on small grids: the same
//! optimum cost, and the same verdict when no path exists.

use racecars_avoid::dp::{atan2_fast, heading_change};
use racecars_avoid::{Dp, DpOutcome, DpProblem};
use racecars_track::Vec2;

/// A small deterministic generator (xorshift64*).
struct Rng(u64);
impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// eq 5.6 for one path, written from the definitions (not from the recursion).
fn path_cost(p: &DpProblem, q: &[usize]) -> f64 {
    let n = p.nodes;
    let mut prev_dir = p.heading;
    let mut prev_pt = p.start;
    let mut total = 0.0;
    for (k, &j) in q.iter().enumerate() {
        let pt = p.positions[k * n + j];
        let d = pt - prev_pt;
        let len = d.norm();
        let dpsi = heading_change(atan2_fast(prev_dir.y, prev_dir.x), atan2_fast(d.y, d.x));
        let excess = (dpsi - p.max_turn[k]).max(0.0);
        total += p.angle_weight * dpsi
            + p.turn_weight * excess * excess
            + p.distance_weight * len
            + p.node_cost[k * n + j];
        prev_dir = d;
        prev_pt = pt;
    }
    total
}

/// Every node sequence within the window and on free nodes: the minimum, or None.
fn exhaustive(p: &DpProblem) -> Option<f64> {
    let (kk, n) = (p.lines, p.nodes);
    let mut best: Option<f64> = None;
    let mut q = vec![0usize; kk];
    let total = n.pow(kk as u32);
    'next: for code in 0..total {
        let mut c = code;
        for slot in q.iter_mut() {
            *slot = c % n;
            c /= n;
        }
        for k in 0..kk {
            if p.free[k] & (1 << q[k]) == 0 {
                continue 'next;
            }
            if k > 0 && q[k].abs_diff(q[k - 1]) > p.window {
                continue 'next;
            }
        }
        let v = path_cost(p, &q);
        best = Some(best.map_or(v, |b: f64| b.min(v)));
    }
    best
}

#[test]
fn dp_finds_the_exhaustive_optimum() {
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let mut dp = Dp::new(6, 6);
    let mut checked = (0, 0);
    for case in 0..300 {
        let kk = 2 + case % 4; // 2..=5 lines
        let n = 3 + (case / 4) % 3; // 3..=5 nodes
        let window = 1 + (case / 12) % n; // 1..=n (n: unconstrained)
        let mut positions = Vec::new();
        let mut free = Vec::new();
        let mut cost = Vec::new();
        for k in 0..kk {
            let mut mask = 0u32;
            for j in 0..n {
                // Lines 5 cm apart along x, nodes across y, jittered by 1 cm.
                let x = 0.05 * (k + 1) as f64 + 0.01 * (rng.uniform() - 0.5);
                let y = 0.03 * j as f64 + 0.01 * (rng.uniform() - 0.5);
                positions.push(Vec2::new(x, y));
                if rng.uniform() > 0.3 {
                    mask |= 1 << j;
                }
                cost.push(20.0 * rng.uniform());
            }
            free.push(mask);
        }
        // Turn limits from none to ones that most paths exceed.
        let max_turn: Vec<f64> = (0..kk)
            .map(|_| [10.0, 0.4, 0.1][case % 3] * (0.5 + rng.uniform()))
            .collect();
        let p = DpProblem {
            max_turn: &max_turn,
            turn_weight: [0.0, 50.0, 500.0][(case / 3) % 3],
            start: Vec2::new(0.0, 0.03 * rng.uniform() * n as f64),
            heading: Vec2::new(1.0, 0.0),
            lines: kk,
            nodes: n,
            positions: &positions,
            free: &free,
            node_cost: &cost,
            window,
            angle_weight: [0.5, 1.0, 0.01][case % 3],
            distance_weight: [0.5, 1.0, 100.0][case % 3],
        };
        let mut path = vec![usize::MAX; kk];
        let got = dp.solve(&p, &mut path);
        match (got, exhaustive(&p)) {
            (DpOutcome::Solved { cost }, Some(best)) => {
                // Same optimum to rounding (the sums run in different orders).
                assert!(
                    (cost - best).abs() < 1e-9 * (1.0 + best.abs()),
                    "case {case}: dp {cost} exhaustive {best}"
                );
                // And the path it returns has that cost and is admissible.
                assert!((path_cost(&p, &path) - cost).abs() < 1e-9 * (1.0 + cost));
                for k in 0..kk {
                    assert!(free[k] & (1 << path[k]) != 0, "case {case}: occupied node");
                    if k > 0 {
                        assert!(path[k].abs_diff(path[k - 1]) <= window);
                    }
                }
                checked.0 += 1;
            }
            (DpOutcome::Blocked { first_blocked }, None) => {
                assert!(first_blocked < kk);
                checked.1 += 1;
            }
            (g, e) => panic!("case {case}: dp {g:?} but exhaustive {e:?}"),
        }
    }
    // Both kinds of case were exercised.
    assert!(checked.0 > 100 && checked.1 > 10, "{checked:?}");
}

#[test]
fn the_heading_change_is_the_angle_between_the_segments() {
    // atan2_fast against f64::atan2 all round the circle, and dpsi against arccos of eq 5.9
    // (the cosine of the angle between the segments) for random pairs.
    let mut worst = 0.0_f64;
    for i in 0..36_000 {
        let a = -std::f64::consts::PI + std::f64::consts::TAU * i as f64 / 36_000.0;
        let (y, x) = (0.3 * a.sin(), 0.3 * a.cos());
        // The wrapped difference: at a = pi the two may land on either branch of +-pi.
        worst = worst.max(heading_change(atan2_fast(y, x), y.atan2(x)));
    }
    assert!(worst < 2e-5, "atan2: {worst}");
    let mut rng = Rng(7);
    let mut worst = 0.0_f64;
    for _ in 0..10_000 {
        let u = Vec2::new(rng.uniform() - 0.5, rng.uniform() - 0.5);
        let v = Vec2::new(rng.uniform() - 0.5, rng.uniform() - 0.5);
        let r = (u.dot(&v) / (u.norm() * v.norm())).clamp(-1.0, 1.0);
        let dpsi = heading_change(atan2_fast(u.y, u.x), atan2_fast(v.y, v.x));
        worst = worst.max((dpsi - r.acos()).abs());
    }
    assert!(worst < 4e-5, "dpsi vs arccos r: {worst}");
    assert_eq!(atan2_fast(0.0, 0.0), 0.0);
}
