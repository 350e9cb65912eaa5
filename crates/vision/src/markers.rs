//! Calibration markers in an image, each looked for near a hint (a click, or where the marker
//! should be) and refined to sub-pixel. Three kinds ([`MarkerKind`]):
//!
//! - **Discs** (the default): bright discs on a darker ground. In each hint's square window the
//!   grey image is thresholded by Otsu's method, the outer contours are taken, and of those
//!   with a disc's area and a roundness `4 pi area / perimeter^2` of at least 0.6 (a border
//!   line or a corner of the track is not round) the one nearest the hint wins; its centre is
//!   the blob's area centroid.
//! - **Crosses**: two straight strokes crossing (tape on a table), dark on light or light on
//!   dark ([`Polarity`]). The centre is the intersection of two fitted lines, which is what
//!   makes it exact under perspective: a homography maps lines to lines and their
//!   intersection to the intersection, while a blob's centroid is biased by foreshortening.
//!   The window is thresholded (Otsu), the stroke class's connected component nearest the
//!   hint is taken, and a histogram of its pixels' directions seen from its centroid gives
//!   the two strokes' directions (two peaks at least 25 degrees apart, the smaller at least a
//!   quarter of the larger, or it is no cross). Then, in a window re-centred on it, each
//!   pixel is given to the nearer line and each line is refitted by weighted total least
//!   squares (the principal axis of its pixels' second moments), weights the grey level
//!   scaled from background (0) to stroke (1): edge pixels count by how much of them is
//!   stroke, hence sub-pixel. Only pixels within a circle about the current intersection are
//!   used (a circle cuts every arm square to its axis, a square window would cut oblique arms
//!   lopsidedly), without the overlap of the two strokes at the centre; five rounds. A stroke
//!   wider than 0.8 of that circle's radius, or one reaching out on one side only (a T, an
//!   L), is no cross.
//!   The strokes need not be perpendicular in the image (perspective), only straight.
//! - **Checkerboard corners**: one inner corner (x-junction) of a checker pattern. Every
//!   pixel of the window is scored on a ring of 16 samples about it: a corner's ring is
//!   unchanged by a half turn and inverted by a quarter turn, so the score is
//!   `mean |v(a) - v(a + 90 deg)| - mean |v(a) - v(a + 180 deg)|` (an edge or an outer
//!   L-corner scores zero or less), less the difference between the centre's grey and
//!   the ring's mean (a corner is a saddle; a stroke as wide as the ring, which would pass
//!   the ring test, is not). The best-scoring pixel nearest the hint (within 70 % of
//!   the best score), if it scores at least 0.35 of the window's contrast, is refined by
//!   OpenCV's `cornerSubPix` (the point where the image's gradients in its window are all
//!   orthogonal to the direction to it).
//!
//! A hint with nothing found is `None`: the caller says which marker was not found.

use opencv::core::{Mat, Point, Point2f, Rect, Size, TermCriteria, Vector};
use opencv::imgproc;
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

use crate::detect::DetectError;

/// What a disc marker looks like.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerSpec {
    /// Half side of the search window around a hint, pixels.
    pub search_half_px: i32,
    /// Smallest accepted disc area, px^2.
    pub min_area_px: f64,
    /// Largest accepted disc area, px^2.
    pub max_area_px: f64,
}

/// The kinds of marker (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MarkerKind {
    /// A bright disc on a darker ground; centre: area centroid.
    #[default]
    Disc,
    /// Two crossing strokes; centre: the intersection of two fitted lines.
    Cross,
    /// An inner corner of a checker pattern; centre: `cornerSubPix`.
    Checker,
}

impl std::fmt::Display for MarkerKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            MarkerKind::Disc => "disc",
            MarkerKind::Cross => "cross",
            MarkerKind::Checker => "checker corner",
        })
    }
}

/// Whether a cross's strokes are darker or lighter than the ground.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Polarity {
    /// The class (of Otsu's two in the window) with fewer pixels is the stroke.
    #[default]
    Auto,
    /// Dark strokes on a light ground.
    Dark,
    /// Light strokes on a dark ground.
    Bright,
}

/// One marker to look for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    /// Where to look, pixels.
    pub hint: [f64; 2],
    /// What to look for.
    pub kind: MarkerKind,
}

/// How markers are looked for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FindOptions {
    /// Half side of the search window around a hint, pixels (for a cross also the radius of
    /// the circle its lines are fitted in).
    pub search_half_px: i32,
    /// Discs: accepted area range, px^2.
    pub disc_area_px: [f64; 2],
    /// Crosses: dark or light strokes.
    pub polarity: Polarity,
    /// Checker corners: half side of `cornerSubPix`'s window and radius of the scoring ring,
    /// pixels; below a square's side in the image.
    pub corner_half_px: i32,
}

fn to_grey(image: &Mat) -> Result<Mat, DetectError> {
    let mut grey = Mat::default();
    if image.channels() == 3 {
        imgproc::cvt_color(image, &mut grey, imgproc::COLOR_BGR2GRAY, 0)?;
    } else {
        grey = image.try_clone()?;
    }
    Ok(grey)
}

