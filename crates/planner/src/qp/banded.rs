//! A primal-dual interior-point method for the open (non-periodic) [`BandQp`], whose Newton
//! systems are banded.
//!
//! The inequalities (finite bounds and pair-row ends) are written `G x + s = h`, `s >= 0`, with
//! multipliers `z >= 0`. Each iteration solves the reduced Newton system
//! `(H + G' (Z/S) G) dx = -r_d + G' S^-1 (r_c - Z r_p)` (r_d = Hx + g + G'z, r_p = Gx + s - h,
//! r_c the complementarity target), twice with one factorisation (Mehrotra's predictor and
//! corrector). Every row of G touches one variable or two neighbours, so `G' W G` is
//! tridiagonal and the matrix keeps the band of H: a banded Cholesky factorisation, O(n p^2).
//! Fixed variables (lo = hi) are eliminated (their Newton row is the identity, their step 0).
//! The start is CVXOPT's: the least-squares point of `H + G'G` (one more factorisation),
//! shifted into the positive orthant.
//!
//! Stops when the residuals are below `tolerance` relative to the data and the duality gap
//! `s'z` is below `tolerance` relative to the objective, the accuracy of Clarabel's defaults
//! (1e-8) or better: the default tolerance is 1e-11.

use std::time::Instant;

use super::tridiag::Tridiag;
use super::{BandQp, QpError, QpReport};

/// One inequality `ca x_i + cb x_j <= h` (j = i + 1, or cb = 0 for a bound).
#[derive(Debug, Clone, Copy)]
struct Ineq {
    i: usize,
    j: usize,
    ca: f64,
    cb: f64,
    h: f64,
}

/// The banded interior-point solver and its workspace (reused across solves: no allocation
/// once it has seen the largest problem).
#[derive(Debug, Clone)]
pub struct BandedIpm {
    /// Convergence tolerance (relative residuals and gap), default 1e-11.
    pub tolerance: f64,
    /// Iteration limit, default 60.
    pub max_iterations: u32,
    /// Start from the `x` passed to [`BandedIpm::solve`] (clamped into the bounds) instead of
    /// CVXOPT's least-squares point; default false.
    pub warm_start: bool,
    /// Take tridiagonal problems (p = 1, at most one pair row per variable, as the velocity
    /// QP) on the specialised path of `tridiag.rs` (same method, per-family arrays and an
    /// L D L' factorisation); default true. False forces the general band routine.
    pub tridiagonal: bool,
    tri: Tridiag,
    ineq: Vec<Ineq>,
    fixed: Vec<bool>,
    s: Vec<f64>,
    z: Vec<f64>,
    ds: Vec<f64>,
    dz: Vec<f64>,
    rp: Vec<f64>,
    rc: Vec<f64>,
    w: Vec<f64>,
    rd: Vec<f64>,
    dx: Vec<f64>,
    rhs: Vec<f64>,
    /// Band of the Newton matrix, then of its Cholesky factor U (A = U'U), same layout as H.
    m: Vec<f64>,
    /// The iterate with the smallest residuals so far.
    best_x: Vec<f64>,
    /// 1 / U[i][i] (back substitution multiplies instead of dividing).
    inv_diag: Vec<f64>,
    /// 1 / s.
    inv_s: Vec<f64>,
}

impl Default for BandedIpm {
    fn default() -> Self {
        Self::new()
    }
}

impl BandedIpm {
    /// A solver with the default tolerance.
    pub fn new() -> Self {
        BandedIpm {
            tolerance: 1e-11,
            max_iterations: 60,
            warm_start: false,
            tridiagonal: true,
            tri: Tridiag::default(),
            ineq: Vec::new(),
            fixed: Vec::new(),
            s: Vec::new(),
            z: Vec::new(),
            ds: Vec::new(),
            dz: Vec::new(),
            rp: Vec::new(),
            rc: Vec::new(),
            w: Vec::new(),
            rd: Vec::new(),
            dx: Vec::new(),
            rhs: Vec::new(),
            m: Vec::new(),
            best_x: Vec::new(),
            inv_diag: Vec::new(),
            inv_s: Vec::new(),
        }
    }

