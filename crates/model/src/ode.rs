//! The interface every model offers to the integrators, the NMPC and the simulator.

use nalgebra::{SMatrix, SVector};

/// A continuous-time model `x' = f(x, u)` with `NX` states and `NU` inputs.
///
/// Implementations compute the Jacobians exactly (forward-mode automatic differentiation of the
/// same code as `f`) and allocate nothing.
pub trait OdeModel<const NX: usize, const NU: usize> {
    /// The state derivative `f(x, u)`.
    fn f(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> SVector<f64, NX>;

    /// `f(x, u)` together with `A = df/dx` and `B = df/du`, in one pass.
    fn f_and_jacobians(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
    ) -> (SVector<f64, NX>, SMatrix<f64, NX, NX>, SMatrix<f64, NX, NU>);

    /// `A = df/dx` and `B = df/du`.
    #[inline]
    fn jacobians(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
    ) -> (SMatrix<f64, NX, NX>, SMatrix<f64, NX, NU>) {
        let (_, a, b) = self.f_and_jacobians(x, u);
        (a, b)
    }
}
