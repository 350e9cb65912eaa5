//! The colour detection pipeline of thesis section 1.2 (Figure 1.4), on OpenCV.
//!
//! Per frame:
//! 1. **Colour conversion**, once per searched region for all targets: BGR -> HSV. HSV
//!    because the table-top light changes in brightness (vignetting, flicker, shadows) far
//!    more than in colour, and a multiplicative brightness change moves V only: hue and
//!    saturation thresholds stay valid. (A chromaticity space would do as well; HSV is what
//!    OpenCV converts fastest and what the thesis tuned.)
//! 2. **Threshold** per target colour (`inRange`, hue wrapping through 0 for reds), AND the
//!    **track mask** (the track widened by a margin: objects of the car's colour off the
//!    track are ignored), then **dilate** and **erode** with a 3x3 kernel (one iteration
//!    each by default: each one moves a border by a pixel, the other moves it back). The
//!    default order is a closing (dilate first), not the thesis's opening: a 1:43 car's
//!    coloured body is a ring a few pixels wide around its dark windows, which an erosion
//!    first would cut into pieces, while speckles of the car's saturated colour are rare
//!    on asphalt and fail the size filter anyway. `morphology = "open"` restores the
//!    thesis's order.
//! 3. **Contours** (`findContours`, outer only: the car's windows are holes), `minAreaRect`
//!    per contour and a **size filter** in track metres (the rectangle's corners mapped by
//!    the calibration), the best candidate by size and distance from the prediction.
//! 4. **Position and heading**: the centroid and the long-axis angle come from the
//!    contour's area moments rather than from the rectangle: they use every boundary pixel,
//!    so they are sub-pixel (the rectangle's angle jumps by a pixel's worth, ~1.5 deg on a
//!    40-pixel car). The centre goes to track metres by the calibration at the target's roof
//!    height; the axis is mapped too, and the half-turn is resolved by the caller
//!    ([`crate::tracker`], section 1.2.3).
//!
//! **Acquisition** (a search of the full frame). Every blob of the target's colour whose
//! size matches is a candidate, with its [`Quality`]. A candidate *cut by the track mask* (pixels
//! of its colour continue outside the mask next to it: a larger object that only the mask's
//! edge trimmed to car size, such as a disc of the car's colour beside the border) is never
//! taken: a car on the track, or up to `track_margin_m` off it, lies wholly inside the mask.
//! Candidates at a spot the tracker has ruled out ([`Pipeline::set_excluded`]) are skipped.
//! Of the rest the best is taken, a candidate whose centre is on the track always before one
//! beyond the borders (in the mask's margin); the tracker decides what to do with the latter
//! ([`crate::tracker`]). Every candidate is kept ([`Pipeline::candidates`]) with the scan's
//! tallies ([`Pipeline::scan`]), so the tracker can keep rival hypotheses and say why a
//! target is not found.
//!
//! **Search regions.** A target with a prediction is searched only in a square region of
//! interest around it, at full resolution. Without one (first frame, lost, or not found in
//! its region) the whole frame is searched at `full_frame_scale` (half resolution by
//! default: 4x fewer pixels), and each coarse find is refined by a region pass at full
//! resolution, so every measurement is a full-resolution one.

use opencv::core::{self, Mat, Point, Rect, Scalar, Size, Vector};
use opencv::imgproc;
use opencv::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::Instant;
use thiserror::Error;

use crate::calibration::Calibration;
use racecars_track::Track;

/// What a target is to the VCU.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// The controlled car (exactly one).
    #[default]
    Car,
    /// Another car, reported in the obstacle list.
    Obstacle,
}

/// One coloured object to find.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetConfig {
    /// Name for logs and overlays.
    pub name: String,
    /// Controlled car or obstacle.
    #[serde(default)]
    pub role: Role,
    /// Id sent to the VCU: an obstacle's id, or a controlled car's car id (the estimate's
    /// `car_id`; 0 for the one car of a single-car run; a race's cars 0 to N - 1, as the
    /// simulator numbers them). Unique across all targets.
    #[serde(default)]
    pub id: u32,
    /// Lower HSV bound (OpenCV scale: H 0-179, S and V 0-255). A lower hue above the
    /// upper one wraps through 0 (reds).
    pub hsv_min: [u8; 3],
    /// Upper HSV bound.
    pub hsv_max: [u8; 3],
    /// Body length as seen from above, m.
    pub length_m: f64,
    /// Body width, m.
    pub width_m: f64,
    /// Accepted relative size deviation (motion blur lengthens, erosion shrinks).
    #[serde(default = "default_size_tolerance")]
    pub size_tolerance: f64,
    /// Height of the coloured top face above the track, m (parallax correction).
    #[serde(default)]
    pub roof_height_m: f64,
}

fn default_size_tolerance() -> f64 {
    0.4
}

/// The order of the morphological operations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Morphology {
    /// Dilate, then erode: closes gaps and thin holes (the default).
    #[default]
    Close,
    /// Erode, then dilate: removes specks (the thesis's order).
    Open,
}

/// Settings of the pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PipelineConfig {
    /// Order of erosion and dilation.
    pub morphology: Morphology,
    /// Scale of the full-frame search (1 = full resolution).
    pub full_frame_scale: f64,
    /// Erosion iterations (3x3).
    pub erode_iterations: u32,
    /// Dilation iterations (3x3).
    pub dilate_iterations: u32,
    /// Half side of a region of interest, m (converted to pixels at the prediction).
    pub roi_half_m: f64,
    /// Margin around the track borders inside which targets are accepted, m.
    pub track_margin_m: f64,
    /// Apply the track mask at all.
    pub use_track_mask: bool,
    /// An obstacle not seen (lost, or never found) is looked for in the full frame only
    /// every this many frames, so that a configured obstacle colour with no car on the
    /// table does not cost a full-frame search per frame. The controlled car is looked
    /// for in every frame.
    pub obstacle_search_every: u32,
    /// While the car is tracked, its whole frame is scanned again for rival candidates every
    /// this many frames (a locked target is re-checked: [`crate::tracker`]); 0 never.
    pub recheck_every: u32,
    /// ... and every this many frames during the first `recheck_fast_frames` after a lock,
    /// when a wrong lock is likeliest (a still object taken before the car moved).
    pub recheck_fast_every: u32,
    /// The frames after a lock with the faster re-check.
    pub recheck_fast_frames: u32,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        Self {
            morphology: Morphology::Close,
            full_frame_scale: 0.5,
            erode_iterations: 1,
            dilate_iterations: 1,
            roi_half_m: 0.12,
            track_margin_m: 0.05,
            use_track_mask: true,
            obstacle_search_every: 10,
            recheck_every: 200,
            recheck_fast_every: 4,
            recheck_fast_frames: 100,
        }
    }
}

