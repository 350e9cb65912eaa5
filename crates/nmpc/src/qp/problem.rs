//! The linear-quadratic (LQ) optimal control problem one real-time iteration solves, stored
//! stage by stage: boxes on states and inputs, and `NG` general rows per stage, each hard or
//! soft.

use nalgebra::{SMatrix, SVector};

/// One stage `k` of an [`LqProblem`]: the dynamics from `x_k` to `x_(k+1)`, the cost of
/// `(x_k, u_k)` and the constraints on them.
///
/// ```text
/// x_(k+1) = A x_k + B u_k + c
/// cost_k  = 1/2 x_k' Q x_k + q' x_k + 1/2 u_k' R u_k + r' u_k
/// x_lo <= x_k <= x_hi,  u_lo <= u_k <= u_hi      (component-wise; +-inf: no bound)
/// g_lo <= C x_k + D u_k <= g_hi                   (NG general rows, as HPIPM's)
/// ```
///
/// `Q` and `R` are diagonal, as the Gauss-Newton Hessian of a least-squares cost with diagonal
/// weights is (thesis eq 3.47): `Q >= 0`, `R > 0` component-wise. The state bounds of stage 0
/// are ignored: `x_0` is fixed ([`LqProblem::x0`]); its general rows are not (`C x_0` is a
/// constant there, `D u_0` is not).
///
/// A general row `i` is **soft** when `soft_l1[i] > 0` or `soft_l2[i] > 0`: each of its
/// sides gets a slack `s >= 0` of its own (`g_lo - s <= g`, `g <= g_hi + s'`) that costs
/// `soft_l1 s + 1/2 soft_l2 s^2`. With `soft_l1` above the row's multiplier in the hard
/// problem, the L1 penalty is exact: the row holds whenever it can (see
/// [`super::RiccatiIpm`]). Rows with both penalties 0 are hard.
#[derive(Clone, Debug, PartialEq)]
pub struct LqStage<const NX: usize, const NU: usize, const NG: usize = 0> {
    /// State transition `A = d x_(k+1) / d x_k`.
    pub a: SMatrix<f64, NX, NX>,
    /// Input matrix `B = d x_(k+1) / d u_k`.
    pub b: SMatrix<f64, NX, NU>,
    /// Affine term `c` of the dynamics.
    pub c: SVector<f64, NX>,
    /// Diagonal of the state Hessian `Q` (nonnegative).
    pub q: SVector<f64, NX>,
    /// Diagonal of the input Hessian `R` (positive).
    pub r: SVector<f64, NU>,
    /// State gradient `q`.
    pub q_lin: SVector<f64, NX>,
    /// Input gradient `r`.
    pub r_lin: SVector<f64, NU>,
    /// Lower bounds on `x_k` (`-inf`: none).
    pub x_lo: SVector<f64, NX>,
    /// Upper bounds on `x_k` (`+inf`: none).
    pub x_hi: SVector<f64, NX>,
    /// Lower bounds on `u_k` (`-inf`: none).
    pub u_lo: SVector<f64, NU>,
    /// Upper bounds on `u_k` (`+inf`: none).
    pub u_hi: SVector<f64, NU>,
    /// The state part `C` of the general rows.
    pub cg: SMatrix<f64, NG, NX>,
    /// The input part `D` of the general rows.
    pub dg: SMatrix<f64, NG, NU>,
    /// Lower bounds of the general rows (`-inf`: none).
    pub g_lo: SVector<f64, NG>,
    /// Upper bounds of the general rows (`+inf`: none).
    pub g_hi: SVector<f64, NG>,
    /// Linear (L1) penalty per unit of a soft row's violation, each side (0 with
    /// `soft_l2` 0: hard).
    pub soft_l1: SVector<f64, NG>,
    /// Quadratic (L2) penalty of a soft row's violation, each side.
    pub soft_l2: SVector<f64, NG>,
}