/// Whether a hint is a finite point no further than `r` outside the picture.
fn hint_inside(hint: [f64; 2], r: f64, grey: &Mat) -> bool {
    let inside = |v: f64, n: i32| v.is_finite() && v >= -r && v <= n as f64 + r;
    inside(hint[0], grey.cols()) && inside(hint[1], grey.rows())
}

/// The square of half side `half` about `centre`, clamped to the image (`None`: under 4x4).
fn window_rect(grey: &Mat, centre: [f64; 2], half: i32) -> Option<Rect> {
    let (w, h) = (grey.cols() as i64, grey.rows() as i64);
    let (cx, cy) = (centre[0].round() as i64, centre[1].round() as i64);
    let r = half.max(0) as i64;
    let x0 = (cx - r).clamp(0, w);
    let y0 = (cy - r).clamp(0, h);
    let x1 = (cx + r + 1).clamp(0, w);
    let y1 = (cy + r + 1).clamp(0, h);
    (x1 - x0 >= 4 && y1 - y0 >= 4)
        .then(|| Rect::new(x0 as i32, y0 as i32, (x1 - x0) as i32, (y1 - y0) as i32))
}

/// The refined centre of each hint's disc, pixels (`None`: not found).
pub fn find_markers(
    image: &Mat,
    hints: &[[f64; 2]],
    spec: &MarkerSpec,
) -> Result<Vec<Option<[f64; 2]>>, DetectError> {
    let grey = to_grey(image)?;
    hints
        .iter()
        .map(|hint| find_disc(&grey, *hint, spec))
        .collect()
}

/// The refined centre of each target's marker, pixels (`None`: not found).
pub fn find_targets(
    image: &Mat,
    targets: &[Target],
    options: &FindOptions,
) -> Result<Vec<Option<[f64; 2]>>, DetectError> {
    let grey = to_grey(image)?;
    let half = options.search_half_px.max(2);
    targets
        .iter()
        .map(|t| match t.kind {
            MarkerKind::Disc => find_disc(
                &grey,
                t.hint,
                &MarkerSpec {
                    search_half_px: half,
                    min_area_px: options.disc_area_px[0],
                    max_area_px: options.disc_area_px[1],
                },
            ),
            MarkerKind::Cross => find_cross(&grey, t.hint, half, options.polarity),
            MarkerKind::Checker => {
                find_checker_corner(&grey, t.hint, half, options.corner_half_px.max(2))
            }
        })
        .collect()
}

fn find_disc(
    grey: &Mat,
    hint: [f64; 2],
    spec: &MarkerSpec,
) -> Result<Option<[f64; 2]>, DetectError> {
    if !hint_inside(hint, spec.search_half_px.max(0) as f64, grey) {
        return Ok(None); // outside the picture (or not a number): nothing to look at
    }
    let Some(rect) = window_rect(grey, hint, spec.search_half_px) else {
        return Ok(None);
    };
    let roi = Mat::roi(grey, rect)?;
    let mut bin = Mat::default();
    imgproc::threshold(
        &roi,
        &mut bin,
        0.0,
        255.0,
        imgproc::THRESH_BINARY | imgproc::THRESH_OTSU,
    )?;
    let mut contours: Vector<Vector<Point>> = Vector::new();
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
    Ok(best.map(|(_, p)| p))
}

/// A grey window's pixels as `f32`, row-major, and where it lies in the image.
struct Window {
    x0: f64,
    y0: f64,
    w: usize,
    h: usize,
    px: Vec<f32>,
}

impl Window {
    fn new(grey: &Mat, rect: Rect) -> Result<Self, DetectError> {
        let roi = Mat::roi(grey, rect)?.try_clone()?; // continuous
        let bytes = roi.data_bytes()?;
        let (w, h) = (rect.width as usize, rect.height as usize);
        if bytes.len() != w * h {
            return Err(DetectError::Frame("markers need an 8-bit image".into()));
        }
        Ok(Window {
            x0: rect.x as f64,
            y0: rect.y as f64,
            w,
            h,
            px: bytes.iter().map(|&b| b as f32).collect(),
        })
    }

    /// 3x3 box mean (edges replicated): for thresholds and scores, not for fits.
    fn smoothed(&self) -> Vec<f32> {
        let (w, h) = (self.w as i64, self.h as i64);
        let at = |x: i64, y: i64| self.px[(y.clamp(0, h - 1) * w + x.clamp(0, w - 1)) as usize];
        let mut out = Vec::with_capacity(self.px.len());
        for y in 0..h {
            for x in 0..w {
                let mut s = 0.0;
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        s += at(x + dx, y + dy);
                    }
                }
                out.push(s / 9.0);
            }
        }
        out
    }
}

