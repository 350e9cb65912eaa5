//! The tridiagonal case of [`super::BandedIpm`]: half-bandwidth p = 1 and at most one pair row
//! per variable, the shape of the velocity QP of eq 3.29 (speeds coupled to their successor by
//! the smoothness term and the increment rows).
//!
//! The method is the same as the general banded one (CVXOPT's start, Mehrotra's
//! predictor-corrector, the same stopping rule, the same polishing), but the data are laid out
//! by constraint family instead of as a list of rows, so that every pass over the constraints
//! is a plain loop over contiguous arrays without index gathers or branches, and the Newton
//! matrix `H + G' (Z/S) G` is factored as a tridiagonal `L D L'` (two multiplications and one
//! division per variable). Four families, each an array of n entries: `x_i <= hi_i`,
//! `-x_i <= -lo_i`, `a_i x_i + b_i x_(i+1) <= hi_i` and `-(a_i x_i + b_i x_(i+1)) <= -lo_i`.
//! A family entry that does not exist (an infinite end, a fixed variable, a variable without a
//! row) is masked: slack 1, multiplier 0, steps 0, so it takes no part in any sum.

use std::time::Instant;

use super::{BandQp, QpError, QpReport};

/// One family of inequalities, an array of n entries (entry i on variable i or row i).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
enum Family {
    /// `x_i <= hi_i`.
    #[default]
    Upper,
    /// `-x_i <= -lo_i`.
    Lower,
    /// `a_i x_i + b_i x_(i+1) <= hi_i`.
    RowHi,
    /// `-(a_i x_i + b_i x_(i+1)) <= -lo_i`.
    RowLo,
}

/// Workspace of the tridiagonal interior-point method (reused: no allocation once sized).
#[derive(Debug, Clone, Default)]
pub(crate) struct Tridiag {
    shape: Shape,
    /// 1 for a free variable, 0 for a fixed one (lo = hi).
    free: Vec<f64>,
    /// H[i][i], H[i][i + 1] (0 for the last), g.
    hd: Vec<f64>,
    ho: Vec<f64>,
    g: Vec<f64>,
    /// Per family entry (`[f * n + i]` for the f-th family present): 1 where the inequality
    /// exists, its right-hand side h (0 where it does not), slack, multiplier and the
    /// solver's vectors.
    on: Vec<f64>,
    h: Vec<f64>,
    s: Vec<f64>,
    z: Vec<f64>,
    ds: Vec<f64>,
    dz: Vec<f64>,
    rp: Vec<f64>,
    rc: Vec<f64>,
    w: Vec<f64>,
    inv_s: Vec<f64>,
    /// 1 / z (0 where the entry is masked).
    inv_z: Vec<f64>,
    gx: Vec<f64>,
    /// Per variable: dual residual, step, right-hand side, H x, the Newton matrix (diagonal,
    /// superdiagonal), its factor (1 / pivot, multipliers) and the best iterate.
    rd: Vec<f64>,
    dx: Vec<f64>,
    rhs: Vec<f64>,
    hx: Vec<f64>,
    md: Vec<f64>,
    mo: Vec<f64>,
    inv_piv: Vec<f64>,
    mult: Vec<f64>,
    best_x: Vec<f64>,
    /// Scratch of the set-up: the four families at full size, and the rows seen.
    on4: Vec<f64>,
    h4: Vec<f64>,
    seen: Vec<bool>,
}

/// The sizes, the families present and the pair-row coefficients: what G is.
#[derive(Debug, Clone, Default)]
struct Shape {
    n: usize,
    /// The families that have at least one inequality, in this order in the family arrays.
    families: [Family; 4],
    count: usize,
    /// Pair-row coefficients of row i (0 where there is none).
    a: Vec<f64>,
    b: Vec<f64>,
}

/// The pair-row values `y_i = a_i x_i + b_i x_(i+1)` (0 for the last).
fn row_values(a: &[f64], b: &[f64], x: &[f64], y: &mut [f64]) {
    let n = x.len();
    if n == 0 {
        return;
    }
    for (((y, a), b), (x0, x1)) in y.iter_mut().zip(a).zip(b).zip(x.iter().zip(&x[1..])) {
        *y = a * x0 + b * x1;
    }
    y[n - 1] = 0.0;
}

