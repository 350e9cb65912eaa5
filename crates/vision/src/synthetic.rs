//! Synthetic camera frames rendered from the simulator's [`Truth`] stream, so
//! the VPU pipeline of thesis Chapter 1 (HSV threshold, contours,
//! minAreaRect and moments, homography, Kalman filter) can run without the
//! table-top rig.
//!
//! What a frame holds:
//! - the table (grey-brown), the track's asphalt between its borders, white
//!   border lines 1 cm wide inside the borders, a dashed centre line and a
//!   chequered start/finish line, all projected through the [`CameraModel`]
//!   (tilt, radial distortion) from border points every centimetre, with
//!   anti-aliased sub-pixel (shift 4) polygons;
//! - each car as a rounded body of its length and width in its colour, seen
//!   on the plane z = `roof_height_m` (so parallax is real), a lighter inner
//!   panel, a darker windscreen and rear window inset inside the body, and
//!   four dark wheels sticking out at the sides (on z = 1 cm). Body, panel and
//!   windows are symmetric about the car's centre in area (the rear window is
//!   placed so the windows' first moments cancel), so the centroid of the
//!   car-coloured pixels is the pose, seen at roof height;
//! - motion blur: the car is averaged over sub-poses pose +- v exposure / 2
//!   (and yaw +- yaw_rate exposure / 2), about two per pixel of travel;
//! - illumination: a fixed spatial gain (separable vignetting that falls to
//!   1 - `vignetting` in the corners, times a left-right ramp of amplitude
//!   `gradient`, normalised to a maximum of 1) times a global flicker
//!   1 + a sin(2 pi t / T), applied to everything, cars included;
//! - Gaussian sensor noise from a precomputed table read at a random offset
//!   per frame;
//! - distractors: flat objects outside the track, half of them in the car's
//!   exact colour (car-sized or scaled rectangles, discs), the rest in other
//!   colours, placed deterministically from `seed`.
//!
//! The static background is drawn once; a frame costs one pass over the
//! image (illumination and noise, 16-bit fixed point) plus the cars'
//! bounding boxes, drawn at 4 x 4 supersampling and area-averaged so the edge
//! pixels have their true coverage. Measured (release, 2-core AMD EPYC,
//! `tests/synthetic.rs` `render_time`): 1280 x 1024 with 3 cars at 2.5 m/s,
//! median 2.0 ms (0.7 ms of it the illumination and noise pass).
//!
//! Note for detection: the default 3 degree tilt's keystone shears a car's
//! image near the image edge, so the principal axis of its *pixel* second
//! moments is off the true heading by up to ~1.5 degrees there; mapping the
//! blob's pixels (or its contour) to the track plane first removes that
//! (the tests measure heading that way).

use std::path::Path;

use opencv::core::{self, Mat, Point, Scalar, Vector};
use opencv::imgproc;
use opencv::prelude::*;
use racecars_protocol::{CarTruth, Pose, Truth};
use racecars_track::Track;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::camera::{CameraConfig, CameraError, CameraModel};

/// The synthetic scene's settings (a scene TOML file); every field has a default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SceneConfig {
    /// The camera (`[camera]` table).
    pub camera: CameraConfig,
    /// Colour of the controlled car (id 0), BGR.
    pub car_colour_bgr: [u8; 3],
    /// Obstacle colours, BGR: obstacle id k uses entry (k - 1) % len.
    pub obstacle_colours_bgr: Vec<[u8; 3]>,
    /// Height of the body's top face that the camera sees, m.
    pub roof_height_m: f64,
    /// Standard deviation of the Gaussian sensor noise, grey levels.
    pub noise_sigma: f64,
    /// Exposure time over which a moving car is blurred, s.
    pub exposure_s: f64,
    /// Brightness in the image corners is 1 - vignetting of the centre's.
    pub vignetting: f64,
    /// Amplitude of the linear left-right brightness ramp (1 -+ gradient).
    pub gradient: f64,
    /// Amplitude a of the global brightness 1 + a sin(2 pi t / T).
    pub flicker_amplitude: f64,
    /// Period T of the flicker, s.
    pub flicker_period_s: f64,
    /// Number of distractor objects outside the track.
    pub distractors: u32,
    /// Draw the dashed centre line and the start/finish line.
    pub markings: bool,
    /// Seed of the distractors' placement and the noise.
    pub seed: u64,
}

impl Default for SceneConfig {
    fn default() -> Self {
        Self {
            camera: CameraConfig::default(),
            car_colour_bgr: [200, 90, 20],
            obstacle_colours_bgr: vec![[40, 170, 40], [20, 200, 230], [180, 40, 200]],
            roof_height_m: 0.03,
            noise_sigma: 3.0,
            exposure_s: 0.002,
            vignetting: 0.25,
            gradient: 0.15,
            flicker_amplitude: 0.2,
            flicker_period_s: 4.0,
            distractors: 6,
            markings: true,
            seed: 1,
        }
    }
}