/// Otsu's threshold of `v` (values 0..=255) and the two classes' means (below, above).
fn otsu(v: &[f32]) -> (f32, f64, f64) {
    let mut hist = [0usize; 256];
    for &x in v {
        hist[(x.round() as i64).clamp(0, 255) as usize] += 1;
    }
    let n = v.len() as f64;
    let total: f64 = hist
        .iter()
        .enumerate()
        .map(|(i, &c)| i as f64 * c as f64)
        .sum();
    let (mut w0, mut s0) = (0.0, 0.0);
    let (mut best, mut t_best) = (-1.0, 0usize);
    for (t, &c) in hist.iter().enumerate() {
        w0 += c as f64;
        s0 += t as f64 * c as f64;
        let w1 = n - w0;
        if w0 == 0.0 || w1 == 0.0 {
            continue;
        }
        let (m0, m1) = (s0 / w0, (total - s0) / w1);
        let between = w0 * w1 * (m0 - m1) * (m0 - m1);
        if between > best {
            best = between;
            t_best = t;
        }
    }
    let t = t_best as f32 + 0.5;
    let (mut lo, mut nlo, mut hi, mut nhi) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for &x in v {
        if x < t {
            lo += x as f64;
            nlo += 1.0;
        } else {
            hi += x as f64;
            nhi += 1.0;
        }
    }
    (t, lo / nlo.max(1.0), hi / nhi.max(1.0))
}

/// 8-connected components of `mask` (w x h): each as its pixel indices.
fn components(mask: &[bool], w: usize, h: usize) -> Vec<Vec<usize>> {
    let mut seen = vec![false; mask.len()];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for start in 0..mask.len() {
        if !mask[start] || seen[start] {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let mut comp = Vec::new();
        while let Some(i) = stack.pop() {
            comp.push(i);
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (nx, ny) = (x + dx, y + dy);
                    if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                        continue;
                    }
                    let j = ny as usize * w + nx as usize;
                    if mask[j] && !seen[j] {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        out.push(comp);
    }
    out
}

/// The stroke mask of a window under threshold `t`.
fn stroke_mask(smooth: &[f32], t: f32, bright: bool) -> Vec<bool> {
    smooth.iter().map(|&v| (v >= t) == bright).collect()
}

/// The stroke class's components of a window, centroids in image pixels, nearest
/// `near` first (at least 8 pixels each).
fn stroke_components(win: &Window, mask: &[bool], near: [f64; 2]) -> Vec<(Vec<usize>, [f64; 2])> {
    let mut comps: Vec<(Vec<usize>, [f64; 2])> = components(mask, win.w, win.h)
        .into_iter()
        .filter(|c| c.len() >= 8)
        .map(|c| {
            let n = c.len() as f64;
            let sx: f64 = c.iter().map(|&i| (i % win.w) as f64).sum();
            let sy: f64 = c.iter().map(|&i| (i / win.w) as f64).sum();
            (c, [win.x0 + sx / n, win.y0 + sy / n])
        })
        .collect();
    let dist = |p: &[f64; 2]| (p[0] - near[0]).hypot(p[1] - near[1]);
    comps.sort_by(|a, b| dist(&a.1).total_cmp(&dist(&b.1)));
    comps
}

/// Weighted total least squares: (mean, unit direction, variance across) of points
/// `(x, y, weight)`; `None` under a weight of 3 pixels.
fn fit_line(pts: &[(f64, f64, f64)]) -> Option<([f64; 2], [f64; 2], f64)> {
    let sw: f64 = pts.iter().map(|p| p.2).sum();
    if sw < 3.0 {
        return None;
    }
    let mx = pts.iter().map(|p| p.0 * p.2).sum::<f64>() / sw;
    let my = pts.iter().map(|p| p.1 * p.2).sum::<f64>() / sw;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for &(x, y, w) in pts {
        let (dx, dy) = (x - mx, y - my);
        sxx += w * dx * dx;
        sxy += w * dx * dy;
        syy += w * dy * dy;
    }
    let (sxx, sxy, syy) = (sxx / sw, sxy / sw, syy / sw);
    // Principal axis of [[sxx, sxy], [sxy, syy]]: angle 0.5 atan2(2 sxy, sxx - syy).
    let a = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let (c, s) = (a.cos(), a.sin());
    let across = s * s * sxx - 2.0 * s * c * sxy + c * c * syy;
    Some(([mx, my], [c, s], across.max(0.0)))
}

/// Where lines (point, direction) meet; `None` when they are within 25 degrees of parallel.
fn intersect(p: [f64; 2], u: [f64; 2], q: [f64; 2], v: [f64; 2]) -> Option<[f64; 2]> {
    let det = u[0] * v[1] - u[1] * v[0]; // sin of the angle between unit directions
    if det.abs() < 25f64.to_radians().sin() {
        return None;
    }
    let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
    let t = (dx * v[1] - dy * v[0]) / det;
    Some([p[0] + t * u[0], p[1] + t * u[1]])
}

/// The two strongest stroke directions (radians, mod pi) of pixels seen from `c`.
fn stroke_directions(pts: &[(f64, f64, f64)], c: [f64; 2], inner: f64) -> Option<[f64; 2]> {
    const BINS: usize = 180;
    let mut hist = [0.0f64; BINS];
    for &(x, y, w) in pts {
        let (dx, dy) = (x - c[0], y - c[1]);
        let r = dx.hypot(dy);
        if r < inner {
            continue;
        }
        let a = dy.atan2(dx).rem_euclid(std::f64::consts::PI);
        hist[((a / std::f64::consts::PI * BINS as f64) as usize).min(BINS - 1)] += w * r;
    }
    let smooth: Vec<f64> = (0..BINS)
        .map(|i| (0..9).map(|k| hist[(i + BINS + k - 4) % BINS]).sum())
        .collect();
    let circ = |i: usize, j: usize| {
        let d = i.abs_diff(j);
        d.min(BINS - d)
    };
    let (p1, &h1) = smooth
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))?;
    let (p2, &h2) = smooth
        .iter()
        .enumerate()
        .filter(|(i, _)| circ(*i, p1) >= 25)
        .max_by(|a, b| a.1.total_cmp(b.1))?;
    if h1 <= 0.0 || h2 < 0.25 * h1 {
        return None;
    }
    let angle = |i: usize| (i as f64 + 0.5) * std::f64::consts::PI / BINS as f64;
    Some([angle(p1), angle(p2)])
}

