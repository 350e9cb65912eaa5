//! A pinhole camera above the table with radial lens distortion: the geometry
//! of the synthetic camera (thesis Chapter 1: a colour camera looks down on
//! the table-top track).
//!
//! # Frames
//! - Track frame: metres, x and y on the table, z up.
//! - Camera frame (OpenCV): x to the image right, y to the image bottom, z
//!   along the optical axis. With yaw 0 and tilt 0 the camera looks straight
//!   down and the track appears as on a map: track +x to the right, track +y
//!   up in the image. That is the rotation diag(1, -1, -1), a proper rotation,
//!   so the image is not mirrored.
//! - `yaw_deg` turns the camera about the vertical: the image x axis points
//!   along (cos yaw, sin yaw) on the track. `tilt_deg` then pitches the optical
//!   axis about the image x axis toward the image top, so the point straight
//!   below the camera (the nadir) appears f tan(tilt) pixels *below* the
//!   principal point.
//! - Pixels: x right, y down, pixel centres at integer coordinates (as OpenCV).
//!
//! # Distortion
//! Brown's radial model on normalised coordinates (x, y) = (X/Z, Y/Z):
//! (x, y) -> (x, y) (1 + k1 r^2 + k2 r^4), r^2 = x^2 + y^2, the same model as
//! [`crate::calibration::Distortion`], so a calibration can hold this camera's
//! k1 and k2 directly. fx = fy (square pixels).

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The camera's settings (the `[camera]` table of a scene file); every field
/// has a default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length fx = fy, pixels. `None`: the largest focal length at which
    /// the track's bounding box, grown by `margin_m`, stays inside the image.
    pub focal_px: Option<f64>,
    /// Principal point (cx, cy), pixels. `None`: the image centre
    /// ((width - 1) / 2, (height - 1) / 2).
    pub principal: Option<[f64; 2]>,
    /// Camera centre in track metres (z up). `None`: `height_m` above the
    /// centre of the track's bounding box.
    pub position: Option<[f64; 3]>,
    /// Camera height above the table when `position` is `None`, m.
    pub height_m: f64,
    /// Free table around the track's bounding box when `focal_px` is `None`, m.
    pub margin_m: f64,
    /// Angle of the image x axis from the track x axis about the vertical, degrees.
    pub yaw_deg: f64,
    /// Angle of the optical axis from straight down, toward the image top, degrees.
    pub tilt_deg: f64,
    /// Radial distortion coefficient of r^2 (negative: barrel).
    pub k1: f64,
    /// Radial distortion coefficient of r^4.
    pub k2: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            width: 1280,
            height: 1024,
            focal_px: None,
            principal: None,
            position: None,
            height_m: 2.0,
            margin_m: 0.1,
            yaw_deg: 0.0,
            tilt_deg: 3.0,
            k1: -0.05,
            k2: 0.0,
        }
    }
}

impl CameraConfig {
    /// The checks that need no track: sizes positive, values finite, the
    /// tilt below 60 degrees, an explicit camera position above the table.
    /// [`CameraModel::new`] runs them first.
    pub fn validate(&self) -> Result<(), CameraError> {
        if self.width == 0 {
            return Err(CameraError::new("width", "must be > 0"));
        }
        if self.height == 0 {
            return Err(CameraError::new("height", "must be > 0"));
        }
        let finite = |key: &'static str, v: &[f64]| {
            if v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(CameraError::new(key, "must be finite"))
            }
        };
        finite("height_m", &[self.height_m])?;
        finite("margin_m", &[self.margin_m])?;
        finite("yaw_deg", &[self.yaw_deg])?;
        finite("tilt_deg", &[self.tilt_deg])?;
        finite("k1", &[self.k1])?;
        finite("k2", &[self.k2])?;
        if let Some(p) = &self.principal {
            finite("principal", p)?;
        }
        if let Some(p) = &self.position {
            finite("position", p)?;
        }
        if let Some(f) = self.focal_px {
            finite("focal_px", &[f])?;
            if f <= 0.0 {
                return Err(CameraError::new("focal_px", "must be > 0"));
            }
        }
        if self.tilt_deg.abs() >= MAX_TILT_DEG {
            return Err(CameraError::new(
                "tilt_deg",
                format!("must be below {MAX_TILT_DEG} degrees in magnitude"),
            ));
        }
        if self.margin_m < 0.0 {
            return Err(CameraError::new("margin_m", "must be >= 0"));
        }
        if let Some(p) = self.position {
            if p[2] <= 0.0 {
                return Err(CameraError::new(
                    "position",
                    "must be above the table (z > 0)",
                ));
            }
        } else if self.height_m <= 0.0 {
            return Err(CameraError::new("height_m", "must be > 0"));
        }
        Ok(())
    }
}

