//! The renderer. The static scene (table, track, distractors on the table, optionally the
//! markers) is painted once into a top-down texture map of the table in track metres; the
//! camera image of it is a per-pixel ray cast onto the table (the rays are built once into
//! `imgproc::remap` maps). Things that stand on the table (the car, the still object) are
//! 3-D prisms whose visible faces are projected vertex by vertex and filled. Lighting, optics
//! blur, noise and JPEG act on the composed image.

use opencv::core::{self, Mat, Point, Rect, Scalar, Size, Vec3f, Vector};
use opencv::imgcodecs;
use opencv::imgproc;
use opencv::prelude::*;
use racecars_track::{Direction, Track, Vec2};
use serde::Serialize;

use crate::AltCamError;
use crate::camera::PerspectiveCamera;
use crate::car::CarShape;
use crate::rng::SplitMix64;
use crate::scene::SceneConfig;
use crate::trajectory::{Pose, Trajectory};

/// Fractional bits of the drawing coordinates.
const SHIFT: i32 = 4;
const ONE: f64 = (1 << SHIFT) as f64;

/// A calibration marker: where it lies and where it is seen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Marker {
    /// Centre on the table, track metres.
    pub track: [f64; 2],
    /// Its true pixel (the projected centre).
    pub pixel: [f64; 2],
    /// The "click" written to `markers.toml`: the true pixel a few pixels off.
    pub hint: [f64; 2],
}

/// What a distractor is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DistractorKind {
    /// A disc on the table beside the track.
    TableDisc,
    /// A disc straddling the 5 cm margin outside the outer border.
    MarginDisc,
    /// A strip in (and a little beyond) the 5 cm margin outside the outer border.
    MarginStrip,
    /// A block of the car's colour and size on the track.
    StillObject,
}

/// An object of the car's colour.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Distractor {
    /// What it is.
    pub kind: DistractorKind,
    /// Centre, track metres.
    pub centre: [f64; 2],
    /// Diameter twice (discs) or length and width, metres.
    pub size: [f64; 2],
    /// Direction of its length from the track x axis, radians.
    pub angle: f64,
}

/// One rendered frame.
#[derive(Debug)]
pub struct Frame {
    /// Frame number.
    pub index: usize,
    /// Time of the middle of the exposure, seconds.
    pub t_s: f64,
    /// The car's true pose at `t_s`.
    pub pose: Pose,
    /// The frame as the camera delivers it: JPEG bytes.
    pub jpeg: Vec<u8>,
    /// The decoded JPEG (BGR, 8 bit).
    pub image: Mat,
}

/// Statistics of the car's paint as seen in frames (OpenCV HSV: H 0-180, S and V 0-255).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ColourStats {
    /// Pixels measured.
    pub pixels: usize,
    /// Median H, S, V.
    pub median_hsv: [u8; 3],
    /// 5th percentile of H, S, V (each separately).
    pub p05_hsv: [u8; 3],
    /// 95th percentile of H, S, V.
    pub p95_hsv: [u8; 3],
}

/// The map from track metres to texels of the table's texture map.
#[derive(Debug, Clone, Copy)]
struct Raster {
    x0: f64,
    y0: f64,
    m: f64,
    cols: i32,
    rows: i32,
}

impl Raster {
    fn texel(&self, p: [f64; 2]) -> [f64; 2] {
        [(p[0] - self.x0) / self.m, (p[1] - self.y0) / self.m]
    }

    fn pt(&self, p: [f64; 2]) -> Point {
        let t = self.texel(p);
        Point::new((t[0] * ONE).round() as i32, (t[1] * ONE).round() as i32)
    }
}

fn bgr(c: [u8; 3]) -> Scalar {
    Scalar::new(c[0] as f64, c[1] as f64, c[2] as f64, 0.0)
}

fn shaded(c: [u8; 3], k: f64) -> Scalar {
    Scalar::new(c[0] as f64 * k, c[1] as f64 * k, c[2] as f64 * k, 0.0)
}

fn v2(p: Vec2) -> [f64; 2] {
    [p.x, p.y]
}

/// White balance of a black body at `kelvin` for a camera balanced at 6500 K: Planck's law
/// at one wavelength per channel (B 465, G 545, R 605 nm), normalised to green.
pub fn white_balance(kelvin: f64) -> [f64; 3] {
    let planck = |lambda_nm: f64, t: f64| {
        let l = lambda_nm * 1e-9;
        1.0 / (l.powi(5) * ((0.014_388 / (l * t)).exp() - 1.0))
    };
    let ratio = |nm: f64| planck(nm, kelvin) / planck(nm, 6500.0);
    let g = ratio(545.0);
    [ratio(465.0) / g, 1.0, ratio(605.0) / g]
}

/// A random luminance texture: blotches at two scales, streaks along x, texel speckle.
fn texture(
    rng: &mut core::RNG,
    rows: i32,
    cols: i32,
    blotch: f64,
    grain: f64,
    speckle: f64,
) -> Result<Mat, AltCamError> {
    let mut lum = Mat::new_rows_cols_with_default(rows, cols, core::CV_32FC1, Scalar::all(0.0))?;
    let mut layer = |lum: &mut Mat, r: i32, c: i32, amp: f64| -> Result<(), AltCamError> {
        if amp <= 0.0 {
            return Ok(());
        }
        let mut small =
            Mat::new_rows_cols_with_default(r.max(2), c.max(2), core::CV_32FC1, Scalar::all(0.0))?;
        rng.fill(
            &mut small,
            core::RNG_UNIFORM,
            &Scalar::all(-amp),
            &Scalar::all(amp),
            false,
        )?;
        let mut big = Mat::default();
        if small.rows() == rows && small.cols() == cols {
            big = small;
        } else {
            imgproc::resize(
                &small,
                &mut big,
                Size::new(cols, rows),
                0.0,
                0.0,
                imgproc::INTER_CUBIC,
            )?;
        }
        let mut sum = Mat::default();
        core::add(lum, &big, &mut sum, &core::no_array(), -1)?;
        *lum = sum;
        Ok(())
    };
    layer(&mut lum, rows / 120, cols / 120, blotch)?;
    layer(&mut lum, rows / 25, cols / 25, 0.5 * blotch)?;
    layer(&mut lum, rows / 2, cols / 90, grain)?;
    layer(&mut lum, rows, cols, speckle)?;
    Ok(lum)
}