fn find_cross(
    grey: &Mat,
    hint: [f64; 2],
    half: i32,
    polarity: Polarity,
) -> Result<Option<[f64; 2]>, DetectError> {
    if !hint_inside(hint, half as f64, grey) {
        return Ok(None);
    }
    let Some(rect) = window_rect(grey, hint, half) else {
        return Ok(None);
    };
    let win = Window::new(grey, rect)?;
    let smooth = win.smoothed();
    let (t, lo, hi) = otsu(&smooth);
    if hi - lo < 10.0 {
        return Ok(None); // a flat window: nothing drawn here
    }
    let bright = match polarity {
        Polarity::Bright => true,
        Polarity::Dark => false,
        Polarity::Auto => 2 * smooth.iter().filter(|&&v| v >= t).count() <= smooth.len(),
    };
    let (bg, fg) = if bright { (lo, hi) } else { (hi, lo) };
    let mask = stroke_mask(&smooth, t, bright);
    for (_, c0) in stroke_components(&win, &mask, hint).into_iter().take(3) {
        if let Some(c) = fit_cross(grey, c0, half, t, bright, [bg, fg])?
            && (c[0] - hint[0]).hypot(c[1] - hint[1]) <= half as f64 * std::f64::consts::SQRT_2
        {
            return Ok(Some(c));
        }
    }
    Ok(None)
}

/// The cross whose stroke component is nearest `c0`, fitted in a window about `c0`.
fn fit_cross(
    grey: &Mat,
    c0: [f64; 2],
    half: i32,
    t: f32,
    bright: bool,
    [bg, fg]: [f64; 2],
) -> Result<Option<[f64; 2]>, DetectError> {
    let Some(rect) = window_rect(grey, c0, half) else {
        return Ok(None);
    };
    let win = Window::new(grey, rect)?;
    let mask = stroke_mask(&win.smoothed(), t, bright);
    let Some((comp, centroid)) = stroke_components(&win, &mask, c0).into_iter().next() else {
        return Ok(None);
    };
    // The component and 2 pixels about it (the blurred edges): the support of the fit.
    let mut support = vec![false; mask.len()];
    for &i in &comp {
        let (x, y) = ((i % win.w) as i64, (i / win.w) as i64);
        for dy in -2..=2 {
            for dx in -2..=2 {
                let (nx, ny) = (x + dx, y + dy);
                if nx >= 0 && ny >= 0 && (nx as usize) < win.w && (ny as usize) < win.h {
                    support[ny as usize * win.w + nx as usize] = true;
                }
            }
        }
    }
    let pts: Vec<(f64, f64, f64)> = (0..mask.len())
        .filter(|&i| support[i])
        .filter_map(|i| {
            let w = ((win.px[i] as f64 - bg) / (fg - bg)).clamp(0.0, 1.0);
            (w > 0.0).then(|| (win.x0 + (i % win.w) as f64, win.y0 + (i / win.w) as f64, w))
        })
        .collect();
    let radius = half as f64 - 1.0;
    let Some([a1, a2]) = stroke_directions(&pts, centroid, 0.25 * radius) else {
        return Ok(None);
    };
    let mut c = centroid;
    let mut dirs = [[a1.cos(), a1.sin()], [a2.cos(), a2.sin()]];
    let mut inner = 0.25 * radius;
    let mut band = f64::INFINITY;
    let mut groups: [Vec<(f64, f64, f64)>; 2] = [Vec::new(), Vec::new()];
    let mut width = 0.0;
    for _ in 0..5 {
        groups[0].clear();
        groups[1].clear();
        for &(x, y, w) in &pts {
            let (dx, dy) = (x - c[0], y - c[1]);
            if dx.hypot(dy) > radius || dx.hypot(dy) < inner {
                continue;
            }
            let d: [f64; 2] = dirs.map(|u| (dx * u[1] - dy * u[0]).abs());
            let k = usize::from(d[1] < d[0]);
            if d[k] <= band {
                groups[k].push((x, y, w));
            }
        }
        let (Some(l1), Some(l2)) = (fit_line(&groups[0]), fit_line(&groups[1])) else {
            return Ok(None);
        };
        let Some(next) = intersect(l1.0, l1.1, l2.0, l2.1) else {
            return Ok(None);
        };
        dirs = [l1.1, l2.1];
        // A uniform stroke of width W has variance W^2 / 12 across it.
        width = (12.0 * l1.2.max(l2.2)).sqrt();
        inner = (0.75 * width).min(0.5 * radius);
        band = width + 2.0;
        let moved = (next[0] - c[0]).hypot(next[1] - c[1]);
        c = next;
        if moved > radius {
            return Ok(None);
        }
        if moved < 1e-3 {
            break;
        }
    }
    // Strokes are slim: the ground between the arms of a cross of the other polarity fits
    // two "strokes" along the diagonals as wide as the window.
    if width > 0.8 * radius {
        return Ok(None);
    }
    // Both strokes must reach beyond the centre on both sides: a T or an L is no cross.
    for (k, g) in groups.iter().enumerate() {
        let u = dirs[k];
        let along = |p: &(f64, f64, f64)| (p.0 - c[0]) * u[0] + (p.1 - c[1]) * u[1];
        let plus: f64 = g.iter().filter(|p| along(p) > 0.0).map(|p| p.2).sum();
        let minus: f64 = g.iter().filter(|p| along(p) < 0.0).map(|p| p.2).sum();
        if plus.min(minus) < 0.25 * plus.max(minus) {
            return Ok(None);
        }
    }
    Ok(Some(c))
}

