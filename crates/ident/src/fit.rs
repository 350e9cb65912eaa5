//! Least-squares fits with confidence intervals.
//!
//! - Pacejka per axle, `F = D sin(C atan(B alpha))` (eq 2.41-2.42, E = 0 as the thesis):
//!   Levenberg-Marquardt from several starts, `B, D > 0`, `0 < C < 2` (the car file's range).
//! - Drivetrain, `F_rx = C_m1 D - C_m2 D v_x - C_r0 - C_r2 v_x^2` (eq 2.43, forces): linear
//!   least squares.
//!
//! Intervals are the asymptotic 95 % ones: `1.96 sqrt(diag(s^2 (J'J)^-1))` with `s^2` the
//! residual variance. They assume independent residuals; neighbouring samples of a smoothed
//! signal are not, so the intervals are narrower than the truth by about the square root of
//! the samples per smoothing window. They are reported with that factor applied
//! ([`Fit::with_correlation`]).

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

/// A fitted parameter.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Estimate {
    /// The value.
    pub value: f64,
    /// Half width of its 95 % confidence interval (same unit).
    pub ci95: f64,
}

/// What a fit found.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Fit {
    /// The parameters, in the fit's order.
    pub params: Vec<Estimate>,
    /// Samples used.
    pub samples: usize,
    /// RMS residual (N).
    pub rms_residual: f64,
}

impl Fit {
    /// Widen the intervals by `sqrt(k)`: `k` neighbouring samples share their information.
    pub fn with_correlation(mut self, k: f64) -> Fit {
        let f = k.max(1.0).sqrt();
        for p in &mut self.params {
            p.ci95 *= f;
        }
        self
    }
}

fn model(p: &[f64; 3], a: f64) -> f64 {
    let [b, c, d] = *p;
    d * (c * (b * a).atan()).sin()
}

/// `dF/d(B, C, D)`.
fn grad(p: &[f64; 3], a: f64) -> [f64; 3] {
    let [b, c, d] = *p;
    let th = (b * a).atan();
    let cs = (c * th).cos();
    [
        d * cs * c * a / (1.0 + b * b * a * a),
        d * cs * th,
        (c * th).sin(),
    ]
}

fn sse(p: &[f64; 3], data: &[(f64, f64)]) -> f64 {
    data.iter().map(|&(a, f)| (f - model(p, a)).powi(2)).sum()
}

fn feasible(p: &[f64; 3]) -> bool {
    p[0] > 0.0 && p[1] > 0.0 && p[1] < 2.0 && p[2] > 0.0 && p.iter().all(|v| v.is_finite())
}

