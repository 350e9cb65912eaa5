//! The planner's QPs and the two solvers that take them.
//!
//! Every QP of the planner (geometry, eq 3.25-3.28, and speed, eq 3.29) has the same shape:
//!
//! ```text
//! minimise   1/2 x' H x + g' x
//! subject to lo_i <= x_i <= hi_i                         (lo_i = hi_i: x_i is fixed)
//!            lo_r <= a_r x_i(r) + b_r x_i(r)+1 <= hi_r   (pair rows: speed increments)
//! ```
//!
//! with H symmetric positive semidefinite and *banded*: `H[i][j] = 0` unless the (cyclic, for a
//! closed lap) distance between i and j is at most the half-bandwidth p (2 for the geometry,
//! whose curvature couples three neighbouring samples; 1 for the speed). [`BandQp`] stores that.
//!
//! - [`ClarabelQp`] solves any [`BandQp`] (open or periodic) with Clarabel 0.11, keeping one
//!   solver and updating P, q, A, b in place (presolve off) while the structure stays the same.
//!   It is the reference and the global solver.
//! - [`BandedIpm`] is this crate's own primal-dual interior-point method (Mehrotra
//!   predictor-corrector) for the open (non-periodic) case: its Newton systems
//!   `H + G' (Z/S) G` keep the band of H, so each iteration is a banded Cholesky factorisation,
//!   O(n p^2). It exists because Clarabel's general sparse LDL' and set-up take 0.1-1 ms on the
//!   receding-horizon QPs of 100 variables, more than the 0.5 ms budget of a control step (see
//!   the benchmark); tests/qp_solvers.rs checks it against Clarabel on random instances.
//!   Tridiagonal problems (p = 1, at most one pair row per variable: the velocity QP) take a
//!   specialised path of the same method (`tridiag.rs`: constraint families as contiguous
//!   arrays, an L D L' factorisation), about twice as fast as the general band routine.

mod banded;
mod clarabel_qp;
mod tridiag;

pub use banded::BandedIpm;
pub use clarabel_qp::ClarabelQp;

/// Why a QP could not be solved.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum QpError {
    /// A bound or row whose lower end is above its upper end (no feasible point).
    #[error("variable or row {index}: lower bound {lo} is above the upper bound {hi}")]
    CrossedBounds {
        /// Variable index (or row index for pair rows).
        index: usize,
        /// Lower bound.
        lo: f64,
        /// Upper bound.
        hi: f64,
    },
    /// NaN or an infinite coefficient in H, g or a row, or a NaN bound.
    #[error("the QP data is not finite (entry {index})")]
    NotFinite {
        /// Index of the variable or row concerned.
        index: usize,
    },
    /// The Newton matrix lost positive definiteness (H is not positive semidefinite).
    #[error("the Newton system is not positive definite at variable {index}")]
    NotPositiveDefinite {
        /// Row of the factorisation that failed.
        index: usize,
    },
    /// No solution within the iteration limit (or the problem is infeasible).
    #[error("the QP solver stopped without a solution after {iterations} iterations ({status})")]
    NotSolved {
        /// Iterations taken.
        iterations: u32,
        /// The solver's own word for how it ended.
        status: &'static str,
    },
    /// The problem does not suit the solver (a periodic QP given to the banded solver, a
    /// periodic QP with n <= 2p + 1).
    #[error("unsupported QP structure: {0}")]
    Unsupported(&'static str),
}

/// A pair row `lo <= a x_i + b x_(i+1) <= hi` (the successor wraps around for a periodic QP).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairRow {
    /// The first variable i.
    pub i: usize,
    /// Coefficient of x_i.
    pub a: f64,
    /// Coefficient of x_(i+1).
    pub b: f64,
    /// Lower end (may be -inf).
    pub lo: f64,
    /// Upper end (may be +inf).
    pub hi: f64,
}

/// A QP with a banded (or cyclically banded) Hessian, box bounds and pair rows (see the module
/// documentation).
#[derive(Debug, Clone)]
pub struct BandQp {
    n: usize,
    p: usize,
    periodic: bool,
    /// `h[i * (p + 1) + k] = H[i][(i + k) mod n]`.
    h: Vec<f64>,
    g: Vec<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    rows: Vec<PairRow>,
}

impl BandQp {
    /// An empty QP (H = 0, g = 0, free variables, no rows) of `n` variables, half-bandwidth `p`.
    pub fn new(n: usize, p: usize, periodic: bool) -> Self {
        let mut qp = BandQp {
            n: 0,
            p,
            periodic,
            h: Vec::new(),
            g: Vec::new(),
            lo: Vec::new(),
            hi: Vec::new(),
            rows: Vec::new(),
        };
        qp.reset(n);
        qp
    }

