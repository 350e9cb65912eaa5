//! [`BandQp`] through Clarabel 0.11.
//!
//! P is the upper triangle of H in CSC form, A stacks the fixed variables (a zero cone) and
//! the one-sided inequalities (a non-negative cone). The solver is kept: when the next QP has
//! the same structure (size, band, which variables are fixed, which bounds are finite, the
//! same rows) P, q, A and b are overwritten in place (`update_P/q/A/b`, presolve and
//! zero-dropping off, as Clarabel requires for updates), which saves the set-up; Clarabel
//! cannot warm start, so every solve starts from its default point. Otherwise a new solver
//! is built. Clarabel allocates inside `new` and may allocate inside `solve` (its timers and
//! iterative refinement); this wrapper does not allocate on the update path.

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

use super::{BandQp, QpError, QpReport};

/// Clarabel with a kept solver.
pub struct ClarabelQp {
    settings: DefaultSettings<f64>,
    solver: Option<DefaultSolver<f64>>,
    /// Structure of the QP the solver was built for.
    signature: Vec<u64>,
    scratch_signature: Vec<u64>,
    /// Band slot (i * (p + 1) + k) -> index in P's nzval.
    p_map: Vec<usize>,
    p_nz: Vec<f64>,
    /// For each A entry: (variable or inequality source, coefficient selector), see `fill_a`.
    a_src: Vec<ASource>,
    a_nz: Vec<f64>,
    b: Vec<f64>,
    q: Vec<f64>,
    /// One-sided inequalities in A-row order (after the fixed rows).
    ineq: Vec<Ineq>,
    fixed: Vec<usize>,
}

#[derive(Debug, Clone, Copy)]
enum ASource {
    /// Coefficient 1 of a fixed-variable row.
    Fixed,
    /// Coefficient of x_i (first) or x_j (second) in inequality `k`.
    First(usize),
    Second(usize),
}

#[derive(Debug, Clone, Copy)]
struct Ineq {
    i: usize,
    j: usize,
    ca: f64,
    cb: f64,
    h: f64,
}

impl std::fmt::Debug for ClarabelQp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClarabelQp")
            .field("built", &self.solver.is_some())
            .field("tol_gap_abs", &self.settings.tol_gap_abs)
            .finish()
    }
}

impl Default for ClarabelQp {
    fn default() -> Self {
        Self::new()
    }
}

impl ClarabelQp {
    /// Clarabel with its default tolerances (1e-8), quiet, presolve off.
    pub fn new() -> Self {
        Self::with_tolerance(1e-8)
    }

    /// Clarabel with `tol_gap_abs = tol_gap_rel = tol_feas = tolerance` (tests use 1e-10 for
    /// a sharper reference).
    pub fn with_tolerance(tolerance: f64) -> Self {
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .tol_gap_abs(tolerance)
            .tol_gap_rel(tolerance)
            .tol_feas(tolerance)
            .max_iter(100)
            .build()
            .unwrap_or_default();
        ClarabelQp {
            settings,
            solver: None,
            signature: Vec::new(),
            scratch_signature: Vec::new(),
            p_map: Vec::new(),
            p_nz: Vec::new(),
            a_src: Vec::new(),
            a_nz: Vec::new(),
            b: Vec::new(),
            q: Vec::new(),
            ineq: Vec::new(),
            fixed: Vec::new(),
        }
    }

