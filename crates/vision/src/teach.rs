//! Teaching a target (`vpu teach`): its colour range and apparent size measured
//! from frames of the real car, so a user does not have to know HSV or OpenCV's hue scale.
//!
//! 1. **Where the car is**: a box given in pixels, or the moving object: each frame against
//!    the per-pixel median of three frames spread over the clip (first, middle, last; the car
//!    is elsewhere in at least two of them, so the median is the empty table), the pixels
//!    that differ by more than [`MOTION_THRESHOLD`] (|dB| + |dG| + |dR|) inside the track
//!    mask, closed by a 5 x 5 kernel, the largest blob ([`moving_region`]).
//! 2. **Its colour** ([`ColourSample`], [`colour_range`]): the region's saturated pixels (S >=
//!    60 and V >= 40 in OpenCV's HSV: the body, not its dark windows, white number or the grey
//!    asphalt), their dominant hue (the mode of a 180-bin histogram smoothed over +-3 bins,
//!    hue wrapping through 0 for reds), the pixels within 25 hue steps of it; the range is
//!    their 1st to 99th hue percentile widened by 3 steps, S and V from their 2nd percentile
//!    less 15 (at least 30 and 20) up to 255. Then the background decides the saturation's
//!    floor: the pixels of the track mask away from the target (every 4th row and column) in
//!    that hue range; the floor is raised above their 99.5th saturation percentile plus 10
//!    (a beige table's hue sits next to an orange car's), but never above the target's own
//!    25th percentile, so that three quarters of the target's pixels stay in.
//! 3. **Its apparent size**: the caller runs the pipeline itself with the taught colour (so the
//!    size is the one the size filter will measure, blur and compression included, at the
//!    full-frame scan's scale and at full resolution), see `vpu teach`.

use opencv::core::{self, Mat, Point, Rect, Scalar, Vector};
use opencv::imgproc;
use opencv::prelude::*;

use crate::detect::DetectError;

/// Colour difference from the background that counts as motion (sum over B, G, R).
pub const MOTION_THRESHOLD: f64 = 40.0;
/// Smallest moving blob taken, pixels.
pub const MIN_MOVING_PX: f64 = 30.0;

/// The saturated pixels of a region, accumulated over frames: hue, saturation, value.
#[derive(Debug, Clone, Default)]
pub struct ColourSample {
    hsv: Vec<[u8; 3]>,
}

impl ColourSample {
    /// Pixels kept so far.
    pub fn len(&self) -> usize {
        self.hsv.len()
    }

    /// Whether no pixel was kept.
    pub fn is_empty(&self) -> bool {
        self.hsv.is_empty()
    }

    /// Adds every 4th row's and column's pixels of `bgr` where `allowed` is non-zero and
    /// outside `away` (the target's boxes, grown by half their size): the background.
    pub fn add_background(
        &mut self,
        bgr: &Mat,
        allowed: &Mat,
        away: &[Rect],
    ) -> Result<(), DetectError> {
        let mut hsv = Mat::default();
        imgproc::cvt_color(bgr, &mut hsv, imgproc::COLOR_BGR2HSV, 0)?;
        let near = |x: i32, y: i32| {
            away.iter().any(|r| {
                let (gx, gy) = (r.width / 2 + 2, r.height / 2 + 2);
                x >= r.x - gx && x < r.x + r.width + gx && y >= r.y - gy && y < r.y + r.height + gy
            })
        };
        for y in (0..hsv.rows()).step_by(4) {
            for x in (0..hsv.cols()).step_by(4) {
                if *allowed.at_2d::<u8>(y, x)? == 0 || near(x, y) {
                    continue;
                }
                let p = hsv.at_2d::<core::Vec3b>(y, x)?;
                self.hsv.push([p[0], p[1], p[2]]);
            }
        }
        Ok(())
    }

    /// Adds the saturated pixels of `bgr` where `region` (8-bit, same size) is non-zero.
    pub fn add(&mut self, bgr: &Mat, region: &Mat) -> Result<(), DetectError> {
        let r = imgproc::bounding_rect(region)?;
        if r.width == 0 || r.height == 0 {
            return Ok(());
        }
        let mut hsv = Mat::default();
        imgproc::cvt_color(&Mat::roi(bgr, r)?, &mut hsv, imgproc::COLOR_BGR2HSV, 0)?;
        let sub = Mat::roi(region, r)?;
        for y in 0..r.height {
            for x in 0..r.width {
                if *sub.at_2d::<u8>(y, x)? == 0 {
                    continue;
                }
                let p = hsv.at_2d::<core::Vec3b>(y, x)?;
                if p[1] >= 60 && p[2] >= 40 {
                    self.hsv.push([p[0], p[1], p[2]]);
                }
            }
        }
        Ok(())
    }
}

