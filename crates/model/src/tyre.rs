//! Pacejka's magic formula with E = 0 (thesis eq 2.22 reduced to eq 2.41-2.42).

use crate::dual::Real;

/// Lateral tyre force of one axle, `F_y = D sin(C atan(B alpha))` (thesis eq 2.41 / 2.42 with
/// E = 0; the thesis prints `alpha_i` in both, read `alpha_f` for the front and `alpha_r` for the
/// rear, docs/ERRATA.md).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pacejka {
    /// Stiffness factor B [1/rad].
    pub b: f64,
    /// Shape factor C [-].
    pub c: f64,
    /// Peak factor D \[N\].
    pub d: f64,
}

impl Pacejka {
    /// Lateral force \[N\] at slip angle `alpha` \[rad\].
    #[inline]
    pub fn force(&self, alpha: f64) -> f64 {
        self.force_generic(alpha)
    }

    #[inline(always)]
    pub(crate) fn force_generic<T: Real>(&self, alpha: T) -> T {
        ((alpha * self.b).atan() * self.c).sin() * self.d
    }

    /// Cornering stiffness `dF_y/dalpha` at `alpha = 0`: `B C D` [N/rad].
    #[inline]
    pub fn cornering_stiffness(&self) -> f64 {
        self.b * self.c * self.d
    }

    /// The largest force magnitude the formula can give, over all slip angles \[N\].
    ///
    /// `atan(B alpha)` ranges over (-pi/2, pi/2), so for `C <= 1` the force grows monotonically
    /// towards `D sin(C pi/2)` (approached as alpha grows, as for the thesis's Table 2.3 with
    /// C = 0.10 and 0.02: 0.80 N front, 0.57 N rear), and for `C > 1` it reaches `D` at
    /// `atan(B alpha) = pi / (2C)` (ORCA's C = 1.2 and 1.27).
    pub fn peak_force(&self) -> f64 {
        if self.c <= 1.0 {
            self.d * (self.c * core::f64::consts::FRAC_PI_2).sin()
        } else {
            self.d
        }
    }

    /// The slip angle at which the force peaks \[rad\], when it peaks at a finite angle (`C > 1`);
    /// `None` when the force keeps growing with the slip angle (`C <= 1`).
    pub fn peak_slip_angle(&self) -> Option<f64> {
        (self.c > 1.0).then(|| (core::f64::consts::FRAC_PI_2 / self.c).tan() / self.b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The peak force is the maximum of `force` over a fine grid of slip angles, to 1e-6
    /// relative (for C <= 1 the supremum is approached at large alpha: the grid reaches
    /// alpha = 1e6 rad, where atan(B alpha) is within 1e-6 of pi/2).
    #[test]
    fn peak_force_is_the_maximum_of_the_curve() {
        for t in [
            Pacejka {
                b: 3.47,
                c: 0.1021,
                d: 5.003,
            },
            Pacejka {
                b: 2.579,
                c: 1.2,
                d: 0.192,
            },
            Pacejka {
                b: 3.3852,
                c: 1.2691,
                d: 0.1737,
            },
        ] {
            let mut best: f64 = 0.0;
            let mut a = 1e-4;
            while a < 1e6 {
                best = best.max(t.force(a));
                a *= 1.0005;
            }
            let peak = t.peak_force();
            assert!(
                (best - peak).abs() <= 1e-6 * peak,
                "{t:?}: grid {best} vs {peak}"
            );
            if let Some(ap) = t.peak_slip_angle() {
                assert!((t.force(ap) - peak).abs() <= 1e-12 * peak);
            }
        }
    }
}