/// Why a pipeline cannot be built or run.
#[derive(Debug, Error)]
pub enum DetectError {
    /// A setting is out of range; `key` names it.
    #[error("`{key}`: {message}")]
    Config {
        /// The key, e.g. `targets[1].length_m`.
        key: String,
        /// What is wrong.
        message: String,
    },
    /// The frame is not 8-bit BGR or has another size than the pipeline's.
    #[error("frame: {0}")]
    Frame(String),
    /// OpenCV failed.
    #[error("opencv: {0}")]
    OpenCv(#[from] opencv::Error),
}

/// How well a found blob matches its target, beyond passing the size filter.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Quality {
    /// Relative size error: `sqrt(dl^2 + dw^2)`, `dl` and `dw` the length's and width's
    /// deviations relative to the target's (the size filter passes each up to
    /// `size_tolerance`).
    pub size_error: f64,
    /// The blob's area over its minimum-area rectangle's: a car's body seen from above is
    /// near 1 (0.85-0.95 with rounded corners; its windows are holes inside the outer
    /// contour, which does not count them out), a disc's segment or a ragged patch less.
    pub fill: f64,
    /// Pixels of the target's colour continue outside the track mask next to the blob: an
    /// object larger than the blob, trimmed by the mask's edge.
    pub truncated: bool,
    /// The blob's centre lies beyond the track's borders (more than 1 cm into the margin).
    pub beyond_border: bool,
}

/// The tallies of the last full-frame scan for one target: what there was of its colour
/// and size, for the reasons a target is not found.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Scan {
    /// Pixels of the target's colour inside the track mask (at the scan's scale).
    pub colour_px: u64,
    /// Blobs of its colour (of at least 4 scan pixels) inside the mask.
    pub blobs: u32,
    /// The blob whose size came closest to the target's, length and width in m (`None`: no
    /// blob).
    pub closest_size_m: Option<[f64; 2]>,
    /// Blobs of the right size cut by the track mask's edge (never taken).
    pub truncated: u32,
    /// Blobs of the right size at a spot the tracker ruled out.
    pub excluded: u32,
    /// Candidates kept (right size, not truncated, not excluded).
    pub candidates: u32,
}

/// How many candidates a scan keeps per target (the best ones).
pub const MAX_CANDIDATES: usize = 8;
/// How many ruled-out spots the tracker may set per target.
pub const MAX_EXCLUDED: usize = 4;
/// A candidate within this distance of a ruled-out spot is skipped, m.
pub const EXCLUDED_RADIUS_M: f64 = 0.03;

/// A found target, in full-resolution pixels and track metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// Centroid, pixels.
    pub pixel: [f64; 2],
    /// Minimum-area rectangle: centre (px), size (px), angle (deg), for overlays.
    pub rect: core::RotatedRect,
    /// Centre on the track, m.
    pub track: [f64; 2],
    /// Long-axis direction on the track, rad, in (-pi/2, pi/2] (the half-turn is open).
    pub axis: f64,
    /// Size on the track: length and width, m.
    pub size_m: [f64; 2],
    /// Contour area, px^2.
    pub area_px: f64,
    /// How well it matches (see [`Quality`]).
    pub quality: Quality,
}

/// Where to look for one target this frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Search {
    /// Around this track point (the filter's prediction).
    Near([f64; 2]),
    /// Everywhere.
    Everywhere,
    /// Not at all (the target is disabled).
    Skip,
    /// Around this track point, and also a scan of the full frame for rival candidates
    /// ([`Pipeline::candidates`]); the measurement comes from the region alone.
    NearAndScan([f64; 2]),
}

/// Phase times of one frame's detection, s (Figure 1.8's split).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct DetectPhases {
    /// Resize and BGR -> HSV.
    pub convert_s: f64,
    /// inRange, track mask, erode, dilate.
    pub threshold_s: f64,
    /// findContours, minAreaRect, moments, size filter, mapping.
    pub contours_s: f64,
    /// Whether any target needed the full frame.
    pub full_frame: bool,
}

/// The pipeline with its working images (allocated once for the frame size).
pub struct Pipeline {
    cfg: PipelineConfig,
    targets: Vec<TargetConfig>,
    calibration: Calibration,
    size: Size,
    window: Rect,
    small_size: Size,
    track_mask: Mat,
    track_mask_small: Mat,
    /// 255 within 1 cm of the track's borders (for [`Quality::beyond_border`]), full
    /// resolution, at the roof height of the mask.
    inside_mask: Mat,
    kernel: Mat,
    small: Mat,
    hsv: Mat,
    mask: Mat,
    mask2: Mat,
    masked: Mat,
    region: Mat,
    chroma: Mat,
    contours: Vector<Vector<Point>>,
    work: Mat,
    candidates: Vec<Vec<Detection>>,
    scans: Vec<Scan>,
    excluded: Vec<[Option<[f64; 2]>; MAX_EXCLUDED]>,
    results: Vec<Option<Detection>>,
    coarse: Vec<Option<[f64; 2]>>,
    searched: Vec<bool>,
    rois: Vec<Option<(Rect, [f64; 2])>>,
    needs_full: Vec<bool>,
}

fn config_err(key: impl Into<String>, message: impl Into<String>) -> DetectError {
    DetectError::Config {
        key: key.into(),
        message: message.into(),
    }
}

