//! The general rows `lo <= g = C x + D u <= hi` of one stage in the interior-point method,
//! hard or soft, and their elimination from the Newton system (see [`super::RiccatiIpm`]).
//!
//! Each bounded side of row `i` is an inequality `c >= 0` with
//!
//! ```text
//! lower side:  c = g + s - lo,     upper side:  c = hi - g + s      (s = 0 on a hard row)
//! ```
//!
//! a slack `t` (`c - t = 0`, the primal residual `r_p = c - t` is not kept at 0: the start
//! need not satisfy the row) and a multiplier `lambda`; a soft side has its own slack
//! `s >= 0` with multiplier `lambda_s` and cost `z1 s + 1/2 z2 s^2`. With `sg = +1` (lower)
//! or `-1` (upper) and `dgs = sg dg`, the linearised conditions
//!
//! ```text
//! dt = dgs + ds + r_p,   lambda dt + t dlambda = -r_c,   lambda_s ds + s dlambda_s = -r_cs,
//! z2 ds - dlambda - dlambda_s = -r_s      (r_s = z2 s + z1 - lambda - lambda_s)
//! ```
//!
//! give, with `d = lambda / t`, `d_s = lambda_s / s`, `K = z2 + d + d_s`,
//! `rho = (r_c + lambda r_p) / t` and `rho_s = r_cs / s`:
//!
//! ```text
//! ds = -(r_s + rho + rho_s + d dgs) / K,   dlambda = -d_eff dgs - rho_eff,
//! d_eff = d (z2 + d_s) / K,                 rho_eff = rho - d (r_s + rho + rho_s) / K
//! ```
//!
//! (a hard side: `ds = 0`, `d_eff = d`, `rho_eff = rho`). The row adds `C' W C`, `D' W C`
//! and `D' W D` to the stage's Hessian blocks, `W = d_eff(lower) + d_eff(upper)`, and
//! `C' e`, `D' e` to the right-hand side, `e = rho_eff(lower) - rho_eff(upper)`. A soft
//! side whose slack is large (`d_s`, `z2` small) has `d_eff` near 0: the row stops pulling,
//! the L1 penalty is paid instead.

// Index loops mirror the component-wise equations.
#![allow(clippy::needless_range_loop)]

use super::problem::is_soft;

/// One side of the general rows of a stage.
#[derive(Clone, Copy, Debug)]
pub(super) struct RowSide<const NG: usize> {
    bound: [f64; NG],
    /// 1: this side is bounded.
    mask: [f64; NG],
    /// 1: bounded and soft.
    soft: [f64; NG],
    z1: [f64; NG],
    z2: [f64; NG],
    t: [f64; NG],
    lam: [f64; NG],
    /// The soft slack (1 where not soft, and masked out).
    pub(super) s: [f64; NG],
    lam_s: [f64; NG],
    rp: [f64; NG],
    rs: [f64; NG],
    dt: [f64; NG],
    dlam: [f64; NG],
    ds: [f64; NG],
    dlam_s: [f64; NG],
    dt_aff: [f64; NG],
    dlam_aff: [f64; NG],
    ds_aff: [f64; NG],
    dlam_s_aff: [f64; NG],
}

impl<const NG: usize> Default for RowSide<NG> {
    fn default() -> Self {
        Self {
            bound: [0.0; NG],
            mask: [0.0; NG],
            soft: [0.0; NG],
            z1: [0.0; NG],
            z2: [0.0; NG],
            t: [1.0; NG],
            lam: [0.0; NG],
            s: [1.0; NG],
            lam_s: [0.0; NG],
            rp: [0.0; NG],
            rs: [0.0; NG],
            dt: [0.0; NG],
            dlam: [0.0; NG],
            ds: [0.0; NG],
            dlam_s: [0.0; NG],
            dt_aff: [0.0; NG],
            dlam_aff: [0.0; NG],
            ds_aff: [0.0; NG],
            dlam_s_aff: [0.0; NG],
        }
    }
}

