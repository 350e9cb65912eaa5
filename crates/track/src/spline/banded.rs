//! Symmetric positive definite systems whose matrix is banded *cyclically*
//! (entry (i, j) is non-zero only when the periodic index distance of i and j
//! is at most `b`), as they come out of periodic spline fits.
//!
//! The interleaving order 0, n-1, 1, n-2, 2, ... puts every cyclic neighbour
//! pair within a small ordinary band, so a plain banded Cholesky factorisation
//! solves the system in O(n b^2) without corner corrections.

/// A cyclically banded SPD matrix, factorised once and solved for any number of
/// right-hand sides.
#[derive(Debug, Clone)]
pub(crate) struct CyclicBandedCholesky {
    n: usize,
    /// Half bandwidth in the interleaved order.
    band: usize,
    /// `pos[i]`: position of index i in the interleaved order.
    pos: Vec<usize>,
    /// Lower factor L, row-major: `l[p * (band + 1) + k]` holds L(p, p - band + k).
    l: Vec<f64>,
}

/// The factorisation met a non-positive pivot (the matrix is not SPD).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct NotPositiveDefinite;

impl CyclicBandedCholesky {
    /// Factorises the n x n matrix whose entries are given by `entry(i, d)` =
    /// A(i, (i + d) mod n) for d in 0..=b (the matrix is symmetric, so the
    /// entries with negative d follow). Requires n > 2 b.
    pub(crate) fn new(
        n: usize,
        b: usize,
        entry: impl Fn(usize, usize) -> f64,
    ) -> Result<Self, NotPositiveDefinite> {
        debug_assert!(n > 2 * b, "cyclic band too wide for n");
        let pos: Vec<usize> = (0..n)
            .map(|i| {
                if 2 * i < n {
                    2 * i
                } else {
                    2 * (n - 1 - i) + 1
                }
            })
            .collect();
        let mut band = 0;
        for i in 0..n {
            for d in 1..=b {
                let j = (i + d) % n;
                band = band.max(pos[i].abs_diff(pos[j]));
            }
        }
        let w = band + 1;
        // Assemble the permuted matrix (lower part) into the band storage.
        let mut l = vec![0.0; n * w];
        for i in 0..n {
            for d in 0..=b {
                let j = (i + d) % n;
                let v = entry(i, d);
                let (p, q) = (pos[i], pos[j]);
                let (hi, lo) = if p >= q { (p, q) } else { (q, p) };
                l[hi * w + (band - (hi - lo))] += v;
            }
        }
        // In-place banded Cholesky: A = L L^T.
        for p in 0..n {
            let first = p.saturating_sub(band);
            for q in first..=p {
                // sum over k of L(p,k) L(q,k) for k in max(first_p, first_q)..q
                let first_q = q.saturating_sub(band);
                let mut sum = l[p * w + (band - (p - q))];
                for k in first.max(first_q)..q {
                    sum -= l[p * w + (band - (p - k))] * l[q * w + (band - (q - k))];
                }
                if q == p {
                    if sum <= 0.0 || !sum.is_finite() {
                        return Err(NotPositiveDefinite);
                    }
                    l[p * w + band] = sum.sqrt();
                } else {
                    l[p * w + (band - (p - q))] = sum / l[q * w + band];
                }
            }
        }
        Ok(Self { n, band, pos, l })
    }

    /// Solves A x = rhs; `work` is scratch of length n (no allocation here).
    pub(crate) fn solve(&self, rhs: &[f64], x: &mut [f64], work: &mut [f64]) {
        let (n, band, w) = (self.n, self.band, self.band + 1);
        for i in 0..n {
            work[self.pos[i]] = rhs[i];
        }
        // Forward: L y = b.
        for p in 0..n {
            let mut sum = work[p];
            for k in p.saturating_sub(band)..p {
                sum -= self.l[p * w + (band - (p - k))] * work[k];
            }
            work[p] = sum / self.l[p * w + band];
        }
        // Backward: L^T x = y.
        for p in (0..n).rev() {
            let mut sum = work[p];
            for k in (p + 1)..n.min(p + band + 1) {
                sum -= self.l[k * w + (band - (k - p))] * work[k];
            }
            work[p] = sum / self.l[p * w + band];
        }
        for i in 0..n {
            x[i] = work[self.pos[i]];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Dense reference product of the cyclic matrix with a vector.
    fn apply(n: usize, b: usize, entry: &impl Fn(usize, usize) -> f64, x: &[f64]) -> Vec<f64> {
        let mut y = vec![0.0; n];
        for i in 0..n {
            for d in 0..=b {
                let j = (i + d) % n;
                let v = entry(i, d);
                y[i] += v * x[j];
                if d > 0 {
                    y[j] += v * x[i];
                }
            }
        }
        y
    }

    #[test]
    fn solves_cyclic_pentadiagonal_systems() {
        for n in [5_usize, 6, 7, 12, 101] {
            let entry = |i: usize, d: usize| match d {
                0 => 6.0 + (i % 3) as f64,
                1 => -1.0 - 0.1 * (i % 5) as f64,
                _ => 0.5,
            };
            let x_true: Vec<f64> = (0..n).map(|i| ((i * 7919) % 13) as f64 - 6.0).collect();
            let rhs = apply(n, 2, &entry, &x_true);
            let chol = CyclicBandedCholesky::new(n, 2, entry).expect("SPD");
            let mut x = vec![0.0; n];
            let mut work = vec![0.0; n];
            chol.solve(&rhs, &mut x, &mut work);
            for (a, b) in x.iter().zip(&x_true) {
                // Well-conditioned (diagonally dominant) system: round-off only.
                assert!((a - b).abs() < 1e-10, "n = {n}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn rejects_an_indefinite_matrix() {
        let entry = |_: usize, d: usize| if d == 0 { 1.0 } else { -2.0 };
        assert!(CyclicBandedCholesky::new(8, 1, entry).is_err());
    }
}