    /// Solves `qp` (must be open, not periodic). `x` is the start with `warm_start` (else its
    /// content is ignored) and the solution on return. Returns the iterations and time.
    pub fn solve(&mut self, qp: &BandQp, x: &mut Vec<f64>) -> Result<QpReport, QpError> {
        let t0 = Instant::now();
        if qp.periodic() {
            return Err(QpError::Unsupported(
                "the banded solver takes open (non-periodic) QPs only",
            ));
        }
        qp.validate()?;
        let n = qp.n();
        let p = qp.bandwidth();
        if p == 1 && self.tridiagonal && self.tri.setup(qp) {
            return self.tri.solve(
                qp,
                x,
                self.tolerance,
                self.max_iterations,
                self.warm_start,
                t0,
            );
        }
        if !(self.warm_start && x.len() == n) {
            x.clear();
            x.resize(n, 0.0);
        }
        self.fixed.clear();
        self.ineq.clear();
        for i in 0..n {
            let (lo, hi) = (qp.lower()[i], qp.upper()[i]);
            let fixed = lo == hi;
            self.fixed.push(fixed);
            if fixed {
                x[i] = lo;
                continue;
            }
            if hi.is_finite() {
                self.ineq.push(Ineq {
                    i,
                    j: i,
                    ca: 1.0,
                    cb: 0.0,
                    h: hi,
                });
            }
            if lo.is_finite() {
                self.ineq.push(Ineq {
                    i,
                    j: i,
                    ca: -1.0,
                    cb: 0.0,
                    h: -lo,
                });
            }
        }
        for row in qp.rows() {
            let j = row.i + 1;
            if row.hi.is_finite() {
                self.ineq.push(Ineq {
                    i: row.i,
                    j,
                    ca: row.a,
                    cb: row.b,
                    h: row.hi,
                });
            }
            if row.lo.is_finite() {
                self.ineq.push(Ineq {
                    i: row.i,
                    j,
                    ca: -row.a,
                    cb: -row.b,
                    h: -row.lo,
                });
            }
        }
        let m = self.ineq.len();
        for v in [
            &mut self.s,
            &mut self.z,
            &mut self.ds,
            &mut self.dz,
            &mut self.rp,
            &mut self.rc,
            &mut self.w,
        ] {
            v.clear();
            v.resize(m, 0.0);
        }
        for v in [&mut self.rd, &mut self.dx, &mut self.rhs] {
            v.clear();
            v.resize(n, 0.0);
        }
        self.m.clear();
        self.m.resize(n * (p + 1), 0.0);
        self.inv_diag.clear();
        self.inv_diag.resize(n, 0.0);

        let g_norm = qp.gradient().iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        let h_norm = self.ineq.iter().fold(0.0_f64, |a, c| a.max(c.h.abs()));

        let warm = self.warm_start && x.len() == n && x.iter().all(|v| v.is_finite());
        if warm {
            // Warm start from the caller's point (clamped into the bounds): slacks at least
            // `floor`, multipliers z = floor / s, so every pair starts at complementarity
            // floor^2 / ... a small, centred mu.
            for i in 0..n {
                let (lo, hi) = (qp.lower()[i], qp.upper()[i]);
                x[i] = if self.fixed[i] {
                    lo
                } else {
                    x[i].clamp(lo, hi)
                };
            }
            let floor = 1e-2 * (1.0 + h_norm);
            let mu0 = 1e-2 * floor * (1.0 + g_norm);
            for (k, c) in self.ineq.iter().enumerate() {
                let sv = (c.h - (c.ca * x[c.i] + c.cb * x[c.j])).max(floor);
                self.s[k] = sv;
                self.z[k] = mu0 / sv;
            }
        } else {
            // Start (CVXOPT): x = argmin 1/2 x'Hx + g'x + 1/2 |Gx - h|^2 over the free variables,
            // s = h - Gx and z = -s, each shifted into the positive orthant.
            self.w.iter_mut().for_each(|w| *w = 1.0);
            self.factor(qp)?;
            for i in 0..n {
                self.rhs[i] = if self.fixed[i] {
                    0.0
                } else {
                    -qp.gradient()[i]
                };
            }
            // The fixed variables' share of H x moves to the right-hand side.
            qp.hess_mul(x, &mut self.rd);
            for i in 0..n {
                if !self.fixed[i] {
                    self.rhs[i] -= self.rd[i];
                }
            }
            for c in &self.ineq {
                // Move G_fixed x_fixed to the right-hand side: G'(h - G_fixed x_fixed).
                let mut r = c.h;
                if self.fixed[c.i] {
                    r -= c.ca * x[c.i];
                }
                if c.cb != 0.0 && self.fixed[c.j] {
                    r -= c.cb * x[c.j];
                }
                if !self.fixed[c.i] {
                    self.rhs[c.i] += c.ca * r;
                }
                if c.cb != 0.0 && !self.fixed[c.j] {
                    self.rhs[c.j] += c.cb * r;
                }
            }
            self.back_solve(p);
            for i in 0..n {
                if !self.fixed[i] {
                    x[i] = self.rhs[i];
                }
            }
            for (k, c) in self.ineq.iter().enumerate() {
                self.s[k] = c.h - (c.ca * x[c.i] + c.cb * x[c.j]);
            }
            // Shift s by 1 - min(s) and z = -s by 1 + max(s) where they are not positive.
            let min_s = self.s.iter().fold(f64::INFINITY, |a, &v| a.min(v));
            let max_s = self.s.iter().fold(f64::NEG_INFINITY, |a, &v| a.max(v));
            for k in 0..m {
                let sv = self.s[k];
                self.s[k] = if min_s > 0.0 { sv } else { sv + 1.0 - min_s };
                self.z[k] = if max_s < 0.0 { -sv } else { 1.0 + max_s - sv };
            }
        }
        let tol = self.tolerance;
        let mut best_metric = f64::INFINITY;
        for iteration in 1..=self.max_iterations {
            // Residuals.
            qp.hess_mul(x, &mut self.rd);
            for i in 0..n {
                self.rd[i] += qp.gradient()[i];
            }
            let mut gap = 0.0;
            let mut rp_norm = 0.0_f64;
            for (k, c) in self.ineq.iter().enumerate() {
                self.rd[c.i] += c.ca * self.z[k];
                if c.cb != 0.0 {
                    self.rd[c.j] += c.cb * self.z[k];
                }
                self.rp[k] = c.ca * x[c.i] + c.cb * x[c.j] + self.s[k] - c.h;
                rp_norm = rp_norm.max(self.rp[k].abs());
                gap += self.s[k] * self.z[k];
            }
            let mut rd_norm = 0.0_f64;
            for i in 0..n {
                if self.fixed[i] {
                    self.rd[i] = 0.0;
                }
                rd_norm = rd_norm.max(self.rd[i].abs());
            }
            let obj = qp_objective_light(qp, x, &mut self.dx);
            let metric = (rp_norm / (1.0 + h_norm))
                .max(rd_norm / (1.0 + g_norm))
                .max(gap / (1.0 + obj.abs()));
            // Rounding can stall the last digits (huge z/s on pair rows): at the iteration
            // limit a point within 1e-8 is accepted (reduced accuracy, then polished).
            if !(metric.is_finite() && gap.is_finite() && x.iter().all(|v| v.is_finite())) {
                return Err(QpError::NotSolved {
                    iterations: iteration,
                    status: "not finite",
                });
            }
            if metric < best_metric {
                best_metric = metric;
                self.best_x.clear();
                self.best_x.extend_from_slice(x);
            }
            // Once the gap has closed, rounding can stall the dual residual near 1e-10 and
            // then, with z/s at 1e20 and more, make it grow: stop at the best point when it
            // is within 1e-8 (reduced accuracy; polishing then makes it exact).
            let stalled = best_metric <= 1e-8
                && (iteration == self.max_iterations || metric > 100.0 * best_metric);
            if stalled {
                x.copy_from_slice(&self.best_x);
            }
            if metric <= tol || stalled {
                if m > 0 {
                    self.polish(qp, x);
                }
                return Ok(QpReport {
                    iterations: iteration - 1,
                    seconds: t0.elapsed().as_secs_f64(),
                });
            }
            if m == 0 {
                // Unconstrained (or all fixed): one Newton step solves it.
                self.factor(qp)?;
                for i in 0..n {
                    self.rhs[i] = -self.rd[i];
                }
                self.back_solve(p);
                for i in 0..n {
                    x[i] += self.rhs[i];
                }
                continue;
            }
            let mu = gap / m as f64;
            self.inv_s.clear();
            for k in 0..m {
                let inv = 1.0 / self.s[k];
                self.inv_s.push(inv);
                self.w[k] = self.z[k] * inv;
            }
            self.factor(qp)?;

            // Predictor (affine scaling): r_c = s z.
            for k in 0..m {
                self.rc[k] = self.s[k] * self.z[k];
            }
            self.newton_step(x, p);
            let a_aff = self.max_step();
            let mut mu_aff = 0.0;
            for k in 0..m {
                mu_aff += (self.s[k] + a_aff * self.ds[k]) * (self.z[k] + a_aff * self.dz[k]);
            }
            mu_aff /= m as f64;
            let sigma = (mu_aff / mu).clamp(0.0, 1.0).powi(3);

            // Corrector: r_c = s z + ds_aff dz_aff - sigma mu.
            for k in 0..m {
                self.rc[k] = self.s[k] * self.z[k] + self.ds[k] * self.dz[k] - sigma * mu;
            }
            self.newton_step(x, p);
            let step = (0.99 * self.max_step()).min(1.0);
            for i in 0..n {
                x[i] += step * self.dx[i];
            }
            for k in 0..m {
                self.s[k] += step * self.ds[k];
                self.z[k] += step * self.dz[k];
            }
        }
        Err(QpError::NotSolved {
            iterations: self.max_iterations,
            status: "iteration limit",
        })
    }