/// Errors of a scene file or of building the synthetic camera.
#[derive(Debug, Error)]
pub enum SceneError {
    /// The file could not be read.
    #[error("{file}: {source}")]
    Io {
        /// File name.
        file: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// Not valid TOML or not the expected schema.
    #[error(transparent)]
    Parse(#[from] crate::toml_error::ParseError),
    /// A value that parses but cannot be used.
    #[error("{file}{}: {key} {message}", line.map(|l| format!(":{l}")).unwrap_or_default())]
    Value {
        /// File name (`<config>` when built from a value, not a file).
        file: String,
        /// 1-based line of the key, when known.
        line: Option<usize>,
        /// The key, with its table (`camera.width`).
        key: String,
        /// What is wrong with it.
        message: String,
    },
    /// OpenCV failed while drawing the background.
    #[error("drawing the synthetic background: {0}")]
    OpenCv(#[from] opencv::Error),
}

impl SceneConfig {
    /// Parses and checks a scene file's text; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, SceneError> {
        let cfg: SceneConfig = toml::from_str(text)
            .map_err(|e| SceneError::Parse(crate::toml_error::ParseError::new(file, text, &e)))?;
        cfg.validate().map_err(|(key, message)| {
            let (table, name) = match key.split_once('.') {
                Some((t, n)) => (Some(t), n),
                None => (None, key.as_str()),
            };
            SceneError::Value {
                file: file.to_string(),
                line: line_of_key(text, table, name),
                key,
                message,
            }
        })?;
        Ok(cfg)
    }

    /// Reads and checks a scene file.
    pub fn from_file(path: &Path) -> Result<Self, SceneError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| SceneError::Io {
            file: file.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &file)
    }

    /// The checks that need no track: (full key, message) of the first problem.
    pub fn validate(&self) -> Result<(), (String, String)> {
        self.camera
            .validate()
            .map_err(|e| (format!("camera.{}", e.key), e.message))?;
        let bad = |key: &str, message: &str| Err((key.to_string(), message.to_string()));
        let range = |key: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && v >= lo && v < hi {
                Ok(())
            } else {
                Err((key.to_string(), format!("must be in [{lo}, {hi}), not {v}")))
            }
        };
        if self.obstacle_colours_bgr.is_empty() {
            return bad("obstacle_colours_bgr", "must hold at least one colour");
        }
        range("roof_height_m", self.roof_height_m, 0.0, 0.5)?;
        range("noise_sigma", self.noise_sigma, 0.0, 40.0)?;
        range("exposure_s", self.exposure_s, 0.0, 0.1)?;
        range("vignetting", self.vignetting, 0.0, 1.0)?;
        range("gradient", self.gradient, 0.0, 1.0)?;
        range("flicker_amplitude", self.flicker_amplitude, 0.0, 1.0)?;
        if !(self.flicker_period_s.is_finite() && self.flicker_period_s > 0.0) {
            return bad("flicker_period_s", "must be > 0");
        }
        if self.distractors > MAX_DISTRACTORS {
            return Err((
                "distractors".to_string(),
                format!("must be at most {MAX_DISTRACTORS}"),
            ));
        }
        Ok(())
    }

    /// The colour of car `id`: the controlled car's for 0, else the obstacle palette's.
    pub fn colour_of(&self, id: u32) -> [u8; 3] {
        if id == 0 || self.obstacle_colours_bgr.is_empty() {
            self.car_colour_bgr
        } else {
            let k = (id as usize - 1) % self.obstacle_colours_bgr.len();
            self.obstacle_colours_bgr[k]
        }
    }
}

/// The 1-based line of `key` in `table` (`None`: the top level) of a TOML text.
fn line_of_key(text: &str, table: Option<&str>, key: &str) -> Option<usize> {
    let mut current: Option<String> = None;
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if let Some(rest) = t.strip_prefix('[') {
            current = rest.split(']').next().map(|s| s.trim().to_string());
            continue;
        }
        let Some((k, _)) = t.split_once('=') else {
            continue;
        };
        let k = k.trim().trim_matches('"');
        let full = k.split_once('.');
        let hit = match (table, current.as_deref(), full) {
            (Some(tb), Some(cur), None) => tb == cur && k == key,
            (Some(tb), None, Some((a, b))) => tb == a.trim() && b.trim() == key,
            (None, None, None) => k == key,
            _ => false,
        };
        if hit {
            return Some(i + 1);
        }
    }
    None
}

/// Most distractors a scene may ask for.
const MAX_DISTRACTORS: u32 = 100;
/// A car is drawn at this many times the image resolution, then area-averaged.
const SUPERSAMPLE: i32 = 4;
/// Sub-pixel bits of every polygon vertex (OpenCV's `shift`).
const SHIFT: i32 = 4;
/// 2^SHIFT.
const SUBPIXEL: f64 = 16.0;
/// Noise table length (a power of two) beyond one row.
const NOISE_LEN: usize = 1 << 20;
/// Odd hop between the noise-table offsets of successive rows.
const NOISE_ROW_HOP: usize = 40_503;
/// Least distance of a distractor from the track surface, m.
const DISTRACTOR_CLEARANCE_M: f64 = 0.08;
/// Sample spacing of the track for the distractor clearance test, m.
const CLEARANCE_SPACING_M: f64 = 0.02;
/// Height of the wheels' top face, fraction of the roof height.
const WHEEL_HEIGHT: f64 = 0.5;

/// Table (grey-brown), BGR.
const TABLE_BGR: [u8; 3] = [92, 108, 124];
/// Asphalt (dark grey), BGR.
const ASPHALT_BGR: [u8; 3] = [62, 62, 64];
/// Border lines, BGR.
const LINE_BGR: [u8; 3] = [235, 235, 235];
/// Centre-line dashes, BGR.
const DASH_BGR: [u8; 3] = [205, 205, 205];
/// Dark squares of the start line, BGR.
const CHECKER_DARK_BGR: [u8; 3] = [25, 25, 25];
/// Windows (dark grey glass, no hue of its own), BGR.
const WINDOW_BGR: [u8; 3] = [50, 47, 45];
/// Wheels, BGR.
const WHEEL_BGR: [u8; 3] = [28, 28, 28];
/// Distractor colours that are not the car's, BGR.
const OTHER_BGR: [[u8; 3]; 4] = [[40, 40, 190], [20, 120, 220], [200, 200, 200], [40, 60, 90]];
/// Width of the border lines, m.
const BORDER_LINE_M: f64 = 0.01;
/// Centre-line dash: length, period and width, m.
const DASH_M: (f64, f64, f64) = (0.1, 0.2, 0.006);
/// Start line: squares of this size, two rows, m.
const CHECKER_M: f64 = 0.02;

