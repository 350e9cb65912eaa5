//! Forward-mode automatic differentiation on the stack.
//!
//! Every model writes its right-hand side once, generic over [`Real`]. Evaluated on `f64` it is
//! the model; evaluated on [`Dual<N>`] (a value plus its gradient with respect to `N` seeded
//! variables) it gives the exact Jacobian in the same pass, with no heap allocation and no
//! hand-derived formulas that could drift from the model. The gradient is a plain `[f64; N]`, so
//! the compiler unrolls and vectorises the per-operation loops.

use core::ops::{Add, Div, Mul, Neg, Sub};

/// The scalar operations the model equations need. Implemented by `f64` and [`Dual<N>`].
pub trait Real:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
{
    /// The value (the real part).
    fn re(self) -> f64;
    /// A constant (zero gradient).
    fn cst(v: f64) -> Self;
    /// `sin(x)`.
    fn sin(self) -> Self;
    /// `cos(x)`.
    fn cos(self) -> Self;
    /// `tan(x)`.
    fn tan(self) -> Self;
    /// `atan(x)`.
    fn atan(self) -> Self;
    /// `tanh(x)`.
    fn tanh(self) -> Self;
    /// `|x|`; its derivative at 0 is taken as 0 (only used in `x |x|`, which is C1).
    fn abs(self) -> Self;
    /// `sqrt(x)`, for `x > 0`.
    fn sqrt(self) -> Self;
}

impl Real for f64 {
    #[inline(always)]
    fn re(self) -> f64 {
        self
    }
    #[inline(always)]
    fn cst(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn sin(self) -> Self {
        f64::sin(self)
    }
    #[inline(always)]
    fn cos(self) -> Self {
        f64::cos(self)
    }
    #[inline(always)]
    fn tan(self) -> Self {
        f64::tan(self)
    }
    #[inline(always)]
    fn atan(self) -> Self {
        f64::atan(self)
    }
    #[inline(always)]
    fn tanh(self) -> Self {
        f64::tanh(self)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
}

/// A value and its gradient with respect to `N` seeded variables.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dual<const N: usize> {
    /// Value.
    pub re: f64,
    /// Gradient.
    pub du: [f64; N],
}

impl<const N: usize> Dual<N> {
    /// The `i`-th independent variable with value `re` (gradient = unit vector `e_i`).
    #[inline(always)]
    pub fn var(re: f64, i: usize) -> Self {
        let mut du = [0.0; N];
        du[i] = 1.0;
        Self { re, du }
    }

    /// Chain rule for a unary function with value `re` and derivative `d` at `self.re`.
    #[inline(always)]
    fn chain(self, re: f64, d: f64) -> Self {
        let mut du = self.du;
        for g in &mut du {
            *g *= d;
        }
        Self { re, du }
    }
}

impl<const N: usize> Add for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        let mut du = self.du;
        for (g, h) in du.iter_mut().zip(o.du.iter()) {
            *g += h;
        }
        Self {
            re: self.re + o.re,
            du,
        }
    }
}

impl<const N: usize> Sub for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        let mut du = self.du;
        for (g, h) in du.iter_mut().zip(o.du.iter()) {
            *g -= h;
        }
        Self {
            re: self.re - o.re,
            du,
        }
    }
}

impl<const N: usize> Mul for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        let mut du = [0.0; N];
        for ((g, a), b) in du.iter_mut().zip(self.du.iter()).zip(o.du.iter()) {
            *g = a * o.re + b * self.re;
        }
        Self {
            re: self.re * o.re,
            du,
        }
    }
}

impl<const N: usize> Div for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        // The value is computed exactly as `f64` division so that f and its Jacobian pass agree
        // to the last bit.
        let re = self.re / o.re;
        let inv = 1.0 / o.re;
        let mut du = [0.0; N];
        for ((g, a), b) in du.iter_mut().zip(self.du.iter()).zip(o.du.iter()) {
            *g = (a - re * b) * inv;
        }
        Self { re, du }
    }
}