    /// Clears everything and sets the size to `n` (no allocation when the capacity suffices).
    pub fn reset(&mut self, n: usize) {
        self.n = n;
        let w = self.p + 1;
        self.h.clear();
        self.h.resize(n * w, 0.0);
        self.g.clear();
        self.g.resize(n, 0.0);
        self.lo.clear();
        self.lo.resize(n, f64::NEG_INFINITY);
        self.hi.clear();
        self.hi.resize(n, f64::INFINITY);
        self.rows.clear();
    }

    /// Clears H and g only (bounds and rows stay).
    pub fn clear_objective(&mut self) {
        self.h.iter_mut().for_each(|v| *v = 0.0);
        self.g.iter_mut().for_each(|v| *v = 0.0);
    }

    /// Number of variables.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Half-bandwidth p.
    pub fn bandwidth(&self) -> usize {
        self.p
    }

    /// True for a closed lap (indices wrap around).
    pub fn periodic(&self) -> bool {
        self.periodic
    }

    /// Band slot of H[i][j] as (row, offset), or None when |i - j| (cyclic) exceeds p.
    #[inline]
    pub(crate) fn slot(&self, i: usize, j: usize) -> Option<(usize, usize)> {
        let n = self.n;
        if self.periodic {
            let fwd = (j + n - i) % n;
            if fwd <= self.p {
                Some((i, fwd))
            } else {
                let back = (i + n - j) % n;
                (back <= self.p).then_some((j, back))
            }
        } else if j >= i {
            (j - i <= self.p).then_some((i, j - i))
        } else {
            (i - j <= self.p).then_some((j, i - j))
        }
    }

    /// H[i][(i + k) mod n] for k in 0..=p.
    #[inline]
    pub fn band(&self, i: usize, k: usize) -> f64 {
        self.h[i * (self.p + 1) + k]
    }

    /// Adds `weight * c c'` to H on the variables `idx` (a Gauss-Newton or rank-one term).
    /// Entries outside the band are ignored (callers only pass neighbours).
    pub fn add_outer(&mut self, idx: &[usize], c: &[f64], weight: f64) {
        let w = self.p + 1;
        for (a, (&ia, &ca)) in idx.iter().zip(c).enumerate() {
            for (&ib, &cb) in idx[a..].iter().zip(&c[a..]) {
                if let Some((r, k)) = self.slot(ia, ib) {
                    // Off-diagonal pairs are visited once; H[a][b] = H[b][a] is stored once.
                    self.h[r * w + k] += weight * ca * cb;
                }
            }
        }
    }

    /// Adds `v` to H[i][i].
    pub fn add_diagonal(&mut self, i: usize, v: f64) {
        self.h[i * (self.p + 1)] += v;
    }

    /// Adds `v` to g_i.
    pub fn add_gradient(&mut self, i: usize, v: f64) {
        self.g[i] += v;
    }

    /// The linear term g.
    pub fn gradient(&self) -> &[f64] {
        &self.g
    }

    /// The linear term g, writable.
    pub fn gradient_mut(&mut self) -> &mut [f64] {
        &mut self.g
    }

    /// The band of H, `[i * (p + 1) + k] = H[i][(i + k) mod n]`.
    pub fn band_values(&self) -> &[f64] {
        &self.h
    }

    /// The band of H, writable.
    pub fn band_values_mut(&mut self) -> &mut [f64] {
        &mut self.h
    }

    /// Sets the bounds of x_i (lo = hi fixes it).
    pub fn set_bounds(&mut self, i: usize, lo: f64, hi: f64) {
        self.lo[i] = lo;
        self.hi[i] = hi;
    }

    /// Lower bounds.
    pub fn lower(&self) -> &[f64] {
        &self.lo
    }

    /// Upper bounds.
    pub fn upper(&self) -> &[f64] {
        &self.hi
    }

    /// Appends a pair row.
    pub fn push_row(&mut self, row: PairRow) {
        self.rows.push(row);
    }

    /// The pair rows.
    pub fn rows(&self) -> &[PairRow] {
        &self.rows
    }

    /// Index of the successor of i (wraps for a periodic QP).
    #[inline]
    pub(crate) fn next(&self, i: usize) -> usize {
        if i + 1 == self.n { 0 } else { i + 1 }
    }