impl<const NX: usize, const NU: usize, const NG: usize> Default for LqStage<NX, NU, NG> {
    /// Identity dynamics, zero cost, no bounds, no general rows (all unbounded).
    fn default() -> Self {
        Self {
            a: SMatrix::identity(),
            b: SMatrix::zeros(),
            c: SVector::zeros(),
            q: SVector::zeros(),
            r: SVector::repeat(1.0),
            q_lin: SVector::zeros(),
            r_lin: SVector::zeros(),
            x_lo: SVector::repeat(f64::NEG_INFINITY),
            x_hi: SVector::repeat(f64::INFINITY),
            u_lo: SVector::repeat(f64::NEG_INFINITY),
            u_hi: SVector::repeat(f64::INFINITY),
            cg: SMatrix::zeros(),
            dg: SMatrix::zeros(),
            g_lo: SVector::repeat(f64::NEG_INFINITY),
            g_hi: SVector::repeat(f64::INFINITY),
            soft_l1: SVector::zeros(),
            soft_l2: SVector::zeros(),
        }
    }
}

/// The terminal stage `N`: cost and constraints of `x_N` (general rows `g_lo <= C x_N <=
/// g_hi`, soft as in [`LqStage`]).
#[derive(Clone, Debug, PartialEq)]
pub struct LqTerminal<const NX: usize, const NG: usize = 0> {
    /// Diagonal of the terminal Hessian `W` (nonnegative).
    pub q: SVector<f64, NX>,
    /// Terminal gradient.
    pub q_lin: SVector<f64, NX>,
    /// Lower bounds on `x_N`.
    pub x_lo: SVector<f64, NX>,
    /// Upper bounds on `x_N`.
    pub x_hi: SVector<f64, NX>,
    /// The general rows `C`.
    pub cg: SMatrix<f64, NG, NX>,
    /// Their lower bounds.
    pub g_lo: SVector<f64, NG>,
    /// Their upper bounds.
    pub g_hi: SVector<f64, NG>,
    /// L1 penalties of the soft rows.
    pub soft_l1: SVector<f64, NG>,
    /// L2 penalties of the soft rows.
    pub soft_l2: SVector<f64, NG>,
}

impl<const NX: usize, const NG: usize> Default for LqTerminal<NX, NG> {
    /// Zero cost, no bounds.
    fn default() -> Self {
        Self {
            q: SVector::zeros(),
            q_lin: SVector::zeros(),
            x_lo: SVector::repeat(f64::NEG_INFINITY),
            x_hi: SVector::repeat(f64::INFINITY),
            cg: SMatrix::zeros(),
            g_lo: SVector::repeat(f64::NEG_INFINITY),
            g_hi: SVector::repeat(f64::INFINITY),
            soft_l1: SVector::zeros(),
            soft_l2: SVector::zeros(),
        }
    }
}

/// Whether a soft row's penalties make it soft (see [`LqStage`]).
#[inline]
pub(crate) fn is_soft(l1: f64, l2: f64) -> bool {
    l1 > 0.0 || l2 > 0.0
}

/// The cost of a soft row's violation at `g` (0 inside `[lo, hi]`, and for a hard row: its
/// feasibility, as the boxes', is not the objective's).
fn row_violation_cost(g: f64, lo: f64, hi: f64, l1: f64, l2: f64) -> f64 {
    let v = (lo - g).max(0.0) + (g - hi).max(0.0);
    if is_soft(l1, l2) {
        l1 * v + 0.5 * l2 * v * v
    } else {
        0.0
    }
}

/// An LQ optimal control problem with horizon `N`:
///
/// ```text
/// minimise   sum_(k<N) cost_k(x_k, u_k) + 1/2 x_N' W x_N + w' x_N  (+ soft rows' penalties)
/// subject to x_0 = x0,  x_(k+1) = A_k x_k + B_k u_k + c_k,  bounds on x_1..x_N, u_0..u_(N-1),
///            general rows on every stage (hard, or soft)
/// ```
///
/// The KKT matrix is banded (stage k couples only `x_k`, `u_k`, `x_(k+1)`), which
/// [`super::RiccatiIpm`] exploits. The storage is allocated once by [`LqProblem::new`] and
/// filled in place.
#[derive(Clone, Debug, PartialEq)]
pub struct LqProblem<const NX: usize, const NU: usize, const NG: usize = 0> {
    /// Stages `0..N`.
    pub stages: Vec<LqStage<NX, NU, NG>>,
    /// Terminal stage `N`.
    pub terminal: LqTerminal<NX, NG>,
    /// The fixed initial state `x_0`.
    pub x0: SVector<f64, NX>,
}