/// The terms of one bounded side `i` for the affine (`None`) or corrector right-hand side:
/// `(d, rho, rho_s, K)`; `K` is infinite for a hard side.
#[inline(always)]
fn side_terms<const NG: usize>(
    sd: &RowSide<NG>,
    i: usize,
    corrector: Option<f64>,
) -> (f64, f64, f64, f64) {
    let (t, l) = (sd.t[i], sd.lam[i]);
    let rc = match corrector {
        None => t * l,
        Some(sigma_mu) => t * l + sd.dt_aff[i] * sd.dlam_aff[i] - sigma_mu,
    };
    let d = l / t;
    let rho = (rc + l * sd.rp[i]) / t;
    if sd.soft[i] == 0.0 {
        return (d, rho, 0.0, f64::INFINITY);
    }
    let (s, ls) = (sd.s[i], sd.lam_s[i]);
    let rcs = match corrector {
        None => s * ls,
        Some(sigma_mu) => s * ls + sd.ds_aff[i] * sd.dlam_s_aff[i] - sigma_mu,
    };
    (d, rho, rcs / s, sd.z2[i] + d + ls / s)
}

impl<const NG: usize> RowSide<NG> {
    /// Sets side `i` for the bound `b` (infinite: unbounded) at the start value `c0` of its
    /// `c` without the soft slack (`g - lo` or `hi - g`); returns the inequalities it adds.
    #[allow(clippy::too_many_arguments)]
    fn init(
        &mut self,
        i: usize,
        b: f64,
        c0: f64,
        l1: f64,
        l2: f64,
        margin: f64,
        mu0: f64,
    ) -> usize {
        if !b.is_finite() {
            self.bound[i] = 0.0;
            self.mask[i] = 0.0;
            self.soft[i] = 0.0;
            self.t[i] = 1.0;
            self.lam[i] = 0.0;
            self.s[i] = 1.0;
            self.lam_s[i] = 0.0;
            return 0;
        }
        self.bound[i] = b;
        self.mask[i] = 1.0;
        self.z1[i] = l1;
        self.z2[i] = l2;
        if is_soft(l1, l2) {
            // The soft slack takes up what the start violates: c = c0 + s = t >= margin.
            // Where the start holds the row, it starts small, at mu0 over its price: with
            // lambda_s near that price (r_s = 0 below), s lambda_s is then mu0 as every other
            // pair's, where a slack at `margin` would start the complementarity 1e4 times
            // higher and cost the IPM several iterations to bring down.
            let s_holds = (mu0 / (l1 + l2 * margin).max(mu0 / margin)).clamp(1e-9, margin);
            let s = if c0 >= margin {
                s_holds
            } else {
                margin - c0 + s_holds
            };
            self.soft[i] = 1.0;
            self.s[i] = s;
            self.t[i] = c0 + s;
            self.lam[i] = mu0 / self.t[i];
            // Dual feasible in s from the start (r_s = 0): with an L1 weight far above
            // mu0 / s, a start at mu0 / s has the IPM chase a huge r_s first and diverge.
            self.lam_s[i] = (mu0 / s).max(l1 + l2 * s - self.lam[i]);
            2
        } else {
            self.soft[i] = 0.0;
            self.s[i] = 1.0;
            self.lam_s[i] = 0.0;
            self.t[i] = c0.max(margin);
            self.lam[i] = mu0 / self.t[i];
            1
        }
    }

    /// Residuals at `c0` (`g - lo` or `hi - g`): `max |r_p|`, `max |r_s|`, `sum t lambda + s
    /// lambda_s`.
    fn residuals(&mut self, i: usize, c0: f64) -> (f64, f64, f64) {
        if self.mask[i] == 0.0 {
            self.rp[i] = 0.0;
            self.rs[i] = 0.0;
            return (0.0, 0.0, 0.0);
        }
        let soft = self.soft[i];
        self.rp[i] = c0 + soft * self.s[i] - self.t[i];
        self.rs[i] = soft * (self.z2[i] * self.s[i] + self.z1[i] - self.lam[i] - self.lam_s[i]);
        let comp = self.t[i] * self.lam[i] + soft * self.s[i] * self.lam_s[i];
        (self.rp[i].abs(), self.rs[i].abs(), comp)
    }

