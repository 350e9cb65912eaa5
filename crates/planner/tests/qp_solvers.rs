//! The banded interior-point solver against Clarabel (the reference) on random QPs of the
//! planner's shapes: banded H (p = 1, 2), box bounds (some infinite, some fixed), pair rows.
#![allow(clippy::needless_range_loop)]

use racecars_planner::qp::{BandQp, BandedIpm, ClarabelQp, PairRow, QpError};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// A random feasible QP: strictly convex (so the optimum is unique), built around a point
/// x* that satisfies every bound and row.
fn random_qp(rng: &mut StdRng, n: usize, p: usize, rows: bool) -> BandQp {
    let mut qp = BandQp::new(n, p, false);
    for i in 0..n.saturating_sub(p) {
        let idx: Vec<usize> = (i..=i + p).collect();
        let c: Vec<f64> = (0..=p).map(|_| rng.random_range(-1.0..1.0)).collect();
        qp.add_outer(&idx, &c, rng.random_range(0.1..10.0));
    }
    let x_star: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    for i in 0..n {
        qp.add_diagonal(i, rng.random_range(1e-3..1e-1));
        qp.add_gradient(i, rng.random_range(-5.0..5.0));
        let kind = rng.random_range(0..10);
        let (lo, hi) = match kind {
            0 => (f64::NEG_INFINITY, f64::INFINITY),
            1 => (x_star[i], x_star[i]),
            2 => (f64::NEG_INFINITY, x_star[i] + rng.random_range(0.0..0.5)),
            3 => (x_star[i] - rng.random_range(0.0..0.5), f64::INFINITY),
            _ => (
                x_star[i] - rng.random_range(0.01..0.5),
                x_star[i] + rng.random_range(0.01..0.5),
            ),
        };
        qp.set_bounds(i, lo, hi);
    }
    if rows {
        for i in 0..n - 1 {
            if rng.random_range(0..3) == 0 {
                continue;
            }
            let (a, b) = (rng.random_range(-1.5..1.5), rng.random_range(-1.5..1.5));
            let v = a * x_star[i] + b * x_star[i + 1];
            qp.push_row(PairRow {
                i,
                a,
                b,
                lo: v - rng.random_range(0.01..0.3),
                hi: v + rng.random_range(0.01..0.3),
            });
        }
    }
    qp
}

#[test]
fn banded_solver_matches_clarabel_on_random_instances() {
    let mut rng = StdRng::seed_from_u64(20141213);
    let mut banded = BandedIpm::new();
    // The same method through the general band routine (p = 1 problems otherwise take the
    // tridiagonal path).
    let mut general = BandedIpm::new();
    general.tridiagonal = false;
    let mut clarabel = ClarabelQp::with_tolerance(1e-12);
    let (mut xb, mut xc, mut xg) = (Vec::new(), Vec::new(), Vec::new());
    let mut worst = 0.0_f64;
    for case in 0..300 {
        let n = rng.random_range(4..=100);
        let p = rng.random_range(1..=2);
        let rows = p == 1 || rng.random_range(0..2) == 0;
        let qp = random_qp(&mut rng, n, p, rows);
        if let Err(e) = banded.solve(&qp, &mut xb) {
            panic!("case {case} (n {n}, p {p}, rows {rows}): banded: {e}");
        }
        clarabel.solve(&qp, &mut xc).expect("Clarabel solves");
        let diff = xb
            .iter()
            .zip(&xc)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        worst = worst.max(diff);
        // The bar: the same optimum within 1e-6. Some instances are ill-conditioned along the
        // active rows (case 49: both solvers at a 1e-10 tolerance are 5e-6 from the solution
        // they agree on to 2e-9 at 1e-13), so the reference runs at 1e-12 and the banded
        // solver at its default (1e-11).
        assert!(
            diff <= 1e-6,
            "case {case} (n {n}, p {p}): |x_banded - x_clarabel| = {diff:e}"
        );
        let (ob, oc) = (qp.objective(&xb), qp.objective(&xc));
        assert!(
            (ob - oc).abs() <= 1e-8 * (1.0 + oc.abs()),
            "case {case}: {ob} vs {oc}"
        );
        if p == 1 {
            general
                .solve(&qp, &mut xg)
                .expect("general band path solves");
            let diff = xg
                .iter()
                .zip(&xc)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(
                diff <= 1e-6,
                "case {case} (n {n}): |x_general - x_clarabel| = {diff:e}"
            );
        }
    }
    eprintln!("largest difference over 300 instances: {worst:e}");
}

