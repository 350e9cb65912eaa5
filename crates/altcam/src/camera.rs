//! The perspective camera: a pinhole at a 3-D position with a yaw/tilt/roll orientation and a
//! one-parameter division-model lens.
//!
//! World (track) frame: x, y on the table, z up, metres. Camera frame: x right in the image,
//! y down in the image, z along the optical axis. A world point `X` is seen at
//! `Xc = R (X - C)`, normalised ideal coordinates `q = (Xc.x, Xc.y) / Xc.z`, then the lens:
//! the seen (distorted) normalised point `d` satisfies `q = d / (1 + lambda |d|^2)` (the
//! division model; its inverse is closed-form too), and the pixel is `f d + principal`.

use serde::Serialize;

/// A pinhole camera with a division-model lens.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PerspectiveCamera {
    width: u32,
    height: u32,
    focal_px: f64,
    principal: [f64; 2],
    lambda: f64,
    centre: [f64; 3],
    /// Rows: the camera's x, y, z axes in world coordinates (world -> camera rotation).
    axes: [[f64; 3]; 3],
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn lin(a: f64, u: [f64; 3], b: f64, v: [f64; 3]) -> [f64; 3] {
    [
        a * u[0] + b * v[0],
        a * u[1] + b * v[1],
        a * u[2] + b * v[2],
    ]
}