/// Levenberg-Marquardt from `p0`.
fn lm(mut p: [f64; 3], data: &[(f64, f64)]) -> [f64; 3] {
    let mut lambda = 1e-3;
    let mut cost = sse(&p, data);
    for _ in 0..200 {
        let mut jtj = Matrix3::<f64>::zeros();
        let mut jtr = Vector3::<f64>::zeros();
        for &(a, f) in data {
            let g = Vector3::from(grad(&p, a));
            let r = f - model(&p, a);
            jtj += g * g.transpose();
            jtr += g * r;
        }
        let mut improved = false;
        for _ in 0..20 {
            let mut m = jtj;
            for k in 0..3 {
                m[(k, k)] *= 1.0 + lambda;
                m[(k, k)] += 1e-12;
            }
            let Some(step) = m.lu().solve(&jtr) else {
                lambda *= 10.0;
                continue;
            };
            let q = [p[0] + step[0], p[1] + step[1], p[2] + step[2]];
            if feasible(&q) {
                let c = sse(&q, data);
                if c < cost {
                    let rel = (cost - c) / cost.max(1e-300);
                    p = q;
                    cost = c;
                    lambda = (lambda * 0.3).max(1e-12);
                    improved = true;
                    if rel < 1e-12 {
                        return p;
                    }
                    break;
                }
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    p
}

/// Fit Pacejka's B, C, D to (slip angle, force) pairs. None with fewer than 10 samples.
pub fn pacejka(data: &[(f64, f64)]) -> Option<Fit> {
    if data.len() < 10 {
        return None;
    }
    // The slope at the origin (B C D) from the small slip angles, and the largest force.
    let small: Vec<_> = data.iter().filter(|(a, _)| a.abs() < 0.03).collect();
    let slope = if small.len() >= 3 {
        let num: f64 = small.iter().map(|(a, f)| a * f).sum();
        let den: f64 = small.iter().map(|(a, _)| a * a).sum();
        (num / den).abs()
    } else {
        let num: f64 = data.iter().map(|(a, f)| a * f).sum();
        let den: f64 = data.iter().map(|(a, _)| a * a).sum();
        (num / den).abs()
    };
    let fmax = data.iter().map(|(_, f)| f.abs()).fold(0.0, f64::max);
    let mut best: Option<([f64; 3], f64)> = None;
    for c0 in [0.05, 0.3, 0.8, 1.2, 1.6, 1.9] {
        for dscale in [1.05, 1.5, 3.0, 10.0] {
            let d0 = fmax * dscale;
            let b0 = slope / (c0 * d0);
            let p0 = [b0, c0, d0];
            if !feasible(&p0) {
                continue;
            }
            let p = lm(p0, data);
            let c = sse(&p, data);
            if best.is_none_or(|(_, bc)| c < bc) {
                best = Some((p, c));
            }
        }
    }
    let (p, cost) = best?;
    let n = data.len();
    let s2 = cost / (n as f64 - 3.0).max(1.0);
    let mut jtj = Matrix3::<f64>::zeros();
    for &(a, _) in data {
        let g = Vector3::from(grad(&p, a));
        jtj += g * g.transpose();
    }
    // An ill-conditioned J'J (parameters that trade against each other, data in the linear
    // range only) has no meaningful inverse: the intervals are then infinite.
    let sv = jtj.singular_values();
    let well = sv.max() > 0.0 && sv.min() / sv.max() > 1e-12;
    let cov = well.then(|| jtj.try_inverse()).flatten().map(|m| m * s2);
    let ci = |k: usize| cov.map_or(f64::INFINITY, |c| 1.96 * c[(k, k)].max(0.0).sqrt());
    Some(Fit {
        params: (0..3)
            .map(|k| Estimate {
                value: p[k],
                ci95: ci(k),
            })
            .collect(),
        samples: n,
        rms_residual: (cost / n as f64).sqrt(),
    })
}

/// Linear least squares `y = X theta`; none when X'X is singular or there are too few rows.
pub fn linear(x: &[Vec<f64>], y: &[f64]) -> Option<Fit> {
    let n = y.len();
    let p = x.first()?.len();
    if n < p + 5 {
        return None;
    }
    let xm = DMatrix::from_fn(n, p, |r, c| x[r][c]);
    let yv = DVector::from_column_slice(y);
    let xtx = xm.transpose() * &xm;
    let inv = xtx.try_inverse()?;
    let theta = &inv * xm.transpose() * &yv;
    let r = &yv - &xm * &theta;
    let cost = r.dot(&r);
    let s2 = cost / (n - p) as f64;
    Some(Fit {
        params: (0..p)
            .map(|k| Estimate {
                value: theta[k],
                ci95: 1.96 * (inv[(k, k)] * s2).max(0.0).sqrt(),
            })
            .collect(),
        samples: n,
        rms_residual: (cost / n as f64).sqrt(),
    })
}

/// The force curve's slope at `alpha` relative to its slope at 0: 1 in the linear range, 0 at
/// the peak, negative beyond it.
pub fn relative_slope(b: f64, c: f64, alpha: f64) -> f64 {
    let th = (b * alpha).atan();
    (c * th).cos() / (1.0 + b * b * alpha * alpha)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pacejka_recovers_noisy_orca_rear_data_that_saturates() {
        // ORCA rear axle: B 3.3852, C 1.2691, D 0.1737; slip to 0.45 rad both ways, 2 mN of
        // noise (a deterministic pattern).
        let p = [3.3852, 1.2691, 0.1737];
        let data: Vec<(f64, f64)> = (0..400)
            .map(|k| {
                let a = -0.45 + 0.9 * k as f64 / 399.0;
                let noise = 0.002 * (((k * 7919) % 13) as f64 / 6.0 - 1.0);
                (a, model(&p, a) + noise)
            })
            .collect();
        let f = pacejka(&data).expect("fit");
        for (k, (est, truth)) in f.params.iter().zip(p).enumerate() {
            let e = (est.value - truth) / truth;
            assert!(e.abs() < 0.03, "param {k}: {est:?}");
            assert!(est.ci95 > 0.0 && est.ci95.is_finite());
        }
    }

    #[test]
    fn linear_least_squares_is_exact_on_exact_data() {
        let x: Vec<Vec<f64>> = (0..20).map(|k| vec![1.0, k as f64]).collect();
        let y: Vec<f64> = (0..20).map(|k| 2.0 + 0.5 * k as f64).collect();
        let f = linear(&x, &y).unwrap();
        assert!((f.params[0].value - 2.0).abs() < 1e-9 && (f.params[1].value - 0.5).abs() < 1e-9);
    }
}
