//! The Riccati interior-point solver against Clarabel (the project's general QP solver) on
//! randomised LQ problems of the NMPC's structure: boxes, then general rows `C x + D u`,
//! hard and soft (Clarabel gets the soft rows' slacks as variables of their own): the same
//! optimum to 1e-6.
// Index loops mirror the stage and component indices of the problem.
#![allow(clippy::needless_range_loop)]

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT,
    ZeroConeT,
};
use nalgebra::{SMatrix, SVector};
use racecars_nmpc::qp::{LqProblem, QpSettings, QpStatus, RiccatiIpm};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// How the random weights are drawn.
#[derive(Clone, Copy)]
enum Weights {
    /// Q in [1e-2, 16] (some 0), R in [1e-2, 1]: the optimum is well determined.
    Conditioned,
    /// The thesis's range (Tables 4.3-4.22): Q in [1e-6, 16], R in [1e-5, 1e-2]. Some
    /// directions are so flat that the minimiser is determined only to about 1e-4 by any
    /// solver at double precision; the optimal value is determined far better.
    Thesis,
}

/// The general rows of a random problem.
#[derive(Clone, Copy, PartialEq)]
enum RowKind {
    /// Hard rows whose bounds contain the random trajectory (within 0-0.2), some one-sided.
    Hard,
    /// The same rows, soft (L1 in [1, 10], L2 in [0, 1], some 0).
    Soft,
    /// Soft rows, a third of them shifted off the random trajectory by 0.05-0.3 (some of
    /// those cannot hold at all), and on every other stage a row that asks the last
    /// actuator state above its box: infeasible unless softened.
    SoftInfeasible,
}

/// Random general rows at the trajectory point `(x, u)` (`u` none on the terminal stage):
/// `(C, D, lo, hi, l1, l2)`.
#[allow(clippy::type_complexity)]
fn random_rows<const NX: usize, const NU: usize, const NG: usize>(
    rng: &mut StdRng,
    kind: RowKind,
    x: &SVector<f64, NX>,
    u: Option<&SVector<f64, NU>>,
    x_hi_last: f64,
    k: usize,
) -> (
    SMatrix<f64, NG, NX>,
    SMatrix<f64, NG, NU>,
    [SVector<f64, NG>; 4],
) {
    let mut c = SMatrix::<f64, NG, NX>::from_fn(|_, _| rng.random_range(-1.0..1.0));
    let mut d = match u {
        Some(_) => SMatrix::<f64, NG, NU>::from_fn(|_, _| rng.random_range(-1.0..1.0)),
        None => SMatrix::zeros(),
    };
    let mut g = c * x + u.map_or(SVector::zeros(), |u| d * u);
    let (mut lo, mut hi) = (SVector::zeros(), SVector::zeros());
    let (mut l1, mut l2) = (SVector::zeros(), SVector::zeros());
    for i in 0..NG {
        if kind == RowKind::SoftInfeasible && i == 0 && k % 2 == 1 && x_hi_last.is_finite() {
            // The last actuator state 0.1-0.3 above its upper bound: no trajectory holds it.
            c.row_mut(i).fill(0.0);
            d.row_mut(i).fill(0.0);
            c[(i, NX - 1)] = 1.0;
            g[i] = x_hi_last + rng.random_range(0.1..0.3);
        } else if kind == RowKind::SoftInfeasible && rng.random_bool(0.33) {
            g[i] += rng.random_range(0.05..0.3) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        }
        let side = rng.random_range(0..4);
        lo[i] = if side == 0 {
            f64::NEG_INFINITY
        } else {
            g[i] - rng.random_range(0.0..0.2)
        };
        hi[i] = if side == 1 {
            f64::INFINITY
        } else {
            g[i] + rng.random_range(0.0..0.2)
        };
        if kind != RowKind::Hard {
            l1[i] = rng.random_range(1.0..10.0);
            l2[i] = if rng.random_bool(0.3) {
                0.0
            } else {
                rng.random_range(0.0..1.0)
            };
        }
    }
    (c, d, [lo, hi, l1, l2])
}

