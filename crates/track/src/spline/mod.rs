//! Periodic cubic splines: interpolation, smoothing (Reinsch) and Gauss-Legendre
//! quadrature, on knots given by their spacings `h[i]` = t(i+1) - t(i), where
//! segment n-1 closes the loop from the last knot back to knot 0.

mod banded;

use banded::CyclicBandedCholesky;
pub(crate) use banded::NotPositiveDefinite;

/// One cubic piece a + b t + c t^2 + d t^3 on t in [0, h].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct Cubic {
    pub a: f64,
    pub b: f64,
    pub c: f64,
    pub d: f64,
}

impl Cubic {
    /// Value at local parameter t.
    #[inline]
    pub(crate) fn value(&self, t: f64) -> f64 {
        self.a + t * (self.b + t * (self.c + t * self.d))
    }

    /// First derivative at t.
    #[inline]
    pub(crate) fn d1(&self, t: f64) -> f64 {
        self.b + t * (2.0 * self.c + t * 3.0 * self.d)
    }

    /// Second derivative at t.
    #[inline]
    pub(crate) fn d2(&self, t: f64) -> f64 {
        2.0 * self.c + 6.0 * self.d * t
    }
}

/// The periodic interpolation matrix R (the second derivatives M solve
/// R M = D y, with D the periodic divided second difference): entry(i, d) is
/// R(i, i + d).
fn interpolation_entry(h: &[f64], i: usize, d: usize) -> f64 {
    let n = h.len();
    let h_prev = h[(i + n - 1) % n];
    match d {
        0 => (h_prev + h[i]) / 3.0,
        1 => h[i] / 6.0,
        _ => 0.0,
    }
}

/// (D y)(i): (y(i+1) - y(i)) / h(i) - (y(i) - y(i-1)) / h(i-1).
fn second_difference(h: &[f64], y: &[f64], out: &mut [f64]) {
    let n = h.len();
    for i in 0..n {
        let ip = (i + 1) % n;
        let im = (i + n - 1) % n;
        out[i] = (y[ip] - y[i]) / h[i] - (y[i] - y[im]) / h[im];
    }
}

/// Cubic pieces from knot values and second derivatives.
fn pieces(h: &[f64], y: &[f64], m: &[f64]) -> Vec<Cubic> {
    let n = h.len();
    (0..n)
        .map(|i| {
            let ip = (i + 1) % n;
            let hi = h[i];
            Cubic {
                a: y[i],
                b: (y[ip] - y[i]) / hi - hi * (2.0 * m[i] + m[ip]) / 6.0,
                c: 0.5 * m[i],
                d: (m[ip] - m[i]) / (6.0 * hi),
            }
        })
        .collect()
}

/// Periodic C2 cubic interpolation of each channel in `values` (each of length
/// n = h.len() >= 3). Returns the pieces per channel.
pub(crate) fn interpolate(
    h: &[f64],
    values: &[&[f64]],
) -> Result<Vec<Vec<Cubic>>, NotPositiveDefinite> {
    let n = h.len();
    let chol = CyclicBandedCholesky::new(n, 1, |i, d| interpolation_entry(h, i, d))?;
    let mut rhs = vec![0.0; n];
    let mut m = vec![0.0; n];
    let mut work = vec![0.0; n];
    let mut out = Vec::with_capacity(values.len());
    for y in values {
        second_difference(h, y, &mut rhs);
        chol.solve(&rhs, &mut m, &mut work);
        out.push(pieces(h, y, &m));
    }
    Ok(out)
}

/// Periodic cubic smoothing spline (Reinsch) with a penalty weight per knot:
/// minimises sum_i (y_i - g_i)^2 / mu_i + integral of g''(t)^2 dt (for mu_i > 0;
/// mu_i = 0 pins g_i = y_i), for each channel, and returns the smoothed knot
/// values g_i. With M = diag(mu) and D the periodic second difference, the
/// knot second derivatives solve (R + D M D) gamma = D y and g = y - M D gamma;
/// the spline itself is the periodic interpolating spline of the g_i.
/// A uniform mu = lambda is the classic sum (y - g)^2 + lambda integral g''^2.
/// Needs n >= 5.
pub(crate) fn smooth(
    h: &[f64],
    values: &[&[f64]],
    mu: &[f64],
) -> Result<Vec<Vec<f64>>, NotPositiveDefinite> {
    let n = h.len();
    let inv = |i: usize| 1.0 / h[i % n];
    let m = |i: usize| mu[i % n];
    // (D M D)(i, i + d).
    let dmd = |i: usize, d: usize| -> f64 {
        let (hm, h0, h1) = (inv(i + n - 1), inv(i), inv(i + 1));
        match d {
            0 => m(i + n - 1) * hm * hm + m(i) * (hm + h0) * (hm + h0) + m(i + 1) * h0 * h0,
            1 => -m(i) * h0 * (hm + h0) - m(i + 1) * h0 * (h0 + h1),
            2 => m(i + 1) * h0 * h1,
            _ => 0.0,
        }
    };
    let chol = CyclicBandedCholesky::new(n, 2, |i, d| interpolation_entry(h, i, d) + dmd(i, d))?;
    let mut rhs = vec![0.0; n];
    let mut gamma = vec![0.0; n];
    let mut work = vec![0.0; n];
    let mut dgamma = vec![0.0; n];
    let mut out = Vec::with_capacity(values.len());
    for y in values {
        second_difference(h, y, &mut rhs);
        chol.solve(&rhs, &mut gamma, &mut work);
        // D is symmetric, so D^T gamma = D gamma.
        second_difference(h, &gamma, &mut dgamma);
        out.push(
            y.iter()
                .zip(&dgamma)
                .zip(mu)
                .map(|((yi, dg), mi)| yi - mi * dg)
                .collect(),
        );
    }
    Ok(out)
}

