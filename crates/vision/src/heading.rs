//! Heading disambiguation (thesis section 1.2.3, "Position and Orientation").
//!
//! A minimum-area rectangle gives an axis, not a direction: the car may point
//! along `angle` or `angle + pi`. The thesis compares with the previous heading
//! and adds 180 degrees when the difference exceeds 90 degrees. OpenCV's
//! `minAreaRect` also swaps width and length as the box turns (its angle lives
//! in a quarter turn), so the candidate set is `angle + k pi/2` unless the
//! long side is known. Every function here returns the candidate nearest the
//! previous heading, which is the thesis's rule written for any period.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// Wraps an angle to (-pi, pi]. Non-finite input is returned unchanged.
pub fn wrap_angle(angle: f64) -> f64 {
    if !angle.is_finite() {
        return angle;
    }
    let mut a = angle.rem_euclid(TAU); // [0, 2 pi)
    if a > PI {
        a -= TAU;
    }
    a
}

/// The candidate `angle + k period` (k integer) nearest to `previous`,
/// wrapped to (-pi, pi]. `period` must be positive; a non-positive or
/// non-finite period returns `wrap_angle(angle)`.
pub fn nearest_candidate(angle: f64, period: f64, previous: f64) -> f64 {
    if !(period.is_finite() && period > 0.0) {
        return wrap_angle(angle);
    }
    let diff = wrap_angle(previous - angle);
    let k = (diff / period).round();
    wrap_angle(angle + k * period)
}

/// The thesis's rule (section 1.2.3): of `angle` and `angle + pi`, the one
/// within 90 degrees of `previous`.
pub fn disambiguate_half_turn(angle: f64, previous: f64) -> f64 {
    nearest_candidate(angle, PI, previous)
}

/// Heading of the car from a minimum-area rectangle: `angle` is the rectangle's
/// angle (radians, direction of its `width` side), `width` and `height` its side
/// lengths. The car's long axis is the `width` direction when `width >= height`
/// and the perpendicular one otherwise; of its two directions the one nearest
/// `previous` is chosen. When the sides are within `square_tolerance`
/// (relative) of each other the long axis is unknown and the candidate set is
/// `angle + k pi/2`.
pub fn from_min_area_rect(
    angle: f64,
    width: f64,
    height: f64,
    previous: f64,
    square_tolerance: f64,
) -> f64 {
    let long = width.max(height);
    if !long.is_finite() || long <= 0.0 || (width - height).abs() <= square_tolerance * long {
        return nearest_candidate(angle, FRAC_PI_2, previous);
    }
    let axis = if width >= height {
        angle
    } else {
        angle + FRAC_PI_2
    };
    disambiguate_half_turn(axis, previous)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Angles computed from exact arithmetic above: 1e-12 rad leaves room for
    /// a few roundings of values of order 10.
    const EPS: f64 = 1e-12;

    fn ang_dist(a: f64, b: f64) -> f64 {
        wrap_angle(a - b).abs()
    }

    #[test]
    fn wrap_is_in_half_open_interval() {
        assert!((wrap_angle(PI) - PI).abs() < EPS);
        assert!((wrap_angle(-PI) - PI).abs() < EPS);
        assert!((wrap_angle(3.0 * PI + 0.1) - (-PI + 0.1)).abs() < 1e-9);
        assert!((wrap_angle(-0.3) + 0.3).abs() < EPS);
        for i in -100..100 {
            let a = wrap_angle(i as f64 * 0.37);
            assert!(a > -PI && a <= PI, "{a}");
        }
    }

    #[test]
    fn half_turn_flips_when_more_than_90_degrees_off() {
        // Previous 10 deg, measured axis 190 deg: the car kept its heading.
        let h = disambiguate_half_turn(190f64.to_radians(), 10f64.to_radians());
        assert!(ang_dist(h, 10f64.to_radians()) < 1e-9);
        // Within 90 degrees: kept as measured.
        let h = disambiguate_half_turn(50f64.to_radians(), 10f64.to_radians());
        assert!(ang_dist(h, 50f64.to_radians()) < 1e-9);
        // Across the seam: previous 179 deg, axis -3 deg -> 177 deg.
        let h = disambiguate_half_turn((-3f64).to_radians(), 179f64.to_radians());
        assert!(ang_dist(h, 177f64.to_radians()) < 1e-9);
    }

    #[test]
    fn rect_long_side_and_square_cases() {
        // Box reported with width the short side: height (long) is at angle + 90.
        let h = from_min_area_rect(0.2, 0.05, 0.1, 0.2 + FRAC_PI_2 + PI, 0.05);
        assert!(ang_dist(h, 0.2 + FRAC_PI_2 + PI) < 1e-9);
        // A nearly square blob: any quarter turn is a candidate.
        let h = from_min_area_rect(0.2, 0.1, 0.1, 0.2 + 3.0 * FRAC_PI_2 + 0.1, 0.05);
        assert!(ang_dist(h, 0.2 + 3.0 * FRAC_PI_2) < 1e-9);
    }

    /// A car driving 10 laps of a circle, counter-clockwise, at 40 Hz, seen by
    /// a minAreaRect that reports a quarter-turn-ambiguous angle with swapped
    /// sides (OpenCV's convention: angle in [0, 90), width/height swapped as
    /// the box turns) and small angle noise. The disambiguated heading must
    /// follow the true heading with no flip: every error below the noise
    /// bound plus rounding (3 deg noise -> 3.1 deg bound).
    #[test]
    fn ten_laps_on_a_circle_without_flip() {
        let frames_per_lap = 400; // 10 s lap at 40 Hz: 0.9 deg per frame
        let mut previous = FRAC_PI_2; // known initial heading (the thesis's "first step")
        let mut seed: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut max_err: f64 = 0.0;
        for k in 1..=10 * frames_per_lap {
            let phi = TAU * k as f64 / frames_per_lap as f64;
            let truth = wrap_angle(phi + FRAC_PI_2); // tangent of a CCW circle
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = (seed >> 11) as f64 / (1u64 << 53) as f64; // [0, 1)
            let noise = (u - 0.5) * 2.0 * 3f64.to_radians();
            // OpenCV-like report: angle in [0, pi/2), sides swapped accordingly.
            let measured = truth + noise;
            let q = measured.rem_euclid(FRAC_PI_2);
            let turns = ((measured - q) / FRAC_PI_2).round() as i64;
            let (w, h) = if turns.rem_euclid(2) == 0 {
                (0.1, 0.05)
            } else {
                (0.05, 0.1)
            };
            let heading = from_min_area_rect(q, w, h, previous, 0.05);
            let err = ang_dist(heading, truth);
            max_err = max_err.max(err);
            assert!(err < 3.1f64.to_radians(), "frame {k}: error {err} rad");
            previous = heading;
        }
        assert!(max_err > 0.0);
    }
}