/// A random problem shaped like the NMPC's: `A` near the identity (a discretised ODE),
/// the last `NU` states integrate the inputs (the actuator states delta and D), bounds on
/// those states and on the inputs, some of them active at the optimum, and `NG` general
/// rows per stage of `rows`' kind. Feasible by construction (but for
/// [`RowKind::SoftInfeasible`]): the bounds contain a random trajectory.
fn random_problem<const NX: usize, const NU: usize, const NG: usize>(
    rng: &mut StdRng,
    n: usize,
    weights: Weights,
    rows: RowKind,
) -> LqProblem<NX, NU, NG> {
    let (q_exp, r_exp) = match weights {
        Weights::Conditioned => (-2.0..1.2, -2.0..0.0),
        Weights::Thesis => (-6.0..1.2, -5.0..-2.0),
    };
    let mut qp = LqProblem::<NX, NU, NG>::new(n);
    let mut x = SVector::<f64, NX>::from_fn(|_, _| rng.random_range(-1.0..1.0));
    qp.x0 = x;
    for k in 0..n {
        let st = &mut qp.stages[k];
        st.a = SMatrix::identity() + SMatrix::from_fn(|_, _| rng.random_range(-0.1..0.1));
        st.b = SMatrix::from_fn(|_, _| rng.random_range(-0.1..0.1));
        for j in 0..NU {
            let row = NX - NU + j;
            for c in 0..NX {
                st.a[(row, c)] = if c == row { 1.0 } else { 0.0 };
            }
            for c in 0..NU {
                st.b[(row, c)] = if c == j { 0.1 } else { 0.0 };
            }
        }
        st.c = SVector::from_fn(|_, _| rng.random_range(-0.05..0.05));
        // Diagonal weights, some states unweighted.
        st.q = SVector::from_fn(|_, _| {
            if rng.random_bool(0.1) {
                0.0
            } else {
                10f64.powf(rng.random_range(q_exp.clone()))
            }
        });
        st.r = SVector::from_fn(|_, _| 10f64.powf(rng.random_range(r_exp.clone())));
        st.q_lin = SVector::from_fn(|_, _| rng.random_range(-5.0..5.0));
        st.r_lin = SVector::from_fn(|_, _| rng.random_range(-1.0..1.0));
        // A feasible input and the state it leads to.
        let u = SVector::<f64, NU>::from_fn(|_, _| rng.random_range(-0.5..0.5));
        for j in 0..NU {
            st.u_lo[j] = u[j] - rng.random_range(0.05..1.0);
            st.u_hi[j] = u[j] + rng.random_range(0.05..1.0);
        }
        if k > 0 {
            for i in NX - NU..NX {
                st.x_lo[i] = x[i] - rng.random_range(0.01..0.5);
                st.x_hi[i] = x[i] + rng.random_range(0.01..0.5);
            }
            // A bound on a "dynamic" state now and then, one-sided.
            if rng.random_bool(0.3) {
                st.x_hi[2] = x[2] + rng.random_range(0.0..0.3);
            }
        }
        if NG > 0 {
            let (c, d, [lo, hi, l1, l2]) =
                random_rows::<NX, NU, NG>(rng, rows, &x, Some(&u), st.x_hi[NX - 1], k);
            (st.cg, st.dg, st.g_lo, st.g_hi, st.soft_l1, st.soft_l2) = (c, d, lo, hi, l1, l2);
        }
        x = st.a * x + st.b * u + st.c;
    }
    qp.terminal.q = SVector::from_fn(|_, _| 10f64.powf(rng.random_range(q_exp.clone())));
    qp.terminal.q_lin = SVector::from_fn(|_, _| rng.random_range(-5.0..5.0));
    for i in NX - NU..NX {
        qp.terminal.x_lo[i] = x[i] - rng.random_range(0.01..0.5);
        qp.terminal.x_hi[i] = x[i] + rng.random_range(0.01..0.5);
    }
    if NG > 0 {
        let t = &mut qp.terminal;
        let (c, _, [lo, hi, l1, l2]) =
            random_rows::<NX, NU, NG>(rng, rows, &x, None, t.x_hi[NX - 1], n);
        (t.cg, t.g_lo, t.g_hi, t.soft_l1, t.soft_l2) = (c, lo, hi, l1, l2);
    }
    qp
}