impl Shape {
    /// out = G x (every family present, masks not applied).
    fn g_mul(&self, x: &[f64], out: &mut [f64]) {
        let n = self.n;
        for (f, block) in self.families[..self.count]
            .iter()
            .zip(out.chunks_exact_mut(n.max(1)))
        {
            match f {
                Family::Upper => block.copy_from_slice(x),
                Family::Lower => block.iter_mut().zip(x).for_each(|(o, x)| *o = -x),
                Family::RowHi => row_values(&self.a, &self.b, x, block),
                Family::RowLo => {
                    row_values(&self.a, &self.b, x, block);
                    block.iter_mut().for_each(|o| *o = -*o);
                }
            }
        }
    }

    /// out += G' v.
    fn gt_add(&self, v: &[f64], out: &mut [f64]) {
        let n = self.n;
        if n == 0 {
            return;
        }
        for (f, block) in self.families[..self.count].iter().zip(v.chunks_exact(n)) {
            let sign = match f {
                Family::Upper | Family::RowHi => 1.0,
                Family::Lower | Family::RowLo => -1.0,
            };
            match f {
                Family::Upper | Family::Lower => {
                    out.iter_mut().zip(block).for_each(|(o, v)| *o += sign * v)
                }
                Family::RowHi | Family::RowLo => {
                    for ((o, a), v) in out.iter_mut().zip(&self.a).zip(block) {
                        *o += sign * a * v;
                    }
                    for ((o, b), v) in out[1..].iter_mut().zip(&self.b).zip(block) {
                        *o += sign * b * v;
                    }
                }
            }
        }
    }
}

/// y = H x for the tridiagonal H.
fn h_mul(hd: &[f64], ho: &[f64], x: &[f64], y: &mut [f64]) {
    let n = x.len();
    if n == 0 {
        return;
    }
    for ((y, d), x) in y.iter_mut().zip(hd).zip(x) {
        *y = d * x;
    }
    for ((y, o), x1) in y.iter_mut().zip(ho).zip(&x[1..]) {
        *y += o * x1;
    }
    for ((y, o), x0) in y[1..].iter_mut().zip(ho).zip(x) {
        *y += o * x0;
    }
}

impl Tridiag {
    /// Takes `qp` (already validated, p = 1, open) into the workspace. False when it has two
    /// pair rows on the same variable (the general banded path handles that).
    pub(crate) fn setup(&mut self, qp: &BandQp) -> bool {
        let n = qp.n();
        self.shape.n = n;
        for v in [
            &mut self.free,
            &mut self.hd,
            &mut self.ho,
            &mut self.g,
            &mut self.shape.a,
            &mut self.shape.b,
            &mut self.rd,
            &mut self.dx,
            &mut self.rhs,
            &mut self.hx,
            &mut self.md,
            &mut self.mo,
            &mut self.inv_piv,
            &mut self.mult,
        ] {
            v.clear();
            v.resize(n, 0.0);
        }
        for v in [&mut self.on4, &mut self.h4] {
            v.clear();
            v.resize(4 * n, 0.0);
        }
        self.seen.clear();
        self.seen.resize(n, false);
        for i in 0..n {
            self.hd[i] = qp.band(i, 0);
            self.ho[i] = if i + 1 < n { qp.band(i, 1) } else { 0.0 };
            self.g[i] = qp.gradient()[i];
            let (lo, hi) = (qp.lower()[i], qp.upper()[i]);
            if lo == hi {
                continue;
            }
            self.free[i] = 1.0;
            if hi.is_finite() {
                self.on4[i] = 1.0;
                self.h4[i] = hi;
            }
            if lo.is_finite() {
                self.on4[n + i] = 1.0;
                self.h4[n + i] = -lo;
            }
        }
        for row in qp.rows() {
            let i = row.i;
            if i + 1 >= n || self.seen[i] {
                return false;
            }
            self.seen[i] = true;
            self.shape.a[i] = row.a;
            self.shape.b[i] = row.b;
            if row.hi.is_finite() {
                self.on4[2 * n + i] = 1.0;
                self.h4[2 * n + i] = row.hi;
            }
            if row.lo.is_finite() {
                self.on4[3 * n + i] = 1.0;
                self.h4[3 * n + i] = -row.lo;
            }
        }
        // Keep the families that have an inequality.
        self.shape.count = 0;
        self.on.clear();
        self.h.clear();
        for (f, family) in [Family::Upper, Family::Lower, Family::RowHi, Family::RowLo]
            .into_iter()
            .enumerate()
        {
            let block = f * n..(f + 1) * n;
            if self.on4[block.clone()].iter().any(|&o| o != 0.0) {
                self.shape.families[self.shape.count] = family;
                self.shape.count += 1;
                self.on.extend_from_slice(&self.on4[block.clone()]);
                self.h.extend_from_slice(&self.h4[block]);
            }
        }
        let nf = self.on.len();
        for v in [
            &mut self.s,
            &mut self.z,
            &mut self.ds,
            &mut self.dz,
            &mut self.rp,
            &mut self.rc,
            &mut self.w,
            &mut self.inv_s,
            &mut self.inv_z,
            &mut self.gx,
        ] {
            v.clear();
            v.resize(nf, 0.0);
        }
        true
    }

