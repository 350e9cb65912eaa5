//! Car bodies as oriented rectangles, and the contact tests between them.

/// A rectangle of `length` x `width` centred at (`x`, `y`), its length along `yaw`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrientedBox {
    /// Centre x, m.
    pub x: f64,
    /// Centre y, m.
    pub y: f64,
    /// Heading of the length axis, rad.
    pub yaw: f64,
    /// Extent along the heading, m.
    pub length: f64,
    /// Extent across the heading, m.
    pub width: f64,
}

impl OrientedBox {
    /// The four corners, counter-clockwise from front right.
    pub fn corners(&self) -> [[f64; 2]; 4] {
        let (s, c) = self.yaw.sin_cos();
        let (hl, hw) = (0.5 * self.length, 0.5 * self.width);
        let pt = |a: f64, b: f64| [self.x + a * c - b * s, self.y + a * s + b * c];
        [pt(hl, -hw), pt(hl, hw), pt(-hl, hw), pt(-hl, -hw)]
    }

    /// Unit axes of the box: along and across its heading.
    fn axes(&self) -> [[f64; 2]; 2] {
        let (s, c) = self.yaw.sin_cos();
        [[c, s], [-s, c]]
    }

    /// Whether the two boxes overlap (separating-axis test on the four face normals; touching
    /// counts as overlap).
    pub fn overlaps(&self, other: &OrientedBox) -> bool {
        let a = self.corners();
        let b = other.corners();
        for axis in self.axes().iter().chain(other.axes().iter()) {
            let proj = |pts: &[[f64; 2]; 4]| {
                pts.iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                        let d = p[0] * axis[0] + p[1] * axis[1];
                        (lo.min(d), hi.max(d))
                    })
            };
            let (a_lo, a_hi) = proj(&a);
            let (b_lo, b_hi) = proj(&b);
            if a_hi < b_lo || b_hi < a_lo {
                return false;
            }
        }
        true
    }
}

impl OrientedBox {
    /// Distance between the two boxes' outlines, m; 0 when they overlap or touch.
    pub fn distance(&self, other: &OrientedBox) -> f64 {
        if self.overlaps(other) {
            return 0.0;
        }
        // Apart: the nearest points are a corner of one and an edge of the other.
        let (a, b) = (self.corners(), other.corners());
        let mut d = f64::INFINITY;
        for (pts, poly) in [(&a, &b), (&b, &a)] {
            for p in pts.iter() {
                for i in 0..4 {
                    d = d.min(point_segment(*p, poly[i], poly[(i + 1) % 4]));
                }
            }
        }
        d
    }
}

fn point_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (abx, aby) = (b[0] - a[0], b[1] - a[1]);
    let (apx, apy) = (p[0] - a[0], p[1] - a[1]);
    let l2 = abx * abx + aby * aby;
    let t = if l2 > 0.0 {
        ((apx * abx + apy * aby) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (dx, dy) = (apx - t * abx, apy - t * aby);
    (dx * dx + dy * dy).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b(x: f64, y: f64, yaw: f64) -> OrientedBox {
        OrientedBox {
            x,
            y,
            yaw,
            length: 0.1,
            width: 0.05,
        }
    }

    #[test]
    fn corners_of_an_axis_aligned_box() {
        let c = b(1.0, 2.0, 0.0).corners();
        assert_eq!(c[0], [1.05, 1.975]);
        assert_eq!(c[2], [0.95, 2.025]);
    }

    #[test]
    fn separated_and_overlapping_boxes() {
        // Side by side with 1 cm between them: apart.
        assert!(!b(0.0, 0.0, 0.0).overlaps(&b(0.0, 0.06, 0.0)));
        // 1 cm overlap across: touching.
        assert!(b(0.0, 0.0, 0.0).overlaps(&b(0.0, 0.04, 0.0)));
        // Nose to tail, 1 cm gap.
        assert!(!b(0.0, 0.0, 0.0).overlaps(&b(0.11, 0.0, 0.0)));
        // A box rotated by 45 degrees whose corner pokes into the other: the axis-aligned
        // bounding boxes overlap in both cases, only the rotated test tells them apart.
        let r = std::f64::consts::FRAC_PI_4;
        // Centre distance along x at which the rotated box's corner reaches x = 0.05:
        // half-diagonal projection = (0.05 + 0.025) * cos(45 deg) = 0.053.
        assert!(b(0.0, 0.0, 0.0).overlaps(&b(0.10, 0.0, r)));
        assert!(!b(0.0, 0.0, 0.0).overlaps(&b(0.11, 0.0, r)));
    }

    #[test]
    fn distances_between_boxes() {
        // Side by side, 1 cm apart; nose to tail 2 cm apart; overlapping: 0.
        assert!((b(0.0, 0.0, 0.0).distance(&b(0.0, 0.06, 0.0)) - 0.01).abs() < 1e-12);
        assert!((b(0.0, 0.0, 0.0).distance(&b(0.12, 0.0, 0.0)) - 0.02).abs() < 1e-12);
        assert_eq!(b(0.0, 0.0, 0.0).distance(&b(0.0, 0.04, 0.0)), 0.0);
        // Corner to corner along the diagonal: (0.01, 0.01) apart -> sqrt(2) cm.
        let d = b(0.0, 0.0, 0.0).distance(&b(0.11, 0.06, 0.0));
        assert!((d - 0.01_f64.hypot(0.01)).abs() < 1e-9, "{d}");
    }
}