/// One soft side of a general row for Clarabel: stage, row, upper side, and its slack's
/// column.
struct SoftSide {
    k: usize,
    i: usize,
    upper: bool,
    col: usize,
}

/// The general rows of stage `k` (`k = N`: the terminal ones): `C`, `D` (zero at `N`),
/// bounds and penalties.
#[allow(clippy::type_complexity)]
fn rows_of<const NX: usize, const NU: usize, const NG: usize>(
    qp: &LqProblem<NX, NU, NG>,
    k: usize,
) -> (
    SMatrix<f64, NG, NX>,
    SMatrix<f64, NG, NU>,
    [SVector<f64, NG>; 4],
) {
    if k < qp.horizon() {
        let st = &qp.stages[k];
        (st.cg, st.dg, [st.g_lo, st.g_hi, st.soft_l1, st.soft_l2])
    } else {
        let t = &qp.terminal;
        (
            t.cg,
            SMatrix::zeros(),
            [t.g_lo, t.g_hi, t.soft_l1, t.soft_l2],
        )
    }
}

/// Solves `qp` with Clarabel on the variables `[u_0, x_1, u_1, x_2, ..., u_(N-1), x_N]`
/// followed by one slack per soft side of a general row; returns `(x_1..x_N,
/// u_0..u_(N-1))` flattened per stage.
fn clarabel_solve<const NX: usize, const NU: usize, const NG: usize>(
    qp: &LqProblem<NX, NU, NG>,
) -> (Vec<SVector<f64, NX>>, Vec<SVector<f64, NU>>) {
    let n = qp.horizon();
    let nzs = n * (NX + NU);
    let mut soft = Vec::new();
    for k in 0..=n {
        let (_, _, [lo, hi, l1, l2]) = rows_of(qp, k);
        for i in 0..NG {
            if l1[i] > 0.0 || l2[i] > 0.0 {
                for (upper, b) in [(false, lo[i]), (true, hi[i])] {
                    if b.is_finite() {
                        let col = nzs + soft.len();
                        soft.push(SoftSide { k, i, upper, col });
                    }
                }
            }
        }
    }
    let nz = nzs + soft.len();
    let ui = |k: usize| k * (NX + NU);
    let xi = |k: usize| (k - 1) * (NX + NU) + NU; // k >= 1
    let (mut pi, mut pj, mut pv) = (vec![], vec![], vec![]);
    let mut q = vec![0.0; nz];
    let mut push_block = |r0: usize, c0: usize, m: &[f64], rows: usize, cols: usize| {
        for c in 0..cols {
            for r in 0..rows {
                if r0 + r <= c0 + c {
                    pi.push(r0 + r);
                    pj.push(c0 + c);
                    pv.push(m[c * rows + r]);
                }
            }
        }
    };
    for k in 0..n {
        let st = &qp.stages[k];
        push_block(
            ui(k),
            ui(k),
            SMatrix::<f64, NU, NU>::from_diagonal(&st.r).as_slice(),
            NU,
            NU,
        );
        q[ui(k)..ui(k) + NU].copy_from_slice(st.r_lin.as_slice());
        if k > 0 {
            push_block(
                xi(k),
                xi(k),
                SMatrix::<f64, NX, NX>::from_diagonal(&st.q).as_slice(),
                NX,
                NX,
            );
            q[xi(k)..xi(k) + NX].copy_from_slice(st.q_lin.as_slice());
        }
    }
    push_block(
        xi(n),
        xi(n),
        SMatrix::<f64, NX, NX>::from_diagonal(&qp.terminal.q).as_slice(),
        NX,
        NX,
    );
    q[xi(n)..xi(n) + NX].copy_from_slice(qp.terminal.q_lin.as_slice());
    for sd in &soft {
        let (_, _, [_, _, l1, l2]) = rows_of(qp, sd.k);
        push_block(sd.col, sd.col, &[l2[sd.i]], 1, 1);
        q[sd.col] = l1[sd.i];
    }
    let p = CscMatrix::new_from_triplets(nz, nz, pi, pj, pv);

    // Equalities x_(k+1) - A x_k - B u_k = c_k (x_0 moved to the right-hand side), then
    // bounds as v <= hi and -v <= -lo.
    let (mut ai, mut aj, mut av) = (vec![], vec![], vec![]);
    let mut b = vec![];
    let mut row = 0;
    for k in 0..n {
        let st = &qp.stages[k];
        let rhs = if k == 0 { st.c + st.a * qp.x0 } else { st.c };
        for i in 0..NX {
            ai.push(row);
            aj.push(xi(k + 1) + i);
            av.push(1.0);
            for j in 0..NU {
                ai.push(row);
                aj.push(ui(k) + j);
                av.push(-st.b[(i, j)]);
            }
            if k > 0 {
                for j in 0..NX {
                    ai.push(row);
                    aj.push(xi(k) + j);
                    av.push(-st.a[(i, j)]);
                }
            }
            b.push(rhs[i]);
            row += 1;
        }
    }
    let n_eq = row;
    let mut bound = |col: usize, lo: f64, hi: f64, ai: &mut Vec<usize>, aj: &mut Vec<usize>| {
        if hi.is_finite() {
            ai.push(row);
            aj.push(col);
            av.push(1.0);
            b.push(hi);
            row += 1;
        }
        if lo.is_finite() {
            ai.push(row);
            aj.push(col);
            av.push(-1.0);
            b.push(-lo);
            row += 1;
        }
    };
    for k in 0..n {
        let st = &qp.stages[k];
        for j in 0..NU {
            bound(ui(k) + j, st.u_lo[j], st.u_hi[j], &mut ai, &mut aj);
        }
        let (lo, hi) = if k + 1 == n {
            (qp.terminal.x_lo, qp.terminal.x_hi)
        } else {
            (qp.stages[k + 1].x_lo, qp.stages[k + 1].x_hi)
        };
        for i in 0..NX {
            bound(xi(k + 1) + i, lo[i], hi[i], &mut ai, &mut aj);
        }
    }
    // General rows: g <= hi (+ s) and -g <= -lo (+ s), x_0's part on the right; then s >= 0.
    for k in 0..=n {
        let (c, d, [lo, hi, _, _]) = rows_of(qp, k);
        for i in 0..NG {
            for (upper, bnd) in [(true, hi[i]), (false, lo[i])] {
                if !bnd.is_finite() {
                    continue;
                }
                let sign = if upper { 1.0 } else { -1.0 };
                let mut rhs = sign * bnd;
                if k == 0 {
                    rhs -= sign * (c.row(i) * qp.x0)[0];
                } else {
                    for j in 0..NX {
                        ai.push(row);
                        aj.push(xi(k) + j);
                        av.push(sign * c[(i, j)]);
                    }
                }
                if k < n {
                    for j in 0..NU {
                        ai.push(row);
                        aj.push(ui(k) + j);
                        av.push(sign * d[(i, j)]);
                    }
                }
                if let Some(sd) = soft
                    .iter()
                    .find(|sd| sd.k == k && sd.i == i && sd.upper == upper)
                {
                    ai.push(row);
                    aj.push(sd.col);
                    av.push(-1.0);
                }
                b.push(rhs);
                row += 1;
            }
        }
    }
    for sd in &soft {
        ai.push(row);
        aj.push(sd.col);
        av.push(-1.0);
        b.push(0.0);
        row += 1;
    }
    let a = CscMatrix::new_from_triplets(row, nz, ai, aj, av);
    let cones: [SupportedConeT<f64>; 2] = [ZeroConeT(n_eq), NonnegativeConeT(row - n_eq)];
    let settings = DefaultSettings {
        verbose: false,
        tol_gap_abs: 1e-13,
        tol_gap_rel: 1e-13,
        tol_feas: 1e-13,
        tol_ktratio: 1e-10,
        max_iter: 100,
        ..DefaultSettings::default()
    };
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings).expect("clarabel set-up");
    solver.solve();
    assert_eq!(
        solver.solution.status,
        SolverStatus::Solved,
        "clarabel solves"
    );
    let z = &solver.solution.x;
    let xs = (1..=n)
        .map(|k| SVector::from_column_slice(&z[xi(k)..xi(k) + NX]))
        .collect();
    let us = (0..n)
        .map(|k| SVector::from_column_slice(&z[ui(k)..ui(k) + NU]))
        .collect();
    (xs, us)
}