    /// Solves the QP taken by [`Tridiag::setup`]; the arguments are [`super::BandedIpm`]'s.
    pub(crate) fn solve(
        &mut self,
        qp: &BandQp,
        x: &mut Vec<f64>,
        tol: f64,
        max_iterations: u32,
        warm_start: bool,
        t0: Instant,
    ) -> Result<QpReport, QpError> {
        let n = self.shape.n;
        let warm = warm_start && x.len() == n && x.iter().all(|v| v.is_finite());
        if !warm {
            x.clear();
            x.resize(n, 0.0);
        }
        for i in 0..n {
            if self.free[i] == 0.0 {
                x[i] = qp.lower()[i];
            }
        }
        let m = self.on.iter().filter(|&&o| o != 0.0).count();
        let g_norm = self.g.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        let h_norm = self.h.iter().fold(0.0_f64, |a, v| a.max(v.abs()));

        if warm {
            // As the general path: clamp into the bounds, slacks at least `floor`,
            // multipliers z = mu0 / s.
            for i in 0..n {
                if self.free[i] != 0.0 {
                    x[i] = x[i].clamp(qp.lower()[i], qp.upper()[i]);
                }
            }
            let floor = 1e-2 * (1.0 + h_norm);
            let mu0 = 1e-2 * floor * (1.0 + g_norm);
            self.shape.g_mul(x, &mut self.gx);
            for k in 0..self.on.len() {
                if self.on[k] != 0.0 {
                    let sv = (self.h[k] - self.gx[k]).max(floor);
                    self.s[k] = sv;
                    self.z[k] = mu0 / sv;
                } else {
                    self.s[k] = 1.0;
                    self.z[k] = 0.0;
                }
            }
        } else {
            // CVXOPT's start: x = argmin 1/2 x'Hx + g'x + 1/2 |Gx - h|^2 over the free
            // variables (x is 0 there now), s = h - Gx and z = -s shifted into the positive
            // orthant.
            self.w.copy_from_slice(&self.on);
            self.factor()?;
            h_mul(&self.hd, &self.ho, x, &mut self.hx);
            self.shape.g_mul(x, &mut self.gx);
            for (((r, o), h), gx) in self.rp.iter_mut().zip(&self.on).zip(&self.h).zip(&self.gx) {
                *r = o * (h - gx);
            }
            for ((r, g), hx) in self.rhs.iter_mut().zip(&self.g).zip(&self.hx) {
                *r = -g - hx;
            }
            self.shape.gt_add(&self.rp, &mut self.rhs);
            for (r, f) in self.rhs.iter_mut().zip(&self.free) {
                *r *= f;
            }
            self.back_solve();
            for i in 0..n {
                if self.free[i] != 0.0 {
                    x[i] = self.rhs[i];
                }
            }
            self.shape.g_mul(x, &mut self.gx);
            let (mut min_s, mut max_s) = (f64::INFINITY, f64::NEG_INFINITY);
            for k in 0..self.on.len() {
                if self.on[k] != 0.0 {
                    let sv = self.h[k] - self.gx[k];
                    self.s[k] = sv;
                    min_s = min_s.min(sv);
                    max_s = max_s.max(sv);
                }
            }
            for k in 0..self.on.len() {
                if self.on[k] != 0.0 {
                    let sv = self.s[k];
                    self.s[k] = if min_s > 0.0 { sv } else { sv + 1.0 - min_s };
                    self.z[k] = if max_s < 0.0 { -sv } else { 1.0 + max_s - sv };
                } else {
                    self.s[k] = 1.0;
                    self.z[k] = 0.0;
                }
            }
        }

        let mut best_metric = f64::INFINITY;
        for iteration in 1..=max_iterations {
            // Residuals.
            h_mul(&self.hd, &self.ho, x, &mut self.hx);
            let mut obj = 0.0;
            for (((rd, hx), g), x) in self.rd.iter_mut().zip(&self.hx).zip(&self.g).zip(&*x) {
                obj += x * (0.5 * hx + g);
                *rd = hx + g;
            }
            self.shape.gt_add(&self.z, &mut self.rd);
            let mut rd_norm = 0.0_f64;
            for (rd, f) in self.rd.iter_mut().zip(&self.free) {
                *rd *= f;
                rd_norm = rd_norm.max(rd.abs());
            }
            self.shape.g_mul(x, &mut self.gx);
            let mut gap = 0.0;
            let mut rp_norm = 0.0_f64;
            for ((((rp, o), gx), s), (h, z)) in self
                .rp
                .iter_mut()
                .zip(&self.on)
                .zip(&self.gx)
                .zip(&self.s)
                .zip(self.h.iter().zip(&self.z))
            {
                let r = o * (gx + s - h);
                *rp = r;
                rp_norm = rp_norm.max(r.abs());
                gap += s * z;
            }
            let metric = (rp_norm / (1.0 + h_norm))
                .max(rd_norm / (1.0 + g_norm))
                .max(gap / (1.0 + obj.abs()));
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
            // The same stall rule as the general path (see there).
            let stalled = best_metric <= 1e-8
                && (iteration == max_iterations || metric > 100.0 * best_metric);
            if stalled {
                x.copy_from_slice(&self.best_x);
            }
            if metric <= tol || stalled {
                if m > 0 {
                    self.polish(x);
                }
                return Ok(QpReport {
                    iterations: iteration - 1,
                    seconds: t0.elapsed().as_secs_f64(),
                });
            }
            if m == 0 {
                // Unconstrained (or all fixed): one Newton step solves it.
                self.w.iter_mut().for_each(|w| *w = 0.0);
                self.factor()?;
                for (r, rd) in self.rhs.iter_mut().zip(&self.rd) {
                    *r = -rd;
                }
                self.back_solve();
                for (x, r) in x.iter_mut().zip(&self.rhs) {
                    *x += r;
                }
                continue;
            }
            let mu = gap / m as f64;
            for ((((inv_s, inv_z), w), s), z) in self
                .inv_s
                .iter_mut()
                .zip(self.inv_z.iter_mut())
                .zip(self.w.iter_mut())
                .zip(&self.s)
                .zip(&self.z)
            {
                let inv = 1.0 / s;
                *inv_s = inv;
                *w = z * inv;
                *inv_z = if *z > 0.0 { 1.0 / z } else { 0.0 };
            }
            self.factor()?;

            // Predictor (affine scaling): r_c = s z.
            for ((rc, s), z) in self.rc.iter_mut().zip(&self.s).zip(&self.z) {
                *rc = s * z;
            }
            self.newton_step();
            let a_aff = self.max_step();
            let mut mu_aff = 0.0;
            for (((s, ds), z), dz) in self.s.iter().zip(&self.ds).zip(&self.z).zip(&self.dz) {
                mu_aff += (s + a_aff * ds) * (z + a_aff * dz);
            }
            mu_aff /= m as f64;
            let sigma = (mu_aff / mu).clamp(0.0, 1.0).powi(3);

            // Corrector: r_c = s z + ds_aff dz_aff - sigma mu (masked entries stay at 0).
            let target = sigma * mu;
            for ((((rc, o), s), z), (ds, dz)) in self
                .rc
                .iter_mut()
                .zip(&self.on)
                .zip(&self.s)
                .zip(&self.z)
                .zip(self.ds.iter().zip(&self.dz))
            {
                *rc = o * (s * z + ds * dz - target);
            }
            self.newton_step();
            let step = (0.99 * self.max_step()).min(1.0);
            for (x, dx) in x.iter_mut().zip(&self.dx) {
                *x += step * dx;
            }
            for (s, ds) in self.s.iter_mut().zip(&self.ds) {
                *s += step * ds;
            }
            for (z, dz) in self.z.iter_mut().zip(&self.dz) {
                *z += step * dz;
            }
        }
        Err(QpError::NotSolved {
            iterations: max_iterations,
            status: "iteration limit",
        })
    }