/// A camera setting that cannot be used; the message names the key.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("camera.{key} {message}")]
pub struct CameraError {
    /// The offending key of the `[camera]` table.
    pub key: &'static str,
    /// What is wrong with it.
    pub message: String,
}

impl CameraError {
    fn new(key: &'static str, message: impl Into<String>) -> Self {
        Self {
            key,
            message: message.into(),
        }
    }
}

/// Largest tilt accepted, degrees: beyond it the table is seen so obliquely
/// that a top-down model (and the VPU's homography) makes little sense.
const MAX_TILT_DEG: f64 = 60.0;

/// A calibrated pinhole camera with radial distortion, placed above the track.
#[derive(Debug, Clone)]
pub struct CameraModel {
    width: u32,
    height: u32,
    focal: f64,
    principal: [f64; 2],
    position: Vector3<f64>,
    /// Track -> camera rotation: rows are the camera axes in track coordinates.
    rotation: Matrix3<f64>,
    tilt: f64,
    k1: f64,
    k2: f64,
}

impl CameraModel {
    /// The camera of `cfg`; `track_min` and `track_max` are the corners of the
    /// track's bounding box (metres), used for the defaults of `position` and
    /// `focal_px`.
    ///
    /// Errors name the key: sizes must be positive, values finite, the camera
    /// above the table, the tilt below 60 degrees, the distortion monotonic
    /// (r (1 + k1 r^2 + k2 r^4) increasing) out to the image corners, and with
    /// `focal_px` unset, the track in front of the camera.
    pub fn new(
        cfg: &CameraConfig,
        track_min: [f64; 2],
        track_max: [f64; 2],
    ) -> Result<Self, CameraError> {
        cfg.validate()?;
        if !(track_min.iter().chain(&track_max).all(|v| v.is_finite())
            && track_min[0] <= track_max[0]
            && track_min[1] <= track_max[1])
        {
            return Err(CameraError::new(
                "position",
                "cannot be chosen: the track's bounding box is not finite",
            ));
        }
        let position = match cfg.position {
            Some(p) => {
                if p[2] <= 0.0 {
                    return Err(CameraError::new(
                        "position",
                        "must be above the table (z > 0)",
                    ));
                }
                Vector3::new(p[0], p[1], p[2])
            }
            None => {
                if cfg.height_m <= 0.0 {
                    return Err(CameraError::new("height_m", "must be > 0"));
                }
                Vector3::new(
                    0.5 * (track_min[0] + track_max[0]),
                    0.5 * (track_min[1] + track_max[1]),
                    cfg.height_m,
                )
            }
        };
        let principal = cfg.principal.unwrap_or([
            0.5 * (f64::from(cfg.width) - 1.0),
            0.5 * (f64::from(cfg.height) - 1.0),
        ]);
        let rotation = rotation(cfg.yaw_deg.to_radians(), cfg.tilt_deg.to_radians());
        let mut model = Self {
            width: cfg.width,
            height: cfg.height,
            focal: cfg.focal_px.unwrap_or(1.0),
            principal,
            position,
            rotation,
            tilt: cfg.tilt_deg.to_radians(),
            k1: cfg.k1,
            k2: cfg.k2,
        };
        if cfg.focal_px.is_none() {
            model.focal = model.fitting_focal(track_min, track_max, cfg.margin_m)?;
        }
        model.check_distortion()?;
        Ok(model)
    }