/// Renders camera frames of the track and the cars of a [`Truth`].
pub struct SyntheticCamera {
    cfg: SceneConfig,
    camera: CameraModel,
    /// The static scene without illumination or noise.
    background: Mat,
    /// The background with this frame's cars (restored after each frame).
    canvas: Mat,
    /// Spatial gain per byte of a row (vignetting x part and ramp, 3 per
    /// pixel), Q16 fixed point (at most 1).
    gain_x: Vec<u16>,
    /// Spatial gain per row (vignetting y part).
    gain_y: Vec<f32>,
    /// Gaussian noise table, NOISE_LEN plus one row.
    noise: Vec<i8>,
    rng: StdRng,
    distractors: Vec<[f64; 2]>,
    /// Canvas regions the cars were drawn into.
    dirty: Vec<core::Rect>,
    /// Car scratch: the sum of the sub-poses, the region at SUPERSAMPLE
    /// times the resolution (before the car, with one sub-pose), and one
    /// sub-pose back at the image resolution.
    roi_sum: Vec<u32>,
    hi_base: Mat,
    hi: Mat,
    lo: Mat,
    polygon: Vector<Point>,
}

impl std::fmt::Debug for SyntheticCamera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SyntheticCamera")
            .field("cfg", &self.cfg)
            .field("camera", &self.camera)
            .field("distractors", &self.distractors)
            .finish_non_exhaustive()
    }
}

/// A BGR colour as an OpenCV scalar.
fn scalar(c: [u8; 3]) -> Scalar {
    Scalar::new(f64::from(c[0]), f64::from(c[1]), f64::from(c[2]), 0.0)
}

/// A colour scaled in brightness (hue and saturation kept unless a channel clips).
fn scaled(c: [u8; 3], k: f64) -> [u8; 3] {
    c.map(|v| (f64::from(v) * k).round().clamp(0.0, 255.0) as u8)
}

/// A pixel position as a shift-4 OpenCV point (clamped far outside any image).
fn subpixel(p: [f64; 2]) -> Point {
    let c = |v: f64| (v * SUBPIXEL).round().clamp(-1.0e8, 1.0e8) as i32;
    Point::new(c(p[0]), c(p[1]))
}

impl SyntheticCamera {
    /// The camera of `cfg` above `track`, with its static background
    /// (table, track, markings, distractors) drawn once.
    pub fn new(cfg: &SceneConfig, track: &Track) -> Result<Self, SceneError> {
        let value_err = |key: String, message: String| SceneError::Value {
            file: "<config>".to_string(),
            line: None,
            key,
            message,
        };
        cfg.validate().map_err(|(k, m)| value_err(k, m))?;
        let samples = track.samples(0.01);
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for s in &samples {
            for p in [s.border_left(), s.border_right()] {
                lo = [lo[0].min(p.x), lo[1].min(p.y)];
                hi = [hi[0].max(p.x), hi[1].max(p.y)];
            }
        }
        let camera = CameraModel::new(&cfg.camera, lo, hi)
            .map_err(|e: CameraError| value_err(format!("camera.{}", e.key), e.message))?;
        if cfg.roof_height_m >= 0.9 * camera.position()[2] {
            return Err(value_err(
                "roof_height_m".to_string(),
                "must be well below the camera".to_string(),
            ));
        }
        let (w, h) = (camera.width() as usize, camera.height() as usize);
        let mut rng = StdRng::seed_from_u64(cfg.seed);

        let mut background =
            Mat::new_rows_cols_with_default(h as i32, w as i32, core::CV_8UC3, scalar(TABLE_BGR))?;
        let mut polygon = Vector::<Point>::new();
        draw_track(&mut background, &camera, track, &samples, cfg.markings)?;
        let distractors =
            place_distractors(&mut background, &camera, track, cfg, &mut rng, &mut polygon)?;
        add_grain(&mut background, &mut rng)?;
        let canvas = background.try_clone()?;

        // Separable vignetting: (1 - a u^2)(1 - b v^2) with u, v in [-1, 1]
        // and (1 - a)(1 - b) = 1 - vignetting, a = b.
        let a = 1.0 - (1.0 - cfg.vignetting).sqrt();
        let norm = |i: usize, n: usize| {
            if n > 1 {
                2.0 * i as f64 / (n - 1) as f64 - 1.0
            } else {
                0.0
            }
        };
        let peak = 1.0 + cfg.gradient;
        let mut gain_x = Vec::with_capacity(3 * w);
        for x in 0..w {
            let u = norm(x, w);
            let g = (1.0 - a * u * u) * (1.0 + cfg.gradient * u) / peak;
            gain_x.extend([(g * 65535.0).round().clamp(0.0, 65535.0) as u16; 3]);
        }
        let gain_y = (0..h)
            .map(|y| {
                let v = norm(y, h);
                (1.0 - a * v * v) as f32
            })
            .collect();

        let mut noise = Vec::with_capacity(NOISE_LEN + 3 * w);
        while noise.len() < NOISE_LEN + 3 * w {
            let (z0, z1) = gaussian_pair(&mut rng);
            for z in [z0, z1] {
                noise.push((z * cfg.noise_sigma).round().clamp(-127.0, 127.0) as i8);
            }
        }
        noise.truncate(NOISE_LEN + 3 * w);

        Ok(Self {
            cfg: cfg.clone(),
            camera,
            background,
            canvas,
            gain_x,
            gain_y,
            noise,
            rng,
            distractors,
            dirty: Vec::new(),
            roi_sum: Vec::new(),
            hi_base: Mat::default(),
            hi: Mat::default(),
            lo: Mat::default(),
            polygon,
        })
    }