impl<const NX: usize, const NU: usize, const NG: usize> LqProblem<NX, NU, NG> {
    /// A problem of horizon `n` with default stages (identity dynamics, no cost, no bounds).
    pub fn new(n: usize) -> Self {
        Self {
            stages: vec![LqStage::default(); n],
            terminal: LqTerminal::default(),
            x0: SVector::zeros(),
        }
    }

    /// The horizon N (number of stages with an input).
    #[inline]
    pub fn horizon(&self) -> usize {
        self.stages.len()
    }

    /// Whether every number that enters the solver is finite (bounds may be infinite, never
    /// NaN), every lower bound is at most its upper bound, and no soft penalty is negative.
    pub fn is_well_formed(&self) -> bool {
        let bounds_ok = |lo: f64, hi: f64| !lo.is_nan() && !hi.is_nan() && lo <= hi;
        let finite_m = |m: &[f64]| m.iter().all(|v| v.is_finite());
        let penalties_ok = |m: &[f64]| m.iter().all(|v| v.is_finite() && *v >= 0.0);
        let rows_ok = |lo: &SVector<f64, NG>, hi: &SVector<f64, NG>, l1: &[f64], l2: &[f64]| {
            lo.iter().zip(hi.iter()).all(|(&l, &h)| bounds_ok(l, h))
                && penalties_ok(l1)
                && penalties_ok(l2)
        };
        let t = &self.terminal;
        self.x0.iter().all(|v| v.is_finite())
            && finite_m(t.cg.as_slice())
            && rows_ok(&t.g_lo, &t.g_hi, t.soft_l1.as_slice(), t.soft_l2.as_slice())
            && finite_m(self.terminal.q.as_slice())
            && finite_m(self.terminal.q_lin.as_slice())
            && self
                .terminal
                .x_lo
                .iter()
                .zip(self.terminal.x_hi.iter())
                .all(|(&l, &h)| bounds_ok(l, h))
            && self.stages.iter().enumerate().all(|(k, s)| {
                finite_m(s.a.as_slice())
                    && finite_m(s.b.as_slice())
                    && finite_m(s.c.as_slice())
                    && finite_m(s.q.as_slice())
                    && finite_m(s.r.as_slice())
                    && finite_m(s.q_lin.as_slice())
                    && finite_m(s.r_lin.as_slice())
                    && (k == 0
                        || s.x_lo
                            .iter()
                            .zip(s.x_hi.iter())
                            .all(|(&l, &h)| bounds_ok(l, h)))
                    && s.u_lo
                        .iter()
                        .zip(s.u_hi.iter())
                        .all(|(&l, &h)| bounds_ok(l, h))
                    && finite_m(s.cg.as_slice())
                    && finite_m(s.dg.as_slice())
                    && rows_ok(&s.g_lo, &s.g_hi, s.soft_l1.as_slice(), s.soft_l2.as_slice())
            })
    }

    /// The objective at a trajectory (`x` of length N + 1, `u` of length N), the soft rows'
    /// penalties at their smallest slacks included (boxes and hard rows are not checked).
    pub fn objective(&self, x: &[SVector<f64, NX>], u: &[SVector<f64, NU>]) -> f64 {
        let mut j = 0.0;
        for (k, s) in self.stages.iter().enumerate() {
            j += 0.5 * s.q.dot(&x[k].component_mul(&x[k]))
                + s.q_lin.dot(&x[k])
                + 0.5 * s.r.dot(&u[k].component_mul(&u[k]))
                + s.r_lin.dot(&u[k]);
            let g = s.cg * x[k] + s.dg * u[k];
            for i in 0..NG {
                j += row_violation_cost(g[i], s.g_lo[i], s.g_hi[i], s.soft_l1[i], s.soft_l2[i]);
            }
        }
        let n = self.horizon();
        let t = &self.terminal;
        let g = t.cg * x[n];
        for i in 0..NG {
            j += row_violation_cost(g[i], t.g_lo[i], t.g_hi[i], t.soft_l1[i], t.soft_l2[i]);
        }
        j + 0.5 * t.q.dot(&x[n].component_mul(&x[n])) + t.q_lin.dot(&x[n])
    }
}