/// Tight settings for the comparisons.
fn tight() -> QpSettings {
    QpSettings {
        tol_stationarity: 1e-11,
        tol_equality: 1e-11,
        tol_complementarity: 1e-13,
        ..QpSettings::default()
    }
}

/// Solves one random problem with both solvers: (largest difference of any x or u,
/// relative difference of the objectives, iterations, active input bounds at the optimum).
fn compare<const NX: usize, const NU: usize, const NG: usize>(
    seed: u64,
    n: usize,
    weights: Weights,
    rows: RowKind,
) -> (f64, f64, u32, usize) {
    let mut rng = StdRng::seed_from_u64(seed);
    let qp = random_problem::<NX, NU, NG>(&mut rng, n, weights, rows);
    compare_on(seed, &qp)
}

/// [`compare`] on a given problem.
fn compare_on<const NX: usize, const NU: usize, const NG: usize>(
    seed: u64,
    qp: &LqProblem<NX, NU, NG>,
) -> (f64, f64, u32, usize) {
    let n = qp.horizon();
    let qp = qp.clone();
    let mut ipm = RiccatiIpm::<NX, NU, NG>::new(n, tight());
    let out = ipm.solve(&qp);
    assert_eq!(out.status, QpStatus::Solved, "seed {seed}: {out:?}");
    let (xs, us) = clarabel_solve(&qp);
    let mut err = 0.0f64;
    let mut active = 0;
    for k in 0..n {
        err = err.max((ipm.u(k) - us[k]).amax());
        err = err.max((ipm.x(k + 1) - xs[k]).amax());
        let st = &qp.stages[k];
        for j in 0..NU {
            if (us[k][j] - st.u_lo[j]).abs() < 1e-7 || (st.u_hi[j] - us[k][j]).abs() < 1e-7 {
                active += 1;
            }
        }
    }
    let mut x_ref = vec![qp.x0];
    x_ref.extend(xs.iter().copied());
    // General rows at a bound (held exactly, or violated: a soft row that pulls).
    for k in 0..=n {
        let (c, d, [lo, hi, _, _]) = rows_of(&qp, k);
        let g = c * x_ref[k] + if k < n { d * us[k] } else { SVector::zeros() };
        for i in 0..NG {
            if g[i] < lo[i] + 1e-7 || g[i] > hi[i] - 1e-7 {
                active += 1;
            }
        }
    }
    let x_ipm: Vec<_> = (0..=n).map(|k| ipm.x(k)).collect();
    let u_ipm: Vec<_> = (0..n).map(|k| ipm.u(k)).collect();
    let (j_ipm, j_ref) = (qp.objective(&x_ipm, &u_ipm), qp.objective(&x_ref, &us));
    let rel = (j_ipm - j_ref).abs() / (1.0 + j_ref.abs());
    (err, rel, out.iterations, active)
}