fn find_checker_corner(
    grey: &Mat,
    hint: [f64; 2],
    half: i32,
    ring: i32,
) -> Result<Option<[f64; 2]>, DetectError> {
    if !hint_inside(hint, half as f64, grey) {
        return Ok(None);
    }
    let Some(rect) = window_rect(grey, hint, half + ring + 1) else {
        return Ok(None);
    };
    let win = Window::new(grey, rect)?;
    let smooth = win.smoothed();
    let (_, lo, hi) = otsu(&smooth);
    let contrast = hi - lo;
    if contrast < 10.0 {
        return Ok(None);
    }
    const N: usize = 16;
    let offsets: Vec<(i64, i64)> = (0..N)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / N as f64;
            (
                (ring as f64 * a.cos()).round() as i64,
                (ring as f64 * a.sin()).round() as i64,
            )
        })
        .collect();
    let (w, h, r) = (win.w as i64, win.h as i64, ring as i64);
    let mut scored: Vec<(f64, [f64; 2])> = Vec::new();
    for y in r..h - r {
        for x in r..w - r {
            let p = [win.x0 + x as f64, win.y0 + y as f64];
            if (p[0] - hint[0]).abs() > half as f64 || (p[1] - hint[1]).abs() > half as f64 {
                continue;
            }
            let v: Vec<f64> = offsets
                .iter()
                .map(|&(dx, dy)| smooth[((y + dy) * w + x + dx) as usize] as f64)
                .collect();
            let (mut quarter, mut halfturn) = (0.0, 0.0);
            for j in 0..N {
                quarter += (v[j] - v[(j + N / 4) % N]).abs();
                halfturn += (v[j] - v[(j + N / 2) % N]).abs();
            }
            // A corner is a saddle: its centre is the ring's mean grey. A stroke about as wide
            // as the ring also looks alike after a half turn and inverted after a quarter
            // turn, but its centre is the stroke's grey.
            let centre = smooth[(y * w + x) as usize] as f64;
            let mean = v.iter().sum::<f64>() / N as f64;
            scored.push(((quarter - halfturn) / N as f64 - (centre - mean).abs(), p));
        }
    }
    let Some(best) = scored.iter().map(|s| s.0).max_by(f64::total_cmp) else {
        return Ok(None);
    };
    if best < 0.35 * contrast {
        return Ok(None);
    }
    let dist = |p: &[f64; 2]| (p[0] - hint[0]).hypot(p[1] - hint[1]);
    let Some(&(_, start)) = scored
        .iter()
        .filter(|s| s.0 >= 0.7 * best)
        .min_by(|a, b| dist(&a.1).total_cmp(&dist(&b.1)))
    else {
        return Ok(None);
    };
    let mut corners: Vector<Point2f> = Vector::new();
    corners.push(Point2f::new(start[0] as f32, start[1] as f32));
    let criteria = TermCriteria::new(
        opencv::core::TermCriteria_COUNT + opencv::core::TermCriteria_EPS,
        50,
        1e-3,
    )?;
    imgproc::corner_sub_pix(
        grey,
        &mut corners,
        Size::new(ring, ring),
        Size::new(-1, -1),
        criteria,
    )?;
    let q = corners.get(0)?;
    let q = [q.x as f64, q.y as f64];
    let ok =
        q.iter().all(|v| v.is_finite()) && (q[0] - start[0]).hypot(q[1] - start[1]) <= ring as f64;
    Ok(ok.then_some(q))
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