/// `base + lum` in every channel, as 8-bit BGR.
fn colourise(lum: &Mat, base: [u8; 3]) -> Result<Mat, AltCamError> {
    let mut lum3 = Mat::default();
    imgproc::cvt_color(lum, &mut lum3, imgproc::COLOR_GRAY2BGR, 0)?;
    let mut out = Mat::default();
    core::add(
        &lum3,
        &bgr(base),
        &mut out,
        &core::no_array(),
        core::CV_8UC3,
    )?;
    Ok(out)
}

/// The renderer of one scene on one track.
pub struct AltCam {
    cfg: SceneConfig,
    camera: PerspectiveCamera,
    trajectory: Trajectory,
    car: CarShape,
    block: CarShape,
    still: Option<Pose>,
    background: Mat,
    markers_background: Mat,
    gain: Mat,
    markers: Vec<Marker>,
    distractors: Vec<Distractor>,
    light_dir: [f64; 2],
    seed: u64,
}

impl std::fmt::Debug for AltCam {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AltCam")
            .field("camera", &self.camera)
            .field("markers", &self.markers.len())
            .field("distractors", &self.distractors)
            .finish_non_exhaustive()
    }
}

/// Places the camera of a scene over a track.
pub fn place_camera(cfg: &SceneConfig, track: &Track) -> PerspectiveCamera {
    let c = &cfg.camera;
    let (yaw, tilt, roll) = (
        c.yaw_deg.to_radians(),
        c.tilt_deg.to_radians(),
        c.roll_deg.to_radians(),
    );
    let (w, h) = (c.width, c.height);
    let principal = c.principal.unwrap_or([
        0.5 * (w as f64 - 1.0) + c.principal_offset_px[0],
        0.5 * (h as f64 - 1.0) + c.principal_offset_px[1],
    ]);
    // The track's borders, pushed out by the margin.
    let mut pts = Vec::new();
    for smp in track.samples(0.02) {
        pts.push(v2(
            smp.position + (smp.width_right + c.margin_m) * smp.normal
        ));
        pts.push(v2(smp.position - (smp.width_left + c.margin_m) * smp.normal));
    }
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in &pts {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let centre = c.position_m.unwrap_or_else(|| {
        let mid = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])];
        let axis = PerspectiveCamera::axis_direction(yaw, tilt);
        // Back along the axis's horizontal part so that it meets the table at `mid`.
        let t = c.height_m / -axis[2];
        [mid[0] - t * axis[0], mid[1] - t * axis[1], c.height_m]
    });
    let focal = c.focal_px.unwrap_or_else(|| {
        let probe = PerspectiveCamera::new(w, h, 1.0, [0.0, 0.0], 0.0, centre, yaw, tilt, roll);
        let mut f = f64::INFINITY;
        for p in &pts {
            if let Some(q) = probe.ideal([p[0], p[1], 0.0]) {
                let room_x = if q[0] >= 0.0 {
                    w as f64 - 1.0 - principal[0]
                } else {
                    principal[0]
                };
                let room_y = if q[1] >= 0.0 {
                    h as f64 - 1.0 - principal[1]
                } else {
                    principal[1]
                };
                if q[0].abs() > 1e-9 {
                    f = f.min(room_x / q[0].abs());
                }
                if q[1].abs() > 1e-9 {
                    f = f.min(room_y / q[1].abs());
                }
            }
        }
        if f.is_finite() { f } else { 1000.0 }
    });
    PerspectiveCamera::new(
        w,
        h,
        focal,
        principal,
        c.distortion_lambda,
        centre,
        yaw,
        tilt,
        roll,
    )
}

/// Distance of a point from the asphalt (negative on it) and the arc length of the nearest
/// track point.
fn off_track(track: &Track, p: [f64; 2]) -> (f64, f64) {
    let pr = track.project_global(Vec2::new(p[0], p[1]));
    let (wr, wl) = (track.width_right(pr.s), track.width_left(pr.s));
    let d = if pr.offset >= 0.0 {
        pr.offset - wr
    } else {
        -pr.offset - wl
    };
    (d, pr.s)
}