impl<const N: usize> Neg for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.chain(-self.re, -1.0)
    }
}

impl<const N: usize> Add<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn add(self, c: f64) -> Self {
        Self {
            re: self.re + c,
            du: self.du,
        }
    }
}

impl<const N: usize> Sub<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, c: f64) -> Self {
        Self {
            re: self.re - c,
            du: self.du,
        }
    }
}

impl<const N: usize> Mul<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, c: f64) -> Self {
        self.chain(self.re * c, c)
    }
}

impl<const N: usize> Div<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, c: f64) -> Self {
        self.chain(self.re / c, 1.0 / c)
    }
}

impl<const N: usize> Real for Dual<N> {
    #[inline(always)]
    fn re(self) -> f64 {
        self.re
    }
    #[inline(always)]
    fn cst(v: f64) -> Self {
        Self {
            re: v,
            du: [0.0; N],
        }
    }
    #[inline(always)]
    fn sin(self) -> Self {
        let (s, c) = self.re.sin_cos();
        self.chain(s, c)
    }
    #[inline(always)]
    fn cos(self) -> Self {
        let (s, c) = self.re.sin_cos();
        self.chain(c, -s)
    }
    #[inline(always)]
    fn tan(self) -> Self {
        let t = self.re.tan();
        self.chain(t, 1.0 + t * t)
    }
    #[inline(always)]
    fn atan(self) -> Self {
        self.chain(self.re.atan(), 1.0 / (1.0 + self.re * self.re))
    }
    #[inline(always)]
    fn tanh(self) -> Self {
        let t = self.re.tanh();
        self.chain(t, 1.0 - t * t)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        if self.re < 0.0 { -self } else { self }
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        let r = self.re.sqrt();
        self.chain(r, 0.5 / r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Compares every rule with a central difference; 1e-8 absolute is far above the
    /// O(h^2) = 1e-10 truncation and the 1e-16 / h roundoff of the difference at h = 1e-5.
    #[test]
    fn unary_and_binary_rules_match_central_differences() {
        type D = Dual<2>;
        type Case = (&'static str, fn(D, D) -> D, fn(f64, f64) -> f64);
        let funcs: [Case; 10] = [
            (
                "sqrt",
                |a, b| (a * b + 1.0).sqrt(),
                |a, b| (a * b + 1.0).sqrt(),
            ),
            ("mul", |a, b| a * b, |a, b| a * b),
            ("div", |a, b| a / b, |a, b| a / b),
            ("sub", |a, b| a - b * 3.0, |a, b| a - b * 3.0),
            ("sin", |a, b| (a * b).sin(), |a, b| (a * b).sin()),
            ("cos", |a, b| (a + b).cos(), |a, b| (a + b).cos()),
            ("tan", |a, b| (a - b).tan(), |a, b| (a - b).tan()),
            ("atan", |a, b| (a / b).atan(), |a, b| (a / b).atan()),
            ("tanh", |a, b| (a * b).tanh(), |a, b| (a * b).tanh()),
            ("abs", |a, b| (a - b).abs() * a, |a, b| (a - b).abs() * a),
        ];
        let (a0, b0) = (0.7, 1.3);
        let h = 1e-5;
        for (name, fd, ff) in funcs {
            let r = fd(D::var(a0, 0), D::var(b0, 1));
            assert!((r.re - ff(a0, b0)).abs() < 1e-15, "{name} value");
            let da = (ff(a0 + h, b0) - ff(a0 - h, b0)) / (2.0 * h);
            let db = (ff(a0, b0 + h) - ff(a0, b0 - h)) / (2.0 * h);
            assert!(
                (r.du[0] - da).abs() < 1e-8,
                "{name} d/da {} vs {da}",
                r.du[0]
            );
            assert!(
                (r.du[1] - db).abs() < 1e-8,
                "{name} d/db {} vs {db}",
                r.du[1]
            );
        }
    }
}