impl Pipeline {
    /// A pipeline for `width` x `height` BGR frames. The track mask is drawn from `track`
    /// through the calibration (at the lowest roof height of the targets).
    pub fn new(
        cfg: PipelineConfig,
        targets: Vec<TargetConfig>,
        calibration: Calibration,
        track: &Track,
        width: u32,
        height: u32,
    ) -> Result<Self, DetectError> {
        validate(&cfg, &targets)?;
        if width < 16 || height < 16 || width > 16384 || height > 16384 {
            return Err(config_err(
                "camera size",
                format!("{width}x{height} is not a usable frame size"),
            ));
        }
        let size = Size::new(width as i32, height as i32);
        let roof = targets
            .iter()
            .map(|t| t.roof_height_m)
            .fold(f64::INFINITY, f64::min);
        let track_mask = draw_track_mask(track, &calibration, size, cfg.track_margin_m, roof)?;
        let inside_mask = draw_track_mask(track, &calibration, size, 0.01, roof)?;
        // The full-frame search covers the track mask's bounding box (nothing outside it
        // can be found): on a wide, flat track that is half the picture. Grown by 3 pixels
        // of the search's scale, so that an object of a target's colour that the mask's edge
        // cuts is seen to continue beyond it (`Quality::truncated`).
        let window = if cfg.use_track_mask {
            let r = imgproc::bounding_rect(&track_mask)?;
            if r.width < 8 || r.height < 8 {
                return Err(config_err(
                    "calibration",
                    "the track is not in the picture (its mask is empty)",
                ));
            }
            let pad = (3.0 / cfg.full_frame_scale).ceil() as i32;
            let (x0, y0) = ((r.x - pad).max(0), (r.y - pad).max(0));
            let x1 = (r.x + r.width + pad).min(size.width);
            let y1 = (r.y + r.height + pad).min(size.height);
            Rect::new(x0, y0, x1 - x0, y1 - y0)
        } else {
            Rect::new(0, 0, size.width, size.height)
        };
        // With an integer factor 1/scale, align the window to it: resizing by exactly 1/n
        // takes OpenCV's fast path (twice as fast as a fractional ratio).
        let inv = 1.0 / cfg.full_frame_scale;
        let window = if (inv - inv.round()).abs() < 1e-9 && inv.round() >= 2.0 {
            let n = inv.round() as i32;
            let x0 = window.x / n * n;
            let y0 = window.y / n * n;
            let x1 = ((window.x + window.width + n - 1) / n * n).min(size.width / n * n);
            let y1 = ((window.y + window.height + n - 1) / n * n).min(size.height / n * n);
            Rect::new(x0, y0, x1 - x0, y1 - y0)
        } else {
            window
        };
        let small_size = Size::new(
            ((window.width as f64 * cfg.full_frame_scale).round() as i32).max(8),
            ((window.height as f64 * cfg.full_frame_scale).round() as i32).max(8),
        );
        let mut track_mask_small = Mat::default();
        imgproc::resize(
            &Mat::roi(&track_mask, window)?,
            &mut track_mask_small,
            small_size,
            0.0,
            0.0,
            imgproc::INTER_NEAREST,
        )?;
        let kernel = imgproc::get_structuring_element(
            imgproc::MORPH_RECT,
            Size::new(3, 3),
            Point::new(-1, -1),
        )?;
        let n = targets.len();
        Ok(Self {
            cfg,
            targets,
            calibration,
            size,
            window,
            small_size,
            track_mask,
            inside_mask,
            track_mask_small,
            kernel,
            small: Mat::default(),
            hsv: Mat::default(),
            mask: Mat::default(),
            mask2: Mat::default(),
            masked: Mat::default(),
            region: Mat::default(),
            chroma: Mat::default(),
            contours: Vector::new(),
            work: Mat::default(),
            candidates: (0..n).map(|_| Vec::with_capacity(MAX_CANDIDATES)).collect(),
            scans: vec![Scan::default(); n],
            excluded: vec![[None; MAX_EXCLUDED]; n],
            results: vec![None; n],
            coarse: vec![None; n],
            searched: vec![false; n],
            rois: vec![None; n],
            needs_full: vec![false; n],
        })
    }

    /// The targets, in the order of [`Self::detect`]'s results.
    pub fn targets(&self) -> &[TargetConfig] {
        &self.targets
    }

    /// The candidates of target `i`'s last full-frame scan, best first (empty when it was
    /// not scanned; see the module docs).
    pub fn candidates(&self, i: usize) -> &[Detection] {
        self.candidates.get(i).map_or(&[], |c| c.as_slice())
    }

    /// The tallies of target `i`'s last full-frame scan.
    pub fn scan(&self, i: usize) -> Scan {
        self.scans.get(i).copied().unwrap_or_default()
    }

    /// Spots where target `i` is not to be taken (the tracker's ruled-out still objects):
    /// a scan skips a candidate within [`EXCLUDED_RADIUS_M`] of one. At most
    /// [`MAX_EXCLUDED`]; more are ignored.
    pub fn set_excluded(&mut self, i: usize, spots: &[[f64; 2]]) {
        if let Some(e) = self.excluded.get_mut(i) {
            *e = [None; MAX_EXCLUDED];
            for (slot, p) in e.iter_mut().zip(spots) {
                *slot = Some(*p);
            }
        }
    }

    /// The calibration in use.
    pub fn calibration(&self) -> &Calibration {
        &self.calibration
    }

    /// The configuration.
    pub fn config(&self) -> &PipelineConfig {
        &self.cfg
    }

    /// The track mask (255 where targets are accepted), full resolution.
    pub fn track_mask(&self) -> &Mat {
        &self.track_mask
    }

    /// The region of interest around a track point for target `i`, in pixels (clamped to
    /// the frame), or `None` when the point is not in view.
    pub fn roi_for(&self, i: usize, p: [f64; 2]) -> Option<Rect> {
        let t = self.targets.get(i)?;
        let h = t.roof_height_m;
        let c = self.calibration.track_to_pixel(p, h)?;
        let e = self.calibration.track_to_pixel([p[0] + 0.01, p[1]], h)?;
        let n = self.calibration.track_to_pixel([p[0], p[1] + 0.01], h)?;
        // Pixels per metre here, the larger axis (perspective and distortion differ by axis).
        let ppm = 100.0 * dist(c, e).max(dist(c, n));
        let half = (self.cfg.roi_half_m * ppm).ceil();
        if !(c[0].is_finite() && c[1].is_finite() && half.is_finite()) {
            return None;
        }
        let x0 = (c[0] - half).floor().max(0.0);
        let y0 = (c[1] - half).floor().max(0.0);
        let x1 = (c[0] + half).ceil().min(self.size.width as f64);
        let y1 = (c[1] + half).ceil().min(self.size.height as f64);
        if x1 - x0 < 4.0 || y1 - y0 < 4.0 {
            return None;
        }
        Some(Rect::new(
            x0 as i32,
            y0 as i32,
            (x1 - x0) as i32,
            (y1 - y0) as i32,
        ))
    }