#[test]
fn crossed_bounds_and_nan_are_errors() {
    let mut qp = BandQp::new(5, 1, false);
    for i in 0..5 {
        qp.add_diagonal(i, 1.0);
    }
    qp.set_bounds(2, 1.0, 0.0);
    let mut x = Vec::new();
    assert!(matches!(
        BandedIpm::new().solve(&qp, &mut x),
        Err(QpError::CrossedBounds { index: 2, .. })
    ));
    assert!(matches!(
        ClarabelQp::new().solve(&qp, &mut x),
        Err(QpError::CrossedBounds { index: 2, .. })
    ));
    qp.set_bounds(2, 0.0, 1.0);
    qp.add_gradient(3, f64::NAN);
    assert!(matches!(
        BandedIpm::new().solve(&qp, &mut x),
        Err(QpError::NotFinite { index: 3 })
    ));
}

#[test]
fn banded_solver_refuses_periodic_problems() {
    let qp = BandQp::new(10, 1, true);
    let mut x = Vec::new();
    assert!(matches!(
        BandedIpm::new().solve(&qp, &mut x),
        Err(QpError::Unsupported(_))
    ));
}

#[test]
fn two_rows_on_one_variable_take_the_general_path() {
    // p = 1 with a second pair row on some variables is not tridiagonal-with-one-row: the
    // solver must fall back to the general band routine and still find Clarabel's optimum
    // (same 1e-6 bar as above).
    let mut rng = StdRng::seed_from_u64(7);
    let mut banded = BandedIpm::new();
    let mut clarabel = ClarabelQp::with_tolerance(1e-12);
    let (mut xb, mut xc) = (Vec::new(), Vec::new());
    let (mut solved, mut binding) = (0, 0);
    for case in 0..20 {
        let n = rng.random_range(6..=60);
        let mut qp = random_qp(&mut rng, n, 1, true);
        // An extra row x_i + x_(i+1) in [-10, 1..2] on every third variable: it cuts the
        // boxes of random_qp (|x*| < 1) and binds at many optima, and can make an instance
        // infeasible, which Clarabel then reports (such instances are skipped).
        for i in (0..n - 1).step_by(3) {
            qp.push_row(PairRow {
                i,
                a: 1.0,
                b: 1.0,
                lo: -10.0,
                hi: 1.0 + rng.random_range(0.0..1.0),
            });
        }
        if clarabel.solve(&qp, &mut xc).is_err() {
            continue;
        }
        solved += 1;
        let extra = qp.rows().len() - (n - 1).div_ceil(3);
        if qp.rows()[extra..]
            .iter()
            .any(|r| xc[r.i] + xc[r.i + 1] >= r.hi - 1e-6)
        {
            binding += 1;
        }
        banded
            .solve(&qp, &mut xb)
            .unwrap_or_else(|e| panic!("case {case}: {e}"));
        let diff = xb
            .iter()
            .zip(&xc)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(
            diff <= 1e-6,
            "case {case}: |x_banded - x_clarabel| = {diff:e}"
        );
    }
    eprintln!("{solved} of 20 instances feasible, {binding} with an extra row binding");
    assert!(
        solved >= 10 && binding >= 5,
        "{solved} feasible, {binding} binding"
    );
}
