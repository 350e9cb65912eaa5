//! Whether the borders' uncertainty margin keeps its promise: in a lock-step run, every
//! stage `k = 1..=N` of every step's plan is compared with where the car truly is `k` samples
//! later.
//!
//! The NMPC backs each border row off by `z sigma_k`, `sigma_k = sqrt(n_k' Sigma_k n_k)` with
//! `Sigma_k` the state's covariance propagated along the plan and `z` the normal quantile of
//! the preset's `violation_probability` `p`. The promise: the car's true position at that
//! stage lies beyond `z sigma_k` of the planned one, along the border's normal, with
//! probability `p` on each side. The observed rate is the share of (stage, side) pairs where
//! it did, over all stages with `sigma_k > 0`; its binomial standard error is reported with it.

use std::collections::VecDeque;

use serde::Serialize;

/// One step's plan: its time and, per stage `k = 1..=N`, the planned position, the border's
/// normal and `sigma_k`.
struct Pending {
    t0: f64,
    stages: Vec<[f64; 5]>,
}

/// The accumulator of one run.
pub struct Calibration {
    p: f64,
    z: f64,
    ts: f64,
    pending: VecDeque<Pending>,
    free: Vec<Vec<[f64; 5]>>,
    samples: u64,
    beyond_left: u64,
    beyond_right: u64,
    sigma_sum: f64,
}

/// What a run showed.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct CalibrationReport {
    /// The promised probability per side, `p`.
    pub violation_probability: f64,
    /// Its normal quantile `z`.
    pub z: f64,
    /// Stages compared (each has two sides).
    pub samples: u64,
    /// The share of stages whose true position was beyond `z sigma` on the left.
    pub observed_left: f64,
    /// The same on the right.
    pub observed_right: f64,
    /// Both sides together, per side: `(left + right) / (2 samples)`.
    pub observed: f64,
    /// The binomial standard error of `observed` at the promised `p`.
    pub standard_error: f64,
    /// Mean `sigma_k` over the stages compared, m.
    pub sigma_mean_m: f64,
}

impl Calibration {
    /// An accumulator for the probability `p` per side (its quantile `z`) and sample time
    /// `ts`.
    pub fn new(p: f64, z: f64, ts: f64) -> Self {
        Calibration {
            p,
            z,
            ts,
            pending: VecDeque::new(),
            free: Vec::new(),
            samples: 0,
            beyond_left: 0,
            beyond_right: 0,
            sigma_sum: 0.0,
        }
    }

    /// The plan made at `t0`: `stages` yields, for `k = 1..=N`, the planned position, the
    /// border's unit normal (to the left) and `sigma_k`.
    pub fn plan(&mut self, t0: f64, stages: impl Iterator<Item = [f64; 5]>) {
        let mut v = self.free.pop().unwrap_or_default();
        v.clear();
        v.extend(stages);
        self.pending.push_back(Pending { t0, stages: v });
    }

    /// The car's true position at `t`: compared with every pending plan's stage for `t`.
    pub fn truth(&mut self, t: f64, x: f64, y: f64) {
        for p in &self.pending {
            let k = ((t - p.t0) / self.ts).round();
            if k < 1.0 || (t - p.t0 - k * self.ts).abs() > 0.25 * self.ts {
                continue;
            }
            let Some(st) = p.stages.get(k as usize - 1) else {
                continue;
            };
            let [px, py, nx, ny, sigma] = *st;
            if sigma.is_nan() || sigma <= 0.0 {
                continue;
            }
            let d = nx * (x - px) + ny * (y - py);
            self.samples += 1;
            self.sigma_sum += sigma;
            if d > self.z * sigma {
                self.beyond_left += 1;
            }
            if d < -self.z * sigma {
                self.beyond_right += 1;
            }
        }
        while let Some(front) = self.pending.front() {
            if t - front.t0 > (front.stages.len() as f64 + 0.5) * self.ts {
                let done = self.pending.pop_front().expect("front exists");
                self.free.push(done.stages);
            } else {
                break;
            }
        }
    }

    /// The figures so far.
    pub fn report(&self) -> CalibrationReport {
        let n = self.samples.max(1) as f64;
        CalibrationReport {
            violation_probability: self.p,
            z: self.z,
            samples: self.samples,
            observed_left: self.beyond_left as f64 / n,
            observed_right: self.beyond_right as f64 / n,
            observed: (self.beyond_left + self.beyond_right) as f64 / (2.0 * n),
            standard_error: (self.p * (1.0 - self.p) / (2.0 * n)).sqrt(),
            sigma_mean_m: self.sigma_sum / n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truths drawn as the plan's position plus Gaussian noise of the promised sigma along
    /// the normal: the observed rate is the promised one.
    #[test]
    fn a_true_sigma_gives_the_promised_rate() {
        // xorshift64*: uniform in (0, 1).
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut uniform = move || {
            state ^= state >> 12;
            state ^= state << 25;
            state ^= state >> 27;
            ((state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let (p, z) = (0.05, 1.6448536270);
        let mut cal = Calibration::new(p, z, 0.01);
        let sigma = 0.01;
        // One stage per plan, its truth one sample later.
        for i in 0..40_000 {
            let t0 = i as f64 * 0.01;
            cal.plan(t0, std::iter::once([0.0, 0.0, 0.0, 1.0, sigma]));
            // A standard normal by Box-Muller.
            let (u1, u2) = (uniform(), uniform());
            let g = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
            cal.truth(t0 + 0.01, 0.3, sigma * g);
        }
        let r = cal.report();
        assert_eq!(r.samples, 40_000);
        // Four standard errors (about 0.0024).
        assert!((r.observed - p).abs() < 4.0 * r.standard_error, "{r:?}");
        // A mean of 40 000 equal values: rounding only.
        assert!((r.sigma_mean_m - sigma).abs() < 1e-12, "{}", r.sigma_mean_m);
    }

    #[test]
    fn stages_meet_the_truth_k_samples_later() {
        let mut cal = Calibration::new(0.05, 1.0, 0.01);
        // Stage 2 of the plan at 0 is 1 m to the left: beyond at t = 0.02 only.
        cal.plan(
            0.0,
            [[0.0, 0.0, 0.0, 1.0, 0.1], [0.0, -1.0, 0.0, 1.0, 0.1]].into_iter(),
        );
        cal.truth(0.01, 0.0, 0.0);
        cal.truth(0.02, 0.0, 0.0);
        let r = cal.report();
        assert_eq!(r.samples, 2);
        assert_eq!(r.observed_left, 0.5);
        assert_eq!(r.observed_right, 0.0);
        // The plan is dropped once its last stage has passed.
        cal.truth(0.03, 0.0, 0.0);
        assert!(cal.pending.is_empty());
    }
}