    /// Finds the targets in a BGR frame; `search[i]` says where to look for target `i`
    /// (missing entries: everywhere). Returns one entry per target.
    pub fn detect(
        &mut self,
        frame: &Mat,
        search: &[Search],
        phases: &mut DetectPhases,
    ) -> Result<&[Option<Detection>], DetectError> {
        if frame.typ() != core::CV_8UC3 {
            return Err(DetectError::Frame(format!(
                "expected 8-bit BGR (CV_8UC3), got type {}",
                frame.typ()
            )));
        }
        if frame.cols() != self.size.width || frame.rows() != self.size.height {
            return Err(DetectError::Frame(format!(
                "expected {}x{}, got {}x{}",
                self.size.width,
                self.size.height,
                frame.cols(),
                frame.rows()
            )));
        }
        *phases = DetectPhases::default();
        let n = self.targets.len();
        for i in 0..n {
            self.results[i] = None;
            self.coarse[i] = None;
            self.searched[i] = false;
        }
        // Each target's region at its prediction, once per frame; the targets without a
        // usable one (and not skipped) are searched in the full frame.
        let mut need_full = false;
        for i in 0..n {
            let s = search.get(i).copied().unwrap_or(Search::Everywhere);
            self.rois[i] = match s {
                Search::Near(p) | Search::NearAndScan(p) => self.roi_for(i, p).map(|r| (r, p)),
                _ => None,
            };
            self.needs_full[i] = (self.rois[i].is_none() && s != Search::Skip)
                || matches!(s, Search::NearAndScan(_));
            need_full |= self.needs_full[i];
        }
        if need_full {
            phases.full_frame = true;
            self.full_frame_pass(frame, None, phases)?;
        }
        for i in 0..n {
            // A coarse find is searched around (an acquisition: a candidate cut by the mask
            // is not taken there either); otherwise the prediction's region.
            let scanned = matches!(search.get(i), Some(Search::NearAndScan(_)));
            let (region, acquire) = match self.coarse[i] {
                Some(q) if !scanned => (self.roi_for(i, q).map(|r| (r, q)), true),
                _ => (self.rois[i], false),
            };
            let Some((rect, p)) = region else { continue };
            self.results[i] = self.roi_pass(frame, i, rect, p, acquire, phases)?;
            // Not in its region: the full frame once more (found coarse if it is anywhere),
            // unless this target was already searched there this frame. The region passes
            // have overwritten the converted frame, so it is converted again.
            if self.results[i].is_none() && !self.searched[i] {
                phases.full_frame = true;
                self.full_frame_pass(frame, Some(i), phases)?;
                if let Some(q) = self.coarse[i]
                    && let Some(rect) = self.roi_for(i, q)
                {
                    self.results[i] = self.roi_pass(frame, i, rect, q, true, phases)?;
                }
            }
        }
        Ok(&self.results)
    }

    /// Converts the full frame (the search window at `full_frame_scale`) and finds coarse
    /// positions: of target `only`, or of every target that needs the full frame.
    fn full_frame_pass(
        &mut self,
        frame: &Mat,
        only: Option<usize>,
        phases: &mut DetectPhases,
    ) -> Result<(), DetectError> {
        let t0 = Instant::now();
        self.convert_full(frame)?;
        phases.convert_s += t0.elapsed().as_secs_f64();
        for i in 0..self.targets.len() {
            if only.map_or(self.needs_full[i], |k| k == i) {
                self.coarse_find(i, phases)?;
            }
        }
        Ok(())
    }

    fn convert_full(&mut self, frame: &Mat) -> Result<(), DetectError> {
        let window = Mat::roi(frame, self.window)?;
        if self.small_size == self.window.size() {
            imgproc::cvt_color(&window, &mut self.hsv, imgproc::COLOR_BGR2HSV, 0)?;
        } else {
            imgproc::resize(
                &window,
                &mut self.small,
                self.small_size,
                0.0,
                0.0,
                imgproc::INTER_AREA,
            )?;
            imgproc::cvt_color(&self.small, &mut self.hsv, imgproc::COLOR_BGR2HSV, 0)?;
        }
        Ok(())
    }

    /// Coarse find of target `i` in the converted (scaled) full frame: its centre on the
    /// track, in `self.coarse[i]`.
    fn coarse_find(&mut self, i: usize, phases: &mut DetectPhases) -> Result<(), DetectError> {
        let t1 = Instant::now();
        let mask = self.cfg.use_track_mask.then_some(&self.track_mask_small);
        let t2 = segment(
            &self.hsv,
            &self.targets[i],
            mask,
            &self.kernel,
            &self.cfg,
            [
                &mut self.mask,
                &mut self.mask2,
                &mut self.work,
                &mut self.masked,
            ],
            &mut self.contours,
            (Point::new(0, 0), imgproc::CHAIN_APPROX_SIMPLE),
        )?;
        let colour_px = core::count_non_zero(&self.mask2)? as u64;
        phases.threshold_s += (t2 - t1).as_secs_f64();
        // Scaled-frame pixel (i) covers full pixels [i/s, (i+1)/s): centre (i + 0.5)/s - 0.5.
        let sx = self.window.width as f64 / self.small_size.width as f64;
        let sy = self.window.height as f64 / self.small_size.height as f64;
        let (ox, oy) = (self.window.x as f64, self.window.y as f64);
        let to_full = |p: [f64; 2]| [ox + (p[0] + 0.5) * sx - 0.5, oy + (p[1] + 0.5) * sy - 0.5];
        let mut scan = Scan {
            colour_px,
            ..Scan::default()
        };
        let best = best_candidate(
            &Blobs {
                contours: &self.contours,
                colour: &self.mask,
                track_mask: self.cfg.use_track_mask.then_some(&self.track_mask_small),
                offset: Point::new(0, 0),
            },
            &Judge {
                target: &self.targets[i],
                cal: &self.calibration,
                inside: &self.inside_mask,
                excluded: &self.excluded[i],
            },
            None,
            true,
            to_full,
            (sx * sy).sqrt(),
            Some((&mut self.candidates[i], &mut scan)),
        )?;
        self.scans[i] = scan;
        self.coarse[i] = best.map(|(_, d)| d.track);
        self.searched[i] = true;
        phases.contours_s += t2.elapsed().as_secs_f64();
        Ok(())
    }