#[test]
fn same_optimum_as_clarabel_on_random_nmpc_shaped_qps() {
    let mut worst = 0.0f64;
    let mut active_total = 0;
    let mut max_iter = 0;
    for seed in 0..120u64 {
        let n = 5 + (seed as usize * 7) % 46;
        let (err, _, iters, active) = if seed % 2 == 0 {
            compare::<8, 2, 0>(seed, n, Weights::Conditioned, RowKind::Hard)
        } else {
            compare::<6, 2, 0>(seed, n, Weights::Conditioned, RowKind::Hard)
        };
        // 1e-6: the agreement asked for. Both solvers run to about 1e-13, and with every
        // curvature at least 1e-2 that determines the minimiser to about 1e-8 (measured
        // worst: 1.7e-7 over 400 seeds), so a larger gap is a wrong solution.
        assert!(err <= 1e-6, "seed {seed}, N {n}: max difference {err:e}");
        worst = worst.max(err);
        active_total += active;
        max_iter = max_iter.max(iters);
    }
    // The problems must exercise the constraints, or the comparison says little.
    assert!(
        active_total > 1000,
        "only {active_total} active input bounds"
    );
    eprintln!(
        "worst difference {worst:e}, {active_total} active input bounds, max {max_iter} iterations"
    );
}