#[cfg(test)]
mod tests {
    //! Synthetic marker images under a known homography: a camera 1 m above the table,
    //! looking at it 45 degrees from straight down with a 12-degree roll, so squares are
    //! trapezoids and lines at every angle. Polygons are projected vertex by vertex (a
    //! homography keeps straight edges straight) and filled anti-aliased at 1/16 px, then
    //! blurred (Gaussian, sigma 1 px) and given Gaussian noise (sigma 3 grey levels).
    use super::*;
    use crate::calibration::{Calibration, Correspondence};
    use crate::marker_file::MarkersFile;
    use nalgebra::{Matrix3, Vector3};
    use opencv::core::{CV_8UC1, Scalar};
    use rand::{Rng, SeedableRng, rngs::StdRng};

    const W: i32 = 960;
    const H: i32 = 720;

    /// Track (x, y, 0) -> pixel of a pinhole camera at `c` looking at `target`, rolled.
    fn tilted_camera() -> Matrix3<f64> {
        let c = Vector3::new(0.15, -0.75, 1.0);
        let target = Vector3::new(0.0, 0.25, 0.0);
        let z = (target - c).normalize();
        let x0 = z.cross(&Vector3::z()).normalize();
        let y0 = z.cross(&x0);
        let roll = 12f64.to_radians();
        let x = x0 * roll.cos() + y0 * roll.sin();
        let y = z.cross(&x);
        let r = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
        let t = -(r * c);
        let k = Matrix3::new(850.0, 0.0, 479.5, 0.0, 850.0, 359.5, 0.0, 0.0, 1.0);
        k * Matrix3::from_columns(&[r.column(0).clone_owned(), r.column(1).clone_owned(), t])
    }

    fn apply(h: &Matrix3<f64>, p: [f64; 2]) -> [f64; 2] {
        let q = h * Vector3::new(p[0], p[1], 1.0);
        [q[0] / q[2], q[1] / q[2]]
    }

    fn ground(level: f64) -> Mat {
        Mat::new_rows_cols_with_default(H, W, CV_8UC1, Scalar::all(level)).expect("mat")
    }

    /// Fills the track polygon `pts` as seen through `h`.
    fn fill(img: &mut Mat, h: &Matrix3<f64>, pts: &[[f64; 2]], level: f64) {
        let poly: Vector<Point> = pts
            .iter()
            .map(|p| {
                let q = apply(h, *p);
                Point::new((q[0] * 16.0).round() as i32, (q[1] * 16.0).round() as i32)
            })
            .collect();
        imgproc::fill_convex_poly(img, &poly, Scalar::all(level), imgproc::LINE_AA, 4)
            .expect("fill");
    }

    /// Blur and seeded noise.
    fn degrade(img: &Mat, seed: u64) -> Mat {
        let mut blurred = Mat::default();
        imgproc::gaussian_blur(
            img,
            &mut blurred,
            Size::new(0, 0),
            1.0,
            1.0,
            opencv::core::BORDER_REPLICATE,
        )
        .expect("blur");
        let mut rng = StdRng::seed_from_u64(seed);
        for v in blurred.data_bytes_mut().expect("continuous") {
            let (u1, u2): (f64, f64) = (rng.random::<f64>().max(1e-12), rng.random());
            let n = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
            *v = (*v as f64 + 3.0 * n).round().clamp(0.0, 255.0) as u8;
        }
        blurred
    }

    /// A cross of two strokes `width` wide and `span` long about `c`, turned by `angle`.
    fn cross(img: &mut Mat, h: &Matrix3<f64>, c: [f64; 2], angle: f64, level: f64) {
        let (span, width) = (0.06, 0.01);
        for a in [angle, angle + std::f64::consts::FRAC_PI_2] {
            let (u, n) = ([a.cos(), a.sin()], [-a.sin(), a.cos()]);
            let corner = |s: f64, t: f64| {
                [
                    c[0] + s * 0.5 * span * u[0] + t * 0.5 * width * n[0],
                    c[1] + s * 0.5 * span * u[1] + t * 0.5 * width * n[1],
                ]
            };
            let quad = [
                corner(-1.0, -1.0),
                corner(1.0, -1.0),
                corner(1.0, 1.0),
                corner(-1.0, 1.0),
            ];
            fill(img, h, &quad, level);
        }
    }