    /// Polishing (as OSQP does): guess the active set from the interior point (z > s), solve
    /// the QP with those constraints as equalities by the method of multipliers on the same
    /// banded matrix `H + rho G_A' G_A`, and keep the result if it is primal and dual feasible
    /// and no worse. An interior point stops at a small but finite gap, which on
    /// ill-conditioned instances still leaves x off by ~1e-6; the polished x is exact to
    /// rounding when the active set is right.
    fn polish(&mut self, qp: &BandQp, x: &mut [f64]) {
        let n = qp.n();
        let m = self.ineq.len();
        let p = qp.bandwidth();
        let dmax = (0..n).map(|i| qp.band(i, 0).abs()).fold(1e-12, f64::max);
        let rho = 1e6 * dmax;
        // y (in z's slot) starts at the interior multipliers of the active rows, 0 elsewhere.
        for k in 0..m {
            let active = self.z[k] > self.s[k];
            self.w[k] = if active { rho } else { 0.0 };
            self.ds[k] = if active { self.z[k] } else { 0.0 };
        }
        if self.factor(qp).is_err() {
            // Too ill-conditioned to polish: keep the interior point.
            return;
        }
        // dx holds the trial point.
        self.dx[..n].copy_from_slice(&x[..n]);
        for _ in 0..6 {
            // r = -(H x + g + G_A'(y + rho (G_A x - h_A))).
            qp.hess_mul(&self.dx, &mut self.rhs);
            for i in 0..n {
                self.rhs[i] = -(self.rhs[i] + qp.gradient()[i]);
            }
            for (k, c) in self.ineq.iter().enumerate() {
                if self.w[k] == 0.0 {
                    continue;
                }
                let r = c.ca * self.dx[c.i] + c.cb * self.dx[c.j] - c.h;
                let t = self.ds[k] + rho * r;
                self.rhs[c.i] -= c.ca * t;
                if c.cb != 0.0 {
                    self.rhs[c.j] -= c.cb * t;
                }
            }
            for i in 0..n {
                if self.fixed[i] {
                    self.rhs[i] = 0.0;
                }
            }
            self.back_solve(p);
            for i in 0..n {
                self.dx[i] += self.rhs[i];
            }
            for (k, c) in self.ineq.iter().enumerate() {
                if self.w[k] != 0.0 {
                    let r = c.ca * self.dx[c.i] + c.cb * self.dx[c.j] - c.h;
                    self.ds[k] += rho * r;
                }
            }
        }
        // Accept only a feasible, dual-feasible, no-worse point.
        let scale = 1.0 + self.ineq.iter().fold(0.0_f64, |a, c| a.max(c.h.abs()));
        for (k, c) in self.ineq.iter().enumerate() {
            let r = c.ca * self.dx[c.i] + c.cb * self.dx[c.j] - c.h;
            if r > 1e-9 * scale || (self.w[k] != 0.0 && self.ds[k] < -1e-9 * (1.0 + self.z[k])) {
                return;
            }
        }
        let before = qp_objective_light(qp, x, &mut self.rhs);
        let trial = std::mem::take(&mut self.dx);
        let after = qp_objective_light(qp, &trial, &mut self.rhs);
        if after <= before + 1e-12 * (1.0 + before.abs()) {
            x[..n].copy_from_slice(&trial[..n]);
        }
        self.dx = trial;
    }