/// Gauss-Legendre nodes on [0, 1] and weights (8 points: exact for degree 15).
pub(crate) const GAUSS_NODES: [f64; 8] = [
    0.019_855_071_751_231_856,
    0.101_666_761_293_186_63,
    0.237_233_795_041_835_5,
    0.408_282_678_752_175_1,
    0.591_717_321_247_825,
    0.762_766_204_958_164_5,
    0.898_333_238_706_813_4,
    0.980_144_928_248_768_1,
];

/// Weights matching [`GAUSS_NODES`] (sum to 1).
pub(crate) const GAUSS_WEIGHTS: [f64; 8] = [
    0.050_614_268_145_188_13,
    0.111_190_517_226_687_24,
    0.156_853_322_938_943_64,
    0.181_341_891_689_181,
    0.181_341_891_689_181,
    0.156_853_322_938_943_64,
    0.111_190_517_226_687_24,
    0.050_614_268_145_188_13,
];

/// Integral of f over [a, b] by 8-point Gauss-Legendre.
pub(crate) fn gauss(a: f64, b: f64, f: impl Fn(f64) -> f64) -> f64 {
    let len = b - a;
    GAUSS_NODES
        .iter()
        .zip(GAUSS_WEIGHTS)
        .map(|(x, w)| w * f(a + len * x))
        .sum::<f64>()
        * len
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::TAU;

    #[test]
    fn interpolates_and_closes_c2() {
        let n = 16;
        let h: Vec<f64> = (0..n).map(|i| 0.5 + 0.05 * (i % 4) as f64).collect();
        let total: f64 = h.iter().sum();
        let mut t = 0.0;
        let y: Vec<f64> = h
            .iter()
            .map(|hi| {
                let v = (TAU * t / total).sin();
                t += hi;
                v
            })
            .collect();
        let p = &interpolate(&h, &[&y]).expect("SPD")[0];
        for i in 0..n {
            let j = (i + 1) % n;
            // Continuity of value, slope and curvature at every knot, the
            // closing one included: only round-off remains.
            assert!((p[i].value(h[i]) - p[j].a).abs() < 1e-12);
            assert!((p[i].d1(h[i]) - p[j].d1(0.0)).abs() < 1e-11);
            assert!((p[i].d2(h[i]) - p[j].d2(0.0)).abs() < 1e-10);
            assert!((p[i].a - y[i]).abs() < 1e-15);
        }
    }

    #[test]
    fn smoothing_with_zero_lambda_interpolates_and_large_lambda_flattens() {
        let n = 20;
        let h = vec![1.0; n];
        let y: Vec<f64> = (0..n).map(|i| (TAU * i as f64 / n as f64).cos()).collect();
        let g0 = &smooth(&h, &[&y], &[0.0; 20]).expect("SPD")[0];
        for (a, b) in g0.iter().zip(&y) {
            assert!((a - b).abs() < 1e-12);
        }
        // A huge penalty leaves (almost) only the straight, here constant,
        // periodic part: the mean of the data, which is 0.
        let g = &smooth(&h, &[&y], &[1e9; 20]).expect("SPD")[0];
        for v in g {
            assert!(v.abs() < 1e-3, "{v}");
        }
        // The mean is preserved for any lambda (D sums to zero).
        let g = &smooth(&h, &[&y], &[3.0; 20]).expect("SPD")[0];
        assert!(g.iter().sum::<f64>().abs() < 1e-9);
    }

    #[test]
    fn gauss_integrates_polynomials_exactly() {
        let v = gauss(0.0, 2.0, |x| x.powi(15));
        assert!((v - 2f64.powi(16) / 16.0).abs() < 1e-9);
    }
}
