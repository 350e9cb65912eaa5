//! The box-constrained linear-quadratic (LQ) optimal control problem one real-time iteration
//! solves, stored stage by stage.

use nalgebra::{SMatrix, SVector};

/// One stage `k` of an [`LqProblem`]: the dynamics from `x_k` to `x_(k+1)`, the cost of
/// `(x_k, u_k)` and the bounds on them.
///
/// ```text
/// x_(k+1) = A x_k + B u_k + c
/// cost_k  = 1/2 x_k' Q x_k + q' x_k + 1/2 u_k' R u_k + r' u_k
/// x_lo <= x_k <= x_hi,  u_lo <= u_k <= u_hi      (component-wise; +-inf: no bound)
/// ```
///
/// `Q` and `R` are diagonal, as the Gauss-Newton Hessian of a least-squares cost with diagonal
/// weights is (thesis eq 3.47): `Q >= 0`, `R > 0` component-wise. The state bounds of stage 0
/// are ignored: `x_0` is fixed ([`LqProblem::x0`]).
#[derive(Clone, Debug, PartialEq)]
pub struct LqStage<const NX: usize, const NU: usize> {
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
}

impl<const NX: usize, const NU: usize> Default for LqStage<NX, NU> {
    /// Identity dynamics, zero cost, no bounds.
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
        }
    }
}

/// The terminal stage `N`: cost and bounds of `x_N`.
#[derive(Clone, Debug, PartialEq)]
pub struct LqTerminal<const NX: usize> {
    /// Diagonal of the terminal Hessian `W` (nonnegative).
    pub q: SVector<f64, NX>,
    /// Terminal gradient.
    pub q_lin: SVector<f64, NX>,
    /// Lower bounds on `x_N`.
    pub x_lo: SVector<f64, NX>,
    /// Upper bounds on `x_N`.
    pub x_hi: SVector<f64, NX>,
}

impl<const NX: usize> Default for LqTerminal<NX> {
    /// Zero cost, no bounds.
    fn default() -> Self {
        Self {
            q: SVector::zeros(),
            q_lin: SVector::zeros(),
            x_lo: SVector::repeat(f64::NEG_INFINITY),
            x_hi: SVector::repeat(f64::INFINITY),
        }
    }
}

/// A box-constrained LQ optimal control problem with horizon `N`:
///
/// ```text
/// minimise   sum_(k<N) cost_k(x_k, u_k) + 1/2 x_N' W x_N + w' x_N
/// subject to x_0 = x0,  x_(k+1) = A_k x_k + B_k u_k + c_k,  bounds on x_1..x_N, u_0..u_(N-1)
/// ```
///
/// The KKT matrix is banded (stage k couples only `x_k`, `u_k`, `x_(k+1)`), which
/// [`super::RiccatiIpm`] exploits. The storage is allocated once by [`LqProblem::new`] and
/// filled in place.
#[derive(Clone, Debug, PartialEq)]
pub struct LqProblem<const NX: usize, const NU: usize> {
    /// Stages `0..N`.
    pub stages: Vec<LqStage<NX, NU>>,
    /// Terminal stage `N`.
    pub terminal: LqTerminal<NX>,
    /// The fixed initial state `x_0`.
    pub x0: SVector<f64, NX>,
}

impl<const NX: usize, const NU: usize> LqProblem<NX, NU> {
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
    /// NaN) and every lower bound is at most its upper bound.
    pub fn is_well_formed(&self) -> bool {
        let bounds_ok = |lo: f64, hi: f64| !lo.is_nan() && !hi.is_nan() && lo <= hi;
        let finite_m = |m: &[f64]| m.iter().all(|v| v.is_finite());
        self.x0.iter().all(|v| v.is_finite())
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
            })
    }

    /// The objective at a trajectory (`x` of length N + 1, `u` of length N).
    pub fn objective(&self, x: &[SVector<f64, NX>], u: &[SVector<f64, NU>]) -> f64 {
        let mut j = 0.0;
        for (k, s) in self.stages.iter().enumerate() {
            j += 0.5 * s.q.dot(&x[k].component_mul(&x[k]))
                + s.q_lin.dot(&x[k])
                + 0.5 * s.r.dot(&u[k].component_mul(&u[k]))
                + s.r_lin.dot(&u[k]);
        }
        let n = self.horizon();
        let t = &self.terminal;
        j + 0.5 * t.q.dot(&x[n].component_mul(&x[n])) + t.q_lin.dot(&x[n])
    }
}
