//! A primal-dual interior-point method for [`LqProblem`]s whose Newton systems are solved by a
//! Riccati recursion, as HPIPM does: the box constraints only add diagonal terms to `Q` and
//! `R`, so every Newton step is the solution of an unconstrained LQ problem, found in
//! `O(N (NX + NU)^3)` operations instead of the `O((N (NX + NU))^3)` of a dense factorisation.
//!
//! # Method
//!
//! Each bound `l <= v` (and `v <= h`) gets a slack `t = v - l >= 0` (`t' = h - v`) and a
//! multiplier `lambda >= 0`. Mehrotra's predictor-corrector: an affine step (centring 0)
//! gives the centring `sigma = (mu_aff / mu)^3`, then a corrected step with the second-order
//! term `dt_aff dlambda_aff` reuses the same factorisation. Eliminating the slacks and
//! multipliers leaves, per stage, the LQ problem with the diagonal Hessians
//! `Q~ = Q + diag(lambda / t + lambda' / t')` (likewise `R~`), solved by a Riccati recursion
//! and a backward and a forward pass for the step.
//!
//! # General and soft rows
//!
//! A stage's general rows `lo <= C x + D u <= hi` (HPIPM's "general constraints") are
//! eliminated the same way (the `rows` module has the algebra): each adds `C' W C` to `Q~`,
//! the cross term `S = D' W C` and `D' W D` to `R~`, with `W` the rows' eliminated barrier
//! weights. The classical recursion takes `H_ux = S + B' P A`; the square-root one stacks the
//! rows `sqrt(W) [D C]` under `U_(k+1) [B A]` (so the Householder QR has `NX + NG` dense
//! rows). The recursion stays `O(N (NX + NU)^3)`. A soft row's slacks are eliminated too
//! (their Newton equations are scalar), so the Riccati structure is untouched. Unlike the
//! boxes, a row need not hold at the start: its primal residual is part of the Newton
//! system and of the equality residual.
//!
//! # Two factorisations
//!
//! The classical recursion (`factor_classical`),
//!
//! ```text
//! H_uu = R~ + B' P B = R_uu' R_uu (Cholesky),  R_ux = R_uu'^-1 B' P A,
//! P_k  = Q~ + A' P A - R_ux' R_ux                                   (P = P_(k+1)),
//! ```
//!
//! is used while every barrier term `lambda / t` is at most
//! [`QpSettings::classical_below`] (1e8). Its subtraction loses about
//! `eps * max(lambda / t)` absolutely once a bound is nearly active: the barrier term of a
//! state that an input sets directly (the actuator states) cancels against itself, which at
//! tight tolerances makes `P` indefinite. Above the threshold the square-root recursion
//! (`factor_square_root`) keeps `P_k = U_k' U_k`, `U_k` upper triangular, and obtains each
//! step from one Householder QR of
//!
//! ```text
//! [ diag(sqrt(R~))          0       ]        [ R_uu  R_ux ]
//! [ U_(k+1) B         U_(k+1) A     ]  = Q   [ 0     U_k  ]
//! [ 0               diag(sqrt(Q~))  ]        [ 0     0    ]
//! ```
//!
//! whose Gram matrix is `[R~ 0; 0 Q~] + [B A]' P_(k+1) [B A]`: the same `R_uu`, `R_ux`, and
//! `P_k`, with errors of `eps` times the square roots. The diagonal blocks make each
//! reflection touch only its own diagonal row and the `NX` rows of `U [B A]`. It costs about
//! 1.3 times the classical step (its square roots and divisions are sequential). The NMPC's
//! QPs (tolerance 1e-6) stay on the classical path; the comparison with Clarabel at 1e-13
//! needs the square-root one.
//!
//! The start is the origin projected into the boxes, so the slacks are consistent with the
//! primal variables from the first iteration on (`t = v - l` holds throughout). The
//! stationarity and dynamics residuals are computed afresh each iteration (with the
//! multipliers of the dynamics, `pi_k = P_(k+1) x_(k+1) + p_(k+1)` of the Newton system).
//! The centring target never goes below a tenth of the complementarity tolerance: a smaller
//! `mu` gains nothing and makes `lambda / t` so large that the multiplier steps lose
//! accuracy and the stationarity residual stalls.
//!
//! Everything is stored per stage in fixed-size arrays allocated by [`RiccatiIpm::new`];
//! [`RiccatiIpm::solve`] allocates nothing.

// Index loops mirror the equations (component-wise barrier terms, triangular solves).
#![allow(clippy::needless_range_loop)]

use nalgebra::SVector;

use super::problem::LqProblem;
use super::rows::Rows;

/// Settings of [`RiccatiIpm`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QpSettings {
    /// Iteration limit; reaching it is [`QpStatus::MaxIterations`].
    pub max_iterations: u32,
    /// Convergence: largest stationarity residual (gradient of the Lagrangian), relative to
    /// `1 + max |q|, |r|` (the linear cost terms).
    pub tol_stationarity: f64,
    /// Convergence: largest dynamics residual, relative to `1 + max |c|, |x0|`.
    pub tol_equality: f64,
    /// Convergence: mean complementarity `mu = sum(t lambda) / m`.
    pub tol_complementarity: f64,
    /// Initial complementarity: the multipliers start at `mu0 / t`.
    pub mu0: f64,
    /// Smallest initial slack: the start is the origin projected this far inside each box.
    pub init_margin: f64,
    /// Fraction of the step to the boundary taken (`tau` < 1).
    pub step_fraction: f64,
    /// The classical Riccati recursion is used while every barrier term `lambda / t` is at
    /// most this, the square-root one above it (0: always square-root; infinity: never).
    /// The classical one costs about half, and loses about `eps * max(lambda / t)`.
    pub classical_below: f64,
}

impl Default for QpSettings {
    /// 50 iterations, tolerances 1e-8, `mu0` 1, margin 0.1, fraction 0.995, classical
    /// recursion up to barrier terms of 1e8.
    fn default() -> Self {
        Self {
            max_iterations: 50,
            tol_stationarity: 1e-8,
            tol_equality: 1e-8,
            tol_complementarity: 1e-8,
            mu0: 1.0,
            init_margin: 0.1,
            step_fraction: 0.995,
            classical_below: 1e8,
        }
    }
}