impl AltCam {
    /// Builds the scene: camera, trajectory, distractors, markers, the static images and the
    /// lighting.
    pub fn new(cfg: &SceneConfig, track: &Track) -> Result<Self, AltCamError> {
        cfg.validate()?;
        let camera = place_camera(cfg, track);
        let trajectory = Trajectory::new(track, &cfg.car);
        let (w, h) = (camera.width() as i32, camera.height() as i32);
        let wf = w as f64;
        let hf = h as f64;
        let in_view = |p: [f64; 2], z: f64, border: f64| {
            camera.project([p[0], p[1], z]).is_some_and(|px| {
                px[0] >= border
                    && px[1] >= border
                    && px[0] <= wf - 1.0 - border
                    && px[1] <= hf - 1.0 - border
            })
        };

        // The table the camera sees.
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        let steps = 32;
        for k in 0..=steps {
            let a = k as f64 / steps as f64;
            for px in [
                [a * (wf - 1.0), 0.0],
                [a * (wf - 1.0), hf - 1.0],
                [0.0, a * (hf - 1.0)],
                [wf - 1.0, a * (hf - 1.0)],
            ] {
                let p = camera
                    .unproject(px, 0.0)
                    .ok_or_else(|| AltCamError::Scene {
                        key: "camera".into(),
                        message: "the image's border does not see the table (tilt too large)"
                            .into(),
                    })?;
                for i in 0..2 {
                    lo[i] = lo[i].min(p[i]);
                    hi[i] = hi[i].max(p[i]);
                }
            }
        }
        let m = cfg.table.mm_per_texel * 1e-3;
        let pad = 0.05;
        let raster = Raster {
            x0: lo[0] - pad,
            y0: lo[1] - pad,
            m,
            cols: ((hi[0] - lo[0] + 2.0 * pad) / m).ceil() as i32 + 1,
            rows: ((hi[1] - lo[1] + 2.0 * pad) / m).ceil() as i32 + 1,
        };
        if (raster.cols as i64) * (raster.rows as i64) > 60_000_000 {
            return Err(AltCamError::Scene {
                key: "table.mm_per_texel".into(),
                message: format!(
                    "the table's texture map would be {} x {} texels; use coarser texels",
                    raster.cols, raster.rows
                ),
            });
        }

        // Distractors.
        let paint = cfg.car.colour_bgr;
        let len = track.length();
        let dcfg = &cfg.distractors;
        let mut rng = SplitMix64::new(cfg.seed, 1);
        let mut distractors = Vec::new();
        let mut side = 1.0;
        for _ in 0..dcfg.table_discs {
            let r = dcfg.disc_radius_m;
            for _ in 0..200 {
                let s = rng.range(0.0, len);
                let gap = rng.range(0.04, 0.20);
                let smp = track.sample(s);
                let c = if side > 0.0 {
                    smp.position + (smp.width_right + gap + r) * smp.normal
                } else {
                    smp.position - (smp.width_left + gap + r) * smp.normal
                };
                let c = v2(c);
                let clear = distractors
                    .iter()
                    .all(|d: &Distractor| (d.centre[0] - c[0]).hypot(d.centre[1] - c[1]) > 0.15);
                if off_track(track, c).0 >= r + 0.03 && in_view(c, 0.0, 30.0) && clear {
                    distractors.push(Distractor {
                        kind: DistractorKind::TableDisc,
                        centre: c,
                        size: [2.0 * r, 2.0 * r],
                        angle: 0.0,
                    });
                    break;
                }
            }
            side = -side;
        }
        let outer = match track.direction() {
            Direction::CounterClockwise => 1.0,
            Direction::Clockwise => -1.0,
        };
        let margin_s = dcfg.margin_s_m.unwrap_or(cfg.car.start_s_m + 0.4 * len);
        let outside = |s: f64, d: f64| {
            let smp = track.sample(s);
            let border = if outer > 0.0 {
                smp.width_right
            } else {
                smp.width_left
            };
            (smp, v2(smp.position + outer * (border + d) * smp.normal))
        };
        if dcfg.margin_strip {
            let (smp, c) = outside(margin_s, 0.0425);
            distractors.push(Distractor {
                kind: DistractorKind::MarginStrip,
                centre: c,
                size: [0.10, 0.025],
                angle: smp.tangent.y.atan2(smp.tangent.x),
            });
        }
        if dcfg.margin_disc {
            let (_, c) = outside(margin_s + 0.6, 0.045);
            distractors.push(Distractor {
                kind: DistractorKind::MarginDisc,
                centre: c,
                size: [0.05, 0.05],
                angle: 0.0,
            });
        }
        let still = dcfg.still_object.then(|| {
            let s = cfg.car.start_s_m + dcfg.still_object_ds_m;
            let smp = track.sample(s);
            let p = smp.position + dcfg.still_object_offset_m * smp.normal;
            Pose {
                x: p.x,
                y: p.y,
                yaw: smp.tangent.y.atan2(smp.tangent.x),
                speed: 0.0,
                curvature: 0.0,
                slip: 0.0,
            }
        });
        if let Some(p) = &still {
            distractors.push(Distractor {
                kind: DistractorKind::StillObject,
                centre: [p.x, p.y],
                size: [cfg.car.length_m, cfg.car.width_m],
                angle: p.yaw,
            });
        }

        // The shadow band: a line through a point, and the distance from it.
        let l = &cfg.lighting;
        let band_point = l
            .shadow_point_m
            .unwrap_or_else(|| v2(track.position(cfg.car.start_s_m + 0.3 * len)));
        let band_normal = {
            let a = l.shadow_angle_deg.to_radians();
            [-a.sin(), a.cos()]
        };
        let band_distance = |p: [f64; 2]| {
            ((p[0] - band_point[0]) * band_normal[0] + (p[1] - band_point[1]) * band_normal[1])
                .abs()
        };

        // Markers on a grid, off the asphalt, away from the distractors and from the shadow
        // band's soft edges (a disc half in the shade is no disc to a threshold).
        let mc = &cfg.markers;
        let mut markers = Vec::new();
        let sp = mc.spacing_m;
        let mut rng_hint = SplitMix64::new(cfg.seed, 2);
        let (gx0, gy0) = ((lo[0] / sp).ceil() * sp, (lo[1] / sp).ceil() * sp);
        let (nx, ny) = (
            ((hi[0] - gx0) / sp).floor() as i64,
            ((hi[1] - gy0) / sp).floor() as i64,
        );
        for j in 0..=ny {
            for i in 0..=nx {
                let p = [gx0 + i as f64 * sp, gy0 + j as f64 * sp];
                if !in_view(p, 0.0, mc.image_border_px) {
                    continue;
                }
                if off_track(track, p).0 < mc.clearance_m + mc.radius_m {
                    continue;
                }
                let near = distractors.iter().any(|d| {
                    (d.centre[0] - p[0]).hypot(d.centre[1] - p[1])
                        < mc.clearance_m + mc.radius_m + 0.5 * d.size[0].max(d.size[1])
                });
                let edge = 0.5 * l.shadow_width_m;
                let d = band_distance(p);
                if near
                    || (l.shadow
                        && d > edge - mc.radius_m - 0.03
                        && d < edge + l.shadow_softness_m + mc.radius_m + 0.03)
                {
                    continue;
                }
                let pixel = camera.project([p[0], p[1], 0.0]).unwrap_or([f64::NAN; 2]);
                let a = rng_hint.range(0.0, std::f64::consts::TAU);
                let e = mc.hint_error_px * rng_hint.range(0.4, 1.0);
                markers.push(Marker {
                    track: p,
                    pixel,
                    hint: [pixel[0] + e * a.cos(), pixel[1] + e * a.sin()],
                });
            }
        }

        // The table's texture map.
        let mut cv_rng = core::RNG::new(SplitMix64::new(cfg.seed, 3).seed_u64())?;
        let t = &cfg.table;
        let lum = texture(
            &mut cv_rng,
            raster.rows,
            raster.cols,
            t.blotch_amplitude,
            t.grain_amplitude,
            t.speckle_amplitude,
        )?;
        let mut tex = colourise(&lum, t.colour_bgr)?;
        drop(lum);
        let ts = &cfg.track_style;
        let samples = track.samples(0.01);
        let n = samples.len();
        let mut mask = Mat::new_rows_cols_with_default(
            raster.rows,
            raster.cols,
            core::CV_8UC1,
            Scalar::all(0.0),
        )?;
        for i in 0..n {
            let (a, b) = (&samples[i], &samples[(i + 1) % n]);
            let quad: Vector<Point> = [
                a.border_right(),
                b.border_right(),
                b.border_left(),
                a.border_left(),
            ]
            .iter()
            .map(|p| raster.pt(v2(*p)))
            .collect();
            imgproc::fill_convex_poly(
                &mut mask,
                &quad,
                Scalar::all(255.0),
                imgproc::LINE_8,
                SHIFT,
            )?;
        }
        let asphalt_lum = texture(
            &mut cv_rng,
            raster.rows,
            raster.cols,
            0.4 * ts.asphalt_speckle,
            0.0,
            ts.asphalt_speckle,
        )?;
        let asphalt = colourise(&asphalt_lum, ts.asphalt_bgr)?;
        drop(asphalt_lum);
        asphalt.copy_to_masked(&mut tex, &mask)?;
        drop(asphalt);
        drop(mask);
        let lw = ts.line_width_m;
        let thick = ((lw / m).round() as i32).max(1);
        for sign in [1.0, -1.0] {
            let line: Vector<Point> = samples
                .iter()
                .map(|smp| {
                    let d = if sign > 0.0 {
                        smp.width_right
                    } else {
                        -smp.width_left
                    };
                    raster.pt(v2(smp.position + (d - sign * 0.5 * lw) * smp.normal))
                })
                .collect();
            let lines: Vector<Vector<Point>> = std::iter::once(line).collect();
            imgproc::polylines(
                &mut tex,
                &lines,
                true,
                bgr(ts.line_bgr),
                thick,
                imgproc::LINE_AA,
                SHIFT,
            )?;
        }
        if ts.start_line {
            let smp = track.sample(0.0);
            let half = 0.0075 * smp.tangent;
            let quad: Vector<Point> = [
                smp.border_right() - half,
                smp.border_right() + half,
                smp.border_left() + half,
                smp.border_left() - half,
            ]
            .iter()
            .map(|p| raster.pt(v2(*p)))
            .collect();
            imgproc::fill_convex_poly(&mut tex, &quad, bgr(ts.line_bgr), imgproc::LINE_AA, SHIFT)?;
        }
        for d in &distractors {
            match d.kind {
                DistractorKind::TableDisc | DistractorKind::MarginDisc => {
                    imgproc::circle(
                        &mut tex,
                        raster.pt(d.centre),
                        (0.5 * d.size[0] / m * ONE).round() as i32,
                        bgr(paint),
                        -1,
                        imgproc::LINE_AA,
                        SHIFT,
                    )?;
                }
                DistractorKind::MarginStrip => {
                    let (s, c) = d.angle.sin_cos();
                    let (hl, hw) = (0.5 * d.size[0], 0.5 * d.size[1]);
                    let quad: Vector<Point> = [(hl, -hw), (hl, hw), (-hl, hw), (-hl, -hw)]
                        .iter()
                        .map(|&(a, b)| {
                            raster.pt([d.centre[0] + c * a - s * b, d.centre[1] + s * a + c * b])
                        })
                        .collect();
                    imgproc::fill_convex_poly(
                        &mut tex,
                        &quad,
                        bgr(paint),
                        imgproc::LINE_AA,
                        SHIFT,
                    )?;
                }
                DistractorKind::StillObject => {}
            }
        }
        let mut tex_markers = tex.try_clone()?;
        for mk in &markers {
            imgproc::circle(
                &mut tex_markers,
                raster.pt(mk.track),
                (mc.radius_m / m * ONE).round() as i32,
                bgr(mc.colour_bgr),
                -1,
                imgproc::LINE_AA,
                SHIFT,
            )?;
        }

        // Rays: texel coordinates and lighting of every pixel.
        let mut map_x = Mat::new_rows_cols_with_default(h, w, core::CV_32FC1, Scalar::all(0.0))?;
        let mut map_y = Mat::new_rows_cols_with_default(h, w, core::CV_32FC1, Scalar::all(0.0))?;
        let mut gain = Mat::new_rows_cols_with_default(h, w, core::CV_32FC3, Scalar::all(0.0))?;
        let corners = [
            [0.0, 0.0],
            [wf - 1.0, 0.0],
            [0.0, hf - 1.0],
            [wf - 1.0, hf - 1.0],
        ];
        let c4_corner = corners
            .iter()
            .map(|&p| camera.cos_off_axis(p).powi(4))
            .fold(1.0, f64::min);
        let light_dir = {
            let a = l.gradient_direction_deg.to_radians();
            [a.cos(), a.sin()]
        };
        let mid = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])];
        let half_extent = [
            [lo[0], lo[1]],
            [hi[0], lo[1]],
            [lo[0], hi[1]],
            [hi[0], hi[1]],
        ]
        .iter()
        .map(|p| ((p[0] - mid[0]) * light_dir[0] + (p[1] - mid[1]) * light_dir[1]).abs())
        .fold(1e-9, f64::max);
        let wb = white_balance(l.colour_temperature_k);
        {
            let mx = map_x.data_typed_mut::<f32>()?;
            let my = map_y.data_typed_mut::<f32>()?;
            let g = gain.data_typed_mut::<Vec3f>()?;
            for v in 0..h {
                for u in 0..w {
                    let idx = (v * w + u) as usize;
                    let px = [u as f64, v as f64];
                    let Some(p) = camera.unproject(px, 0.0) else {
                        mx[idx] = -1.0;
                        my[idx] = -1.0;
                        continue;
                    };
                    let tx = raster.texel(p);
                    mx[idx] = tx[0] as f32;
                    my[idx] = tx[1] as f32;
                    let c4 = camera.cos_off_axis(px).powi(4);
                    let vign = if c4_corner < 1.0 {
                        1.0 - l.vignetting * (1.0 - c4) / (1.0 - c4_corner)
                    } else {
                        1.0
                    };
                    let along = ((p[0] - mid[0]) * light_dir[0] + (p[1] - mid[1]) * light_dir[1])
                        / half_extent;
                    let grad = (1.0 + l.gradient * along.clamp(-1.0, 1.0)) / (1.0 + l.gradient);
                    let shade = if l.shadow {
                        let d = band_distance(p);
                        let core_half = 0.5 * l.shadow_width_m;
                        let f = if d <= core_half {
                            1.0
                        } else if d < core_half + l.shadow_softness_m {
                            0.5 * (1.0
                                + (std::f64::consts::PI * (d - core_half) / l.shadow_softness_m)
                                    .cos())
                        } else {
                            0.0
                        };
                        1.0 - l.shadow_strength * f
                    } else {
                        1.0
                    };
                    let k = l.exposure_gain * vign * grad * shade;
                    g[idx] =
                        Vec3f::from([(k * wb[0]) as f32, (k * wb[1]) as f32, (k * wb[2]) as f32]);
                }
            }
        }
        // Each pixel sees about mpp metres of table: low-pass the texture to that first.
        let mpp = camera.centre()[2] / camera.focal_px();
        let sigma = 0.45 * mpp / m;
        let warp = |tex: &Mat| -> Result<Mat, AltCamError> {
            let mut soft = Mat::default();
            if sigma > 0.3 {
                imgproc::gaussian_blur(
                    tex,
                    &mut soft,
                    Size::new(0, 0),
                    sigma,
                    sigma,
                    core::BORDER_REFLECT,
                )?;
            } else {
                soft = tex.try_clone()?;
            }
            let mut out = Mat::default();
            imgproc::remap(
                &soft,
                &mut out,
                &map_x,
                &map_y,
                imgproc::INTER_LINEAR,
                core::BORDER_CONSTANT,
                Scalar::all(0.0),
            )?;
            Ok(out)
        };
        let mut background = warp(&tex)?;
        drop(tex);
        let mut markers_background = warp(&tex_markers)?;
        drop(tex_markers);

        let mut cam = Self {
            cfg: cfg.clone(),
            camera,
            trajectory,
            car: CarShape::race_car(&cfg.car),
            block: CarShape::plain_block(&cfg.car),
            still,
            background: Mat::default(),
            markers_background: Mat::default(),
            gain,
            markers,
            distractors,
            light_dir,
            seed: cfg.seed,
        };
        if let Some(p) = cam.still {
            for img in [&mut background, &mut markers_background] {
                if cam.cfg.lighting.car_shadow {
                    cam.contact_shadow(img, [0.0, 0.0], &cam.block, &p)?;
                }
                cam.draw_shape(img, [0.0, 0.0], &cam.block, &p)?;
            }
        }
        cam.background = background;
        cam.markers_background = markers_background;
        Ok(cam)
    }

    /// The scene.
    pub fn config(&self) -> &SceneConfig {
        &self.cfg
    }

    /// The camera.
    pub fn camera(&self) -> &PerspectiveCamera {
        &self.camera
    }

    /// The scripted drive.
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// The car's shape.
    pub fn car_shape(&self) -> &CarShape {
        &self.car
    }

    /// The calibration markers.
    pub fn markers(&self) -> &[Marker] {
        &self.markers
    }

    /// The objects of the car's colour.
    pub fn distractors(&self) -> &[Distractor] {
        &self.distractors
    }

    /// Frames of the scene's `laps` at its frame rate.
    pub fn default_frame_count(&self) -> usize {
        (self.cfg.laps * self.trajectory.lap_time() * self.cfg.fps).ceil() as usize
    }

    /// Time of frame `k` (the middle of its exposure), seconds.
    pub fn frame_time(&self, k: usize) -> f64 {
        k as f64 / self.cfg.fps
    }

    /// The car's true pose in frame `k`.
    pub fn truth(&self, k: usize) -> Pose {
        self.trajectory.pose(self.frame_time(k))
    }

    fn body_to_world(pose: &Pose, p: [f64; 2], z: f64) -> [f64; 3] {
        let (s, c) = pose.yaw.sin_cos();
        [
            pose.x + c * p[0] - s * p[1],
            pose.y + s * p[0] + c * p[1],
            z,
        ]
    }

    /// Pixel of a body point at height z.
    pub fn body_pixel(&self, pose: &Pose, p: [f64; 2], z: f64) -> Option<[f64; 2]> {
        self.camera.project(Self::body_to_world(pose, p, z))
    }

    fn poly(&self, pose: &Pose, pts: &[[f64; 2]], z: f64, off: [f64; 2]) -> Option<Vector<Point>> {
        let mut out = Vector::with_capacity(pts.len());
        for &p in pts {
            let px = self.body_pixel(pose, p, z)?;
            out.push(Point::new(
                ((px[0] - off[0]) * ONE).round() as i32,
                ((px[1] - off[1]) * ONE).round() as i32,
            ));
        }
        Some(out)
    }

    fn fill(img: &mut Mat, poly: Vector<Point>, colour: Scalar) -> Result<(), AltCamError> {
        let polys: Vector<Vector<Point>> = std::iter::once(poly).collect();
        imgproc::fill_poly(
            img,
            &polys,
            colour,
            imgproc::LINE_AA,
            SHIFT,
            Point::new(0, 0),
        )?;
        Ok(())
    }

    /// The vertical faces of a prism that face the camera, then its top.
    #[allow(clippy::too_many_arguments)]
    fn prism(
        &self,
        img: &mut Mat,
        off: [f64; 2],
        pose: &Pose,
        outline: &[[f64; 2]],
        z0: f64,
        z1: f64,
        side: [u8; 3],
        top: Option<[u8; 3]>,
    ) -> Result<(), AltCamError> {
        let cam = self.camera.centre();
        let n = outline.len();
        for i in 0..n {
            let (a, b) = (outline[i], outline[(i + 1) % n]);
            let wa = Self::body_to_world(pose, a, 0.0);
            let wb = Self::body_to_world(pose, b, 0.0);
            let normal = [wb[1] - wa[1], -(wb[0] - wa[0])];
            let mid = [0.5 * (wa[0] + wb[0]), 0.5 * (wa[1] + wb[1])];
            if normal[0] * (cam[0] - mid[0]) + normal[1] * (cam[1] - mid[1]) <= 0.0 {
                continue;
            }
            let nl = normal[0].hypot(normal[1]).max(1e-12);
            let lit = (normal[0] * self.light_dir[0] + normal[1] * self.light_dir[1]) / nl;
            let k = 0.6 + 0.25 * lit;
            let mut quad = Vector::with_capacity(4);
            for (p, z) in [(a, z0), (b, z0), (b, z1), (a, z1)] {
                let Some(px) = self.body_pixel(pose, p, z) else {
                    return Ok(());
                };
                quad.push(Point::new(
                    ((px[0] - off[0]) * ONE).round() as i32,
                    ((px[1] - off[1]) * ONE).round() as i32,
                ));
            }
            Self::fill(img, quad, shaded(side, k))?;
        }
        if let Some(top) = top
            && let Some(p) = self.poly(pose, outline, z1, off)
        {
            Self::fill(img, p, bgr(top))?;
        }
        Ok(())
    }

    /// Draws a shape at a pose into `img`, whose pixel (0, 0) is the camera's pixel `off`.
    fn draw_shape(
        &self,
        img: &mut Mat,
        off: [f64; 2],
        shape: &CarShape,
        pose: &Pose,
    ) -> Result<(), AltCamError> {
        self.prism(
            img,
            off,
            pose,
            &shape.outline,
            shape.floor,
            shape.roof,
            shape.paint_bgr,
            None,
        )?;
        const TYRE: [u8; 3] = [26, 26, 28];
        for wheel in &shape.wheels {
            self.prism(
                img,
                off,
                pose,
                &wheel.corners(),
                0.0,
                wheel.height,
                [40, 40, 42],
                Some(TYRE),
            )?;
        }
        if let Some(p) = self.poly(pose, &shape.outline, shape.roof, off) {
            Self::fill(img, p, bgr(shape.paint_bgr))?;
        }
        for d in &shape.decals {
            if let Some(p) = self.poly(pose, &d.corners, shape.roof, off) {
                Self::fill(img, p, bgr(d.colour_bgr))?;
            }
        }
        Ok(())
    }

    /// Darkens the ground under a shape (a blurred, slightly grown footprint); `img`'s pixel
    /// (0, 0) is the camera's pixel `off`.
    fn contact_shadow(
        &self,
        img: &mut Mat,
        off: [f64; 2],
        shape: &CarShape,
        pose: &Pose,
    ) -> Result<(), AltCamError> {
        let grown: Vec<[f64; 2]> = shape
            .outline
            .iter()
            .map(|p| [1.1 * p[0], 1.15 * p[1]])
            .collect();
        let Some(poly) = self.poly(pose, &grown, 0.0, off) else {
            return Ok(());
        };
        let mut mask = Mat::new_rows_cols_with_default(
            img.rows(),
            img.cols(),
            core::CV_32FC1,
            Scalar::all(0.0),
        )?;
        Self::fill(&mut mask, poly, Scalar::all(1.0))?;
        let mut soft = Mat::default();
        imgproc::gaussian_blur(
            &mask,
            &mut soft,
            Size::new(0, 0),
            2.5,
            2.5,
            core::BORDER_CONSTANT,
        )?;
        let mut factor = Mat::default();
        soft.convert_to(&mut factor, core::CV_32FC1, -0.45, 1.0)?;
        let mut factor3 = Mat::default();
        imgproc::cvt_color(&factor, &mut factor3, imgproc::COLOR_GRAY2BGR, 0)?;
        let mut f = Mat::default();
        img.convert_to(&mut f, core::CV_32FC3, 1.0, 0.0)?;
        let mut out = Mat::default();
        core::multiply(&f, &factor3, &mut out, 1.0, core::CV_8UC3)?;
        *img = out;
        Ok(())
    }

    /// The car's sub-frame poses over frame k's exposure.
    fn exposure_poses(&self, t: f64) -> Vec<Pose> {
        let l = &self.cfg.lighting;
        let n = l.subframes.max(1);
        (0..n)
            .map(|j| {
                let dt = l.exposure_s * ((j as f64 + 0.5) / n as f64 - 0.5);
                self.trajectory.pose(t + dt)
            })
            .collect()
    }

    /// The image rectangle the car can cover over these poses (with room for its shadow).
    fn car_rect(&self, poses: &[Pose]) -> Option<Rect> {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        let (hl, hw) = (
            0.5 * self.cfg.car.length_m + 0.01,
            0.5 * self.cfg.car.width_m + 0.01,
        );
        for pose in poses {
            for p in [[hl, hw], [hl, -hw], [-hl, hw], [-hl, -hw]] {
                for z in [0.0, self.car.roof] {
                    let px = self.body_pixel(pose, p, z)?;
                    for k in 0..2 {
                        lo[k] = lo[k].min(px[k]);
                        hi[k] = hi[k].max(px[k]);
                    }
                }
            }
        }
        let pad = 10.0;
        let (w, h) = (self.camera.width() as i32, self.camera.height() as i32);
        let x0 = ((lo[0] - pad).floor() as i32).clamp(0, w);
        let y0 = ((lo[1] - pad).floor() as i32).clamp(0, h);
        let x1 = ((hi[0] + pad).ceil() as i32).clamp(0, w);
        let y1 = ((hi[1] + pad).ceil() as i32).clamp(0, h);
        (x1 - x0 >= 2 && y1 - y0 >= 2).then(|| Rect::new(x0, y0, x1 - x0, y1 - y0))
    }

    /// The scene's light before lighting and sensor: background plus the moving car averaged
    /// over the exposure.
    pub fn radiance(&self, k: usize) -> Result<Mat, AltCamError> {
        let t = self.frame_time(k);
        let mut img = self.background.try_clone()?;
        let poses = self.exposure_poses(t);
        let Some(rect) = self.car_rect(&poses) else {
            return Ok(img);
        };
        let mut ground = Mat::roi(&img, rect)?.try_clone()?;
        let off = [rect.x as f64, rect.y as f64];
        if self.cfg.lighting.car_shadow {
            let mid = self.trajectory.pose(t);
            self.contact_shadow(&mut ground, off, &self.car, &mid)?;
        }
        let mut acc = Mat::new_rows_cols_with_default(
            rect.height,
            rect.width,
            core::CV_32FC3,
            Scalar::all(0.0),
        )?;
        for pose in &poses {
            let mut sub = ground.try_clone()?;
            self.draw_shape(&mut sub, off, &self.car, pose)?;
            imgproc::accumulate(&sub, &mut acc, &core::no_array())?;
        }
        let mut avg = Mat::default();
        acc.convert_to(&mut avg, core::CV_8UC3, 1.0 / poses.len() as f64, 0.0)?;
        let mut dst = Mat::roi_mut(&mut img, rect)?;
        avg.copy_to(&mut dst)?;
        Ok(img)
    }

    /// Light, optics, sensor noise: the 8-bit picture before compression. `stream` seeds the
    /// noise (one per frame).
    pub fn expose(&self, radiance: &Mat, stream: u64) -> Result<Mat, AltCamError> {
        let l = &self.cfg.lighting;
        let mut f = Mat::default();
        radiance.convert_to(&mut f, core::CV_32FC3, 1.0, 0.0)?;
        let mut lit = Mat::default();
        core::multiply(&f, &self.gain, &mut lit, 1.0, -1)?;
        let sigma = self.cfg.camera.optics_blur_px;
        let sharp = if sigma > 0.0 {
            let mut b = Mat::default();
            imgproc::gaussian_blur(
                &lit,
                &mut b,
                Size::new(0, 0),
                sigma,
                sigma,
                core::BORDER_REFLECT,
            )?;
            b
        } else {
            lit
        };
        let mut out = Mat::default();
        if l.read_noise > 0.0 || l.shot_noise > 0.0 {
            let mut var = Mat::default();
            sharp.convert_to(
                &mut var,
                core::CV_32FC3,
                l.shot_noise,
                l.read_noise * l.read_noise,
            )?;
            let mut sd = Mat::default();
            core::sqrt(&var, &mut sd)?;
            let mut noise = Mat::new_rows_cols_with_default(
                sharp.rows(),
                sharp.cols(),
                core::CV_32FC3,
                Scalar::all(0.0),
            )?;
            let mut rng = core::RNG::new(SplitMix64::new(self.seed, 1000 + stream).seed_u64())?;
            rng.fill(
                &mut noise,
                core::RNG_NORMAL,
                &Scalar::all(0.0),
                &Scalar::all(1.0),
                false,
            )?;
            let mut scaled = Mat::default();
            core::multiply(&noise, &sd, &mut scaled, 1.0, -1)?;
            core::add(&sharp, &scaled, &mut out, &core::no_array(), core::CV_8UC3)?;
        } else {
            sharp.convert_to(&mut out, core::CV_8UC3, 1.0, 0.0)?;
        }
        Ok(out)
    }

    /// Frame `k`: the car at its pose, lit, blurred, noisy, JPEG-compressed.
    pub fn render_frame(&self, k: usize) -> Result<Frame, AltCamError> {
        let radiance = self.radiance(k)?;
        let raw = self.expose(&radiance, k as u64)?;
        let mut buf = Vector::<u8>::new();
        let params: Vector<i32> = [imgcodecs::IMWRITE_JPEG_QUALITY, self.cfg.jpeg_quality]
            .into_iter()
            .collect();
        imgcodecs::imencode(".jpg", &raw, &mut buf, &params)?;
        let image = imgcodecs::imdecode(&buf, imgcodecs::IMREAD_COLOR)?;
        Ok(Frame {
            index: k,
            t_s: self.frame_time(k),
            pose: self.truth(k),
            jpeg: buf.to_vec(),
            image,
        })
    }

    /// The calibration picture: the table with the markers (and the distractors and still
    /// object, not the car), lit and noisy, not compressed.
    pub fn render_markers(&self) -> Result<Mat, AltCamError> {
        self.expose(&self.markers_background, u64::MAX / 2)
    }

    /// `markers.toml` for `vpu calibrate --markers FILE --image markers.png`.
    pub fn markers_toml(&self) -> String {
        let mut s = String::new();
        s.push_str(
            "# altcam calibration markers: white discs on the table, `pixel` is a click a few\n",
        );
        s.push_str(&format!(
            "# pixels off the disc's centre (at most {:.1} px); markers.png is the image.\n",
            self.cfg.markers.hint_error_px
        ));
        if self.cfg.markers.lens_in_file {
            let c = self.camera.centre();
            let p = self.camera.principal();
            s.push_str(&format!("focal_px = {:.2}\n", self.camera.focal_px()));
            s.push_str(&format!("principal = [{:.2}, {:.2}]\n", p[0], p[1]));
            s.push_str(&format!(
                "camera_position_m = [{:.4}, {:.4}, {:.4}]\n",
                c[0], c[1], c[2]
            ));
        }
        for m in &self.markers {
            s.push_str(&format!(
                "\n[[markers]]\ntrack = [{:.4}, {:.4}]\npixel = [{:.1}, {:.1}]\n",
                m.track[0], m.track[1], m.hint[0], m.hint[1]
            ));
        }
        s
    }

    /// A mask of the car's visible paint on its top face in frame `k` (windows and stripes
    /// left out, one pixel eroded).
    pub fn paint_mask(&self, k: usize) -> Result<Mat, AltCamError> {
        let (w, h) = (self.camera.width() as i32, self.camera.height() as i32);
        let pose = self.truth(k);
        let mut mask = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0))?;
        if let Some(p) = self.poly(&pose, &self.car.outline, self.car.roof, [0.0, 0.0]) {
            Self::fill(&mut mask, p, Scalar::all(255.0))?;
        }
        for d in &self.car.decals {
            if let Some(p) = self.poly(&pose, &d.corners, self.car.roof, [0.0, 0.0]) {
                Self::fill(&mut mask, p, Scalar::all(0.0))?;
            }
        }
        let mut bin = Mat::default();
        imgproc::threshold(&mask, &mut bin, 200.0, 255.0, imgproc::THRESH_BINARY)?;
        let kernel = imgproc::get_structuring_element(
            imgproc::MORPH_RECT,
            Size::new(3, 3),
            Point::new(-1, -1),
        )?;
        let mut out = Mat::default();
        imgproc::erode(
            &bin,
            &mut out,
            &kernel,
            Point::new(-1, -1),
            1,
            core::BORDER_CONSTANT,
            imgproc::morphology_default_border_value()?,
        )?;
        Ok(out)
    }

    /// The car's apparent size in frame `k`: length and width of its top face, pixels.
    pub fn apparent_size_px(&self, k: usize) -> Option<[f64; 2]> {
        let pose = self.truth(k);
        let (hl, hw) = (0.5 * self.cfg.car.length_m, 0.5 * self.cfg.car.width_m);
        let z = self.car.roof;
        let f = self.body_pixel(&pose, [hl, 0.0], z)?;
        let r = self.body_pixel(&pose, [-hl, 0.0], z)?;
        let a = self.body_pixel(&pose, [0.0, hw], z)?;
        let b = self.body_pixel(&pose, [0.0, -hw], z)?;
        Some([
            (f[0] - r[0]).hypot(f[1] - r[1]),
            (a[0] - b[0]).hypot(a[1] - b[1]),
        ])
    }
}

