//! Calibration markers in an image: bright discs on a darker ground, each looked for near a
//! hint (a click, or where the marker should be), refined to the blob's area centroid.
//!
//! In each hint's square window the grey image is thresholded by Otsu's method, the outer
//! contours are taken, and of those with a disc's area and a roundness
//! `4 pi area / perimeter^2` of at least 0.6 (a border line or a corner of the track is
//! not round) the one nearest the hint wins. A hint with none is `None`: the caller says
//! which marker was not found.

use opencv::core::{Mat, Point, Rect, Vector};
use opencv::imgproc;
use opencv::prelude::*;

use crate::detect::DetectError;

/// What a marker looks like.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerSpec {
    /// Half side of the search window around a hint, pixels.
    pub search_half_px: i32,
    /// Smallest accepted disc area, px^2.
    pub min_area_px: f64,
    /// Largest accepted disc area, px^2.
    pub max_area_px: f64,
}

/// The refined centre of each hint's marker, pixels (`None`: not found).
pub fn find_markers(
    image: &Mat,
    hints: &[[f64; 2]],
    spec: &MarkerSpec,
) -> Result<Vec<Option<[f64; 2]>>, DetectError> {
    let mut grey = Mat::default();
    if image.channels() == 3 {
        imgproc::cvt_color(image, &mut grey, imgproc::COLOR_BGR2GRAY, 0)?;
    } else {
        grey = image.try_clone()?;
    }
    let (w, h) = (grey.cols(), grey.rows());
    let mut bin = Mat::default();
    let mut contours: Vector<Vector<Point>> = Vector::new();
    let mut out = Vec::with_capacity(hints.len());
    for hint in hints {
        let r = spec.search_half_px.max(0) as f64;
        let inside = |v: f64, n: i32| v.is_finite() && v >= -r && v <= n as f64 + r;
        if !(inside(hint[0], w) && inside(hint[1], h)) {
            out.push(None); // outside the picture (or not a number): nothing to look at
            continue;
        }
        let (cx, cy) = (hint[0].round() as i64, hint[1].round() as i64);
        let r = spec.search_half_px as i64;
        let x0 = (cx - r).clamp(0, w as i64);
        let y0 = (cy - r).clamp(0, h as i64);
        let x1 = (cx + r + 1).clamp(0, w as i64);
        let y1 = (cy + r + 1).clamp(0, h as i64);
        if x1 - x0 < 4 || y1 - y0 < 4 {
            out.push(None);
            continue;
        }
        let rect = Rect::new(x0 as i32, y0 as i32, (x1 - x0) as i32, (y1 - y0) as i32);
        let roi = Mat::roi(&grey, rect)?;
        imgproc::threshold(
            &roi,
            &mut bin,
            0.0,
            255.0,
            imgproc::THRESH_BINARY | imgproc::THRESH_OTSU,
        )?;
        contours.clear();
        imgproc::find_contours(
            &bin,
            &mut contours,
            imgproc::RETR_EXTERNAL,
            imgproc::CHAIN_APPROX_NONE,
            Point::new(rect.x, rect.y),
        )?;
        let mut best: Option<(f64, [f64; 2])> = None;
        for c in contours.iter() {
            let m = imgproc::moments(&c, false)?;
            if m.m00 < spec.min_area_px || m.m00 > spec.max_area_px {
                continue;
            }
            let perimeter = imgproc::arc_length(&c, true)?;
            let round = 4.0 * std::f64::consts::PI * m.m00 / (perimeter * perimeter).max(1e-9);
            if round < 0.6 {
                continue;
            }
            let p = [m.m10 / m.m00, m.m01 / m.m00];
            let d = (p[0] - hint[0]).hypot(p[1] - hint[1]);
            if best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, p));
            }
        }
        out.push(best.map(|(_, p)| p));
    }
    Ok(out)
}