    #[allow(clippy::too_many_arguments)]
    fn roi_pass(
        &mut self,
        frame: &Mat,
        i: usize,
        rect: Rect,
        near: [f64; 2],
        acquire: bool,
        phases: &mut DetectPhases,
    ) -> Result<Option<Detection>, DetectError> {
        let t0 = Instant::now();
        let roi = Mat::roi(frame, rect)?;
        imgproc::cvt_color(&roi, &mut self.hsv, imgproc::COLOR_BGR2HSV, 0)?;
        let t1 = Instant::now();
        phases.convert_s += (t1 - t0).as_secs_f64();
        let mask_roi = Mat::roi(&self.track_mask, rect)?;
        let t2 = segment(
            &self.hsv,
            &self.targets[i],
            self.cfg.use_track_mask.then_some(&mask_roi),
            &self.kernel,
            &self.cfg,
            [
                &mut self.mask,
                &mut self.mask2,
                &mut self.work,
                &mut self.masked,
            ],
            &mut self.contours,
            (Point::new(rect.x, rect.y), imgproc::CHAIN_APPROX_NONE),
        )?;
        phases.threshold_s += (t2 - t1).as_secs_f64();
        let found = best_candidate(
            &Blobs {
                contours: &self.contours,
                colour: &self.mask,
                track_mask: self.cfg.use_track_mask.then_some(&mask_roi),
                offset: Point::new(rect.x, rect.y),
            },
            &Judge {
                target: &self.targets[i],
                cal: &self.calibration,
                inside: &self.inside_mask,
                excluded: &self.excluded[i],
            },
            Some(near),
            acquire,
            |p| p,
            1.0,
            None,
        )?;
        let refined = match found {
            Some((index, d)) => Some(self.refine(rect, index, i, d)?),
            None => None,
        };
        phases.contours_s += t2.elapsed().as_secs_f64();
        Ok(refined)
    }