/// A taught colour range.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ColourRange {
    /// Lower bound (OpenCV HSV; a hue above the upper one wraps through 0).
    pub hsv_min: [u8; 3],
    /// Upper bound.
    pub hsv_max: [u8; 3],
    /// The dominant hue.
    pub hue_mode: u8,
    /// Pixels the range was measured from.
    pub pixels: usize,
}

fn percentile(sorted: &[i32], q: f64) -> i32 {
    let k = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[k.min(sorted.len() - 1)]
}

/// The colour range of the sample against the background (see the module docs); `None`
/// when fewer than 20 pixels.
pub fn colour_range(sample: &ColourSample, background: &ColourSample) -> Option<ColourRange> {
    if sample.hsv.len() < 20 {
        return None;
    }
    let mut hist = [0u64; 180];
    for p in &sample.hsv {
        hist[usize::from(p[0]).min(179)] += 1;
    }
    let smoothed = |h: i32| -> u64 {
        (-3..=3)
            .map(|d| hist[(h + d).rem_euclid(180) as usize])
            .sum()
    };
    let mode = (0..180).max_by_key(|&h| smoothed(h)).unwrap_or(0);
    let wrap = |d: i32| (d + 90).rem_euclid(180) - 90;
    let near: Vec<&[u8; 3]> = sample
        .hsv
        .iter()
        .filter(|p| wrap(i32::from(p[0]) - mode).abs() <= 25)
        .collect();
    if near.len() < 20 {
        return None;
    }
    let mut dh: Vec<i32> = near.iter().map(|p| wrap(i32::from(p[0]) - mode)).collect();
    let mut s: Vec<i32> = near.iter().map(|p| i32::from(p[1])).collect();
    let mut v: Vec<i32> = near.iter().map(|p| i32::from(p[2])).collect();
    dh.sort_unstable();
    s.sort_unstable();
    v.sort_unstable();
    let lo = (mode + percentile(&dh, 0.01) - 3).rem_euclid(180) as u8;
    let hi = (mode + percentile(&dh, 0.99) + 3).rem_euclid(180) as u8;
    let in_hue = |h: u8| {
        let d = wrap(i32::from(h) - mode);
        d >= percentile(&dh, 0.01) - 3 && d <= percentile(&dh, 0.99) + 3
    };
    let mut bg: Vec<i32> = background
        .hsv
        .iter()
        .filter(|p| in_hue(p[0]))
        .map(|p| i32::from(p[1]))
        .collect();
    bg.sort_unstable();
    let floor = if bg.is_empty() {
        0
    } else {
        (percentile(&bg, 0.995) + 10).min(percentile(&s, 0.25))
    };
    let s_min = (percentile(&s, 0.02) - 15).max(floor).clamp(30, 255) as u8;
    let v_min = (percentile(&v, 0.02) - 15).clamp(20, 255) as u8;
    Some(ColourRange {
        hsv_min: [lo, s_min, v_min],
        hsv_max: [hi, 255, 255],
        hue_mode: mode as u8,
        pixels: near.len(),
    })
}

/// The per-pixel median of three BGR frames (the empty table when the car is elsewhere in
/// two of them).
pub fn median_of_three(a: &Mat, b: &Mat, c: &Mat) -> Result<Mat, DetectError> {
    let (mut lo, mut hi, mut m, mut out) = (
        Mat::default(),
        Mat::default(),
        Mat::default(),
        Mat::default(),
    );
    core::min(a, b, &mut lo)?;
    core::max(a, b, &mut hi)?;
    core::min(&hi, c, &mut m)?;
    core::max(&lo, &m, &mut out)?;
    Ok(out)
}