/// How a QP solve ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QpStatus {
    /// Converged to the tolerances.
    Solved,
    /// Hit [`QpSettings::max_iterations`] (the iterate is returned but not trusted).
    MaxIterations,
    /// A NaN or infinity appeared in the data or the iterates.
    NonFinite,
    /// A Riccati step met a singular `H_uu` (`R` not positive, or a negative weight).
    NotPositiveDefinite,
    /// The problem does not fit the solver (another horizon) or a bound pair is not ordered
    /// (`lo < hi` is required; either may be infinite).
    IllFormed,
}

/// The result of [`RiccatiIpm::solve`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QpOutcome {
    /// How it ended.
    pub status: QpStatus,
    /// Interior-point iterations (Riccati factorisations).
    pub iterations: u32,
    /// Of those, the iterations that used the square-root factorisation.
    pub square_root_iterations: u32,
    /// Final mean complementarity.
    pub mu: f64,
    /// Final largest stationarity or dynamics residual (relative, as the tolerances).
    pub residual: f64,
}

/// One side of the boxes of a vector of `N` components: bound, mask (1 bounded, 0 not),
/// slack and multiplier. Unbounded components keep `t = 1`, `lambda = 0` and are masked out
/// of every sum, so the loops need no branches.
#[derive(Clone, Copy, Debug)]
struct Side<const N: usize> {
    bound: [f64; N],
    mask: [f64; N],
    t: [f64; N],
    lam: [f64; N],
}

impl<const N: usize> Default for Side<N> {
    fn default() -> Self {
        Self {
            bound: [0.0; N],
            mask: [0.0; N],
            t: [1.0; N],
            lam: [0.0; N],
        }
    }
}

/// Per-stage workspace: stage `k` holds `x_k`, `u_k`, their bounds and general rows, and the
/// factorisation of step `k` (`U_k` is that of `P_k`).
#[derive(Clone, Debug)]
struct Stage<const NX: usize, const NU: usize, const NG: usize> {
    x: [f64; NX],
    u: [f64; NU],
    dx: [f64; NX],
    du: [f64; NU],
    dx_aff: [f64; NX],
    du_aff: [f64; NU],
    /// Multiplier of the dynamics of step k and its step.
    pi: [f64; NX],
    dpi: [f64; NX],
    x_lo: Side<NX>,
    x_hi: Side<NX>,
    u_lo: Side<NU>,
    u_hi: Side<NU>,
    /// Residuals: stationarity of x_k and u_k, dynamics of step k.
    rdx: [f64; NX],
    rdu: [f64; NU],
    rdyn: [f64; NX],
    /// `P_k = U' U`, `U` upper triangular, by columns (square-root factorisation).
    uf: [[f64; NX]; NX],
    /// `P_k` itself, by columns (classical factorisation).
    p: [[f64; NX]; NX],
    /// `R_uu` (upper triangular) and `R_ux` of step k, by columns.
    ruu: [[f64; NU]; NU],
    rux: [[f64; NU]; NX],
    /// Affine parts of the Newton solve: `p_k` and `y_k = R_uu'^-1 h_k`.
    p_lin: [f64; NX],
    y: [f64; NU],
    /// The general rows of this stage (of `x_N` for the terminal one).
    rows: Rows<NG>,
}

impl<const NX: usize, const NU: usize, const NG: usize> Default for Stage<NX, NU, NG> {
    fn default() -> Self {
        Self {
            x: [0.0; NX],
            u: [0.0; NU],
            dx: [0.0; NX],
            du: [0.0; NU],
            dx_aff: [0.0; NX],
            du_aff: [0.0; NU],
            pi: [0.0; NX],
            dpi: [0.0; NX],
            x_lo: Side::default(),
            x_hi: Side::default(),
            u_lo: Side::default(),
            u_hi: Side::default(),
            rdx: [0.0; NX],
            rdu: [0.0; NU],
            rdyn: [0.0; NX],
            uf: [[0.0; NX]; NX],
            p: [[0.0; NX]; NX],
            ruu: [[0.0; NU]; NU],
            rux: [[0.0; NU]; NX],
            p_lin: [0.0; NX],
            y: [0.0; NU],
            rows: Rows::default(),
        }
    }
}

/// Interior-point solver for [`LqProblem`]s of one horizon, with its workspace allocated once
/// ([`RiccatiIpm::new`]); [`RiccatiIpm::solve`] allocates nothing.
#[derive(Clone, Debug)]
pub struct RiccatiIpm<const NX: usize, const NU: usize, const NG: usize = 0> {
    settings: QpSettings,
    w: Vec<Stage<NX, NU, NG>>,
    n_bounds: usize,
    scale_stat: f64,
    scale_eq: f64,
    /// Whether the last factorisation was the square-root one.
    square_root: bool,
}

// ---------------------------------------------------------------------------------------------
// Small fixed-size kernels. Written on arrays so that the compiler unrolls and vectorises them;
// `dot` keeps four partial sums so that its additions need not be sequential.

