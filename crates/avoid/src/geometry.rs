//! Obstacle boxes (eq 5.3-5.5) and where a grid line crosses them.

use racecars_track::Vec2;

/// A rectangle with centre, heading of its length axis, and half extents.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    /// Centre.
    pub centre: Vec2,
    /// Heading of the length axis, rad.
    pub yaw: f64,
    /// Half length (along `yaw`), m.
    pub half_length: f64,
    /// Half width, m.
    pub half_width: f64,
}

impl Rect {
    /// The corners P_xy of eq 5.3/5.4: R(phi) C + centre with C of eq 5.5 (front left, front
    /// right, rear left, rear right).
    pub fn corners(&self) -> [Vec2; 4] {
        let (s, c) = self.yaw.sin_cos();
        let (l, w) = (self.half_length, self.half_width);
        let p = |a: f64, b: f64| self.centre + Vec2::new(a * c - b * s, a * s + b * c);
        [p(l, w), p(l, -w), p(-l, w), p(-l, -w)]
    }

    /// Whether `p` is inside (or on the edge of) the rectangle.
    pub fn contains(&self, p: Vec2) -> bool {
        let (s, c) = self.yaw.sin_cos();
        let d = p - self.centre;
        (d.x * c + d.y * s).abs() <= self.half_length
            && (-d.x * s + d.y * c).abs() <= self.half_width
    }

    /// The parameter interval `[t_lo, t_hi]` of the points `a + t d`, t in [0, 1], that lie in
    /// the rectangle (a slab clip in the rectangle's frame), or `None`.
    pub fn clip(&self, a: Vec2, d: Vec2) -> Option<(f64, f64)> {
        let (s, c) = self.yaw.sin_cos();
        let r = a - self.centre;
        let (mut lo, mut hi) = (0.0_f64, 1.0_f64);
        for (p0, dp, h) in [
            (r.x * c + r.y * s, d.x * c + d.y * s, self.half_length),
            (-r.x * s + r.y * c, -d.x * s + d.y * c, self.half_width),
        ] {
            if dp.abs() < 1e-12 {
                if p0.abs() > h {
                    return None;
                }
                continue;
            }
            let (t1, t2) = ((-h - p0) / dp, (h - p0) / dp);
            let (t1, t2) = if t1 <= t2 { (t1, t2) } else { (t2, t1) };
            lo = lo.max(t1);
            hi = hi.min(t2);
            if lo > hi {
                return None;
            }
        }
        Some((lo, hi))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_across_an_axis_aligned_box() {
        let r = Rect {
            centre: Vec2::new(0.0, 0.0),
            yaw: 0.0,
            half_length: 0.05,
            half_width: 0.025,
        };
        // A vertical line x = 0.01 from y = -1 to y = 1 crosses y in [-0.025, 0.025].
        let (lo, hi) = r
            .clip(Vec2::new(0.01, -1.0), Vec2::new(0.0, 2.0))
            .expect("crosses");
        assert!((lo - 0.4875).abs() < 1e-12 && (hi - 0.5125).abs() < 1e-12);
        // x = 0.06 misses it.
        assert!(r.clip(Vec2::new(0.06, -1.0), Vec2::new(0.0, 2.0)).is_none());
        // The corners are on the edge.
        for c in r.corners() {
            assert!(r.contains(c));
        }
        assert!(!r.contains(Vec2::new(0.051, 0.0)));
    }

    #[test]
    fn a_rotated_box_is_clipped_in_its_own_frame() {
        let r = Rect {
            centre: Vec2::new(1.0, 2.0),
            yaw: std::f64::consts::FRAC_PI_2,
            half_length: 0.05,
            half_width: 0.025,
        };
        // Rotated by 90 degrees: x extent +-0.025, y extent +-0.05. A horizontal line y = 2.
        let (lo, hi) = r
            .clip(Vec2::new(0.0, 2.0), Vec2::new(2.0, 0.0))
            .expect("crosses");
        assert!((2.0 * lo - 0.975).abs() < 1e-9 && (2.0 * hi - 1.025).abs() < 1e-9);
    }
}