    /// dx, ds, dz for the current r_d, r_p, r_c (the factorisation is in place).
    fn newton_step(&mut self) {
        // t = S^-1 (r_c - Z r_p), kept in ds for the moment.
        for ((((t, rc), z), rp), inv_s) in self
            .ds
            .iter_mut()
            .zip(&self.rc)
            .zip(&self.z)
            .zip(&self.rp)
            .zip(&self.inv_s)
        {
            *t = (rc - z * rp) * inv_s;
        }
        for (r, rd) in self.rhs.iter_mut().zip(&self.rd) {
            *r = -rd;
        }
        self.shape.gt_add(&self.ds, &mut self.rhs);
        for (r, f) in self.rhs.iter_mut().zip(&self.free) {
            *r *= f;
        }
        self.back_solve();
        self.dx.copy_from_slice(&self.rhs);
        self.shape.g_mul(&self.dx, &mut self.gx);
        for (((((ds, dz), rp), o), gx), ((rc, z), inv_s)) in self
            .ds
            .iter_mut()
            .zip(self.dz.iter_mut())
            .zip(&self.rp)
            .zip(&self.on)
            .zip(&self.gx)
            .zip(self.rc.iter().zip(&self.z).zip(&self.inv_s))
        {
            let d = -rp - o * gx;
            *ds = d;
            *dz = -(rc + z * d) * inv_s;
        }
    }