    /// The camera model (for projections, and as ground truth for calibration).
    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// The scene settings.
    pub fn config(&self) -> &SceneConfig {
        &self.cfg
    }

    /// Centres of the distractor objects, track metres.
    pub fn distractor_positions(&self) -> &[[f64; 2]] {
        &self.distractors
    }

    /// The global brightness factor 1 + a sin(2 pi t / T) at time `t_s`.
    pub fn flicker(&self, t_s: f64) -> f64 {
        let phase = std::f64::consts::TAU * t_s / self.cfg.flicker_period_s;
        (1.0 + self.cfg.flicker_amplitude * phase.sin()).max(0.0)
    }

    /// The frame the camera sees at `truth`: BGR, CV_8UC3, width x height.
    /// `out` is reused when it already has that size and type.
    pub fn render(&mut self, truth: &Truth, out: &mut Mat) -> opencv::Result<()> {
        self.dirty.clear();
        for car in truth.cars.iter() {
            self.draw_car_blurred(car)?;
        }
        let flicker = self.flicker(truth.sim_time.as_secs_f64()) as f32;
        let offset = self.rng.random_range(0..NOISE_LEN);
        prepare_output(out, self.camera.width(), self.camera.height())?;
        composite(
            &self.canvas,
            out,
            &self.gain_x,
            &self.gain_y,
            flicker,
            &self.noise,
            offset,
        )?;
        // Restore the canvas to the background where the cars were.
        let step = 3 * self.camera.width() as usize;
        let bg = self.background.data_bytes()?;
        let canvas = self.canvas.data_bytes_mut()?;
        for r in &self.dirty {
            for y in r.y..r.y + r.height {
                let i = y as usize * step + 3 * r.x as usize;
                let n = 3 * r.width as usize;
                canvas[i..i + n].copy_from_slice(&bg[i..i + n]);
            }
        }
        Ok(())
    }

    /// A calibration frame: the background (illumination at t = 0, noise)
    /// with white discs of radius 1 cm on the track plane at `markers` (track
    /// metres) and no cars.
    pub fn render_markers(&self, markers: &[[f64; 2]], out: &mut Mat) -> opencv::Result<()> {
        let mut canvas = self.background.try_clone()?;
        let mut polygon = Vector::<Point>::new();
        for m in markers {
            polygon.clear();
            for k in 0..48 {
                let a = std::f64::consts::TAU * k as f64 / 48.0;
                let p = [m[0] + 0.01 * a.cos(), m[1] + 0.01 * a.sin(), 0.0];
                if let Some(px) = self.camera.project(p) {
                    polygon.push(subpixel(px));
                }
            }
            if polygon.len() >= 3 {
                imgproc::fill_convex_poly(
                    &mut canvas,
                    &polygon,
                    scalar([255, 255, 255]),
                    imgproc::LINE_AA,
                    SHIFT,
                )?;
            }
        }
        prepare_output(out, self.camera.width(), self.camera.height())?;
        composite(
            &canvas,
            out,
            &self.gain_x,
            &self.gain_y,
            self.flicker(0.0) as f32,
            &self.noise,
            0,
        )
    }

    /// Draws one car into the canvas, averaged over its motion during the
    /// exposure, and records the region it touched.
    fn draw_car_blurred(&mut self, car: &CarTruth) -> opencv::Result<()> {
        let valid = [
            car.pose.x,
            car.pose.y,
            car.pose.yaw,
            car.vx,
            car.vy,
            car.yaw_rate,
        ]
        .iter()
        .all(|v| v.is_finite())
            && car.length.is_finite()
            && car.width.is_finite()
            && car.length > 0.0
            && car.width > 0.0;
        if !valid {
            return Ok(());
        }
        let half_t = 0.5 * self.cfg.exposure_s;
        let sub_pose = |k: usize, n: usize| {
            let f = if n > 1 {
                (2.0 * k as f64 / (n - 1) as f64 - 1.0) * half_t
            } else {
                0.0
            };
            (
                car.pose.x + car.vx * f,
                car.pose.y + car.vy * f,
                car.pose.yaw + car.yaw_rate * f,
            )
        };
        // A sub-pose per pixel of travel of the car's farthest point.
        let mpp = self.camera.metres_per_pixel();
        let travel = (car.vx.hypot(car.vy)
            + car.yaw_rate.abs() * 0.5 * car.length.hypot(car.width))
            * self.cfg.exposure_s;
        let n = ((travel / mpp).ceil() as usize + 1).clamp(1, 12);

        // Region: the car's outline (with its wheels) at the two extreme sub-poses.
        let (w, h) = (self.camera.width() as i32, self.camera.height() as i32);
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        let hl = 0.5 * car.length + 0.01;
        let hw = 0.5 * car.width + 0.01;
        for k in [0, n - 1] {
            let (px, py, yaw) = sub_pose(k, n);
            let (s, c) = yaw.sin_cos();
            for (bx, by) in [(hl, hw), (hl, -hw), (-hl, hw), (-hl, -hw)] {
                for z in [0.0, self.cfg.roof_height_m] {
                    let p = [px + c * bx - s * by, py + s * bx + c * by, z];
                    let Some(q) = self.camera.project(p) else {
                        return Ok(());
                    };
                    x0 = x0.min(q[0]);
                    y0 = y0.min(q[1]);
                    x1 = x1.max(q[0]);
                    y1 = y1.max(q[1]);
                }
            }
        }
        let rx0 = ((x0.floor() as i64) - 2).clamp(0, i64::from(w)) as i32;
        let ry0 = ((y0.floor() as i64) - 2).clamp(0, i64::from(h)) as i32;
        let rx1 = ((x1.ceil() as i64) + 3).clamp(0, i64::from(w)) as i32;
        let ry1 = ((y1.ceil() as i64) + 3).clamp(0, i64::from(h)) as i32;
        if rx1 <= rx0 || ry1 <= ry0 {
            return Ok(());
        }
        let roi = core::Rect::new(rx0, ry0, rx1 - rx0, ry1 - ry0);
        self.dirty.push(roi);
        let colour = self.cfg.colour_of(car.id);
        let roof = self.cfg.roof_height_m;
        let step = 3 * w as usize;
        let row_len = 3 * roi.width as usize;
        let rows = roi.y as usize..(roi.y + roi.height) as usize;
        let col0 = 3 * roi.x as usize;
        let hi_size = core::Size::new(roi.width * SUPERSAMPLE, roi.height * SUPERSAMPLE);
        let lo_size = core::Size::new(roi.width, roi.height);
        let to_hi = PixelMap {
            origin: [f64::from(roi.x), f64::from(roi.y)],
            scale: f64::from(SUPERSAMPLE),
        };

        // The region under the car, at SUPERSAMPLE times the resolution.
        {
            let base = Mat::roi(&self.canvas, roi)?;
            imgproc::resize(
                &base,
                &mut self.hi_base,
                hi_size,
                0.0,
                0.0,
                imgproc::INTER_NEAREST,
            )?;
        }
        self.roi_sum.clear();
        self.roi_sum.resize(row_len * roi.height as usize, 0);
        for k in 0..n {
            self.hi_base.copy_to(&mut self.hi)?;
            let (px, py, yaw) = sub_pose(k, n);
            draw_car(
                &mut self.hi,
                &self.camera,
                to_hi,
                [px, py, yaw],
                [car.length, car.width],
                colour,
                roof,
                &mut self.polygon,
            )?;
            // Pixel coverage: the area average of each SUPERSAMPLE^2 block.
            imgproc::resize(
                &self.hi,
                &mut self.lo,
                lo_size,
                0.0,
                0.0,
                imgproc::INTER_AREA,
            )?;
            let lo = self.lo.data_bytes()?;
            for (s, &v) in self.roi_sum.iter_mut().zip(lo) {
                *s += u32::from(v);
            }
        }
        let data = self.canvas.data_bytes_mut()?;
        let n = n as u32;
        for (j, y) in rows.enumerate() {
            let i = y * step + col0;
            let sum = &self.roi_sum[j * row_len..(j + 1) * row_len];
            for (d, &s) in data[i..i + row_len].iter_mut().zip(sum) {
                *d = ((s + n / 2) / n) as u8;
            }
        }
        Ok(())
    }
}