#[inline(always)]
fn dot<const N: usize>(a: &[f64; N], b: &[f64; N]) -> f64 {
    let mut acc = [0.0f64; 4];
    let mut i = 0;
    while i + 4 <= N {
        for j in 0..4 {
            acc[j] += a[i + j] * b[i + j];
        }
        i += 4;
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    while i < N {
        s += a[i] * b[i];
        i += 1;
    }
    s
}

/// `y += alpha x`.
#[inline(always)]
fn axpy<const N: usize>(y: &mut [f64; N], alpha: f64, x: &[f64; N]) {
    for i in 0..N {
        y[i] += alpha * x[i];
    }
}

/// `M v` for `M` stored by columns (`R` rows, `C` columns).
#[inline(always)]
fn mat_vec<const R: usize, const C: usize>(m: &[[f64; R]; C], v: &[f64; C]) -> [f64; R] {
    let mut out = [0.0; R];
    for c in 0..C {
        axpy(&mut out, v[c], &m[c]);
    }
    out
}

/// `M' v` for `M` stored by columns.
#[inline(always)]
fn mat_tr_vec<const R: usize, const C: usize>(m: &[[f64; R]; C], v: &[f64; R]) -> [f64; C] {
    let mut out = [0.0; C];
    for c in 0..C {
        out[c] = dot(&m[c], v);
    }
    out
}

/// `x` with `R x = b`, `R` upper triangular by columns, nonzero diagonal.
#[inline(always)]
fn solve_upper<const N: usize>(r: &[[f64; N]; N], b: &[f64; N]) -> [f64; N] {
    let mut x = *b;
    for i in (0..N).rev() {
        x[i] /= r[i][i];
        let xi = x[i];
        for j in 0..i {
            x[j] -= r[i][j] * xi;
        }
    }
    x
}

/// `x` with `R' x = b`, `R` upper triangular by columns, nonzero diagonal.
#[inline(always)]
fn solve_upper_tr<const N: usize>(r: &[[f64; N]; N], b: &[f64; N]) -> [f64; N] {
    let mut x = *b;
    for i in 0..N {
        let mut v = x[i];
        for j in 0..i {
            v -= r[i][j] * x[j];
        }
        x[i] = v / r[i][i];
    }
    x
}

/// `P_k v` from either factorisation.
#[inline(always)]
fn p_times<const NX: usize, const NU: usize, const NG: usize>(
    w: &Stage<NX, NU, NG>,
    square_root: bool,
    v: &[f64; NX],
) -> [f64; NX] {
    if square_root {
        mat_tr_vec(&w.uf, &mat_vec(&w.uf, v))
    } else {
        mat_vec(&w.p, v)
    }
}

/// The columns of `m` scaled row-wise by `w`: `diag(w) M`, by columns.
#[inline(always)]
fn scale_rows<const R: usize, const C: usize>(m: &[[f64; R]; C], w: &[f64; R]) -> [[f64; R]; C] {
    let mut out = *m;
    for col in &mut out {
        for i in 0..R {
            col[i] *= w[i];
        }
    }
    out
}

/// The state columns' part of the square-root step (see the module documentation): the
/// columns have `sqrt(dq_i)` on their own diagonal rows and dense parts `(ma_i, mg_i)`; the
/// upper triangular `U` with `U' U` their Gram matrix. `None` if a `dq_i` is negative or not
/// finite.
#[inline(always)]
fn qr_state_columns<const NX: usize, const NG: usize>(
    dq: &[f64; NX],
    ma: &mut [[f64; NX]; NX],
    mg: &mut [[f64; NG]; NX],
) -> Option<[[f64; NX]; NX]> {
    let mut uf = [[0.0; NX]; NX];
    for i in 0..NX {
        let d2 = dq[i];
        if !(d2 >= 0.0 && d2.is_finite()) {
            return None;
        }
        let (pa, pg) = (ma[i], mg[i]);
        let n2 = dot(&pa, &pa) + dot(&pg, &pg);
        // A zero column: no curvature in this direction, a zero row of U (P_k singular there
        // is fine: only R_uu is ever solved with).
        let Some((norm, u0, beta)) = reflect(d2, n2) else {
            continue;
        };
        uf[i][i] = norm;
        for c in i + 1..NX {
            let s = beta * (dot(&pa, &ma[c]) + dot(&pg, &mg[c]));
            uf[c][i] = s * u0;
            axpy(&mut ma[c], -s, &pa);
            axpy(&mut mg[c], -s, &pg);
        }
    }
    Some(uf)
}

#[inline(always)]
fn arr<const N: usize>(v: &SVector<f64, N>) -> &[f64; N] {
    &v.data.0[0]
}

/// Start of one box `[lo, hi]` (either side may be infinite): the origin projected `margin`
/// inside, or the midpoint of a box narrower than `2 margin`. Returns `(v, t_lo, t_hi)`.
#[inline]
fn start_in_box(lo: f64, hi: f64, margin: f64) -> (f64, f64, f64) {
    match (lo.is_finite(), hi.is_finite()) {
        (false, false) => (0.0, 1.0, 1.0),
        (true, false) => {
            let v = 0.0f64.max(lo + margin);
            (v, v - lo, 1.0)
        }
        (false, true) => {
            let v = 0.0f64.min(hi - margin);
            (v, 1.0, hi - v)
        }
        (true, true) => {
            let width = hi - lo;
            if width <= 2.0 * margin {
                let v = 0.5 * (lo + hi);
                (v, 0.5 * width, 0.5 * width)
            } else {
                let v = 0.0f64.clamp(lo + margin, hi - margin);
                (v, v - lo, hi - v)
            }
        }
    }
}

/// Sets the boxes of one vector and its starting point. False if a pair is not ordered.
fn init_boxes<const N: usize>(
    lo_b: &SVector<f64, N>,
    hi_b: &SVector<f64, N>,
    margin: f64,
    mu0: f64,
    v: &mut [f64; N],
    lo: &mut Side<N>,
    hi: &mut Side<N>,
) -> Option<usize> {
    let mut count = 0;
    for i in 0..N {
        let (l, h) = (lo_b[i], hi_b[i]);
        if l.is_nan() || h.is_nan() || l >= h {
            return None;
        }
        let (vi, tl, th) = start_in_box(l, h, margin);
        v[i] = vi;
        let (ml, mh) = (l.is_finite(), h.is_finite());
        lo.bound[i] = if ml { l } else { 0.0 };
        hi.bound[i] = if mh { h } else { 0.0 };
        lo.mask[i] = ml as u8 as f64;
        hi.mask[i] = mh as u8 as f64;
        lo.t[i] = if ml { tl } else { 1.0 };
        hi.t[i] = if mh { th } else { 1.0 };
        lo.lam[i] = if ml { mu0 / tl } else { 0.0 };
        hi.lam[i] = if mh { mu0 / th } else { 0.0 };
        count += ml as usize + mh as usize;
    }
    Some(count)
}

/// `lambda / t + lambda' / t'` per component (0 where unbounded).
#[inline(always)]
fn barrier<const N: usize>(lo: &Side<N>, hi: &Side<N>) -> [f64; N] {
    let mut d = [0.0; N];
    for i in 0..N {
        d[i] = lo.mask[i] * lo.lam[i] / lo.t[i] + hi.mask[i] * hi.lam[i] / hi.t[i];
    }
    d
}

/// `sum(t lambda)` of both sides.
#[inline(always)]
fn comp_sum<const N: usize>(lo: &Side<N>, hi: &Side<N>) -> f64 {
    let mut s = 0.0;
    for i in 0..N {
        s += lo.mask[i] * lo.t[i] * lo.lam[i] + hi.mask[i] * hi.t[i] * hi.lam[i];
    }
    s
}

/// The right-hand side `rho = r_d + r_c / t - r_c' / t'` of one vector, with
/// `r_c = t lambda` (affine) or `t lambda + dt_aff dlambda_aff - sigma mu` (corrector).
#[inline(always)]
fn rhs<const N: usize>(
    rd: &[f64; N],
    lo: &Side<N>,
    hi: &Side<N>,
    dv_aff: &[f64; N],
    corrector: Option<f64>,
) -> [f64; N] {
    let mut rho = *rd;
    match corrector {
        None => {
            for i in 0..N {
                rho[i] += lo.mask[i] * lo.lam[i] - hi.mask[i] * hi.lam[i];
            }
        }
        Some(sigma_mu) => {
            for i in 0..N {
                let dv = dv_aff[i];
                let (t, l) = (lo.t[i], lo.lam[i]);
                let dl = -l - l * dv / t;
                let rc_lo = (t * l + dv * dl - sigma_mu) / t;
                let (t, l) = (hi.t[i], hi.lam[i]);
                let dl = -l + l * dv / t;
                let rc_hi = (t * l - dv * dl - sigma_mu) / t;
                rho[i] += lo.mask[i] * rc_lo - hi.mask[i] * rc_hi;
            }
        }
    }
    rho
}

/// Multiplier steps of both sides for the primal step `dv` (`dt = dv` below, `-dv` above):
/// `dlambda = (-r_c - lambda dt) / t`.
#[inline(always)]
fn dlambda<const N: usize>(
    lo: &Side<N>,
    hi: &Side<N>,
    dv: &[f64; N],
    dv_aff: &[f64; N],
    corrector: Option<f64>,
) -> ([f64; N], [f64; N]) {
    let mut dl_lo = [0.0; N];
    let mut dl_hi = [0.0; N];
    for i in 0..N {
        let (t, l) = (lo.t[i], lo.lam[i]);
        let rc = match corrector {
            None => t * l,
            Some(sigma_mu) => {
                let dl_aff = -l - l * dv_aff[i] / t;
                t * l + dv_aff[i] * dl_aff - sigma_mu
            }
        };
        dl_lo[i] = lo.mask[i] * (-rc - l * dv[i]) / t;
        let (t, l) = (hi.t[i], hi.lam[i]);
        let rc = match corrector {
            None => t * l,
            Some(sigma_mu) => {
                let dl_aff = -l + l * dv_aff[i] / t;
                t * l - dv_aff[i] * dl_aff - sigma_mu
            }
        };
        dl_hi[i] = hi.mask[i] * (-rc + l * dv[i]) / t;
    }
    (dl_lo, dl_hi)
}

/// Largest step keeping `t + alpha dt >= 0` and `lambda + alpha dlambda >= 0` on both sides
/// (infinite if nothing limits it).
#[inline(always)]
fn max_step<const N: usize>(
    lo: &Side<N>,
    hi: &Side<N>,
    dv: &[f64; N],
    dl_lo: &[f64; N],
    dl_hi: &[f64; N],
) -> f64 {
    let mut alpha = f64::INFINITY;
    for i in 0..N {
        let dt_lo = lo.mask[i] * dv[i];
        let dt_hi = -hi.mask[i] * dv[i];
        if dt_lo < 0.0 {
            alpha = alpha.min(-lo.t[i] / dt_lo);
        }
        if dl_lo[i] < 0.0 {
            alpha = alpha.min(-lo.lam[i] / dl_lo[i]);
        }
        if dt_hi < 0.0 {
            alpha = alpha.min(-hi.t[i] / dt_hi);
        }
        if dl_hi[i] < 0.0 {
            alpha = alpha.min(-hi.lam[i] / dl_hi[i]);
        }
    }
    alpha
}

/// `sum((t + alpha dt)(lambda + alpha dlambda))` of the affine step.
#[inline(always)]
fn affine_comp<const N: usize>(lo: &Side<N>, hi: &Side<N>, dv: &[f64; N], alpha: f64) -> f64 {
    let (dl_lo, dl_hi) = dlambda(lo, hi, dv, dv, None);
    let mut s = 0.0;
    for i in 0..N {
        s += lo.mask[i] * (lo.t[i] + alpha * dv[i]) * (lo.lam[i] + alpha * dl_lo[i]);
        s += hi.mask[i] * (hi.t[i] - alpha * dv[i]) * (hi.lam[i] + alpha * dl_hi[i]);
    }
    s
}

/// Moves slacks and multipliers of one vector by `alpha` times the corrected step.
#[inline(always)]
fn step_sides<const N: usize>(
    lo: &mut Side<N>,
    hi: &mut Side<N>,
    dv: &[f64; N],
    dv_aff: &[f64; N],
    sigma_mu: f64,
    alpha: f64,
) {
    let (dl_lo, dl_hi) = dlambda(lo, hi, dv, dv_aff, Some(sigma_mu));
    for i in 0..N {
        lo.t[i] += alpha * lo.mask[i] * dv[i];
        lo.lam[i] += alpha * dl_lo[i];
        hi.t[i] -= alpha * hi.mask[i] * dv[i];
        hi.lam[i] += alpha * dl_hi[i];
    }
}

/// The Householder reflection of one column of the square-root Riccati step: the column has
/// `sqrt(d2)` on its own diagonal row and a dense part of squared norm `n2`. Returns the
/// diagonal entry of the triangular factor `norm`, `u0 = sqrt(d2) + norm` (the first entry
/// of the reflector, whose dense part is the column itself) and `beta = 2 / |u|^2`; `None`
/// for a zero column. A later column with dense part `m` becomes `m - s pivot` with
/// `s = beta pivot' m`, and its entry in the factor's row is `s u0`.
#[inline(always)]
fn reflect(d2: f64, n2: f64) -> Option<(f64, f64, f64)> {
    let norm = (d2 + n2).sqrt();
    if norm == 0.0 {
        return None;
    }
    let u0 = d2.sqrt() + norm;
    Some((norm, u0, 1.0 / (norm * u0)))
}

impl<const NX: usize, const NU: usize, const NG: usize> RiccatiIpm<NX, NU, NG> {
    /// A solver for problems of horizon `n`.
    pub fn new(n: usize, settings: QpSettings) -> Self {
        Self {
            settings,
            w: vec![Stage::default(); n + 1],
            n_bounds: 0,
            scale_stat: 1.0,
            scale_eq: 1.0,
            square_root: false,
        }
    }

    /// The horizon N this solver was built for.
    #[inline]
    pub fn horizon(&self) -> usize {
        self.w.len() - 1
    }

    /// The settings in use.
    pub fn settings(&self) -> &QpSettings {
        &self.settings
    }

    /// Replaces the settings.
    pub fn set_settings(&mut self, settings: QpSettings) {
        self.settings = settings;
    }

    /// `x_k` of the last solve, `k = 0..=N`.
    #[inline]
    pub fn x(&self, k: usize) -> SVector<f64, NX> {
        SVector::from(self.w[k].x)
    }

    /// `u_k` of the last solve, `k = 0..N`.
    #[inline]
    pub fn u(&self, k: usize) -> SVector<f64, NU> {
        SVector::from(self.w[k].u)
    }

    /// The soft slacks of the general rows of stage `k = 0..=N` after the last solve (lower
    /// and upper side; 0 where a row is hard, unbounded, or holds).
    pub fn soft_slacks(&self, k: usize) -> (SVector<f64, NG>, SVector<f64, NG>) {
        let (lo, hi) = self.w[k].rows.soft_slacks();
        (SVector::from(lo), SVector::from(hi))
    }

    /// The feedback gain `K_k = -R_uu^-1 R_ux` of stage `k = 0..N` at the last factorisation:
    /// the Newton step's input is `du_k = K_k dx_k + const` (the LQ problem's optimal
    /// feedback, the barrier terms included).
    pub fn feedback_gain(&self, k: usize) -> nalgebra::SMatrix<f64, NU, NX> {
        let w = &self.w[k];
        let mut gain = nalgebra::SMatrix::<f64, NU, NX>::zeros();
        for c in 0..NX {
            let col = solve_upper(&w.ruu, &w.rux[c]);
            for j in 0..NU {
                gain[(j, c)] = -col[j];
            }
        }
        gain
    }

    /// `C x_k + D u_k` of the general rows of stage `k` at the last solve (`C x_N` at `N`).
    pub fn row_values(&self, qp: &LqProblem<NX, NU, NG>, k: usize) -> SVector<f64, NG> {
        SVector::from(self.row_value(qp, k))
    }

    fn row_value(&self, qp: &LqProblem<NX, NU, NG>, k: usize) -> [f64; NG] {
        let w = &self.w[k];
        if k < self.horizon() {
            let st = &qp.stages[k];
            let mut g = mat_vec(&st.cg.data.0, &w.x);
            axpy(&mut g, 1.0, &mat_vec(&st.dg.data.0, &w.u));
            g
        } else {
            mat_vec(&qp.terminal.cg.data.0, &w.x)
        }
    }

    /// Solves `qp` (its horizon must be [`Self::horizon`]).
    pub fn solve(&mut self, qp: &LqProblem<NX, NU, NG>) -> QpOutcome {
        let mut sqrt_iterations = 0u32;
        let fail = |status, iterations, square_root_iterations| QpOutcome {
            status,
            iterations,
            square_root_iterations,
            mu: f64::NAN,
            residual: f64::NAN,
        };
        if qp.horizon() != self.horizon() || !self.initialise(qp) {
            return fail(QpStatus::IllFormed, 0, 0);
        }
        let s = self.settings;
        let m = self.n_bounds.max(1) as f64;
        let mut iterations = 0u32;
        loop {
            let (res_stat, res_eq, comp) = self.residuals(qp);
            let (res_stat, res_eq) = (res_stat / self.scale_stat, res_eq / self.scale_eq);
            let mu = comp / m;
            if !(mu.is_finite() && res_stat.is_finite() && res_eq.is_finite()) {
                return fail(QpStatus::NonFinite, iterations, sqrt_iterations);
            }
            let outcome = |status| QpOutcome {
                status,
                iterations,
                square_root_iterations: sqrt_iterations,
                mu,
                residual: res_stat.max(res_eq),
            };
            if res_stat <= s.tol_stationarity
                && res_eq <= s.tol_equality
                && mu <= s.tol_complementarity
            {
                return outcome(QpStatus::Solved);
            }
            if iterations >= s.max_iterations {
                return outcome(QpStatus::MaxIterations);
            }
            iterations += 1;

            let factored = self.factor(qp);
            sqrt_iterations += self.square_root as u32;
            if !factored {
                return fail(QpStatus::NotPositiveDefinite, iterations, sqrt_iterations);
            }
            // Predictor (affine scaling) step.
            self.backward(qp, None);
            let alpha_aff = self.forward(qp, None).min(1.0);
            let sigma = if self.n_bounds == 0 {
                0.0
            } else {
                let mu_aff = self.affine_complementarity(alpha_aff) / m;
                (mu_aff / mu).clamp(0.0, 1.0).powi(3)
            };
            // Corrector step, centred on at least a tenth of the tolerance.
            let sigma_mu = (sigma * mu).max(0.1 * s.tol_complementarity);
            self.backward(qp, Some(sigma_mu));
            let alpha = (s.step_fraction * self.forward(qp, Some(sigma_mu))).min(1.0);
            if !alpha.is_finite() {
                return fail(QpStatus::NonFinite, iterations, sqrt_iterations);
            }
            self.take_step(alpha, sigma_mu);
        }
    }

    /// Copies the bounds, sets the masks, the starting point and the residual scales. False
    /// if a bound pair is not ordered.
    fn initialise(&mut self, qp: &LqProblem<NX, NU, NG>) -> bool {
        let n = self.horizon();
        let s = self.settings;
        let mut count = 0usize;
        for k in 0..=n {
            let w = &mut self.w[k];
            w.pi = [0.0; NX];
            w.dpi = [0.0; NX];
            if k == 0 {
                w.x = *arr(&qp.x0);
                w.x_lo = Side::default();
                w.x_hi = Side::default();
            } else {
                let (lo, hi) = if k == n {
                    (&qp.terminal.x_lo, &qp.terminal.x_hi)
                } else {
                    (&qp.stages[k].x_lo, &qp.stages[k].x_hi)
                };
                match init_boxes(
                    lo,
                    hi,
                    s.init_margin,
                    s.mu0,
                    &mut w.x,
                    &mut w.x_lo,
                    &mut w.x_hi,
                ) {
                    Some(c) => count += c,
                    None => return false,
                }
            }
            if k < n {
                let st = &qp.stages[k];
                match init_boxes(
                    &st.u_lo,
                    &st.u_hi,
                    s.init_margin,
                    s.mu0,
                    &mut w.u,
                    &mut w.u_lo,
                    &mut w.u_hi,
                ) {
                    Some(c) => count += c,
                    None => return false,
                }
            } else {
                w.u = [0.0; NU];
                w.u_lo = Side::default();
                w.u_hi = Side::default();
            }
            let (g, lo, hi, l1, l2) = if k < n {
                let st = &qp.stages[k];
                let mut g = mat_vec(&st.cg.data.0, &w.x);
                axpy(&mut g, 1.0, &mat_vec(&st.dg.data.0, &w.u));
                (g, &st.g_lo, &st.g_hi, &st.soft_l1, &st.soft_l2)
            } else {
                let t = &qp.terminal;
                let g = mat_vec(&t.cg.data.0, &w.x);
                (g, &t.g_lo, &t.g_hi, &t.soft_l1, &t.soft_l2)
            };
            match w
                .rows
                .init(arr(lo), arr(hi), arr(l1), arr(l2), &g, s.init_margin, s.mu0)
            {
                Some(c) => count += c,
                None => return false,
            }
        }
        self.n_bounds = count;
        let mut gs = 0.0f64;
        let mut cs = qp.x0.amax();
        let finite_amax = |v: &SVector<f64, NG>| {
            v.iter()
                .filter(|b| b.is_finite())
                .fold(0.0f64, |m, b| m.max(b.abs()))
        };
        for st in &qp.stages {
            gs = gs.max(st.q_lin.amax()).max(st.r_lin.amax());
            cs = cs
                .max(st.c.amax())
                .max(finite_amax(&st.g_lo))
                .max(finite_amax(&st.g_hi));
        }
        cs = cs
            .max(finite_amax(&qp.terminal.g_lo))
            .max(finite_amax(&qp.terminal.g_hi));
        self.scale_stat = 1.0 + gs.max(qp.terminal.q_lin.amax());
        self.scale_eq = 1.0 + cs;
        true
    }

    /// Computes the stationarity and dynamics residuals at the current iterate; returns their
    /// largest magnitudes and `sum(t lambda)`.
    fn residuals(&mut self, qp: &LqProblem<NX, NU, NG>) -> (f64, f64, f64) {
        let n = self.horizon();
        let mut rs = 0.0f64;
        let mut re = 0.0f64;
        let mut comp = 0.0f64;
        let mut pi_prev = [0.0f64; NX];
        for k in 0..=n {
            let (head, tail) = self.w.split_at_mut(k + 1);
            let w = &mut head[k];
            let (q, q_lin) = if k < n {
                (arr(&qp.stages[k].q), arr(&qp.stages[k].q_lin))
            } else {
                (arr(&qp.terminal.q), arr(&qp.terminal.q_lin))
            };
            if k < n {
                let st = &qp.stages[k];
                let (a, b) = (&st.a.data.0, &st.b.data.0);
                let (r, r_lin) = (arr(&st.r), arr(&st.r_lin));
                let bt_pi = mat_tr_vec(b, &w.pi);
                let dt_net = mat_tr_vec(&st.dg.data.0, &w.rows.net_multiplier());
                for j in 0..NU {
                    w.rdu[j] = r[j] * w.u[j] + r_lin[j] + bt_pi[j] - w.u_lo.mask[j] * w.u_lo.lam[j]
                        + w.u_hi.mask[j] * w.u_hi.lam[j]
                        - dt_net[j];
                    rs = rs.max(w.rdu[j].abs());
                }
                let mut dyn_ = mat_vec(a, &w.x);
                axpy(&mut dyn_, 1.0, &mat_vec(b, &w.u));
                let c = arr(&st.c);
                let next = &tail[0].x;
                for i in 0..NX {
                    w.rdyn[i] = dyn_[i] + c[i] - next[i];
                    re = re.max(w.rdyn[i].abs());
                }
                comp += comp_sum(&w.u_lo, &w.u_hi);
            }
            // The general rows: their values, residuals and complementarity.
            let (g, cg) = if k < n {
                let st = &qp.stages[k];
                let mut g = mat_vec(&st.cg.data.0, &w.x);
                axpy(&mut g, 1.0, &mat_vec(&st.dg.data.0, &w.u));
                (g, &st.cg.data.0)
            } else {
                (
                    mat_vec(&qp.terminal.cg.data.0, &w.x),
                    &qp.terminal.cg.data.0,
                )
            };
            let (rp, rsoft, c) = w.rows.residuals(&g);
            re = re.max(rp);
            rs = rs.max(rsoft);
            comp += c;
            if k > 0 {
                let at_pi = if k < n {
                    mat_tr_vec(&qp.stages[k].a.data.0, &w.pi)
                } else {
                    [0.0; NX]
                };
                let ct_net = mat_tr_vec(cg, &w.rows.net_multiplier());
                for i in 0..NX {
                    w.rdx[i] = q[i] * w.x[i] + q_lin[i] + at_pi[i]
                        - pi_prev[i]
                        - w.x_lo.mask[i] * w.x_lo.lam[i]
                        + w.x_hi.mask[i] * w.x_hi.lam[i]
                        - ct_net[i];
                    rs = rs.max(w.rdx[i].abs());
                }
                comp += comp_sum(&w.x_lo, &w.x_hi);
            } else {
                w.rdx = [0.0; NX];
            }
            pi_prev = w.pi;
        }
        (rs, re, comp)
    }

    /// The Riccati factorisation with the barrier terms on the diagonals: classical while the
    /// barrier terms are moderate, square-root above [`QpSettings::classical_below`]. False if
    /// an `H_uu` is singular or a number is not finite.
    fn factor(&mut self, qp: &LqProblem<NX, NU, NG>) -> bool {
        let mut dmax = 0.0f64;
        for w in &mut self.w {
            for d in barrier(&w.x_lo, &w.x_hi) {
                dmax = dmax.max(d);
            }
            for d in barrier(&w.u_lo, &w.u_hi) {
                dmax = dmax.max(d);
            }
            dmax = dmax.max(w.rows.weights());
        }
        self.square_root = dmax.is_nan() || dmax > self.settings.classical_below;
        if self.square_root {
            self.factor_square_root(qp)
        } else {
            self.factor_classical(qp)
        }
    }

    /// The classical recursion: `H_uu = R~ + B' P B`, `H_ux = B' P A`, `H_uu = R_uu' R_uu`
    /// (Cholesky), `R_ux = R_uu'^-1 H_ux`, `P_k = Q~ + A' P A - R_ux' R_ux`.
    fn factor_classical(&mut self, qp: &LqProblem<NX, NU, NG>) -> bool {
        let n = self.horizon();
        {
            let w = &mut self.w[n];
            let d = barrier(&w.x_lo, &w.x_hi);
            let q = arr(&qp.terminal.q);
            let mut p = [[0.0; NX]; NX];
            for i in 0..NX {
                p[i][i] = q[i] + d[i];
            }
            if NG > 0 {
                let cg = &qp.terminal.cg.data.0;
                let wc = scale_rows(cg, &w.rows.w);
                for c in 0..NX {
                    for i in 0..NX {
                        p[c][i] += dot(&cg[i], &wc[c]);
                    }
                }
            }
            w.p = p;
        }
        for k in (0..n).rev() {
            let st = &qp.stages[k];
            let (head, tail) = self.w.split_at_mut(k + 1);
            let w = &mut head[k];
            let pn = &tail[0].p;
            let (a, b) = (&st.a.data.0, &st.b.data.0);
            let mut pa = [[0.0; NX]; NX];
            for c in 0..NX {
                pa[c] = mat_vec(pn, &a[c]);
            }
            let mut pb = [[0.0; NX]; NU];
            for j in 0..NU {
                pb[j] = mat_vec(pn, &b[j]);
            }
            let du = barrier(&w.u_lo, &w.u_hi);
            let r = arr(&st.r);
            // The general rows' blocks: C' W C, D' W C, D' W D (W C and W D by columns).
            let (cg, dg) = (&st.cg.data.0, &st.dg.data.0);
            let wc = scale_rows(cg, &w.rows.w);
            let wd = scale_rows(dg, &w.rows.w);
            // H_uu (by columns) and its Cholesky factor R_uu (upper, by columns).
            let mut huu = [[0.0; NU]; NU];
            for c in 0..NU {
                for i in 0..NU {
                    huu[c][i] = dot(&b[i], &pb[c]);
                    if NG > 0 {
                        huu[c][i] += dot(&dg[i], &wd[c]);
                    }
                }
                huu[c][c] += r[c] + du[c];
            }
            let mut ruu = [[0.0; NU]; NU];
            for j in 0..NU {
                let mut d = huu[j][j];
                for i in 0..j {
                    d -= ruu[j][i] * ruu[j][i];
                }
                if !(d > 0.0 && d.is_finite()) {
                    return false;
                }
                let rjj = d.sqrt();
                ruu[j][j] = rjj;
                for c in j + 1..NU {
                    let mut v = huu[c][j];
                    for i in 0..j {
                        v -= ruu[j][i] * ruu[c][i];
                    }
                    ruu[c][j] = v / rjj;
                }
            }
            // R_ux = R_uu'^-1 H_ux, H_ux column c = B' P a_c.
            let mut rux = [[0.0; NU]; NX];
            for c in 0..NX {
                let mut hux = mat_tr_vec(b, &pa[c]);
                if NG > 0 {
                    axpy(&mut hux, 1.0, &mat_tr_vec(dg, &wc[c]));
                }
                rux[c] = solve_upper_tr(&ruu, &hux);
            }
            w.ruu = ruu;
            w.rux = rux;
            if k > 0 {
                let dx = barrier(&w.x_lo, &w.x_hi);
                let q = arr(&st.q);
                let mut p = [[0.0; NX]; NX];
                for c in 0..NX {
                    for i in 0..=c {
                        let mut v = dot(&a[i], &pa[c]) - dot(&rux[i], &rux[c]);
                        if NG > 0 {
                            v += dot(&cg[i], &wc[c]);
                        }
                        p[c][i] = v;
                        p[i][c] = v;
                    }
                    p[c][c] += q[c] + dx[c];
                }
                w.p = p;
            }
        }
        true
    }

    /// The square-root Riccati factorisation (see the module documentation).
    fn factor_square_root(&mut self, qp: &LqProblem<NX, NU, NG>) -> bool {
        let n = self.horizon();
        {
            let w = &mut self.w[n];
            let d = barrier(&w.x_lo, &w.x_hi);
            let q = arr(&qp.terminal.q);
            let mut dq = [0.0; NX];
            for i in 0..NX {
                dq[i] = q[i] + d[i];
            }
            let mut ma = [[0.0; NX]; NX];
            let sqrt_w = w.rows.w.map(f64::sqrt);
            let mut mg = scale_rows(&qp.terminal.cg.data.0, &sqrt_w);
            match qr_state_columns(&dq, &mut ma, &mut mg) {
                Some(uf) => w.uf = uf,
                None => return false,
            }
        }
        for k in (0..n).rev() {
            let st = &qp.stages[k];
            let (head, tail) = self.w.split_at_mut(k + 1);
            let w = &mut head[k];
            let uf_next = &tail[0].uf;
            // The dense rows U_(k+1) [B A], by columns.
            let mut mb = [[0.0; NX]; NU];
            for j in 0..NU {
                mb[j] = mat_vec(uf_next, &st.b.data.0[j]);
            }
            let mut ma = [[0.0; NX]; NX];
            for c in 0..NX {
                ma[c] = mat_vec(uf_next, &st.a.data.0[c]);
            }
            // The general rows' dense rows sqrt(W) [D C].
            let sqrt_w = w.rows.w.map(f64::sqrt);
            let mut mbg = scale_rows(&st.dg.data.0, &sqrt_w);
            let mut mg = scale_rows(&st.cg.data.0, &sqrt_w);
            let du = barrier(&w.u_lo, &w.u_hi);
            let r = arr(&st.r);
            let mut ruu = [[0.0; NU]; NU];
            let mut rux = [[0.0; NU]; NX];
            for j in 0..NU {
                let d2 = r[j] + du[j];
                let (pivot, pg) = (mb[j], mbg[j]);
                let n2 = dot(&pivot, &pivot) + dot(&pg, &pg);
                let Some((norm, u0, beta)) = reflect(d2, n2) else {
                    return false;
                };
                if !(norm.is_finite() && d2 >= 0.0) {
                    return false;
                }
                ruu[j][j] = norm;
                for c in j + 1..NU {
                    let s = beta * (dot(&pivot, &mb[c]) + dot(&pg, &mbg[c]));
                    ruu[c][j] = s * u0;
                    axpy(&mut mb[c], -s, &pivot);
                    axpy(&mut mbg[c], -s, &pg);
                }
                for c in 0..NX {
                    let s = beta * (dot(&pivot, &ma[c]) + dot(&pg, &mg[c]));
                    rux[c][j] = s * u0;
                    axpy(&mut ma[c], -s, &pivot);
                    axpy(&mut mg[c], -s, &pg);
                }
            }
            w.ruu = ruu;
            w.rux = rux;
            if k > 0 {
                let dx = barrier(&w.x_lo, &w.x_hi);
                let q = arr(&st.q);
                let mut dq = [0.0; NX];
                for i in 0..NX {
                    dq[i] = q[i] + dx[i];
                }
                match qr_state_columns(&dq, &mut ma, &mut mg) {
                    Some(uf) => w.uf = uf,
                    None => return false,
                }
            }
        }
        true
    }

    /// Backward pass of the Newton solve for the affine (`None`) or corrector right-hand side:
    ///
    /// ```text
    /// v = P_(k+1) c_k + p_(k+1),  h = rho_u + B' v,  y = R_uu'^-1 h,
    /// p_k = rho_x + A' v - R_ux' y                     (c_k: the dynamics residual)
    /// ```
    fn backward(&mut self, qp: &LqProblem<NX, NU, NG>, corrector: Option<f64>) {
        let n = self.horizon();
        let sqrt_mode = self.square_root;
        {
            let w = &mut self.w[n];
            w.p_lin = rhs(&w.rdx, &w.x_lo, &w.x_hi, &w.dx_aff, corrector);
            if NG > 0 {
                let e = w.rows.rhs(corrector);
                axpy(&mut w.p_lin, 1.0, &mat_tr_vec(&qp.terminal.cg.data.0, &e));
            }
        }
        for k in (0..n).rev() {
            let st = &qp.stages[k];
            let (head, tail) = self.w.split_at_mut(k + 1);
            let w = &mut head[k];
            let next = &tail[0];
            let mut v = p_times(next, sqrt_mode, &w.rdyn);
            axpy(&mut v, 1.0, &next.p_lin);
            let e = w.rows.rhs(corrector);
            let mut h = rhs(&w.rdu, &w.u_lo, &w.u_hi, &w.du_aff, corrector);
            axpy(&mut h, 1.0, &mat_tr_vec(&st.b.data.0, &v));
            if NG > 0 {
                axpy(&mut h, 1.0, &mat_tr_vec(&st.dg.data.0, &e));
            }
            let y = solve_upper_tr(&w.ruu, &h);
            w.y = y;
            if k > 0 {
                let mut p = rhs(&w.rdx, &w.x_lo, &w.x_hi, &w.dx_aff, corrector);
                if NG > 0 {
                    axpy(&mut p, 1.0, &mat_tr_vec(&st.cg.data.0, &e));
                }
                axpy(&mut p, 1.0, &mat_tr_vec(&st.a.data.0, &v));
                axpy(&mut p, -1.0, &mat_tr_vec(&w.rux, &y));
                w.p_lin = p;
            }
        }
    }

    /// Forward pass: `du_k = -R_uu^-1 (R_ux dx_k + y_k)`, `dx_(k+1) = A dx_k + B du_k + c_k`;
    /// for the corrector also `dpi_k = P_(k+1) dx_(k+1) + p_(k+1)`. The affine step is kept
    /// in `dx_aff`, `du_aff`. Returns the largest step to the boundary.
    fn forward(&mut self, qp: &LqProblem<NX, NU, NG>, corrector: Option<f64>) -> f64 {
        let n = self.horizon();
        let sqrt_mode = self.square_root;
        let mut alpha = f64::INFINITY;
        self.w[0].dx = [0.0; NX];
        for k in 0..=n {
            let (head, tail) = self.w.split_at_mut(k + 1);
            let w = &mut head[k];
            if k < n {
                let st = &qp.stages[k];
                let mut z = mat_vec(&w.rux, &w.dx);
                axpy(&mut z, 1.0, &w.y);
                let mut du = solve_upper(&w.ruu, &z);
                for v in &mut du {
                    *v = -*v;
                }
                w.du = du;
                let next = &mut tail[0];
                let mut dxn = mat_vec(&st.a.data.0, &w.dx);
                axpy(&mut dxn, 1.0, &mat_vec(&st.b.data.0, &du));
                axpy(&mut dxn, 1.0, &w.rdyn);
                next.dx = dxn;
                if corrector.is_some() {
                    let mut dpi = p_times(next, sqrt_mode, &dxn);
                    axpy(&mut dpi, 1.0, &next.p_lin);
                    w.dpi = dpi;
                }
                let (dl_lo, dl_hi) = dlambda(&w.u_lo, &w.u_hi, &du, &w.du_aff, corrector);
                alpha = alpha.min(max_step(&w.u_lo, &w.u_hi, &du, &dl_lo, &dl_hi));
                if NG > 0 {
                    let mut dg = mat_vec(&st.cg.data.0, &w.dx);
                    axpy(&mut dg, 1.0, &mat_vec(&st.dg.data.0, &du));
                    alpha = alpha.min(w.rows.step(&dg, corrector));
                }
            } else if NG > 0 {
                let dg = mat_vec(&qp.terminal.cg.data.0, &w.dx);
                alpha = alpha.min(w.rows.step(&dg, corrector));
            }
            if k > 0 {
                let (dl_lo, dl_hi) = dlambda(&w.x_lo, &w.x_hi, &w.dx, &w.dx_aff, corrector);
                alpha = alpha.min(max_step(&w.x_lo, &w.x_hi, &w.dx, &dl_lo, &dl_hi));
            }
            if corrector.is_none() {
                w.dx_aff = w.dx;
                w.du_aff = w.du;
            }
        }
        alpha
    }

    /// `sum((t + alpha dt)(lambda + alpha dlambda))` for the affine step.
    fn affine_complementarity(&self, alpha: f64) -> f64 {
        let n = self.horizon();
        let mut sum = 0.0;
        for (k, w) in self.w.iter().enumerate() {
            if k > 0 {
                sum += affine_comp(&w.x_lo, &w.x_hi, &w.dx_aff, alpha);
            }
            if k < n {
                sum += affine_comp(&w.u_lo, &w.u_hi, &w.du_aff, alpha);
            }
            sum += w.rows.affine_comp(alpha);
        }
        sum
    }

    /// Moves every iterate by `alpha` times the corrected step.
    fn take_step(&mut self, alpha: f64, sigma_mu: f64) {
        for w in &mut self.w {
            step_sides(&mut w.x_lo, &mut w.x_hi, &w.dx, &w.dx_aff, sigma_mu, alpha);
            step_sides(&mut w.u_lo, &mut w.u_hi, &w.du, &w.du_aff, sigma_mu, alpha);
            axpy(&mut w.x, alpha, &w.dx);
            axpy(&mut w.u, alpha, &w.du);
            axpy(&mut w.pi, alpha, &w.dpi);
            w.rows.take_step(alpha);
        }
    }
}