    /// dx, ds, dz for the current r_d, r_p, r_c (the factorisation is in `m`).
    fn newton_step(&mut self, x: &[f64], p: usize) {
        let n = x.len();
        for i in 0..n {
            self.rhs[i] = -self.rd[i];
        }
        // + G' S^-1 (r_c - Z r_p)
        for (k, c) in self.ineq.iter().enumerate() {
            let t = (self.rc[k] - self.z[k] * self.rp[k]) * self.inv_s[k];
            self.rhs[c.i] += c.ca * t;
            if c.cb != 0.0 {
                self.rhs[c.j] += c.cb * t;
            }
        }
        for i in 0..n {
            if self.fixed[i] {
                self.rhs[i] = 0.0;
            }
        }
        self.back_solve(p);
        self.dx[..n].copy_from_slice(&self.rhs[..n]);
        for (k, c) in self.ineq.iter().enumerate() {
            let gdx = c.ca * self.dx[c.i] + c.cb * self.dx[c.j];
            self.ds[k] = -self.rp[k] - gdx;
            self.dz[k] = -(self.rc[k] + self.z[k] * self.ds[k]) * self.inv_s[k];
        }
    }

    /// Largest step in (0, 1] keeping s and z non-negative.
    fn max_step(&self) -> f64 {
        let mut a = 1.0_f64;
        for k in 0..self.s.len() {
            if self.ds[k] < 0.0 {
                a = a.min(-self.s[k] / self.ds[k]);
            }
            if self.dz[k] < 0.0 {
                a = a.min(-self.z[k] / self.dz[k]);
            }
        }
        a
    }