/// Where projected pixels are drawn: pixel p of the image goes to
/// (p - origin + 0.5) scale - 0.5 of the drawing (pixel centres at integers
/// in both), so a region can be drawn at a higher resolution.
#[derive(Debug, Clone, Copy)]
struct PixelMap {
    origin: [f64; 2],
    scale: f64,
}

impl PixelMap {
    /// The image itself.
    const IDENTITY: PixelMap = PixelMap {
        origin: [0.0, 0.0],
        scale: 1.0,
    };

    fn apply(self, p: [f64; 2]) -> [f64; 2] {
        [
            (p[0] - self.origin[0] + 0.5) * self.scale - 0.5,
            (p[1] - self.origin[1] + 0.5) * self.scale - 0.5,
        ]
    }
}

/// Makes `out` a continuous CV_8UC3 image of the size, reallocating only when needed.
fn prepare_output(out: &mut Mat, width: u32, height: u32) -> opencv::Result<()> {
    let (w, h) = (width as i32, height as i32);
    if out.rows() != h || out.cols() != w || out.typ() != core::CV_8UC3 || !out.is_continuous() {
        *out = Mat::new_rows_cols_with_default(h, w, core::CV_8UC3, Scalar::all(0.0))?;
    }
    Ok(())
}

/// out = src * gain_x * gain_y * flicker + noise, per byte, saturated: one
/// pass over the image in 16-bit fixed point (so it vectorises):
/// gain_x is Q16 (at most 1), the row's gain gain_y * flicker Q15 (below 2),
/// and the product is carried in Q8 then Q7 by high-half multiplies; the
/// truncations cost at most 1/128 of a grey level each.
fn composite(
    src: &Mat,
    out: &mut Mat,
    gain_x: &[u16],
    gain_y: &[f32],
    flicker: f32,
    noise: &[i8],
    offset: usize,
) -> opencv::Result<()> {
    let row = gain_x.len();
    let src = src.data_bytes()?;
    let dst = out.data_bytes_mut()?;
    for (y, ((s_row, d_row), gy)) in src
        .chunks_exact(row)
        .zip(dst.chunks_exact_mut(row))
        .zip(gain_y)
        .enumerate()
    {
        let rq = (gy * flicker * 32768.0).round().clamp(0.0, 65535.0) as u16;
        let start = (offset + y * NOISE_ROW_HOP) & (NOISE_LEN - 1);
        let n_row = &noise[start..start + row];
        for (((d, &s), &gx), &nz) in d_row.iter_mut().zip(s_row).zip(gain_x).zip(n_row) {
            let q8 = ((u32::from(u16::from(s) << 8) * u32::from(gx)) >> 16) as u16;
            let q7 = ((u32::from(q8) * u32::from(rq)) >> 16) as u16;
            let v = ((q7 + 64) >> 7) as i16 + i16::from(nz);
            *d = v.clamp(0, 255) as u8;
        }
    }
    Ok(())
}

/// Two independent standard normal numbers (Box-Muller).
fn gaussian_pair(rng: &mut StdRng) -> (f64, f64) {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random::<f64>();
    let r = (-2.0 * u1.ln()).sqrt();
    let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
    (r * c, r * s)
}