/// H, S, V values (OpenCV scale) of `image` under `mask`.
pub fn hsv_under_mask(image: &Mat, mask: &Mat) -> Result<Vec<[u8; 3]>, AltCamError> {
    let mut hsv = Mat::default();
    imgproc::cvt_color(image, &mut hsv, imgproc::COLOR_BGR2HSV, 0)?;
    let mut out = Vec::new();
    for r in 0..hsv.rows() {
        for c in 0..hsv.cols() {
            if *mask.at_2d::<u8>(r, c)? > 0 {
                let p = hsv.at_2d::<core::Vec3b>(r, c)?;
                out.push([p[0], p[1], p[2]]);
            }
        }
    }
    Ok(out)
}

/// Median and 5/95 % percentiles of HSV samples, per channel.
pub fn colour_stats(samples: &[[u8; 3]]) -> ColourStats {
    let mut st = ColourStats {
        pixels: samples.len(),
        median_hsv: [0; 3],
        p05_hsv: [0; 3],
        p95_hsv: [0; 3],
    };
    if samples.is_empty() {
        return st;
    }
    for ch in 0..3 {
        let mut v: Vec<u8> = samples.iter().map(|s| s[ch]).collect();
        v.sort_unstable();
        let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
        st.median_hsv[ch] = at(0.5);
        st.p05_hsv[ch] = at(0.05);
        st.p95_hsv[ch] = at(0.95);
    }
    st
}

/// A BGR colour in OpenCV's HSV.
pub fn bgr_to_hsv(c: [u8; 3]) -> Result<[u8; 3], AltCamError> {
    let px = Mat::new_rows_cols_with_default(1, 1, core::CV_8UC3, bgr(c))?;
    let mut hsv = Mat::default();
    imgproc::cvt_color(&px, &mut hsv, imgproc::COLOR_BGR2HSV, 0)?;
    let p = hsv.at_2d::<core::Vec3b>(0, 0)?;
    Ok([p[0], p[1], p[2]])
}