#[test]
fn same_optimal_value_as_clarabel_with_the_thesis_weights() {
    let mut worst = 0.0f64;
    for seed in 1000..1060u64 {
        let n = 20 + (seed as usize * 7) % 31;
        let (_, rel, _, _) = compare::<8, 2, 0>(seed, n, Weights::Thesis, RowKind::Hard);
        // The value is a smooth function of the data even where the minimiser is flat: both
        // solvers stop at a duality gap near 1e-13 times the number of bounds.
        assert!(
            rel <= 1e-9,
            "seed {seed}, N {n}: objective differs by {rel:e} (relative)"
        );
        worst = worst.max(rel);
    }
    eprintln!("worst relative objective difference {worst:e}");
}

#[test]
fn unconstrained_problem_is_one_riccati_step() {
    let mut rng = StdRng::seed_from_u64(99);
    let mut qp = random_problem::<8, 2, 0>(&mut rng, 20, Weights::Conditioned, RowKind::Hard);
    for st in &mut qp.stages {
        st.x_lo = SVector::repeat(f64::NEG_INFINITY);
        st.x_hi = SVector::repeat(f64::INFINITY);
        st.u_lo = SVector::repeat(f64::NEG_INFINITY);
        st.u_hi = SVector::repeat(f64::INFINITY);
    }
    qp.terminal.x_lo = SVector::repeat(f64::NEG_INFINITY);
    qp.terminal.x_hi = SVector::repeat(f64::INFINITY);
    let mut ipm = RiccatiIpm::<8, 2>::new(20, QpSettings::default());
    let out = ipm.solve(&qp);
    assert_eq!(out.status, QpStatus::Solved);
    // Without bounds the Newton step is exact: one factorisation.
    assert_eq!(out.iterations, 1);
    let (xs, us) = clarabel_solve(&qp);
    for k in 0..20 {
        assert!((ipm.u(k) - us[k]).amax() <= 1e-6);
        assert!((ipm.x(k + 1) - xs[k]).amax() <= 1e-6);
    }
}