    /// Image width, pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Image height, pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Camera centre, track metres.
    pub fn position(&self) -> [f64; 3] {
        [self.position.x, self.position.y, self.position.z]
    }

    /// Focal length fx = fy, pixels.
    pub fn focal_px(&self) -> f64 {
        self.focal
    }

    /// Principal point (cx, cy), pixels.
    pub fn principal(&self) -> [f64; 2] {
        self.principal
    }

    /// Radial distortion coefficients (k1, k2).
    pub fn distortion(&self) -> [f64; 2] {
        [self.k1, self.k2]
    }

    /// Track -> camera rotation (rows: the camera's x, y and z axes in track
    /// coordinates).
    pub fn rotation(&self) -> Matrix3<f64> {
        self.rotation
    }

    /// The distorted pixel of a track point; `None` when the point is not in
    /// front of the camera.
    pub fn project(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        let c = self.rotation * (Vector3::new(p[0], p[1], p[2]) - self.position);
        if c.z <= 1e-9 {
            return None;
        }
        let (x, y) = (c.x / c.z, c.y / c.z);
        let g = self.radial_gain(x * x + y * y);
        Some([
            self.principal[0] + self.focal * x * g,
            self.principal[1] + self.focal * y * g,
        ])
    }

    /// The point on the horizontal plane at height `z` (track metres) seen at a
    /// distorted pixel; `None` when that ray does not reach the plane in front
    /// of the camera.
    pub fn unproject(&self, pixel: [f64; 2], z: f64) -> Option<[f64; 2]> {
        let ideal = self.undistort(pixel);
        let x = (ideal[0] - self.principal[0]) / self.focal;
        let y = (ideal[1] - self.principal[1]) / self.focal;
        let dir = self.rotation.transpose() * Vector3::new(x, y, 1.0);
        if dir.z.abs() < 1e-12 {
            return None;
        }
        let t = (z - self.position.z) / dir.z;
        if !(t > 0.0 && t.is_finite()) {
            return None;
        }
        Some([self.position.x + t * dir.x, self.position.y + t * dir.y])
    }

    /// The ideal (pinhole) pixel of a distorted one: the radius is found by
    /// Newton's method on r (1 + k1 r^2 + k2 r^4) = r_d, which converges to
    /// machine precision in a few steps where the model is monotonic (checked
    /// out to the image corners by [`CameraModel::new`]).
    pub fn undistort(&self, pixel: [f64; 2]) -> [f64; 2] {
        let xd = (pixel[0] - self.principal[0]) / self.focal;
        let yd = (pixel[1] - self.principal[1]) / self.focal;
        let rd = xd.hypot(yd);
        if rd == 0.0 {
            return pixel;
        }
        let mut r = rd;
        for _ in 0..50 {
            let r2 = r * r;
            let f = r * self.radial_gain(r2) - rd;
            let df = 1.0 + 3.0 * self.k1 * r2 + 5.0 * self.k2 * r2 * r2;
            if df.is_nan() || df <= 0.0 {
                break;
            }
            let step = f / df;
            r -= step;
            if step.abs() <= 1e-15 * r.abs().max(1e-300) {
                break;
            }
        }
        let s = r / rd;
        [
            self.principal[0] + self.focal * xd * s,
            self.principal[1] + self.focal * yd * s,
        ]
    }

    /// Track metres per pixel on the table around the principal point: the
    /// distance along the optical axis to the table over the focal length.
    pub fn metres_per_pixel(&self) -> f64 {
        self.position.z / (self.focal * self.tilt.cos())
    }

    /// 1 + k1 r^2 + k2 r^4.
    fn radial_gain(&self, r2: f64) -> f64 {
        1.0 + self.k1 * r2 + self.k2 * r2 * r2
    }