    /// Sub-pixel centre and axis: moments, taken on the track plane, of the chroma
    /// `max - min` of B, G, R (in OpenCV's HSV, `S V / 255`) over the chosen blob grown by a
    /// pixel. A pixel that is part car, part grey asphalt has a chroma in proportion to the
    /// car's share of it, so the edge pixels that the binary mask rounds to 0 or 1 count by
    /// their true coverage (on a car 10 pixels wide that is most of the heading's
    /// precision); the dark windows and wheels weigh little either way. The pixel-space
    /// covariance is carried to the track plane through the map's local Jacobian, so a
    /// tilted camera's perspective does not lean the axis (in pixel space it does, by up to
    /// 1.5 degrees at the image edges with a 3-degree tilt). Falls back to the contour's
    /// values when the weights vanish.
    fn refine(
        &mut self,
        rect: Rect,
        index: usize,
        target: usize,
        d: Detection,
    ) -> Result<Detection, DetectError> {
        let size = rect.size();
        if self.region.size()? != size {
            self.region = Mat::new_size_with_default(size, core::CV_8UC1, Scalar::all(0.0))?;
        } else {
            self.region.set_to(&Scalar::all(0.0), &core::no_array())?;
        }
        imgproc::draw_contours(
            &mut self.region,
            &self.contours,
            index as i32,
            Scalar::all(255.0),
            imgproc::FILLED,
            imgproc::LINE_8,
            &core::no_array(),
            i32::MAX,
            Point::new(-rect.x, -rect.y),
        )?;
        imgproc::dilate(
            &self.region,
            &mut self.mask2,
            &self.kernel,
            Point::new(-1, -1),
            1,
            core::BORDER_CONSTANT,
            imgproc::morphology_default_border_value()?,
        )?;
        core::extract_channel(&self.hsv, &mut self.mask, 1)?;
        core::extract_channel(&self.hsv, &mut self.masked, 2)?;
        core::multiply(
            &self.mask,
            &self.masked,
            &mut self.chroma,
            1.0 / 255.0,
            core::CV_32F,
        )?;
        let (Ok(chroma), Ok(region)) = (
            self.chroma.data_typed::<f32>(),
            self.mask2.data_typed::<u8>(),
        ) else {
            return Ok(d);
        };
        let h = self.targets[target].roof_height_m;
        let cols = size.width as usize;
        // Pixel-space moments about the contour's centroid.
        let (u0, v0) = (d.pixel[0] - rect.x as f64, d.pixel[1] - rect.y as f64);
        let (mut sw, mut su, mut sv, mut suu, mut svv, mut suv) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        for (k, (&w, &inside)) in chroma.iter().zip(region).enumerate() {
            if inside == 0 || w <= 0.0 {
                continue;
            }
            let (u, v, w) = ((k % cols) as f64 - u0, (k / cols) as f64 - v0, w as f64);
            sw += w;
            su += w * u;
            sv += w * v;
            suu += w * u * u;
            svv += w * v * v;
            suv += w * u * v;
        }
        if !(sw.is_finite() && sw > 1.0) {
            return Ok(d);
        }
        let (mu, mv) = (su / sw, sv / sw);
        let centroid = [d.pixel[0] + mu, d.pixel[1] + mv];
        let (cuu, cvv, cuv) = (suu / sw - mu * mu, svv / sw - mv * mv, suv / sw - mu * mv);
        // The map's Jacobian at the centroid (central differences over +-2 px): over a car's
        // few dozen pixels the pixel -> track map is affine to well under a thousandth, so
        // the track-plane covariance is J C J^T.
        let map = |du: f64, dv: f64| {
            self.calibration
                .pixel_to_track([centroid[0] + du, centroid[1] + dv], h)
        };
        let (Some(c), Some(xp), Some(xm), Some(yp), Some(ym)) = (
            map(0.0, 0.0),
            map(2.0, 0.0),
            map(-2.0, 0.0),
            map(0.0, 2.0),
            map(0.0, -2.0),
        ) else {
            return Ok(d);
        };
        let j = [
            [(xp[0] - xm[0]) / 4.0, (yp[0] - ym[0]) / 4.0],
            [(xp[1] - xm[1]) / 4.0, (yp[1] - ym[1]) / 4.0],
        ];
        let cov = [[cuu, cuv], [cuv, cvv]];
        let mut t = [[0.0; 2]; 2];
        for r in 0..2 {
            for q in 0..2 {
                let mut acc = 0.0;
                for a in 0..2 {
                    for b in 0..2 {
                        acc += j[r][a] * cov[a][b] * j[q][b];
                    }
                }
                t[r][q] = acc;
            }
        }
        let mut axis = 0.5 * (2.0 * t[0][1]).atan2(t[0][0] - t[1][1]);
        if axis > std::f64::consts::FRAC_PI_2 {
            axis -= std::f64::consts::PI;
        } else if axis <= -std::f64::consts::FRAC_PI_2 {
            axis += std::f64::consts::PI;
        }
        let track = c;
        let pixel = centroid;
        Ok(Detection {
            track,
            axis,
            pixel,
            ..d
        })
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Checks the settings and targets as [`Pipeline::new`] does, before any frame exists
/// (a service refuses a bad file at start-up, not at its first frame).
pub fn validate(cfg: &PipelineConfig, targets: &[TargetConfig]) -> Result<(), DetectError> {
    if !(cfg.full_frame_scale.is_finite()
        && cfg.full_frame_scale > 0.05
        && cfg.full_frame_scale <= 1.0)
    {
        return Err(config_err(
            "pipeline.full_frame_scale",
            format!("must be in (0.05, 1], got {}", cfg.full_frame_scale),
        ));
    }
    if cfg.erode_iterations > 5 || cfg.dilate_iterations > 5 {
        return Err(config_err(
            "pipeline.erode_iterations",
            "erode and dilate iterations above 5 move the borders too far",
        ));
    }
    if cfg.obstacle_search_every == 0 {
        return Err(config_err("pipeline.obstacle_search_every", "must be >= 1"));
    }
    if !(cfg.roi_half_m.is_finite() && cfg.roi_half_m > 0.0) {
        return Err(config_err("pipeline.roi_half_m", "must be finite and > 0"));
    }
    if !(cfg.track_margin_m.is_finite() && cfg.track_margin_m >= 0.0) {
        return Err(config_err(
            "pipeline.track_margin_m",
            "must be finite and >= 0",
        ));
    }
    if targets.is_empty() {
        return Err(config_err(
            "targets",
            "at least the controlled car is needed",
        ));
    }
    let cars = targets.iter().filter(|t| t.role == Role::Car).count();
    if cars == 0 {
        return Err(config_err(
            "targets",
            "at least one target must have role = \"car\" (the controlled car; a race has one \
             per car, each with its car id as `id`)",
        ));
    }
    // Ids are one space: a car's estimate lists every other target under its id.
    for (k, t) in targets.iter().enumerate() {
        if let Some(j) = targets[..k].iter().position(|u| u.id == t.id) {
            return Err(config_err(
                format!("targets[{k}].id"),
                format!(
                    "id {} is also targets[{j}]'s (`{}`): every car and obstacle needs its own \
                     (the controlled car alone is 0 by default)",
                    t.id, targets[j].name
                ),
            ));
        }
    }
    if targets.len() > 1 + racecars_protocol::MAX_OBSTACLES {
        return Err(config_err(
            "targets",
            format!("at most {} targets", 1 + racecars_protocol::MAX_OBSTACLES),
        ));
    }
    for (k, t) in targets.iter().enumerate() {
        let key = |f: &str| format!("targets[{k}].{f}");
        for (f, v) in [("length_m", t.length_m), ("width_m", t.width_m)] {
            if !(v.is_finite() && v > 0.0 && v < 2.0) {
                return Err(config_err(key(f), format!("must be in (0, 2) m, got {v}")));
            }
        }
        if !(t.size_tolerance.is_finite() && t.size_tolerance > 0.0 && t.size_tolerance < 1.0) {
            return Err(config_err(key("size_tolerance"), "must be in (0, 1)"));
        }
        if !(t.roof_height_m.is_finite() && t.roof_height_m >= 0.0 && t.roof_height_m < 0.5) {
            return Err(config_err(key("roof_height_m"), "must be in [0, 0.5) m"));
        }
        if t.hsv_min[0] > 179 || t.hsv_max[0] > 179 {
            return Err(config_err(key("hsv_min"), "hue is 0-179 in OpenCV's scale"));
        }
        if t.hsv_min[1] > t.hsv_max[1] || t.hsv_min[2] > t.hsv_max[2] {
            return Err(config_err(
                key("hsv_min"),
                "saturation and value minima must not exceed the maxima",
            ));
        }
    }
    Ok(())
}

/// inRange (with hue wrap) into `bufs[0]`, AND the track mask into `bufs[1]`, erode and
/// dilate in the configured order (through `bufs[2]`) into `bufs[3]`, then the outer contours
/// of the result into `contours` (offset and chain approximation as given). Returns the
/// instant between the two, for the phase times. `bufs[0]` keeps the colour before the mask
/// (for [`Quality::truncated`]), `bufs[1]` the colour inside it (for [`Scan::colour_px`]).
#[allow(clippy::too_many_arguments)]
fn segment<M: core::ToInputArray>(
    hsv: &Mat,
    t: &TargetConfig,
    track_mask: Option<&M>,
    kernel: &Mat,
    cfg: &PipelineConfig,
    bufs: [&mut Mat; 4],
    contours: &mut Vector<Vector<Point>>,
    (offset, approx): (Point, i32),
) -> Result<Instant, DetectError> {
    let [mask, mask2, work, out] = bufs;
    let lo = |h: u8| Scalar::new(h as f64, t.hsv_min[1] as f64, t.hsv_min[2] as f64, 0.0);
    let hi = |h: u8| Scalar::new(h as f64, t.hsv_max[1] as f64, t.hsv_max[2] as f64, 0.0);
    if t.hsv_min[0] <= t.hsv_max[0] {
        core::in_range(hsv, &lo(t.hsv_min[0]), &hi(t.hsv_max[0]), mask)?;
    } else {
        core::in_range(hsv, &lo(t.hsv_min[0]), &hi(179), work)?;
        core::in_range(hsv, &lo(0), &hi(t.hsv_max[0]), mask2)?;
        core::bitwise_or(&*work, &*mask2, mask, &core::no_array())?;
    }
    if let Some(m) = track_mask {
        core::bitwise_and(&*mask, m, mask2, &core::no_array())?;
    } else {
        mask.copy_to(mask2)?;
    }
    let border = imgproc::morphology_default_border_value()?;
    let anchor = Point::new(-1, -1);
    let (e, d) = (cfg.erode_iterations as i32, cfg.dilate_iterations as i32);
    // mask2 -> work -> out, the two operations in the configured order (0 iterations: copy).
    let op = |src: &Mat, dst: &mut Mat, erode: bool| -> opencv::Result<()> {
        let n = if erode { e } else { d };
        if n == 0 {
            src.copy_to(dst)
        } else if erode {
            imgproc::erode(src, dst, kernel, anchor, n, core::BORDER_CONSTANT, border)
        } else {
            imgproc::dilate(src, dst, kernel, anchor, n, core::BORDER_CONSTANT, border)
        }
    };
    let erode_first = cfg.morphology == Morphology::Open;
    op(mask2, work, erode_first)?;
    op(work, out, !erode_first)?;
    let mid = Instant::now();
    contours.clear();
    imgproc::find_contours(&*out, contours, imgproc::RETR_EXTERNAL, approx, offset)?;
    Ok(mid)
}

/// The segmented blobs of one pass and the images they came from.
struct Blobs<'a, M> {
    contours: &'a Vector<Vector<Point>>,
    /// The target's colour before the track mask, in the pass's pixels.
    colour: &'a Mat,
    /// The track mask over the same pixels (`None`: no mask in use).
    track_mask: Option<&'a M>,
    /// Contour coordinates minus this are the images' pixels.
    offset: Point,
}

/// What a blob is judged against.
struct Judge<'a> {
    target: &'a TargetConfig,
    cal: &'a Calibration,
    /// 255 within 1 cm of the borders, full-resolution pixels.
    inside: &'a Mat,
    excluded: &'a [Option<[f64; 2]>; MAX_EXCLUDED],
}