#[test]
fn bad_problems_are_reported_not_solved() {
    let mut rng = StdRng::seed_from_u64(5);
    let qp = random_problem::<8, 2, 0>(&mut rng, 10, Weights::Conditioned, RowKind::Hard);
    let mut ipm = RiccatiIpm::<8, 2>::new(12, QpSettings::default());
    assert_eq!(
        ipm.solve(&qp).status,
        QpStatus::IllFormed,
        "horizon mismatch"
    );

    let mut ipm = RiccatiIpm::<8, 2>::new(10, QpSettings::default());
    let mut bad = qp.clone();
    bad.stages[3].a[(1, 2)] = f64::NAN;
    let st = ipm.solve(&bad).status;
    assert!(
        matches!(st, QpStatus::NonFinite | QpStatus::NotPositiveDefinite),
        "{st:?}"
    );

    let mut rng = StdRng::seed_from_u64(6);
    let rows = random_problem::<8, 2, 2>(&mut rng, 10, Weights::Conditioned, RowKind::Soft);
    let mut ipm_rows = RiccatiIpm::<8, 2, 2>::new(10, QpSettings::default());
    let mut bad = rows.clone();
    (bad.stages[3].g_lo[1], bad.stages[3].g_hi[1]) = (1.0, -1.0);
    assert_eq!(
        ipm_rows.solve(&bad).status,
        QpStatus::IllFormed,
        "crossed row"
    );
    let mut bad = rows.clone();
    bad.stages[2].soft_l1[0] = -1.0;
    assert_eq!(
        ipm_rows.solve(&bad).status,
        QpStatus::IllFormed,
        "negative penalty"
    );
    let mut bad = rows;
    bad.terminal.cg[(0, 3)] = f64::NAN;
    assert_ne!(
        ipm_rows.solve(&bad).status,
        QpStatus::Solved,
        "NaN in a row"
    );

    let mut bad = qp.clone();
    bad.stages[4].u_lo[0] = 1.0;
    bad.stages[4].u_hi[0] = -1.0;
    assert_eq!(
        ipm.solve(&bad).status,
        QpStatus::IllFormed,
        "crossed bounds"
    );

    let mut bad = qp.clone();
    bad.stages[2].r = SVector::repeat(-1e4);
    assert_eq!(ipm.solve(&bad).status, QpStatus::NotPositiveDefinite);

    // Infeasible: the actuator state cannot reach its bounds within the input bounds.
    let mut bad = qp;
    bad.stages[1].x_lo[7] = bad.stages[1].x_hi[7] + 10.0;
    bad.stages[1].x_hi[7] = bad.stages[1].x_lo[7] + 1.0;
    let st = ipm.solve(&bad).status;
    assert_ne!(
        st,
        QpStatus::Solved,
        "an infeasible QP must not be reported solved"
    );
}

/// Runs `compare` over `seeds` and checks the agreement; returns the rows and bounds active
/// at the optimum over all seeds.
fn agree_over<const NG: usize>(seeds: std::ops::Range<u64>, rows: RowKind) -> usize {
    let mut active_total = 0;
    let mut worst = 0.0f64;
    for seed in seeds {
        let n = 5 + (seed as usize * 7) % 36;
        let (err, rel, _, active) = compare::<8, 2, NG>(seed, n, Weights::Conditioned, rows);
        // 1e-6 as for the boxes: the soft rows' slacks are variables of Clarabel's problem,
        // eliminated in the Riccati solver, and the optimum is the same point.
        assert!(err <= 1e-6, "seed {seed}, N {n}: max difference {err:e}");
        assert!(
            rel <= 1e-8,
            "seed {seed}, N {n}: objective differs by {rel:e}"
        );
        worst = worst.max(err);
        active_total += active;
    }
    eprintln!("worst difference {worst:e}, {active_total} active bounds and rows");
    active_total
}

#[test]
fn hard_general_rows_same_optimum_as_clarabel() {
    let active = agree_over::<3>(2000..2060, RowKind::Hard);
    assert!(active > 1000, "only {active} active bounds and rows");
}

#[test]
fn soft_rows_same_optimum_as_clarabel() {
    agree_over::<2>(3000..3060, RowKind::Soft);
}