/// The marker grid of the synthetic calibration image: every `spacing` metres over the
/// camera's view of the track plane, at least 4-5 cm from the border, centre and start lines
/// (white like the discs), 10 cm from the distractors and 30 px inside the image.
pub fn synthetic_marker_grid(
    camera: &crate::synthetic::SyntheticCamera,
    track: &racecars_track::Track,
    spacing: f64,
) -> Vec<[f64; 2]> {
    let cam = camera.camera();
    let (w, h) = (cam.width() as f64, cam.height() as f64);
    let corners = [[0.0, 0.0], [w, 0.0], [0.0, h], [w, h]];
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for c in corners {
        if let Some(p) = cam.unproject(c, 0.0) {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
    }
    let mut out = Vec::new();
    if !(lo[0].is_finite() && hi[0].is_finite() && spacing > 0.0) {
        return out;
    }
    let nx = ((hi[0] - lo[0]) / spacing).floor() as i64;
    let ny = ((hi[1] - lo[1]) / spacing).floor() as i64;
    for i in 0..=nx {
        for j in 0..=ny {
            let p = [lo[0] + i as f64 * spacing, lo[1] + j as f64 * spacing];
            let Some(px) = cam.project([p[0], p[1], 0.0]) else {
                continue;
            };
            if px[0] < 30.0 || px[1] < 30.0 || px[0] > w - 30.0 || px[1] > h - 30.0 {
                continue;
            }
            let proj = track.project_global(racecars_track::Vec2::new(p[0], p[1]));
            let (wr, wl) = (track.width_right(proj.s), track.width_left(proj.s));
            // Border lines, the dashed centre line and the start/finish line are white too.
            let near_line = (proj.offset - wr).abs() < 0.05
                || (proj.offset + wl).abs() < 0.05
                || (proj.offset.abs() < 0.04 && proj.offset.abs() < wr.min(wl))
                || (proj.offset.abs() < wr.max(wl) + 0.05
                    && track.delta_s(0.0, proj.s).abs() < 0.08);
            let near_distractor = camera
                .distractor_positions()
                .iter()
                .any(|d| (d[0] - p[0]).hypot(d[1] - p[1]) < 0.12);
            if !near_line && !near_distractor {
                out.push(p);
            }
        }
    }
    out
}

/// What [`calibrate_synthetic`] made and how well it fits.
#[derive(Debug, Clone)]
pub struct SyntheticCalibration {
    /// The calibration (lens and camera position included).
    pub calibration: crate::calibration::Calibration,
    /// Markers placed.
    pub markers: usize,
    /// Markers found in the image.
    pub found: usize,
}

/// Calibrates the synthetic camera as a lab would calibrate its camera: markers laid on the
/// track plane, an image of them, each found near where it should be (`hint_error_px`
/// moves every hint, to show the search does not need exact hints), the homography and
/// `k1` fitted with the lens's principal point and focal length, and the camera position
/// (as measured with a tape) for the parallax correction.
pub fn calibrate_synthetic(
    camera: &crate::synthetic::SyntheticCamera,
    track: &racecars_track::Track,
    hint_error_px: f64,
) -> Result<SyntheticCalibration, DetectError> {
    use crate::calibration::{Calibration, Correspondence, Distortion};
    let cam = camera.camera();
    let markers = synthetic_marker_grid(camera, track, 0.2);
    let mut image = Mat::default();
    camera.render_markers(&markers, &mut image)?;
    let hints: Vec<[f64; 2]> = markers
        .iter()
        .enumerate()
        .map(|(k, m)| {
            let p = cam.project([m[0], m[1], 0.0]).unwrap_or([f64::NAN; 2]);
            // Alternating directions: an error in every direction, not one shift.
            let a = k as f64 * 2.39996;
            [
                p[0] + hint_error_px * a.cos(),
                p[1] + hint_error_px * a.sin(),
            ]
        })
        .collect();
    let r_px = 0.01 / cam.metres_per_pixel();
    let area = std::f64::consts::PI * r_px * r_px;
    let spec = MarkerSpec {
        search_half_px: (3.0 * r_px + hint_error_px).ceil() as i32 + 2,
        min_area_px: 0.3 * area,
        max_area_px: 3.0 * area,
    };
    let found = find_markers(&image, &hints, &spec)?;
    let points: Vec<Correspondence> = markers
        .iter()
        .zip(&found)
        .filter_map(|(m, f)| f.map(|pixel| Correspondence { pixel, track: *m }))
        .collect();
    let n_found = points.len();
    let lens = Distortion::lens(cam.principal(), cam.focal_px());
    let calibration =
        Calibration::estimate(points, Some(lens), Some(cam.position())).map_err(|e| {
            DetectError::Config {
                key: "synthetic calibration".into(),
                message: e.to_string(),
            }
        })?;
    Ok(SyntheticCalibration {
        calibration,
        markers: markers.len(),
        found: n_found,
    })
}