    /// Solves `qp`, writing the solution into `x` (resized to n).
    pub fn solve(&mut self, qp: &BandQp, x: &mut Vec<f64>) -> Result<QpReport, QpError> {
        let t0 = Instant::now();
        qp.validate()?;
        self.collect(qp);
        let same = self.solver.is_some() && self.scratch_signature == self.signature;
        if same {
            self.fill_values(qp);
            let solver = self
                .solver
                .as_mut()
                .ok_or(QpError::Unsupported("no solver"))?;
            let ok = solver.update_P(&self.p_nz).is_ok()
                && solver.update_q(&self.q).is_ok()
                && solver.update_A(&self.a_nz).is_ok()
                && solver.update_b(&self.b).is_ok();
            if !ok {
                self.build(qp)?;
            }
        } else {
            self.build(qp)?;
        }
        let solver = self
            .solver
            .as_mut()
            .ok_or(QpError::Unsupported("no solver"))?;
        solver.solve();
        let sol = &solver.solution;
        let iterations = sol.iterations;
        match sol.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {}
            other => {
                return Err(QpError::NotSolved {
                    iterations,
                    status: status_name(other),
                });
            }
        }
        x.clear();
        x.extend_from_slice(&sol.x);
        Ok(QpReport {
            iterations,
            seconds: t0.elapsed().as_secs_f64(),
        })
    }

    /// Lists fixed variables and inequalities, and the structure signature.
    fn collect(&mut self, qp: &BandQp) {
        let n = qp.n();
        self.fixed.clear();
        self.ineq.clear();
        let sig = &mut self.scratch_signature;
        sig.clear();
        sig.push(n as u64);
        sig.push(qp.bandwidth() as u64);
        sig.push(qp.periodic() as u64);
        for i in 0..n {
            let (lo, hi) = (qp.lower()[i], qp.upper()[i]);
            if lo == hi {
                self.fixed.push(i);
                sig.push(1);
                continue;
            }
            let mut code = 0;
            if hi.is_finite() {
                self.ineq.push(Ineq {
                    i,
                    j: i,
                    ca: 1.0,
                    cb: 0.0,
                    h: hi,
                });
                code |= 2;
            }
            if lo.is_finite() {
                self.ineq.push(Ineq {
                    i,
                    j: i,
                    ca: -1.0,
                    cb: 0.0,
                    h: -lo,
                });
                code |= 4;
            }
            sig.push(code);
        }
        for row in qp.rows() {
            let j = qp.next(row.i);
            let mut code = 8 | ((row.i as u64) << 8);
            if row.hi.is_finite() {
                self.ineq.push(Ineq {
                    i: row.i,
                    j,
                    ca: row.a,
                    cb: row.b,
                    h: row.hi,
                });
                code |= 16;
            }
            if row.lo.is_finite() {
                self.ineq.push(Ineq {
                    i: row.i,
                    j,
                    ca: -row.a,
                    cb: -row.b,
                    h: -row.lo,
                });
                code |= 32;
            }
            sig.push(code);
        }
    }

    /// Overwrites q, b and the nonzero values of P and A (structure from the last build).
    fn fill_values(&mut self, qp: &BandQp) {
        self.q.clear();
        self.q.extend_from_slice(qp.gradient());
        self.b.clear();
        for &i in &self.fixed {
            self.b.push(qp.lower()[i]);
        }
        for c in &self.ineq {
            self.b.push(c.h);
        }
        if self.p_map.len() == qp.n() * (qp.bandwidth() + 1) {
            let w = qp.bandwidth() + 1;
            for i in 0..qp.n() {
                for k in 0..w {
                    let slot = i * w + k;
                    let nz = self.p_map[slot];
                    if nz != usize::MAX {
                        self.p_nz[nz] = qp.band(i, k);
                    }
                }
            }
        }
        for (e, src) in self.a_src.iter().enumerate() {
            if e < self.a_nz.len() {
                self.a_nz[e] = match *src {
                    ASource::Fixed => 1.0,
                    ASource::First(k) => self.ineq.get(k).map_or(0.0, |c| c.ca),
                    ASource::Second(k) => self.ineq.get(k).map_or(0.0, |c| c.cb),
                };
            }
        }
    }

    /// Builds P, A and a new solver for the structure in `scratch_signature`.
    fn build(&mut self, qp: &BandQp) -> Result<(), QpError> {
        let n = qp.n();
        let p = qp.bandwidth();
        let w = p + 1;
        // P: upper triangle entries (row, col, slot).
        let mut entries: Vec<(usize, usize, usize)> = Vec::with_capacity(n * w);
        for i in 0..n {
            for k in 0..w {
                let j = i + k;
                let j = if j >= n {
                    if !qp.periodic() {
                        continue;
                    }
                    j - n
                } else {
                    j
                };
                let (r, c) = if i <= j { (i, j) } else { (j, i) };
                entries.push((c, r, i * w + k));
            }
        }
        entries.sort_unstable();
        let mut colptr = vec![0usize; n + 1];
        let mut rowval = Vec::with_capacity(entries.len());
        self.p_map.clear();
        self.p_map.resize(n * w, usize::MAX);
        for (nz, &(c, r, slot)) in entries.iter().enumerate() {
            colptr[c + 1] += 1;
            rowval.push(r);
            self.p_map[slot] = nz;
        }
        for c in 0..n {
            colptr[c + 1] += colptr[c];
        }
        self.p_nz.clear();
        self.p_nz.resize(entries.len(), 0.0);

        // A: (col, row, source).
        let nf = self.fixed.len();
        let mut a_entries: Vec<(usize, usize, ASource)> = Vec::new();
        for (r, &i) in self.fixed.iter().enumerate() {
            a_entries.push((i, r, ASource::Fixed));
        }
        for (k, c) in self.ineq.iter().enumerate() {
            a_entries.push((c.i, nf + k, ASource::First(k)));
            if c.cb != 0.0 || c.j != c.i {
                a_entries.push((c.j, nf + k, ASource::Second(k)));
            }
        }
        a_entries.sort_unstable_by_key(|&(c, r, _)| (c, r));
        let rows = nf + self.ineq.len();
        let mut acolptr = vec![0usize; n + 1];
        let mut arowval = Vec::with_capacity(a_entries.len());
        self.a_src.clear();
        for &(c, r, src) in &a_entries {
            acolptr[c + 1] += 1;
            arowval.push(r);
            self.a_src.push(src);
        }
        for c in 0..n {
            acolptr[c + 1] += acolptr[c];
        }
        self.a_nz.clear();
        self.a_nz.resize(a_entries.len(), 0.0);
        self.fill_values(qp);
        let pm = CscMatrix::new(n, n, colptr, rowval, self.p_nz.clone());
        let am = CscMatrix::new(rows, n, acolptr, arowval, self.a_nz.clone());
        let mut cones = Vec::with_capacity(2);
        if nf > 0 {
            cones.push(SupportedConeT::ZeroConeT(nf));
        }
        if !self.ineq.is_empty() {
            cones.push(SupportedConeT::NonnegativeConeT(self.ineq.len()));
        }
        let solver = DefaultSolver::new(&pm, &self.q, &am, &self.b, &cones, self.settings.clone())
            .map_err(|_| QpError::Unsupported("Clarabel rejected the problem data"))?;
        self.solver = Some(solver);
        self.signature.clear();
        self.signature.extend_from_slice(&self.scratch_signature);
        Ok(())
    }
}

fn status_name(s: SolverStatus) -> &'static str {
    match s {
        SolverStatus::Unsolved => "unsolved",
        SolverStatus::Solved => "solved",
        SolverStatus::PrimalInfeasible => "primal infeasible",
        SolverStatus::DualInfeasible => "dual infeasible",
        SolverStatus::AlmostSolved => "almost solved",
        SolverStatus::AlmostPrimalInfeasible => "almost primal infeasible",
        SolverStatus::AlmostDualInfeasible => "almost dual infeasible",
        SolverStatus::MaxIterations => "iteration limit",
        SolverStatus::MaxTime => "time limit",
        SolverStatus::NumericalError => "numerical error",
        SolverStatus::InsufficientProgress => "insufficient progress",
        SolverStatus::CallbackTerminated => "callback terminated",
    }
}