/// Whether pixels of the colour lie outside the track mask next to the blob (within 2
/// pixels of its bounding box): at least 3 of them and a tenth of the blob's area.
fn truncated_by_mask<M: MatTraitConst>(
    blobs: &Blobs<'_, M>,
    contour: &Vector<Point>,
    area: f64,
) -> Result<bool, DetectError> {
    let Some(track) = blobs.track_mask else {
        return Ok(false);
    };
    let r = imgproc::bounding_rect(contour)?;
    let (cols, rows) = (blobs.colour.cols(), blobs.colour.rows());
    let x0 = (r.x - blobs.offset.x - 2).max(0);
    let y0 = (r.y - blobs.offset.y - 2).max(0);
    let x1 = (r.x - blobs.offset.x + r.width + 2).min(cols);
    let y1 = (r.y - blobs.offset.y + r.height + 2).min(rows);
    let mut outside = 0u32;
    for y in y0..y1 {
        // Row slices: one bounds check per row.
        let (c, m) = (blobs.colour.at_row::<u8>(y)?, track.at_row::<u8>(y)?);
        let (a, b) = (x0 as usize, x1.max(x0) as usize);
        if let (Some(c), Some(m)) = (c.get(a..b), m.get(a..b)) {
            outside += c
                .iter()
                .zip(m)
                .filter(|(c, m)| **c != 0 && **m == 0)
                .count() as u32;
        }
    }
    Ok(outside >= 3 && f64::from(outside) >= 0.1 * area)
}

/// Whether a full-resolution pixel (a blob's centre) lies beyond the borders by more than
/// 1 cm: outside the mask of the track widened by 1 cm, drawn once (a lookup, not a
/// projection onto the centre line per candidate).
fn beyond_border(inside: &Mat, pixel: [f64; 2]) -> bool {
    let (x, y) = (pixel[0].round() as i32, pixel[1].round() as i32);
    if x < 0 || y < 0 || x >= inside.cols() || y >= inside.rows() {
        return true;
    }
    inside.at_2d::<u8>(y, x).is_ok_and(|v| *v == 0)
}