#[test]
fn infeasible_unless_softened_solved_as_clarabel_and_refused_hard() {
    agree_over::<2>(4000..4040, RowKind::SoftInfeasible);
    for seed in 4000..4010u64 {
        let mut rng = StdRng::seed_from_u64(seed);
        let n = 5 + (seed as usize * 7) % 36;
        let mut qp =
            random_problem::<8, 2, 2>(&mut rng, n, Weights::Conditioned, RowKind::SoftInfeasible);
        let mut ipm = RiccatiIpm::<8, 2, 2>::new(n, QpSettings::default());
        let soft = ipm.solve(&qp);
        assert_eq!(soft.status, QpStatus::Solved, "seed {seed}: {soft:?}");
        // Stage 1's first row asks the last state above its box: its slack takes the gap.
        let (_, hi) = (qp.stages[1].g_lo[0], qp.stages[1].x_hi[7]);
        let (s_lo, _) = ipm.soft_slacks(1);
        assert!(
            s_lo[0] >= qp.stages[1].g_lo[0] - hi - 1e-6,
            "seed {seed}: slack {} below the gap {}",
            s_lo[0],
            qp.stages[1].g_lo[0] - hi
        );
        for st in &mut qp.stages {
            st.soft_l1 = SVector::zeros();
            st.soft_l2 = SVector::zeros();
        }
        let hard = ipm.solve(&qp);
        assert_ne!(
            hard.status,
            QpStatus::Solved,
            "seed {seed}: infeasible reported solved"
        );
    }
}

#[test]
fn a_large_l1_penalty_is_exact() {
    for seed in 5000..5030u64 {
        let mut rng = StdRng::seed_from_u64(seed);
        let n = 5 + (seed as usize * 7) % 36;
        let hard = random_problem::<8, 2, 3>(&mut rng, n, Weights::Conditioned, RowKind::Hard);
        let mut soft = hard.clone();
        // Above every multiplier of these problems (their costs' gradients are at most 5 per
        // unit and the rows' coefficients at most 1).
        for st in &mut soft.stages {
            st.soft_l1 = SVector::repeat(1e4);
        }
        soft.terminal.soft_l1 = SVector::repeat(1e4);
        let mut a = RiccatiIpm::<8, 2, 3>::new(n, tight());
        let mut b = RiccatiIpm::<8, 2, 3>::new(n, tight());
        assert_eq!(a.solve(&hard).status, QpStatus::Solved, "seed {seed}");
        let ob = b.solve(&soft);
        assert_eq!(ob.status, QpStatus::Solved, "seed {seed}: {ob:?}");
        for k in 0..=n {
            assert!((a.x(k) - b.x(k)).amax() <= 1e-6, "seed {seed} stage {k}");
            let (lo, hi) = b.soft_slacks(k);
            // The slacks' own tolerance: their complementarity (1e-13) over the L1 weight.
            assert!(
                lo.amax().max(hi.amax()) <= 1e-8,
                "seed {seed} stage {k}: slack"
            );
        }
    }
}

#[test]
fn classical_and_square_root_recursions_agree_on_rows() {
    for seed in 6000..6020u64 {
        let mut rng = StdRng::seed_from_u64(seed);
        let n = 10 + (seed as usize * 7) % 31;
        let qp =
            random_problem::<8, 2, 3>(&mut rng, n, Weights::Conditioned, RowKind::SoftInfeasible);
        let loose = QpSettings {
            tol_stationarity: 1e-9,
            tol_equality: 1e-9,
            tol_complementarity: 1e-10,
            ..QpSettings::default()
        };
        let mut classical = RiccatiIpm::<8, 2, 3>::new(
            n,
            QpSettings {
                classical_below: f64::INFINITY,
                ..loose
            },
        );
        let mut sqrt = RiccatiIpm::<8, 2, 3>::new(
            n,
            QpSettings {
                classical_below: 0.0,
                ..loose
            },
        );
        let (oc, os) = (classical.solve(&qp), sqrt.solve(&qp));
        assert_eq!(oc.status, QpStatus::Solved, "seed {seed}: {oc:?}");
        assert_eq!(os.status, QpStatus::Solved, "seed {seed}: {os:?}");
        assert_eq!(oc.square_root_iterations, 0);
        assert_eq!(os.square_root_iterations, os.iterations);
        for k in 0..n {
            // Both stop at complementarity 1e-10: the minimisers agree to about its root.
            assert!(
                (classical.u(k) - sqrt.u(k)).amax() <= 1e-4,
                "seed {seed} stage {k}"
            );
        }
    }
}