impl PerspectiveCamera {
    /// Builds the orientation from a camera looking straight down (image x = track x,
    /// image up = track y): `yaw` about the vertical, then `tilt` of the optical axis toward
    /// the image top (about the camera x axis), then `roll` about the optical axis; radians.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        width: u32,
        height: u32,
        focal_px: f64,
        principal: [f64; 2],
        lambda: f64,
        centre: [f64; 3],
        yaw: f64,
        tilt: f64,
        roll: f64,
    ) -> Self {
        let (sy, cy) = yaw.sin_cos();
        let ex = [cy, sy, 0.0];
        let ey = [sy, -cy, 0.0];
        let ez = [0.0, 0.0, -1.0];
        let (st, ct) = tilt.sin_cos();
        let ey_t = lin(ct, ey, st, ez);
        let ez_t = lin(ct, ez, -st, ey);
        let (sr, cr) = roll.sin_cos();
        let ex_r = lin(cr, ex, sr, ey_t);
        let ey_r = lin(-sr, ex, cr, ey_t);
        Self {
            width,
            height,
            focal_px,
            principal,
            lambda,
            centre,
            axes: [ex_r, ey_r, ez_t],
        }
    }

    /// The optical axis (unit, world coordinates) for a yaw and tilt, before any placement:
    /// where a camera with these angles looks.
    pub fn axis_direction(yaw: f64, tilt: f64) -> [f64; 3] {
        Self::new(16, 16, 1.0, [8.0, 8.0], 0.0, [0.0; 3], yaw, tilt, 0.0).axes[2]
    }

    /// Image width, pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Image height, pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Focal length, pixels.
    pub fn focal_px(&self) -> f64 {
        self.focal_px
    }

    /// Principal point, pixels.
    pub fn principal(&self) -> [f64; 2] {
        self.principal
    }

    /// Division-model coefficient.
    pub fn lambda(&self) -> f64 {
        self.lambda
    }

    /// Camera centre, world metres.
    pub fn centre(&self) -> [f64; 3] {
        self.centre
    }

    /// The camera's axes in world coordinates (rows: x, y, z).
    pub fn axes(&self) -> [[f64; 3]; 3] {
        self.axes
    }

    /// Ideal normalised coordinates of a world point (`None` behind the camera).
    pub fn ideal(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        let d = [
            p[0] - self.centre[0],
            p[1] - self.centre[1],
            p[2] - self.centre[2],
        ];
        let z = dot(self.axes[2], d);
        if z <= 1e-9 {
            return None;
        }
        Some([dot(self.axes[0], d) / z, dot(self.axes[1], d) / z])
    }

    /// Seen normalised point of an ideal one: solves `q = d / (1 + lambda |d|^2)` for `d`
    /// along q's ray (`lambda r_q r_d^2 - r_d + r_q = 0`, the root near r_q). `None` where
    /// a barrel lens folds (no real root).
    pub fn distort(&self, q: [f64; 2]) -> Option<[f64; 2]> {
        let rq = q[0].hypot(q[1]);
        if rq < 1e-12 || self.lambda == 0.0 {
            return Some(q);
        }
        let disc = 1.0 - 4.0 * self.lambda * rq * rq;
        if disc < 0.0 {
            return None;
        }
        let rd = 2.0 * rq / (1.0 + disc.sqrt());
        let g = rd / rq;
        Some([q[0] * g, q[1] * g])
    }

    /// Ideal normalised point of a seen one.
    pub fn undistort(&self, d: [f64; 2]) -> [f64; 2] {
        let g = 1.0 + self.lambda * (d[0] * d[0] + d[1] * d[1]);
        [d[0] / g, d[1] / g]
    }

    /// Pixel of a world point (`None` behind the camera or beyond the lens's fold).
    pub fn project(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        let q = self.ideal(p)?;
        let d = self.distort(q)?;
        Some([
            self.focal_px * d[0] + self.principal[0],
            self.focal_px * d[1] + self.principal[1],
        ])
    }

    /// The point on the horizontal plane at height `z` seen at a pixel.
    pub fn unproject(&self, pixel: [f64; 2], z: f64) -> Option<[f64; 2]> {
        let d = [
            (pixel[0] - self.principal[0]) / self.focal_px,
            (pixel[1] - self.principal[1]) / self.focal_px,
        ];
        let q = self.undistort(d);
        let ray = [
            q[0] * self.axes[0][0] + q[1] * self.axes[1][0] + self.axes[2][0],
            q[0] * self.axes[0][1] + q[1] * self.axes[1][1] + self.axes[2][1],
            q[0] * self.axes[0][2] + q[1] * self.axes[1][2] + self.axes[2][2],
        ];
        if ray[2].abs() < 1e-12 {
            return None;
        }
        let t = (z - self.centre[2]) / ray[2];
        if t <= 0.0 {
            return None;
        }
        Some([self.centre[0] + t * ray[0], self.centre[1] + t * ray[1]])
    }

    /// Cosine of the angle between a pixel's ray and the optical axis.
    pub fn cos_off_axis(&self, pixel: [f64; 2]) -> f64 {
        let d = [
            (pixel[0] - self.principal[0]) / self.focal_px,
            (pixel[1] - self.principal[1]) / self.focal_px,
        ];
        let q = self.undistort(d);
        1.0 / (1.0 + q[0] * q[0] + q[1] * q[1]).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn project_and_unproject_round_trip() {
        let cam = PerspectiveCamera::new(
            1280,
            1024,
            700.0,
            [646.0, 508.0],
            -0.06,
            [2.0, 0.3, 2.2],
            0.03,
            0.07,
            0.01,
        );
        for &(x, y, z) in &[(2.0, 0.5, 0.0), (0.1, -0.6, 0.0), (3.9, 1.2, 0.03)] {
            let px = cam.project([x, y, z]).unwrap();
            let back = cam.unproject(px, z).unwrap();
            assert!((back[0] - x).abs() < 1e-9 && (back[1] - y).abs() < 1e-9);
        }
        // Straight down with no angles: track +y is image up.
        let down = PerspectiveCamera::new(
            100,
            100,
            50.0,
            [50.0, 50.0],
            0.0,
            [0.0, 0.0, 1.0],
            0.0,
            0.0,
            0.0,
        );
        let p = down.project([0.0, 0.2, 0.0]).unwrap();
        assert!((p[0] - 50.0).abs() < 1e-12 && p[1] < 50.0);
        // A tilted camera looks toward track +y.
        let axis = PerspectiveCamera::axis_direction(0.0, 0.1);
        assert!(axis[1] > 0.0 && axis[2] < 0.0);
        // Barrel: corners pulled in.
        let q = [0.5, 0.4];
        let d = cam.distort(q).unwrap();
        assert!(d[0].hypot(d[1]) < q[0].hypot(q[1]));
        let u = cam.undistort(d);
        assert!((u[0] - q[0]).abs() < 1e-12 && (u[1] - q[1]).abs() < 1e-12);
    }
}