    /// y = H x.
    pub fn hess_mul(&self, x: &[f64], y: &mut [f64]) {
        let n = self.n;
        y[..n].iter_mut().for_each(|v| *v = 0.0);
        for i in 0..n {
            y[i] += self.band(i, 0) * x[i];
            for k in 1..=self.p {
                let j = i + k;
                let j = if j >= n {
                    if !self.periodic {
                        break;
                    }
                    j - n
                } else {
                    j
                };
                let v = self.band(i, k);
                y[i] += v * x[j];
                y[j] += v * x[i];
            }
        }
    }

    /// 1/2 x' H x + g' x (allocates a scratch vector; for tests and reports).
    pub fn objective(&self, x: &[f64]) -> f64 {
        let mut hx = vec![0.0; self.n];
        self.hess_mul(x, &mut hx);
        x.iter()
            .zip(&hx)
            .zip(&self.g)
            .map(|((xi, hxi), gi)| 0.5 * xi * hxi + gi * xi)
            .sum()
    }

    /// Checks finiteness and bound order.
    pub fn validate(&self) -> Result<(), QpError> {
        if self.periodic && self.n <= 2 * self.p + 1 {
            return Err(QpError::Unsupported(
                "a periodic QP needs more than 2p + 1 variables",
            ));
        }
        let w = self.p + 1;
        for i in 0..self.n {
            if !self.g[i].is_finite() || self.h[i * w..(i + 1) * w].iter().any(|v| !v.is_finite()) {
                return Err(QpError::NotFinite { index: i });
            }
            let (lo, hi) = (self.lo[i], self.hi[i]);
            if lo.is_nan() || hi.is_nan() || lo == f64::INFINITY || hi == f64::NEG_INFINITY {
                return Err(QpError::NotFinite { index: i });
            }
            if lo > hi {
                return Err(QpError::CrossedBounds { index: i, lo, hi });
            }
        }
        for (r, row) in self.rows.iter().enumerate() {
            if !(row.a.is_finite() && row.b.is_finite()) || row.lo.is_nan() || row.hi.is_nan() {
                return Err(QpError::NotFinite { index: r });
            }
            if row.i >= self.n || (!self.periodic && row.i + 1 >= self.n) {
                return Err(QpError::Unsupported(
                    "a pair row runs past the last variable",
                ));
            }
            if row.lo > row.hi {
                return Err(QpError::CrossedBounds {
                    index: r,
                    lo: row.lo,
                    hi: row.hi,
                });
            }
            if row.lo == row.hi {
                return Err(QpError::Unsupported("equality pair rows"));
            }
        }
        Ok(())
    }
}

/// How a solve went.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct QpReport {
    /// Interior-point iterations.
    pub iterations: u32,
    /// Wall time of the solve (set-up or update included), seconds.
    pub seconds: f64,
}

/// Which solver a planner uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SolverKind {
    /// Clarabel 0.11 (any QP; the reference).
    Clarabel,
    /// This crate's banded interior-point method (open QPs only).
    Banded,
}

/// One of the two solvers, kept with its workspace.
#[derive(Debug)]
pub enum QpSolver {
    /// Clarabel.
    Clarabel(Box<ClarabelQp>),
    /// Banded IPM.
    Banded(Box<BandedIpm>),
}

impl QpSolver {
    /// A solver of the given kind with default settings.
    pub fn new(kind: SolverKind) -> Self {
        match kind {
            SolverKind::Clarabel => QpSolver::Clarabel(Box::default()),
            SolverKind::Banded => QpSolver::Banded(Box::default()),
        }
    }

    /// Lets the banded solver start from the `x` given to [`QpSolver::solve`] (no effect on
    /// Clarabel, which cannot warm start).
    pub fn set_warm_start(&mut self, on: bool) {
        if let QpSolver::Banded(s) = self {
            s.warm_start = on;
        }
    }

    /// Sets the banded solver's tolerance (no effect on Clarabel, whose tolerance is set at
    /// construction).
    pub fn set_tolerance(&mut self, tolerance: f64) {
        if let QpSolver::Banded(s) = self {
            s.tolerance = tolerance;
        }
    }

    /// Solves `qp`; `x` holds a starting guess on entry (used by the banded solver; Clarabel
    /// cannot warm start) and the solution on exit.
    pub fn solve(&mut self, qp: &BandQp, x: &mut Vec<f64>) -> Result<QpReport, QpError> {
        match self {
            QpSolver::Clarabel(s) => s.solve(qp, x),
            QpSolver::Banded(s) => s.solve(qp, x),
        }
    }
}