/// The contour that best matches the target (size, fill, place, and nearness to `near`),
/// measured. `to_full` maps contour pixels to full-resolution pixels; `px_scale` is the
/// full pixels per contour pixel. `acquire`: a new find, where a blob cut by the track mask
/// or at a ruled-out spot is not taken. With `keep`, every candidate is kept there (best
/// first, at most [`MAX_CANDIDATES`]) and the scan's tallies counted.
#[allow(clippy::too_many_arguments)]
fn best_candidate<M: MatTraitConst>(
    blobs: &Blobs<'_, M>,
    judge: &Judge<'_>,
    near: Option<[f64; 2]>,
    acquire: bool,
    to_full: impl Fn([f64; 2]) -> [f64; 2],
    px_scale: f64,
    mut keep: Option<(&mut Vec<Detection>, &mut Scan)>,
) -> Result<Option<(usize, Detection)>, DetectError> {
    let (t, cal) = (judge.target, judge.cal);
    let h = t.roof_height_m;
    let mut best: Option<(f64, usize, Detection)> = None;
    let mut closest = f64::INFINITY;
    if let Some((list, _)) = keep.as_mut() {
        list.clear();
    }
    // The kept list's scores, parallel to it (a fixed array: nothing allocated).
    let mut scores = [0.0f64; MAX_CANDIDATES];
    for (index, c) in blobs.contours.iter().enumerate() {
        if c.len() < 4 {
            continue;
        }
        let m = imgproc::moments(&c, false)?;
        if m.m00 < 4.0 {
            continue;
        }
        let rect = imgproc::min_area_rect(&c)?;
        let mut corners = [core::Point2f::default(); 4];
        rect.points(&mut corners)?;
        let mut tc = [[0.0; 2]; 4];
        let mut mapped = true;
        for (k, p) in corners.iter().enumerate() {
            match cal.pixel_to_track(to_full([p.x as f64, p.y as f64]), h) {
                Some(q) => tc[k] = q,
                None => mapped = false,
            }
        }
        if !mapped {
            continue;
        }
        let (a, b) = (dist(tc[0], tc[1]), dist(tc[1], tc[2]));
        // Contours run through boundary pixel centres: the blob is one (contour) pixel
        // longer and wider than the rectangle; each side grows by its metres per pixel.
        let (pa, pb) = (
            (corners[0].x - corners[1].x).hypot(corners[0].y - corners[1].y) as f64,
            (corners[1].x - corners[2].x).hypot(corners[1].y - corners[2].y) as f64,
        );
        let grow = |m: f64, p: f64| if p > 0.5 { m * (1.0 + 1.0 / p) } else { m };
        let (a, b) = (grow(a, pa), grow(b, pb));
        let (len, wid) = (a.max(b), a.min(b));
        let tol = t.size_tolerance;
        let dl = (len - t.length_m) / t.length_m;
        let dw = (wid - t.width_m) / t.width_m;
        if let Some((_, scan)) = keep.as_mut() {
            scan.blobs += 1;
            let e = dl * dl + dw * dw;
            if e < closest {
                closest = e;
                scan.closest_size_m = Some([len, wid]);
            }
        }
        if dl.abs() > tol || dw.abs() > tol {
            continue;
        }
        let truncated = truncated_by_mask(blobs, &c, m.m00)?;
        if truncated && acquire {
            if let Some((_, scan)) = keep.as_mut() {
                scan.truncated += 1;
            }
            continue;
        }
        let centroid = to_full([m.m10 / m.m00, m.m01 / m.m00]);
        let Some(track) = cal.pixel_to_track(centroid, h) else {
            continue;
        };
        if acquire
            && judge
                .excluded
                .iter()
                .flatten()
                .any(|e| dist(*e, track) < EXCLUDED_RADIUS_M)
        {
            if let Some((_, scan)) = keep.as_mut() {
                scan.excluded += 1;
            }
            continue;
        }
        // Long-axis angle of the area (second central moments), in pixel space.
        let ang = 0.5 * (2.0 * m.mu11).atan2(m.mu20 - m.mu02);
        let step = 5.0 * px_scale;
        let ahead = [
            centroid[0] + step * ang.cos(),
            centroid[1] + step * ang.sin(),
        ];
        let Some(q) = cal.pixel_to_track(ahead, h) else {
            continue;
        };
        let mut axis = (q[1] - track[1]).atan2(q[0] - track[0]);
        if axis > std::f64::consts::FRAC_PI_2 {
            axis -= std::f64::consts::PI;
        } else if axis <= -std::f64::consts::FRAC_PI_2 {
            axis += std::f64::consts::PI;
        }
        let rect_area = f64::from(rect.size.width) * f64::from(rect.size.height);
        let quality = Quality {
            size_error: (dl * dl + dw * dw).sqrt(),
            fill: if rect_area > 0.0 {
                (m.m00 / rect_area).min(1.0)
            } else {
                0.0
            },
            truncated,
            beyond_border: beyond_border(judge.inside, centroid),
        };
        // Size first; a poor fill (a ragged patch, a disc's segment) costs up to a 50 %
        // size error; a centre beyond the borders costs more than any size error passes, so
        // a candidate on the track always wins.
        let mut score = dl * dl + dw * dw + 0.25 * (0.9 - quality.fill).max(0.0) / 0.3;
        if quality.beyond_border {
            score += 2.0;
        }
        if truncated {
            score += 2.0;
        }
        if let Some(p) = near {
            // A car length away costs as much as a 100 % size error.
            score += (dist(track, p) / t.length_m).powi(2);
        }
        let rect_full = core::RotatedRect {
            center: {
                let c = to_full([rect.center.x as f64, rect.center.y as f64]);
                core::Point2f::new(c[0] as f32, c[1] as f32)
            },
            size: core::Size2f::new(
                rect.size.width * px_scale as f32,
                rect.size.height * px_scale as f32,
            ),
            angle: rect.angle,
        };
        let d = Detection {
            pixel: centroid,
            rect: rect_full,
            track,
            axis,
            size_m: [len, wid],
            area_px: m.m00 * px_scale * px_scale,
            quality,
        };
        if let Some((list, scan)) = keep.as_mut() {
            scan.candidates += 1;
            // Insert by score into the kept list, dropping the worst when it is full.
            let at = scores[..list.len()]
                .iter()
                .position(|&s| score < s)
                .unwrap_or(list.len());
            if at < MAX_CANDIDATES {
                if list.len() == MAX_CANDIDATES {
                    list.pop();
                }
                list.insert(at, d);
                scores.copy_within(at..MAX_CANDIDATES - 1, at + 1);
                scores[at] = score;
            }
        }
        if best.as_ref().is_none_or(|(s, _, _)| score < *s) {
            best = Some((score, index, d));
        }
    }
    Ok(best.map(|(_, i, d)| (i, d)))
}

/// 255 on the track widened by `margin` (borders sampled every 1 cm, mapped at `height`).
fn draw_track_mask(
    track: &Track,
    cal: &Calibration,
    size: Size,
    margin: f64,
    height: f64,
) -> Result<Mat, DetectError> {
    let mut mask = Mat::new_size_with_default(size, core::CV_8UC1, Scalar::all(0.0))?;
    let samples = track.samples(0.01);
    let n = samples.len();
    let to_px = |p: [f64; 2]| -> Option<Point> {
        let q = cal.track_to_pixel(p, height)?;
        // 4 fractional bits (shift = 4).
        let (x, y) = (q[0] * 16.0, q[1] * 16.0);
        if !(x.is_finite() && y.is_finite() && x.abs() < 1e8 && y.abs() < 1e8) {
            return None;
        }
        Some(Point::new(x.round() as i32, y.round() as i32))
    };
    let corner = |s: &racecars_track::TrackSample, right: bool| -> [f64; 2] {
        let p = if right {
            s.position + (s.width_right + margin) * s.normal
        } else {
            s.position - (s.width_left + margin) * s.normal
        };
        [p[0], p[1]]
    };
    let mut quad: Vector<Point> = Vector::with_capacity(4);
    for k in 0..n {
        let (a, b) = (&samples[k], &samples[(k + 1) % n]);
        quad.clear();
        let pts = [
            corner(a, false),
            corner(b, false),
            corner(b, true),
            corner(a, true),
        ];
        let mut ok = true;
        for p in pts {
            match to_px(p) {
                Some(q) => quad.push(q),
                None => ok = false,
            }
        }
        if ok {
            imgproc::fill_convex_poly(&mut mask, &quad, Scalar::all(255.0), imgproc::LINE_8, 4)?;
        }
    }
    Ok(mask)
}
