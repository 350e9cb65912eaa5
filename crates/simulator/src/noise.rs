//! A seeded Gaussian noise source (Box-Muller on a seeded PRNG), so runs repeat exactly.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// Seeded normal and uniform samples.
#[derive(Debug, Clone)]
pub struct Noise {
    rng: StdRng,
    spare: Option<f64>,
}

impl Noise {
    /// A source that gives the same sequence for the same seed.
    pub fn new(seed: u64) -> Self {
        Noise {
            rng: StdRng::seed_from_u64(seed),
            spare: None,
        }
    }

    /// A standard normal sample.
    pub fn standard_normal(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        // u1 in (0, 1] so that ln(u1) is finite.
        let u1: f64 = 1.0 - self.rng.random::<f64>();
        let u2: f64 = self.rng.random::<f64>();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }

    /// A normal sample with the given standard deviation (0 gives exactly 0).
    pub fn normal(&mut self, std_dev: f64) -> f64 {
        if std_dev > 0.0 {
            std_dev * self.standard_normal()
        } else {
            0.0
        }
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        p > 0.0 && self.rng.random::<f64>() < p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moments_of_the_normal_samples() {
        let mut n = Noise::new(7);
        let k = 200_000;
        let xs: Vec<f64> = (0..k).map(|_| n.normal(2.0)).collect();
        let mean = xs.iter().sum::<f64>() / k as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / k as f64;
        // Standard error of the mean is 2/sqrt(2e5) = 0.0045; of the variance about
        // 4*sqrt(2/2e5) = 0.013. Five standard errors each.
        assert!(mean.abs() < 0.023, "mean {mean}");
        assert!((var - 4.0).abs() < 0.065, "variance {var}");
    }

    #[test]
    fn same_seed_same_sequence() {
        let mut a = Noise::new(3);
        let mut b = Noise::new(3);
        for _ in 0..10 {
            assert_eq!(a.normal(1.0), b.normal(1.0));
        }
        assert_eq!(Noise::new(1).normal(0.0), 0.0);
    }
}