/// A static grain of +-2 grey levels (sigma 1.5) over the background, so
/// surfaces are not perfectly flat.
fn add_grain(img: &mut Mat, rng: &mut StdRng) -> opencv::Result<()> {
    let data = img.data_bytes_mut()?;
    for px in data.chunks_exact_mut(6) {
        let (a, b) = gaussian_pair(rng);
        for (half, z) in px.chunks_exact_mut(3).zip([a, b]) {
            let d = (1.5 * z).round().clamp(-4.0, 4.0) as i16;
            for v in half {
                *v = (i16::from(*v) + d).clamp(0, 255) as u8;
            }
        }
    }
    Ok(())
}

/// Projects track points at height `z` into a shift-4 polygon (points behind
/// the camera are left out).
fn project_into(
    camera: &CameraModel,
    map: PixelMap,
    points: impl IntoIterator<Item = [f64; 2]>,
    z: f64,
    out: &mut Vector<Point>,
) {
    out.clear();
    for p in points {
        if let Some(px) = camera.project([p[0], p[1], z]) {
            out.push(subpixel(map.apply(px)));
        }
    }
}

/// Fills the region between closed contours (even-odd rule) in a colour.
fn fill_contours(
    img: &mut Mat,
    contours: &Vector<Vector<Point>>,
    colour: [u8; 3],
) -> opencv::Result<()> {
    imgproc::fill_poly(
        img,
        contours,
        scalar(colour),
        imgproc::LINE_AA,
        SHIFT,
        Point::new(0, 0),
    )
}

/// The track: asphalt between the borders, white border lines, and the
/// markings, from samples every centimetre.
fn draw_track(
    img: &mut Mat,
    camera: &CameraModel,
    track: &Track,
    samples: &[racecars_track::TrackSample],
    markings: bool,
) -> opencv::Result<()> {
    let contour = |offset: &dyn Fn(&racecars_track::TrackSample) -> f64| {
        let mut v = Vector::<Point>::new();
        project_into(
            camera,
            PixelMap::IDENTITY,
            samples.iter().map(|s| {
                let p = s.position + s.normal * offset(s);
                [p.x, p.y]
            }),
            0.0,
            &mut v,
        );
        v
    };
    // Offsets along the normal (to the right): right border +w_right, left -w_left.
    let right = contour(&|s| s.width_right);
    let left = contour(&|s| -s.width_left);
    let both: Vector<Vector<Point>> = [right.clone(), left.clone()].into_iter().collect();
    fill_contours(img, &both, ASPHALT_BGR)?;
    let right_in = contour(&|s| s.width_right - BORDER_LINE_M);
    let left_in = contour(&|s| -(s.width_left - BORDER_LINE_M));
    fill_contours(img, &[right, right_in].into_iter().collect(), LINE_BGR)?;
    fill_contours(img, &[left, left_in].into_iter().collect(), LINE_BGR)?;
    if !markings {
        return Ok(());
    }

    // Dashed centre line: strips along the centre, from s = period / 2 so
    // the start line stays clear.
    let (dash, period, dash_w) = DASH_M;
    let length = track.length();
    let mut polygon = Vector::<Point>::new();
    let mut s0 = 0.5 * period;
    while s0 + dash < length - 0.5 * period + 1e-9 {
        let steps = (dash / 0.01).ceil() as usize;
        let side = |sign: f64| {
            (0..=steps).map(move |k| {
                let s = s0 + dash * k as f64 / steps as f64;
                let p = track.position(s) + track.normal(s) * (sign * 0.5 * dash_w);
                [p.x, p.y]
            })
        };
        let pts: Vec<[f64; 2]> = side(1.0)
            .chain(side(-1.0).collect::<Vec<_>>().into_iter().rev())
            .collect();
        project_into(camera, PixelMap::IDENTITY, pts, 0.0, &mut polygon);
        fill_contours(img, &std::iter::once(polygon.clone()).collect(), DASH_BGR)?;
        s0 += period;
    }

    // Start/finish line at s = 0: two rows of squares across the track.
    let width = track.width_right(0.0) + track.width_left(0.0);
    let cells = (width / CHECKER_M).round().max(1.0) as usize;
    let cell_w = width / cells as f64;
    for row in 0..2 {
        for col in 0..cells {
            let s_a = (row as f64 - 1.0) * CHECKER_M;
            let s_b = s_a + CHECKER_M;
            let off_a = track.width_right(0.0) - col as f64 * cell_w;
            let off_b = off_a - cell_w;
            let at = |s: f64, off: f64| {
                let p = track.position(s) + track.normal(s) * off;
                [p.x, p.y]
            };
            let quad = [
                at(s_a, off_a),
                at(s_b, off_a),
                at(s_b, off_b),
                at(s_a, off_b),
            ];
            project_into(camera, PixelMap::IDENTITY, quad, 0.0, &mut polygon);
            let colour = if (row + col) % 2 == 0 {
                LINE_BGR
            } else {
                CHECKER_DARK_BGR
            };
            if polygon.len() == 4 {
                imgproc::fill_convex_poly(img, &polygon, scalar(colour), imgproc::LINE_AA, SHIFT)?;
            }
        }
    }
    Ok(())
}

/// One distractor: a rectangle (half sizes, rotation) or a disc, flat on the table.
#[derive(Debug, Clone, Copy)]
enum Shape {
    Rect { half_l: f64, half_w: f64, yaw: f64 },
    Disc { radius: f64 },
}

