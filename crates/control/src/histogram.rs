//! Step-time percentiles without allocation: a histogram with logarithmic bins.

/// Bins per decade: adjacent bin edges differ by 10^(1/200) = 1.16 %, so a percentile read
/// from the bin's geometric centre is within 0.58 % of the true sample.
const PER_DECADE: usize = 200;
/// Smallest resolved time: 100 ns; smaller samples land in the first bin.
const MIN_S: f64 = 1e-7;
/// Eight decades: 100 ns to 10 s; larger samples land in the last bin (and `max` keeps them).
const DECADES: usize = 8;
const BINS: usize = PER_DECADE * DECADES;

/// Percentiles of durations in seconds, allocation-free after construction.
#[derive(Debug, Clone)]
pub struct Histogram {
    counts: Box<[u32]>,
    n: u64,
    sum: f64,
    max: f64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl Histogram {
    /// An empty histogram.
    pub fn new() -> Self {
        Histogram {
            counts: vec![0; BINS].into_boxed_slice(),
            n: 0,
            sum: 0.0,
            max: 0.0,
        }
    }

    /// Record one duration, s (non-finite and negative samples count as 0).
    pub fn record(&mut self, seconds: f64) {
        let s = if seconds.is_finite() && seconds > 0.0 {
            seconds
        } else {
            0.0
        };
        let bin = if s <= MIN_S {
            0
        } else {
            (((s / MIN_S).log10() * PER_DECADE as f64) as usize).min(BINS - 1)
        };
        self.counts[bin] = self.counts[bin].saturating_add(1);
        self.n += 1;
        self.sum += s;
        self.max = self.max.max(s);
    }

    /// Number of samples.
    pub fn count(&self) -> u64 {
        self.n
    }

    /// Largest sample, s (exact).
    pub fn max(&self) -> f64 {
        self.max
    }

    /// Mean, s (exact).
    pub fn mean(&self) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            self.sum / self.n as f64
        }
    }

    /// The `q`-quantile (0..=1), s, to within 0.6 %; 0 when empty.
    pub fn quantile(&self, q: f64) -> f64 {
        if self.n == 0 {
            return 0.0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.n as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, &c) in self.counts.iter().enumerate() {
            seen += u64::from(c);
            if seen >= rank {
                if i == BINS - 1 {
                    return self.max;
                }
                let centre = MIN_S * 10f64.powf((i as f64 + 0.5) / PER_DECADE as f64);
                return centre.min(self.max);
            }
        }
        self.max
    }

    /// Share of samples above `seconds` (to the bin resolution).
    pub fn share_above(&self, seconds: f64) -> f64 {
        if self.n == 0 {
            return 0.0;
        }
        let edge = ((seconds / MIN_S).log10() * PER_DECADE as f64).max(0.0) as usize;
        let above: u64 = self
            .counts
            .iter()
            .skip(edge + 1)
            .map(|&c| u64::from(c))
            .sum();
        above as f64 / self.n as f64
    }

    /// Forget all samples.
    pub fn clear(&mut self) {
        self.counts.iter_mut().for_each(|c| *c = 0);
        self.n = 0;
        self.sum = 0.0;
        self.max = 0.0;
    }
}

/// Median, p99 and max in milliseconds, as the reports print them.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Percentiles {
    /// Median, ms.
    pub median: f64,
    /// 99th percentile, ms.
    pub p99: f64,
    /// Maximum, ms.
    pub max: f64,
}

impl From<&Histogram> for Percentiles {
    fn from(h: &Histogram) -> Self {
        Percentiles {
            median: h.quantile(0.5) * 1e3,
            p99: h.quantile(0.99) * 1e3,
            max: h.max() * 1e3,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_within_the_bin_resolution() {
        let mut h = Histogram::new();
        // 1..=1000 microseconds, uniformly.
        for i in 1..=1000 {
            h.record(i as f64 * 1e-6);
        }
        for (q, exact) in [(0.5, 500e-6), (0.99, 990e-6), (0.1, 100e-6)] {
            let got = h.quantile(q);
            assert!((got / exact - 1.0).abs() < 0.006, "q {q}: {got} vs {exact}");
        }
        assert_eq!(h.max(), 1e-3);
        assert!((h.mean() - 500.5e-6).abs() < 1e-12);
        assert!((h.share_above(900e-6) - 0.1).abs() < 0.003);
        let p = Percentiles::from(&h);
        assert!((p.median - 0.5).abs() < 0.003 && p.max == 1.0);
    }

    #[test]
    fn extremes_and_nonsense() {
        let mut h = Histogram::new();
        assert_eq!(h.quantile(0.5), 0.0);
        h.record(f64::NAN);
        h.record(-1.0);
        h.record(100.0);
        assert_eq!(h.count(), 3);
        assert_eq!(h.max(), 100.0);
        assert_eq!(h.quantile(1.0), 100.0);
        h.clear();
        assert_eq!(h.count(), 0);
    }
}
