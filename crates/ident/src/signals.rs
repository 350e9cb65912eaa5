//! Velocities and accelerations from logged poses: a local polynomial (Savitzky-Golay) fit on
//! the actual sample times (frames from a real camera are not evenly spaced), not causal. The
//! identification is offline, so a centred window costs nothing, and the poses are the
//! camera's best output (0.2 mm, 0.2 deg): differentiating them gives velocities about ten
//! times better than the VPU's real-time filter (its yaw rate: 0.3 rad/s RMS).

use nalgebra::{Matrix4, Vector4};

/// Value, first and second derivative of `y(t)` at each sample, from a cubic fitted by least
/// squares to the samples within `half_window_s` of it (at least 5 samples, else none).
pub fn derivatives(t: &[f64], y: &[f64], half_window_s: f64) -> Vec<Option<[f64; 3]>> {
    let n = t.len();
    let mut out = Vec::with_capacity(n);
    let (mut lo, mut hi) = (0usize, 0usize);
    for i in 0..n {
        while t[i] - t[lo] > half_window_s {
            lo += 1;
        }
        while hi + 1 < n && t[hi + 1] - t[i] <= half_window_s {
            hi += 1;
        }
        if hi < i {
            hi = i;
        }
        if hi + 1 - lo < 5 {
            out.push(None);
            continue;
        }
        // Normal equations in tau = (t - t_i) / h, scaled for conditioning.
        let h = half_window_s;
        let mut a = Matrix4::<f64>::zeros();
        let mut b = Vector4::<f64>::zeros();
        for k in lo..=hi {
            let tau = (t[k] - t[i]) / h;
            let p = [1.0, tau, tau * tau, tau * tau * tau];
            for r in 0..4 {
                for c in 0..4 {
                    a[(r, c)] += p[r] * p[c];
                }
                b[r] += p[r] * y[k];
            }
        }
        match a.cholesky() {
            Some(ch) => {
                let c = ch.solve(&b);
                out.push(Some([c[0], c[1] / h, 2.0 * c[2] / (h * h)]));
            }
            None => out.push(None),
        }
    }
    out
}

/// `a` unwrapped: each value moved by whole turns to within pi of the previous one.
pub fn unwrap(a: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(a.len());
    for &v in a {
        match out.last() {
            None => out.push(v),
            Some(&p) => {
                let d = (v - p + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI;
                out.push(p + d);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cubic_is_differentiated_exactly_on_uneven_samples() {
        let t: Vec<f64> = (0..200)
            .map(|k| k as f64 * 0.01 + 0.003 * ((k * 7 % 5) as f64 - 2.0))
            .collect();
        let f = |t: f64| 1.0 + 2.0 * t - 0.5 * t * t + 0.25 * t * t * t;
        let y: Vec<f64> = t.iter().map(|&t| f(t)).collect();
        let d = derivatives(&t, &y, 0.05);
        for (i, d) in d.iter().enumerate() {
            let d = d.expect("enough samples");
            let ti = t[i];
            assert!((d[0] - f(ti)).abs() < 1e-9);
            assert!((d[1] - (2.0 - ti + 0.75 * ti * ti)).abs() < 1e-8, "{i}");
            assert!((d[2] - (-1.0 + 1.5 * ti)).abs() < 1e-6, "{i}");
        }
    }

    #[test]
    fn unwrap_follows_turns() {
        let a = [3.0, -3.1, -2.9, 3.1];
        let u = unwrap(&a);
        assert!((u[1] - (-3.1 + std::f64::consts::TAU)).abs() < 1e-12);
        assert!((u[3] - 3.1 - std::f64::consts::TAU).abs() > 1.0);
    }
}