    /// Largest step in (0, 1] keeping s and z non-negative: 1 / max(1, -ds/s, -dz/z), with
    /// the reciprocals of s and z computed once per iteration.
    fn max_step(&self) -> f64 {
        let mut r = 1.0_f64;
        for (((ds, inv_s), dz), inv_z) in self
            .ds
            .iter()
            .zip(&self.inv_s)
            .zip(&self.dz)
            .zip(&self.inv_z)
        {
            let a = -ds * inv_s;
            let b = -dz * inv_z;
            r = if a > r { a } else { r };
            r = if b > r { b } else { r };
        }
        1.0 / r
    }

    /// Forms `H + G' W G` (identity rows for fixed variables) and factors it: L D L', with
    /// the general path's safeguard on vanishing pivots.
    fn factor(&mut self) -> Result<(), QpError> {
        let n = self.shape.n;
        self.md.copy_from_slice(&self.hd);
        self.mo.copy_from_slice(&self.ho);
        if n == 0 {
            return Ok(());
        }
        for (family, w) in self.shape.families[..self.shape.count]
            .iter()
            .zip(self.w.chunks_exact(n))
        {
            match family {
                Family::Upper | Family::Lower => {
                    self.md.iter_mut().zip(w).for_each(|(m, w)| *m += w);
                }
                Family::RowHi | Family::RowLo => {
                    let (a, b) = (&self.shape.a, &self.shape.b);
                    for ((((md, mo), a), b), w) in self
                        .md
                        .iter_mut()
                        .zip(self.mo.iter_mut())
                        .zip(a)
                        .zip(b)
                        .zip(w)
                    {
                        *md += a * a * w;
                        *mo += a * b * w;
                    }
                    for ((md, b), w) in self.md[1..].iter_mut().zip(b).zip(w) {
                        *md += b * b * w;
                    }
                }
            }
        }
        for i in 0..n {
            if self.free[i] == 0.0 {
                self.md[i] = 1.0;
                self.mo[i] = 0.0;
                if i > 0 {
                    self.mo[i - 1] = 0.0;
                }
            }
        }
        let mut carry = 0.0;
        for (index, ((&diag, &mo), (inv_piv, mult))) in self
            .md
            .iter()
            .zip(&self.mo)
            .zip(self.inv_piv.iter_mut().zip(self.mult.iter_mut()))
            .enumerate()
        {
            let piv = diag - carry;
            if !(diag > 0.0 && piv.is_finite()) {
                return Err(QpError::NotPositiveDefinite { index });
            }
            // Pivots that cancel to rounding level (huge z/s on a pair row) are replaced by
            // 1e-14 of the diagonal entry, as in the general banded Cholesky.
            let piv = if piv > 1e-14 * diag {
                piv
            } else {
                1e-14 * diag
            };
            let inv = 1.0 / piv;
            *inv_piv = inv;
            *mult = mo * inv;
            carry = *mult * mo;
        }
        Ok(())
    }