    /// The focal length at which the bounding box grown by `margin` just fits:
    /// its outline (densely sampled, since distortion bends straight edges) in
    /// normalised distorted coordinates, scaled to the nearest image edge.
    fn fitting_focal(&self, min: [f64; 2], max: [f64; 2], margin: f64) -> Result<f64, CameraError> {
        let (x0, y0) = (min[0] - margin, min[1] - margin);
        let (x1, y1) = (max[0] + margin, max[1] + margin);
        const STEPS: usize = 64;
        let cx = self.principal[0];
        let cy = self.principal[1];
        let right = f64::from(self.width) - 1.0 - cx;
        let bottom = f64::from(self.height) - 1.0 - cy;
        let mut focal = f64::INFINITY;
        for i in 0..4 * STEPS {
            let t = (i % STEPS) as f64 / STEPS as f64;
            let p = match i / STEPS {
                0 => [x0 + t * (x1 - x0), y0],
                1 => [x1, y0 + t * (y1 - y0)],
                2 => [x1 - t * (x1 - x0), y1],
                _ => [x0, y1 - t * (y1 - y0)],
            };
            let c = self.rotation * (Vector3::new(p[0], p[1], 0.0) - self.position);
            if c.z <= 1e-9 {
                return Err(CameraError::new(
                    "tilt_deg",
                    "leaves part of the track behind the camera",
                ));
            }
            let (x, y) = (c.x / c.z, c.y / c.z);
            let g = self.radial_gain(x * x + y * y);
            let (xd, yd) = (x * g, y * g);
            for (d, lo, hi) in [(xd, cx, right), (yd, cy, bottom)] {
                let limit = if d > 0.0 {
                    hi / d
                } else if d < 0.0 {
                    lo / -d
                } else {
                    f64::INFINITY
                };
                focal = focal.min(limit);
            }
        }
        if !(focal.is_finite() && focal > 0.0) {
            return Err(CameraError::new(
                "focal_px",
                "cannot be chosen to fit the track (set it, or move the principal point into the image)",
            ));
        }
        Ok(focal)
    }

    /// The distortion must be monotonic in r out to the farthest image corner,
    /// or pixels would have two ideal positions.
    fn check_distortion(&self) -> Result<(), CameraError> {
        let w = f64::from(self.width) - 1.0;
        let h = f64::from(self.height) - 1.0;
        let rd_max = [[0.0, 0.0], [w, 0.0], [0.0, h], [w, h]]
            .iter()
            .map(|c| (c[0] - self.principal[0]).hypot(c[1] - self.principal[1]) / self.focal)
            .fold(0.0, f64::max);
        // Walk r up until the distorted radius covers the corners; the
        // derivative must stay positive on the way.
        let mut r: f64 = 0.0;
        let dr = (rd_max / 2000.0).max(1e-6);
        while r * self.radial_gain(r * r) < rd_max {
            let r2 = r * r;
            if 1.0 + 3.0 * self.k1 * r2 + 5.0 * self.k2 * r2 * r2 <= 0.0 || r > 100.0 {
                return Err(CameraError::new(
                    "k1",
                    format!(
                        "and k2 ({}, {}) fold the image before its corners (r (1 + k1 r^2 + k2 r^4) must increase)",
                        self.k1, self.k2
                    ),
                ));
            }
            r += dr;
        }
        Ok(())
    }
}

/// Track -> camera rotation for a yaw about the vertical and a tilt of the
/// optical axis toward the image top (see the module documentation).
fn rotation(yaw: f64, tilt: f64) -> Matrix3<f64> {
    let (sy, cy) = yaw.sin_cos();
    let (st, ct) = tilt.sin_cos();
    // Straight down, yawed: x along (cos, sin), y toward the track's image
    // bottom, z down.
    let x = Vector3::new(cy, sy, 0.0);
    let y0 = Vector3::new(sy, -cy, 0.0);
    let z0 = Vector3::new(0.0, 0.0, -1.0);
    // Tilt about x: the optical axis leans toward -y0 (the image top).
    let z = z0 * ct - y0 * st;
    let y = y0 * ct + z0 * st;
    Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()])
}