    /// `(d_eff, rho_eff)` of side `i` (0 where unbounded).
    #[inline(always)]
    fn eliminated(&self, i: usize, corrector: Option<f64>) -> (f64, f64) {
        if self.mask[i] == 0.0 {
            return (0.0, 0.0);
        }
        let (d, rho, rho_s, k) = side_terms(self, i, corrector);
        if self.soft[i] == 0.0 {
            (d, rho)
        } else {
            let ds_ = k - self.z2[i] - d;
            (
                d * (self.z2[i] + ds_) / k,
                rho - d * (self.rs[i] + rho + rho_s) / k,
            )
        }
    }

    /// The step of side `i` for the row step `dgs = sg dg`; returns the largest step length
    /// it allows.
    fn step(&mut self, i: usize, dgs: f64, corrector: Option<f64>) -> f64 {
        if self.mask[i] == 0.0 {
            return f64::INFINITY;
        }
        let (d, rho, rho_s, k) = side_terms(self, i, corrector);
        let soft = self.soft[i] != 0.0;
        let ds = if soft {
            -(self.rs[i] + rho + rho_s + d * dgs) / k
        } else {
            0.0
        };
        let dt = dgs + ds + self.rp[i];
        let dlam = -rho - d * (dgs + ds);
        let dlam_s = if soft {
            let (s, ls) = (self.s[i], self.lam_s[i]);
            let rcs = rho_s * s;
            -(rcs + ls * ds) / s
        } else {
            0.0
        };
        self.dt[i] = dt;
        self.dlam[i] = dlam;
        self.ds[i] = ds;
        self.dlam_s[i] = dlam_s;
        if corrector.is_none() {
            self.dt_aff[i] = dt;
            self.dlam_aff[i] = dlam;
            self.ds_aff[i] = ds;
            self.dlam_s_aff[i] = dlam_s;
        }
        let mut alpha = f64::INFINITY;
        let mut limit = |v: f64, dv: f64| {
            if dv < 0.0 {
                alpha = alpha.min(-v / dv);
            }
        };
        limit(self.t[i], dt);
        limit(self.lam[i], dlam);
        if soft {
            limit(self.s[i], ds);
            limit(self.lam_s[i], dlam_s);
        }
        alpha
    }

    /// `(t + a dt)(lambda + a dlambda) + (s + a ds)(lambda_s + a dlambda_s)` of the affine
    /// step of side `i`.
    fn affine_comp(&self, i: usize, a: f64) -> f64 {
        if self.mask[i] == 0.0 {
            return 0.0;
        }
        (self.t[i] + a * self.dt_aff[i]) * (self.lam[i] + a * self.dlam_aff[i])
            + self.soft[i]
                * (self.s[i] + a * self.ds_aff[i])
                * (self.lam_s[i] + a * self.dlam_s_aff[i])
    }

    fn take_step(&mut self, i: usize, a: f64) {
        if self.mask[i] == 0.0 {
            return;
        }
        self.t[i] += a * self.dt[i];
        self.lam[i] += a * self.dlam[i];
        if self.soft[i] != 0.0 {
            self.s[i] += a * self.ds[i];
            self.lam_s[i] += a * self.dlam_s[i];
        }
    }
}

/// The general rows of one stage: both sides, and the eliminated weights `W`.
#[derive(Clone, Copy, Debug)]
pub(super) struct Rows<const NG: usize> {
    pub(super) lo: RowSide<NG>,
    pub(super) hi: RowSide<NG>,
    /// `W = d_eff(lower) + d_eff(upper)` of the last [`Rows::weights`].
    pub(super) w: [f64; NG],
}

impl<const NG: usize> Default for Rows<NG> {
    fn default() -> Self {
        Self {
            lo: RowSide::default(),
            hi: RowSide::default(),
            w: [0.0; NG],
        }
    }
}