    /// Forms `H + G' W G` (identity rows for fixed variables) and factors it in place: U'U.
    fn factor(&mut self, qp: &BandQp) -> Result<(), QpError> {
        let n = qp.n();
        let p = qp.bandwidth();
        let wd = p + 1;
        for i in 0..n {
            for k in 0..wd {
                self.m[i * wd + k] = if i + k < n { qp.band(i, k) } else { 0.0 };
            }
        }
        for (k, c) in self.ineq.iter().enumerate() {
            let w = self.w[k];
            self.m[c.i * wd] += w * c.ca * c.ca;
            if c.cb != 0.0 {
                self.m[c.j * wd] += w * c.cb * c.cb;
                // j = i + 1: offset 1 in row i.
                self.m[c.i * wd + 1] += w * c.ca * c.cb;
            }
        }
        for i in 0..n {
            if self.fixed[i] {
                for k in 0..wd {
                    self.m[i * wd + k] = if k == 0 { 1.0 } else { 0.0 };
                }
                for k in 1..wd.min(i + 1) {
                    self.m[(i - k) * wd + k] = 0.0;
                }
            }
        }
        // Banded Cholesky, A = U'U with U[i][i + k] stored at m[i * wd + k].
        for i in 0..n {
            for k in 0..wd {
                let j = i + k;
                if j >= n {
                    break;
                }
                let mut sum = self.m[i * wd + k];
                // l runs over rows above i that reach both columns i and j.
                let l0 = j.saturating_sub(p);
                for l in l0..i {
                    sum -= self.m[l * wd + (i - l)] * self.m[l * wd + (j - l)];
                }
                if k == 0 {
                    // Late interior-point iterations make some weights z/s huge (1e12 and
                    // more); on a pair row their rank-one block cancels in the pivots, which
                    // can then come out at rounding level or slightly negative. Such a pivot
                    // is replaced by 1e-14 of the diagonal entry (a modified Cholesky: the
                    // Newton step is barely changed). Only a non-positive diagonal entry, a
                    // free direction with no curvature, is an error.
                    let diag = self.m[i * wd];
                    if !(diag > 0.0 && sum.is_finite()) {
                        return Err(QpError::NotPositiveDefinite { index: i });
                    }
                    let sum = if sum > 1e-14 * diag {
                        sum
                    } else {
                        1e-14 * diag
                    };
                    let u = sum.sqrt();
                    self.m[i * wd] = u;
                    self.inv_diag[i] = 1.0 / u;
                } else {
                    self.m[i * wd + k] = sum * self.inv_diag[i];
                }
            }
        }
        Ok(())
    }

    /// Solves U'U y = rhs in place in `rhs`.
    fn back_solve(&mut self, p: usize) {
        let n = self.rhs.len();
        let wd = p + 1;
        // U' y = b: column i of U' is row i of U.
        for i in 0..n {
            let mut v = self.rhs[i];
            for k in 1..wd.min(i + 1) {
                v -= self.m[(i - k) * wd + k] * self.rhs[i - k];
            }
            self.rhs[i] = v * self.inv_diag[i];
        }
        for i in (0..n).rev() {
            let mut v = self.rhs[i];
            for k in 1..wd {
                if i + k < n {
                    v -= self.m[i * wd + k] * self.rhs[i + k];
                }
            }
            self.rhs[i] = v * self.inv_diag[i];
        }
    }
}

/// 1/2 x'Hx + g'x with a caller's scratch vector.
fn qp_objective_light(qp: &BandQp, x: &[f64], scratch: &mut [f64]) -> f64 {
    qp.hess_mul(x, scratch);
    let mut v = 0.0;
    for i in 0..qp.n() {
        v += x[i] * (0.5 * scratch[i] + qp.gradient()[i]);
    }
    v
}