    /// Hints off by `err` px in turning directions (a hand's clicks).
    fn hints(truth: &[[f64; 2]], err: f64) -> Vec<[f64; 2]> {
        truth
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let a = k as f64 * 2.39996;
                [p[0] + err * a.cos(), p[1] + err * a.sin()]
            })
            .collect()
    }

    /// (rms, max) pixel error, and the calibration's reprojection rms and the bound it is
    /// held to: `tol_px` times the largest track size of a pixel at the markers.
    fn score(
        h: &Matrix3<f64>,
        track: &[[f64; 2]],
        found: &[Option<[f64; 2]>],
        tol_px: f64,
    ) -> (f64, f64, f64, f64) {
        let inv = h.try_inverse().expect("invertible");
        let mut errs = Vec::new();
        let mut points = Vec::new();
        let mut m_per_px: f64 = 0.0;
        for (k, (t, f)) in track.iter().zip(found).enumerate() {
            let f = f.unwrap_or_else(|| panic!("marker {k} at {t:?} not found"));
            let p = apply(h, *t);
            errs.push((f[0] - p[0]).hypot(f[1] - p[1]));
            points.push(Correspondence {
                pixel: f,
                track: *t,
            });
            let (a, b) = (apply(&inv, p), apply(&inv, [p[0] + 1.0, p[1]]));
            let (c, d) = (apply(&inv, p), apply(&inv, [p[0], p[1] + 1.0]));
            m_per_px = m_per_px
                .max((a[0] - b[0]).hypot(a[1] - b[1]))
                .max((c[0] - d[0]).hypot(c[1] - d[1]));
        }
        let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
        let max = errs.iter().copied().fold(0.0, f64::max);
        let cal = Calibration::estimate(points, None, None).expect("calibration");
        (rms, max, cal.report().rms, tol_px * m_per_px)
    }

    fn cross_grid() -> Vec<[f64; 2]> {
        let mut out = Vec::new();
        for i in 0..5 {
            for j in 0..4 {
                out.push([-0.3 + 0.15 * i as f64, 0.05 + 0.15 * j as f64]);
            }
        }
        out
    }

    // Tolerances. Blur is symmetric and the noise is zero-mean, so neither biases a line
    // fit or cornerSubPix; what is left is the noise averaged over the fit's pixels, the
    // anti-aliased rasteriser's 1/16 px vertices, and, for the crosses, a stroke foreshortened
    // along its length (its image is a slim trapezoid whose axis is not quite the image of
    // its centre line). Seen here: crosses rms 0.04 px, worst 0.10 px; checker corners rms
    // 0.08 px, worst 0.16 px. 0.25 px for any one marker leaves room for other seeds and
    // is a quarter of what a whole-pixel (not sub-pixel) answer would be off by. The
    // calibration from the found centres must reproject within the same 0.25 px, taken at
    // the largest track size of a pixel among the markers.
    const TOL_PX: f64 = 0.25;

    #[test]
    fn crosses_are_found_to_a_quarter_pixel_under_perspective() {
        let h = tilted_camera();
        let track = cross_grid();
        for (bright, polarity, seed) in [
            (false, Polarity::Dark, 1),
            (true, Polarity::Auto, 2),
            (false, Polarity::Auto, 3),
        ] {
            let (bg, fg) = if bright { (60.0, 200.0) } else { (190.0, 50.0) };
            let mut img = ground(bg);
            for (k, t) in track.iter().enumerate() {
                let p = apply(&h, *t);
                assert!(
                    p[0] > 40.0 && p[1] > 40.0 && p[0] < W as f64 - 40.0 && p[1] < H as f64 - 40.0
                );
                cross(&mut img, &h, *t, 0.3 * k as f64, fg);
            }
            let img = degrade(&img, seed);
            let targets: Vec<Target> = hints(
                &track.iter().map(|t| apply(&h, *t)).collect::<Vec<_>>(),
                5.0,
            )
            .into_iter()
            .map(|hint| Target {
                hint,
                kind: MarkerKind::Cross,
            })
            .collect();
            let opts = FindOptions {
                search_half_px: 15,
                disc_area_px: [0.0, 0.0],
                polarity,
                corner_half_px: 5,
            };
            let found = find_targets(&img, &targets, &opts).expect("find");
            let (rms, max, rep, bound) = score(&h, &track, &found, TOL_PX);
            eprintln!(
                "crosses (bright {bright}, {polarity:?}): centre error rms {rms:.3} px, max {max:.3} px; \
                 reprojection rms {:.3} mm (bound {:.3} mm)",
                rep * 1e3,
                bound * 1e3
            );
            assert!(max < TOL_PX, "max {max} px");
            assert!(rep < bound, "reprojection {rep} m, bound {bound} m");
            // A wrong polarity finds no cross, or one far off.
            let wrong = FindOptions {
                polarity: if bright {
                    Polarity::Dark
                } else {
                    Polarity::Bright
                },
                ..opts
            };
            let found = find_targets(&img, &targets, &wrong).expect("find");
            let exact = found
                .iter()
                .zip(&track)
                .filter(|(f, t)| {
                    f.is_some_and(|f| {
                        let p = apply(&h, **t);
                        (f[0] - p[0]).hypot(f[1] - p[1]) < TOL_PX
                    })
                })
                .count();
            assert!(
                exact < track.len() / 2,
                "{exact} found with the wrong polarity"
            );
        }
    }

    /// A 9 x 7 checkerboard of 30 mm squares: its 8 x 6 inner corners.
    fn checkerboard(img: &mut Mat, h: &Matrix3<f64>) -> Vec<[f64; 2]> {
        let (x0, y0, q) = (-0.13, 0.06, 0.03);
        // The light board, then the dark squares on it: OpenCV's anti-aliased fill grows a
        // polygon a little, so adjacent squares drawn one after another would each overlap
        // the one before and shift every corner (by 1 px here); dark squares meet only at
        // corners, and grown alike about each corner they leave it in place.
        let (x1, y1) = (x0 + 9.0 * q, y0 + 7.0 * q);
        fill(img, h, &[[x0, y0], [x1, y0], [x1, y1], [x0, y1]], 215.0);
        for i in 0..9 {
            for j in 0..7 {
                if (i + j) % 2 == 0 {
                    let (x, y) = (x0 + q * i as f64, y0 + q * j as f64);
                    fill(
                        img,
                        h,
                        &[[x, y], [x + q, y], [x + q, y + q], [x, y + q]],
                        35.0,
                    );
                }
            }
        }
        let mut corners = Vec::new();
        for i in 1..9 {
            for j in 1..7 {
                corners.push([x0 + q * i as f64, y0 + q * j as f64]);
            }
        }
        corners
    }

    #[test]
    fn checkerboard_corners_are_found_to_a_quarter_pixel_under_perspective() {
        let h = tilted_camera();
        let mut img = ground(120.0);
        let track = checkerboard(&mut img, &h);
        let img = degrade(&img, 4);
        let truth: Vec<[f64; 2]> = track.iter().map(|t| apply(&h, *t)).collect();
        let targets: Vec<Target> = hints(&truth, 4.0)
            .into_iter()
            .map(|hint| Target {
                hint,
                kind: MarkerKind::Checker,
            })
            .collect();
        let opts = FindOptions {
            search_half_px: 7,
            disc_area_px: [0.0, 0.0],
            polarity: Polarity::Auto,
            corner_half_px: 5,
        };
        let found = find_targets(&img, &targets, &opts).expect("find");
        let (rms, max, rep, bound) = score(&h, &track, &found, TOL_PX);
        eprintln!(
            "checker corners: centre error rms {rms:.3} px, max {max:.3} px; \
             reprojection rms {:.3} mm (bound {:.3} mm)",
            rep * 1e3,
            bound * 1e3
        );
        assert!(max < TOL_PX, "max {max} px");
        assert!(rep < bound, "reprojection {rep} m, bound {bound} m");
        // An outer corner of the board, the middle of an edge and bare ground are no
        // inner corners.
        let p = |x: f64, y: f64| apply(&h, [x, y]);
        let not_corners = [p(-0.13, 0.06), p(-0.115, 0.06), p(0.3, 0.5)];
        let none: Vec<Target> = not_corners
            .iter()
            .map(|&hint| Target {
                hint,
                kind: MarkerKind::Checker,
            })
            .collect();
        let found = find_targets(
            &img,
            &none,
            &FindOptions {
                search_half_px: 4,
                ..opts
            },
        )
        .expect("find");
        assert_eq!(found, vec![None; 3], "{not_corners:?}");
    }

    #[test]
    fn a_hint_with_no_marker_near_it_is_an_error_naming_the_marker() {
        let h = tilted_camera();
        let track = cross_grid();
        let mut img = ground(190.0);
        for t in &track[..4] {
            cross(&mut img, &h, *t, 0.2, 50.0);
        }
        let img = degrade(&img, 5);
        // Four crosses drawn, a fifth marker on bare ground, a sixth on a cross but asked
        // for as a checker corner.
        let mut text = String::from("kind = \"cross\"\n");
        for (k, t) in track[..5].iter().enumerate() {
            let p = apply(&h, *t);
            text.push_str(&format!(
                "[[markers]]\ntrack = [{}, {}]\npixel = [{}, {}]\nname = \"M{k}\"\n",
                t[0], t[1], p[0], p[1]
            ));
        }
        let p = apply(&h, track[0]);
        text.push_str(&format!(
            "[[markers]]\ntrack = [1.0, 1.0]\npixel = [{}, {}]\nkind = \"checker\"\n",
            p[0], p[1]
        ));
        let file = MarkersFile::from_toml_str(&text, "m.toml").expect("parses");
        let found = find_targets(&img, &file.targets(), &file.find_options(15)).expect("find");
        assert!(found[..4].iter().all(Option::is_some), "{found:?}");
        assert_eq!(found[4], None);
        assert_eq!(found[5], None);
        let err = file
            .correspondences(&found, 15, false)
            .expect_err("missing marker")
            .to_string();
        assert!(
            err.starts_with("m.toml: markers[4] (\"M4\"): no cross found within 15 px"),
            "{err}"
        );
        let got = file.correspondences(&found, 15, true).expect("skipped");
        assert_eq!(
            (got.points.len(), got.index, got.missing),
            (4, vec![0, 1, 2, 3], vec![4, 5])
        );
        let mut only_checker = found.clone();
        only_checker[4] = Some([0.0, 0.0]);
        let err = file
            .correspondences(&only_checker, 15, false)
            .expect_err("missing marker")
            .to_string();
        assert!(err.contains("markers[5]: no checker corner found"), "{err}");
    }
}