impl<const NG: usize> Rows<NG> {
    /// Sets the rows for the bounds and penalties at the start value `g`. `None` if a bound
    /// pair is NaN or not ordered, or a penalty is negative or not finite.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn init(
        &mut self,
        lo: &[f64; NG],
        hi: &[f64; NG],
        l1: &[f64; NG],
        l2: &[f64; NG],
        g: &[f64; NG],
        margin: f64,
        mu0: f64,
    ) -> Option<usize> {
        let mut count = 0;
        for i in 0..NG {
            let (l, h) = (lo[i], hi[i]);
            let pen_ok = |p: f64| p.is_finite() && p >= 0.0;
            if l.is_nan() || h.is_nan() || l > h || !pen_ok(l1[i]) || !pen_ok(l2[i]) {
                return None;
            }
            count += self.lo.init(i, l, g[i] - l, l1[i], l2[i], margin, mu0);
            count += self.hi.init(i, h, h - g[i], l1[i], l2[i], margin, mu0);
        }
        self.w = [0.0; NG];
        Some(count)
    }

    /// Residuals at `g`: `max |r_p|`, `max |r_s|`, complementarity sum.
    pub(super) fn residuals(&mut self, g: &[f64; NG]) -> (f64, f64, f64) {
        let (mut rp, mut rs, mut comp) = (0.0f64, 0.0f64, 0.0);
        for i in 0..NG {
            let (p, s, c) = self.lo.residuals(i, g[i] - self.lo.bound[i]);
            let (p2, s2, c2) = self.hi.residuals(i, self.hi.bound[i] - g[i]);
            rp = rp.max(p).max(p2);
            rs = rs.max(s).max(s2);
            comp += c + c2;
        }
        (rp, rs, comp)
    }

    /// `lambda(lower) - lambda(upper)` per row: the rows' part of the stationarity residual
    /// is `-C'` (and `-D'`) times it.
    #[inline(always)]
    pub(super) fn net_multiplier(&self) -> [f64; NG] {
        let mut m = [0.0; NG];
        for i in 0..NG {
            m[i] = self.lo.mask[i] * self.lo.lam[i] - self.hi.mask[i] * self.hi.lam[i];
        }
        m
    }

    /// Sets `W` at the current iterate; returns its largest entry.
    pub(super) fn weights(&mut self) -> f64 {
        let mut wmax = 0.0f64;
        for i in 0..NG {
            let w = self.lo.eliminated(i, None).0 + self.hi.eliminated(i, None).0;
            self.w[i] = w;
            wmax = wmax.max(w);
        }
        wmax
    }

    /// The right-hand side `e = rho_eff(lower) - rho_eff(upper)`.
    #[inline(always)]
    pub(super) fn rhs(&self, corrector: Option<f64>) -> [f64; NG] {
        let mut e = [0.0; NG];
        for i in 0..NG {
            e[i] = self.lo.eliminated(i, corrector).1 - self.hi.eliminated(i, corrector).1;
        }
        e
    }

    /// The steps of every side for the row step `dg`; returns the largest step length.
    pub(super) fn step(&mut self, dg: &[f64; NG], corrector: Option<f64>) -> f64 {
        let mut alpha = f64::INFINITY;
        for i in 0..NG {
            alpha = alpha.min(self.lo.step(i, dg[i], corrector));
            alpha = alpha.min(self.hi.step(i, -dg[i], corrector));
        }
        alpha
    }

    /// The complementarity after the affine step of length `a`.
    pub(super) fn affine_comp(&self, a: f64) -> f64 {
        let mut s = 0.0;
        for i in 0..NG {
            s += self.lo.affine_comp(i, a) + self.hi.affine_comp(i, a);
        }
        s
    }

    /// Moves every side by `a` times its last step.
    pub(super) fn take_step(&mut self, a: f64) {
        for i in 0..NG {
            self.lo.take_step(i, a);
            self.hi.take_step(i, a);
        }
    }

    /// The soft slacks of both sides (0 where hard or unbounded).
    pub(super) fn soft_slacks(&self) -> ([f64; NG], [f64; NG]) {
        let mut lo = [0.0; NG];
        let mut hi = [0.0; NG];
        for i in 0..NG {
            lo[i] = self.lo.soft[i] * self.lo.s[i];
            hi[i] = self.hi.soft[i] * self.hi.s[i];
        }
        (lo, hi)
    }
}