impl Shape {
    fn outline(self, centre: [f64; 2]) -> Vec<[f64; 2]> {
        match self {
            Shape::Rect {
                half_l,
                half_w,
                yaw,
            } => {
                let (s, c) = yaw.sin_cos();
                let corners = [
                    (half_l, half_w),
                    (-half_l, half_w),
                    (-half_l, -half_w),
                    (half_l, -half_w),
                ];
                // Edges sampled every ~1 cm so distortion bends them.
                let mut pts = Vec::new();
                for i in 0..4 {
                    let (a, b) = (corners[i], corners[(i + 1) % 4]);
                    let len = (a.0 - b.0).hypot(a.1 - b.1);
                    let steps = (len / 0.01).ceil().max(1.0) as usize;
                    for k in 0..steps {
                        let t = k as f64 / steps as f64;
                        let (bx, by) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
                        pts.push([centre[0] + c * bx - s * by, centre[1] + s * bx + c * by]);
                    }
                }
                pts
            }
            Shape::Disc { radius } => (0..48)
                .map(|k| {
                    let a = std::f64::consts::TAU * k as f64 / 48.0;
                    [centre[0] + radius * a.cos(), centre[1] + radius * a.sin()]
                })
                .collect(),
        }
    }

    fn radius(self) -> f64 {
        match self {
            Shape::Rect { half_l, half_w, .. } => half_l.hypot(half_w),
            Shape::Disc { radius } => radius,
        }
    }
}

/// Places and draws the distractors: random points of the visible table at
/// least [`DISTRACTOR_CLEARANCE_M`] from the track surface, wholly inside the
/// image and apart from each other. Even-numbered ones are in the car's
/// colour. Fewer than asked are placed if the table has no room.
fn place_distractors(
    img: &mut Mat,
    camera: &CameraModel,
    track: &Track,
    cfg: &SceneConfig,
    rng: &mut StdRng,
    polygon: &mut Vector<Point>,
) -> opencv::Result<Vec<[f64; 2]>> {
    let mut placed: Vec<([f64; 2], f64)> = Vec::new();
    if cfg.distractors == 0 {
        return Ok(Vec::new());
    }
    // The table the image sees.
    let (w, h) = (f64::from(camera.width()), f64::from(camera.height()));
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for k in 0..64 {
        let t = k as f64 / 16.0;
        let px = match k / 16 {
            0 => [t.fract() * (w - 1.0), 0.0],
            1 => [w - 1.0, t.fract() * (h - 1.0)],
            2 => [(1.0 - t.fract()) * (w - 1.0), h - 1.0],
            _ => [0.0, (1.0 - t.fract()) * (h - 1.0)],
        };
        if let Some(p) = camera.unproject(px, 0.0) {
            lo = [lo[0].min(p[0]), lo[1].min(p[1])];
            hi = [hi[0].max(p[0]), hi[1].max(p[1])];
        }
    }
    if !(lo[0] < hi[0] && lo[1] < hi[1]) {
        return Ok(Vec::new());
    }
    let coarse = track.samples(CLEARANCE_SPACING_M);
    let clearance = |p: [f64; 2]| {
        coarse
            .iter()
            .map(|s| {
                (s.position.x - p[0]).hypot(s.position.y - p[1]) - s.width_left.max(s.width_right)
            })
            .fold(f64::INFINITY, f64::min)
            // A point between two samples is at most half a spacing closer.
            - 0.5 * CLEARANCE_SPACING_M
    };
    let car = [0.1, 0.05]; // a 1:43 car's length and width, m
    for i in 0..cfg.distractors {
        let in_car_colour = i % 2 == 0;
        for _ in 0..2000 {
            let shape = match i % 4 {
                0 => {
                    let k = rng.random_range(0.6..1.6);
                    Shape::Rect {
                        half_l: 0.5 * car[0] * k,
                        half_w: 0.5 * car[1] * k,
                        yaw: rng.random_range(0.0..std::f64::consts::PI),
                    }
                }
                2 | 3 => Shape::Disc {
                    radius: rng.random_range(0.015..0.045),
                },
                _ => Shape::Rect {
                    half_l: rng.random_range(0.01..0.06),
                    half_w: rng.random_range(0.01..0.04),
                    yaw: rng.random_range(0.0..std::f64::consts::PI),
                },
            };
            let centre = [
                rng.random_range(lo[0]..hi[0]),
                rng.random_range(lo[1]..hi[1]),
            ];
            let r = shape.radius();
            if clearance(centre) < DISTRACTOR_CLEARANCE_M + r {
                continue;
            }
            if placed
                .iter()
                .any(|(c, rc)| (c[0] - centre[0]).hypot(c[1] - centre[1]) < r + rc + 0.02)
            {
                continue;
            }
            let outline = shape.outline(centre);
            let inside = outline.iter().all(|p| {
                camera.project([p[0], p[1], 0.0]).is_some_and(|q| {
                    q[0] >= 2.0 && q[1] >= 2.0 && q[0] <= w - 3.0 && q[1] <= h - 3.0
                })
            });
            if !inside {
                continue;
            }
            let colour = if in_car_colour {
                cfg.car_colour_bgr
            } else {
                OTHER_BGR[(i as usize / 2) % OTHER_BGR.len()]
            };
            project_into(camera, PixelMap::IDENTITY, outline, 0.0, polygon);
            imgproc::fill_convex_poly(img, &*polygon, scalar(colour), imgproc::LINE_AA, SHIFT)?;
            placed.push((centre, r));
            break;
        }
    }
    Ok(placed.into_iter().map(|(c, _)| c).collect())
}

/// Fractions of the car's length (x) and width (y) of its parts, in the body
/// frame (x forward, y left). Every part is mirror-symmetric across the
/// car's axis; the body and panel also front to back.
mod shape {
    /// Corner radius of the body, fraction of the width.
    pub const CORNER: f64 = 0.22;
    /// Inset of the lighter inner panel, fraction of the width.
    pub const PANEL_INSET: f64 = 0.12;
    /// Windscreen: from x0 to x1 (fractions of the length), half widths at x0 and x1 (of the width).
    pub const WINDSCREEN: (f64, f64, f64, f64) = (0.04, 0.26, 0.38, 0.31);
    /// Rear window: length, half widths at its front and rear edge.
    pub const REAR: (f64, f64, f64) = (0.12, 0.34, 0.30);
    /// Wheels: centres at +-x (of the length), length (of the length),
    /// lateral extent from inner to outer (of the width, from the axis).
    pub const WHEEL: (f64, f64, f64, f64) = (0.32, 0.2, 0.36, 0.58);
}