/// The moving object of `frame` against `background`, inside `allowed` (8-bit mask, e.g. the
/// track mask): its filled blob as an 8-bit mask and its bounding box; `None` when nothing
/// moves (see the module docs).
pub fn moving_region(
    frame: &Mat,
    background: &Mat,
    allowed: &Mat,
) -> Result<Option<(Mat, Rect)>, DetectError> {
    let mut diff = Mat::default();
    core::absdiff(frame, background, &mut diff)?;
    let mut channels: Vector<Mat> = Vector::new();
    core::split(&diff, &mut channels)?;
    let mut sum = Mat::default();
    let mut acc = Mat::default();
    core::add(
        &channels.get(0)?,
        &channels.get(1)?,
        &mut acc,
        &core::no_array(),
        core::CV_16U,
    )?;
    core::add(
        &acc,
        &channels.get(2)?,
        &mut sum,
        &core::no_array(),
        core::CV_16U,
    )?;
    let mut moving16 = Mat::default();
    imgproc::threshold(
        &sum,
        &mut moving16,
        MOTION_THRESHOLD,
        255.0,
        imgproc::THRESH_BINARY,
    )?;
    let mut moving = Mat::default();
    moving16.convert_to(&mut moving, core::CV_8U, 1.0, 0.0)?;
    let mut inside = Mat::default();
    core::bitwise_and(&moving, allowed, &mut inside, &core::no_array())?;
    let kernel = imgproc::get_structuring_element(
        imgproc::MORPH_RECT,
        core::Size::new(5, 5),
        Point::new(-1, -1),
    )?;
    let mut closed = Mat::default();
    imgproc::morphology_ex(
        &inside,
        &mut closed,
        imgproc::MORPH_CLOSE,
        &kernel,
        Point::new(-1, -1),
        1,
        core::BORDER_CONSTANT,
        imgproc::morphology_default_border_value()?,
    )?;
    let mut contours: Vector<Vector<Point>> = Vector::new();
    imgproc::find_contours(
        &closed,
        &mut contours,
        imgproc::RETR_EXTERNAL,
        imgproc::CHAIN_APPROX_SIMPLE,
        Point::new(0, 0),
    )?;
    let mut best: Option<(f64, usize)> = None;
    for (k, c) in contours.iter().enumerate() {
        let a = imgproc::contour_area(&c, false)?;
        if a >= MIN_MOVING_PX && best.is_none_or(|(b, _)| a > b) {
            best = Some((a, k));
        }
    }
    let Some((_, k)) = best else {
        return Ok(None);
    };
    let mut region = Mat::new_size_with_default(frame.size()?, core::CV_8UC1, Scalar::all(0.0))?;
    imgproc::draw_contours(
        &mut region,
        &contours,
        k as i32,
        Scalar::all(255.0),
        imgproc::FILLED,
        imgproc::LINE_8,
        &core::no_array(),
        i32::MAX,
        Point::new(0, 0),
    )?;
    let rect = imgproc::bounding_rect(&contours.get(k)?)?;
    Ok(Some((region, rect)))
}

/// A filled box as a region mask of `size`.
pub fn box_region(size: core::Size, r: Rect) -> Result<Mat, DetectError> {
    let mut region = Mat::new_size_with_default(size, core::CV_8UC1, Scalar::all(0.0))?;
    imgproc::rectangle(
        &mut region,
        r,
        Scalar::all(255.0),
        imgproc::FILLED,
        imgproc::LINE_8,
        0,
    )?;
    Ok(region)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(pixels: &[[u8; 3]]) -> ColourSample {
        ColourSample {
            hsv: pixels.to_vec(),
        }
    }

    #[test]
    fn a_red_through_zero_wraps_and_ignores_outliers() {
        let mut px = Vec::new();
        for k in 0..200u32 {
            // Hues 172..179 and 0..6, S 180-240, V 120-220.
            let h = ((172 + k % 15) % 180) as u8;
            px.push([h, 180 + (k % 60) as u8, 120 + (k % 100) as u8]);
        }
        // A few pixels of another colour in the region (a blue number).
        px.extend([[110, 200, 200]; 5]);
        let r = colour_range(&sample(&px), &sample(&[])).expect("range");
        assert!(r.hsv_min[0] > r.hsv_max[0], "wraps: {r:?}");
        assert!((166..=172).contains(&r.hsv_min[0]), "{r:?}");
        assert!((6..=12).contains(&r.hsv_max[0]), "{r:?}");
        assert!(r.hsv_min[1] <= 180 && r.hsv_min[1] >= 150, "{r:?}");
        assert_eq!(r.pixels, 200);
    }

    #[test]
    fn too_few_pixels_give_none() {
        assert!(colour_range(&sample(&[[100, 200, 200]; 10]), &sample(&[])).is_none());
    }

    #[test]
    fn a_background_of_nearby_hue_raises_the_saturation_floor() {
        // The target: hue 10, S 120-240; the background: hue 15, S up to 90.
        let target: Vec<[u8; 3]> = (0..200u32)
            .map(|k| [10, 120 + (k % 121) as u8, 200])
            .collect();
        let bg: Vec<[u8; 3]> = (0..1000u32).map(|k| [15, (k % 91) as u8, 180]).collect();
        let alone = colour_range(&sample(&target), &sample(&[])).expect("range");
        let r = colour_range(&sample(&target), &sample(&bg)).expect("range");
        assert!(alone.hsv_min[1] < 110, "{alone:?}");
        assert!(r.hsv_min[1] >= 100 && r.hsv_min[1] <= 150, "{r:?}");
    }
}