    /// Solves L D L' y = rhs in place.
    fn back_solve(&mut self) {
        let n = self.shape.n;
        if n == 0 {
            return;
        }
        let mut prev = self.rhs[0];
        for (r, m) in self.rhs[1..].iter_mut().zip(&self.mult) {
            *r -= m * prev;
            prev = *r;
        }
        for (r, p) in self.rhs.iter_mut().zip(&self.inv_piv) {
            *r *= p;
        }
        let mut next = self.rhs[n - 1];
        for (r, m) in self.rhs[..n - 1].iter_mut().zip(&self.mult).rev() {
            *r -= m * next;
            next = *r;
        }
    }

    /// 1/2 x'Hx + g'x.
    fn objective(&mut self, x: &[f64]) -> f64 {
        h_mul(&self.hd, &self.ho, x, &mut self.hx);
        x.iter()
            .zip(&self.hx)
            .zip(&self.g)
            .map(|((xi, hxi), gi)| xi * (0.5 * hxi + gi))
            .sum()
    }

    /// Polishing on the guessed active set, as [`super::BandedIpm`] does (see there).
    fn polish(&mut self, x: &mut [f64]) {
        let nf = self.on.len();
        let dmax = self.hd.iter().fold(1e-12_f64, |a, v| a.max(v.abs()));
        let rho = 1e6 * dmax;
        // rc holds the active mask, ds the multipliers y of the active rows.
        for k in 0..nf {
            let active = self.on[k] != 0.0 && self.z[k] > self.s[k];
            self.rc[k] = if active { 1.0 } else { 0.0 };
            self.w[k] = if active { rho } else { 0.0 };
            self.ds[k] = if active { self.z[k] } else { 0.0 };
        }
        if self.factor().is_err() {
            return;
        }
        self.dx.copy_from_slice(x);
        for _ in 0..6 {
            // r = -(H x + g + G_A'(y + rho (G_A x - h_A))).
            h_mul(&self.hd, &self.ho, &self.dx, &mut self.hx);
            for ((r, hx), g) in self.rhs.iter_mut().zip(&self.hx).zip(&self.g) {
                *r = -(hx + g);
            }
            self.shape.g_mul(&self.dx, &mut self.gx);
            for k in 0..nf {
                self.dz[k] = -self.rc[k] * (self.ds[k] + rho * (self.gx[k] - self.h[k]));
            }
            self.shape.gt_add(&self.dz, &mut self.rhs);
            for (r, f) in self.rhs.iter_mut().zip(&self.free) {
                *r *= f;
            }
            self.back_solve();
            for (d, r) in self.dx.iter_mut().zip(&self.rhs) {
                *d += r;
            }
            self.shape.g_mul(&self.dx, &mut self.gx);
            for k in 0..nf {
                self.ds[k] += self.rc[k] * rho * (self.gx[k] - self.h[k]);
            }
        }
        // Accept only a feasible, dual-feasible, no-worse point (gx is G dx now).
        let scale = 1.0 + self.h.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        for k in 0..nf {
            if self.on[k] == 0.0 {
                continue;
            }
            let r = self.gx[k] - self.h[k];
            if r > 1e-9 * scale || (self.rc[k] != 0.0 && self.ds[k] < -1e-9 * (1.0 + self.z[k])) {
                return;
            }
        }
        let before = self.objective(x);
        let trial = std::mem::take(&mut self.dx);
        let after = self.objective(&trial);
        if after <= before + 1e-12 * (1.0 + before.abs()) {
            x.copy_from_slice(&trial);
        }
        self.dx = trial;
    }
}