/// Area and centroid x of a trapezoid from x0 to x1 with half widths a at x0 and b at x1.
fn trapezoid_moment(x0: f64, x1: f64, a: f64, b: f64) -> (f64, f64) {
    let len = x1 - x0;
    let area = len * (a + b); // full width 2 * mean half width
    let cx = x0 + len * (a + 2.0 * b) / (3.0 * (a + b));
    (area, cx)
}

/// One car at `pose` (x, y, yaw) into `img`.
#[allow(clippy::too_many_arguments)]
fn draw_car(
    img: &mut Mat,
    camera: &CameraModel,
    map: PixelMap,
    pose: [f64; 3],
    [length, width]: [f64; 2],
    colour: [u8; 3],
    roof: f64,
    polygon: &mut Vector<Point>,
) -> opencv::Result<()> {
    let (s, c) = pose[2].sin_cos();
    let to_track = |bx: f64, by: f64| [pose[0] + c * bx - s * by, pose[1] + s * bx + c * by];
    let (l, w) = (length, width);
    let mut fill =
        |pts: &mut dyn Iterator<Item = [f64; 2]>, z: f64, colour: [u8; 3], img: &mut Mat| {
            project_into(camera, map, pts, z, polygon);
            if polygon.len() >= 3 {
                imgproc::fill_convex_poly(img, &*polygon, scalar(colour), imgproc::LINE_AA, SHIFT)
            } else {
                Ok(())
            }
        };

    // Wheels, lower than the roof.
    let z_wheel = WHEEL_HEIGHT * roof;
    let (wx, wl, w_in, w_out) = shape::WHEEL;
    for sx in [1.0, -1.0] {
        for sy in [1.0, -1.0] {
            let (x0, x1) = (sx * wx * l - 0.5 * wl * l, sx * wx * l + 0.5 * wl * l);
            let (y0, y1) = (sy * w_in * w, sy * w_out * w);
            let mut pts = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
                .into_iter()
                .map(|(x, y)| to_track(x, y));
            fill(&mut pts, z_wheel, WHEEL_BGR, img)?;
        }
    }

    // Body and inner panel: rounded rectangles, symmetric about the centre.
    let rounded = |inset: f64| {
        let hl = 0.5 * l - inset;
        let hw = 0.5 * w - inset;
        let r = (shape::CORNER * w).min(hw).min(hl);
        let centres = [
            (hl - r, hw - r),
            (-(hl - r), hw - r),
            (-(hl - r), -(hw - r)),
            (hl - r, -(hw - r)),
        ];
        let mut pts = Vec::with_capacity(24);
        for (q, (cx, cy)) in centres.into_iter().enumerate() {
            for k in 0..=5 {
                let a = std::f64::consts::FRAC_PI_2 * (q as f64 + k as f64 / 5.0);
                pts.push(to_track(cx + r * a.cos(), cy + r * a.sin()));
            }
        }
        pts
    };
    fill(
        &mut rounded(0.0).into_iter(),
        roof,
        scaled(colour, 0.9),
        img,
    )?;
    fill(
        &mut rounded(shape::PANEL_INSET * w).into_iter(),
        roof,
        scaled(colour, 1.06),
        img,
    )?;

    // Windows: the windscreen ahead of the centre, the rear window behind it,
    // placed so the two windows' first moments along the car cancel.
    let (f0, f1, fa, fb) = shape::WINDSCREEN;
    let (area_f, cx_f) = trapezoid_moment(f0 * l, f1 * l, fa * w, fb * w);
    let (rlen, ra, rb) = shape::REAR;
    // Rear window from x_front down to x_front - rlen l, half widths ra (front) and rb (rear).
    let (area_r, cx_r_rel) = trapezoid_moment(0.0, rlen * l, ra * w, rb * w);
    let cx_r = -area_f * cx_f / area_r; // its centroid
    let x_front = cx_r + cx_r_rel; // cx_r = x_front - cx_r_rel (mirrored)
    let windscreen = [
        (f0 * l, fa * w),
        (f1 * l, fb * w),
        (f1 * l, -fb * w),
        (f0 * l, -fa * w),
    ];
    fill(
        &mut windscreen.into_iter().map(|(x, y)| to_track(x, y)),
        roof,
        WINDOW_BGR,
        img,
    )?;
    let x_back = x_front - rlen * l;
    let rear = [
        (x_front, ra * w),
        (x_front, -ra * w),
        (x_back, -rb * w),
        (x_back, rb * w),
    ];
    fill(
        &mut rear.into_iter().map(|(x, y)| to_track(x, y)),
        roof,
        WINDOW_BGR,
        img,
    )?;
    Ok(())
}

/// A car (`id` 0, the controlled car's colour) on the centre line at arc length `s`, driving
/// at `v` m/s along it (world-frame velocity, yaw rate `v` times the curvature), of `size`
/// (length, width) in m: the test scenes' and benchmarks' moving car.
pub fn car_on_centre_line(track: &Track, s: f64, v: f64, size: [f64; 2]) -> CarTruth {
    let s = track.wrap(s);
    let (p, tan) = (track.position(s), track.tangent(s));
    CarTruth {
        id: 0,
        pose: Pose {
            x: p[0],
            y: p[1],
            yaw: tan[1].atan2(tan[0]),
        },
        vx: v * tan[0],
        vy: v * tan[1],
        yaw_rate: v * track.curvature(s),
        length: size[0],
        width: size[1],
    }
}
