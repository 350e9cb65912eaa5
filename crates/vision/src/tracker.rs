//! One frame in, one [`StateEstimate`] out: the detection pipeline ([`crate::detect`]), the
//! heading's half-turn (section 1.2.3, [`crate::heading`]) and a Kalman filter per target
//! (eq 1.1-1.8, [`crate::kalman`]).
//!
//! **Half-turn.** The measured axis is turned to the candidate nearest the filter's
//! predicted heading. At the first find (and after Lost) there is no previous heading; the
//! thesis leaves that case open. Here the track's driving direction at the found point is
//! used: a car on the track points along it (a car parked backwards would be reported
//! backwards until it moves; the filter cannot tell either).
//!
//! **Velocities sent.** The filter's state holds world-frame velocities; the VCU's models
//! (eq 2.16-2.19, 2.35) need the body frame: `v_x = cos(theta) v_X + sin(theta) v_Y`,
//! `v_y = -sin(theta) v_X + cos(theta) v_Y` (rotation by -theta), yaw rate as estimated.
//! Obstacles are sent with world-frame velocities, as the protocol's `Obstacle` defines.
//!
//! **Search.** A target the filter tracks (or coasts) is searched near its prediction for
//! this frame's capture time; a lost or new one in the full frame (a lost obstacle only
//! every `obstacle_search_every` frames).
//!
//! **Acquisition and re-checks** (the controlled car). A full-frame scan never takes a blob
//! cut by the track mask ([`crate::detect`]). A candidate whose centre lies beyond the
//! track's borders is not taken either until it has moved [`RIVAL_MOVED_M`] from where it was
//! first seen (a car is driven on the track; a still object in the margin is not a car):
//! until then the car is reported Lost, with the reason. While the car is tracked, the whole
//! frame is scanned again every `recheck_fast_every` frames for the first
//! `recheck_fast_frames` after a lock and every `recheck_every` frames after that; the other
//! candidates found are kept as rivals (matched from scan to scan by position). When a rival
//! has been seen in two scans running and has moved [`RIVAL_MOVED_M`] while the locked target
//! has not moved since the rival was first seen, the tracker switches to the rival (counted
//! in [`TargetHealth::switches`]) and rules the abandoned spot out for
//! [`EXCLUDED_FOR_S`] (a scan skips candidates there): a driven car moves, a still
//! object of its colour does not, and the VPU, which knows no commands, can tell them apart
//! only so.
//!
//! **No jumps.** A tracked target's find farther from the prediction than [`jump_gate`] of the
//! time `t` since it was last measured, `0.05 m + 1 m/s t + 0.5 20 m/s^2 t^2` (the prediction's
//! own error, a speed 1 m/s off, a car turning or braking off its predicted path: 6 cm a frame
//! after a measurement at 100 frames/s, 10.5 cm at 30 frames/s, 25 cm after 10 frames of
//! coasting), is another object, found in the region or in the full-frame fallback when the
//! region missed the car, and is not taken: the filter coasts, and the target is lost if it
//! stays away. For the first [`JUMP_GATE_SETTLE_FRAMES`] frames after a lock the filter's
//! speed is not trusted (it starts at rest) and the speed error is [`MAX_SPEED_MPS`]: a car
//! found at 3.6 m/s by a 30 frames/s camera is 12 cm from the first prediction.
//!
//! **Confidence** ([`TargetHealth::confidence`], sent in every estimate). Per frame where the
//! target is measured: `size x fill x place x motion x rivals`, smoothed over about five
//! frames (`c += 0.2 (c_frame - c)`), with
//! - size `exp(-0.5 (e / (tol / 2))^2)`, `e` the relative size error, `tol` the target's
//!   `size_tolerance` (at half the tolerance 0.61);
//! - fill `clamp((fill - 0.5) / 0.35, 0, 1)`: 1 for a car's near-rectangular body, 0.8 for a
//!   half disc;
//! - place 0.3 when the centre lies beyond the borders, 0.3 again when the blob is cut by the
//!   track mask (a tracked car may slide there; a new find is never taken there);
//! - motion 1 when the target moved [`MOVED_M`] within the last [`STILL_AFTER_S`] x 2, else
//!   0.7 (a car standing still is not doubted for that alone);
//! - rivals 0.8 while rival candidates are kept.
//!
//! A coasting frame multiplies the confidence by 0.8, a Lost target has 0. So a well-seen car
//! has about 0.9 moving and 0.63 standing; a target beyond the borders or cut by the mask
//! has at most 0.3.
//!
//! **Suspect.** A tracked target whose confidence is below [`SUSPECT_BELOW`] and that has not
//! moved [`MOVED_M`] for [`STILL_AFTER_S`] is Suspect: its estimate goes out with that status
//! (the VCU does not drive on it) until it moves or its confidence recovers.
//!
//! **Never found.** A target not measured for [`NOT_FOUND_AFTER_S`] (since the start or since
//! it was lost) gets a reason from the last full-frame scan ([`NotFound`]): no pixel of its
//! colour in the track mask; blobs of its colour, none of its size (with the closest size);
//! its size found only cut by the mask's edge; only at ruled-out spots; only beyond the
//! borders, not yet moved. [`Tracker::health`] has it; the VPU logs it and names it in its
//! summary.

use opencv::core::Mat;
use racecars_protocol::{
    MAX_OBSTACLES, Obstacle, ObstacleList, Pose, StateEstimate, Timestamp, TrackingStatus,
};
use racecars_track::Track;
use serde::Serialize;
use std::time::Instant;

use crate::calibration::Calibration;
use crate::detect::{
    DetectError, DetectPhases, Detection, MAX_EXCLUDED, Pipeline, PipelineConfig, Role, Scan,
    Search, TargetConfig,
};
use crate::heading::{disambiguate_half_turn, wrap_angle};
use crate::kalman::{Estimate, KalmanConfig, KalmanFilter, Measurement, TrackStatus};

/// Phase times of one frame in the tracker, s.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct TrackerPhases {
    /// Detection's phases.
    #[serde(flatten)]
    pub detect: DetectPhases,
    /// Heading disambiguation and the Kalman filters.
    pub filter_s: f64,
}

/// One target's outcome in a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetResult {
    /// What was searched.
    pub search: Search,
    /// What was found and fed to the filter (`None`: not seen this frame).
    pub detection: Option<Detection>,
    /// What was found but not taken: a candidate beyond the borders that has not moved yet,
    /// or the target abandoned by a switch to a rival (see the module docs).
    pub pending: Option<Detection>,
    /// The measured heading after disambiguation, rad.
    pub measured_heading: Option<f64>,
    /// The filter's estimate after this frame.
    pub estimate: Estimate,
}

/// A target that has moved this far from where it was last still has moved, m.
pub const MOVED_M: f64 = 0.02;
/// A target that has not moved [`MOVED_M`] for this long is still, s.
pub const STILL_AFTER_S: f64 = 1.0;
/// A still target below this confidence is Suspect.
pub const SUSPECT_BELOW: f64 = 0.5;
/// A rival (or a candidate beyond the borders) that has moved this far from where it was
/// first seen is taken as the car (see the module docs), m.
pub const RIVAL_MOVED_M: f64 = 0.03;
/// A spot abandoned by a switch is ruled out this long, s.
pub const EXCLUDED_FOR_S: f64 = 30.0;
/// A target not measured this long gets a [`NotFound`] reason, s.
pub const NOT_FOUND_AFTER_S: f64 = 1.0;
/// The jump gate's constant part, m: the prediction's own error a frame after a measurement.
pub const JUMP_GATE_M: f64 = 0.05;
/// The jump gate's velocity error: a filter's speed may be this far off (a fresh start has
/// none yet), m/s.
pub const JUMP_GATE_SPEED_MPS: f64 = 1.0;
/// The jump gate's acceleration: the most a 1:43 car turns or brakes off its predicted path
/// (lateral accelerations reach 10-15 m/s^2), m/s^2.
pub const JUMP_GATE_ACCEL_MPS2: f64 = 20.0;

/// The fastest a 1:43 car drives: the speed error of a filter just started (it starts at
/// rest), m/s.
pub const MAX_SPEED_MPS: f64 = 4.0;
/// The frames after a lock during which the filter's speed is not trusted for the gate.
pub const JUMP_GATE_SETTLE_FRAMES: u64 = 5;

/// How far from its prediction a tracked target may be found `t` s after its last
/// measurement, `frames` frames after its lock (see the module docs), m.
pub fn jump_gate(t: f64, frames: u64) -> f64 {
    let speed_error = if frames < JUMP_GATE_SETTLE_FRAMES {
        MAX_SPEED_MPS
    } else {
        JUMP_GATE_SPEED_MPS
    };
    JUMP_GATE_M + speed_error * t + 0.5 * JUMP_GATE_ACCEL_MPS2 * t * t
}
/// Rivals kept per target.
const MAX_RIVALS: usize = 4;

/// Why a target has not been found (from the last full-frame scan; see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NotFound {
    /// Not one pixel of its colour inside the track mask: the colour range (or the
    /// lighting) is off, or the target is not on the table.
    NoColour,
    /// Blobs of its colour, none of its size; the closest one's length and width, m.
    NoneOfSize {
        /// The closest size seen, m (`None`: the blobs were all too small to measure).
        closest_m: Option<[f64; 2]>,
        /// The configured length and width, m.
        expected_m: [f64; 2],
        /// The configured size tolerance.
        tolerance: f64,
    },
    /// Blobs of its size only where the track mask's edge cuts a larger object of its colour.
    OnlyCutByMask,
    /// Blobs of its size only at spots ruled out as still objects.
    OnlyExcluded,
    /// A candidate beyond the track's borders, at this track point, not yet moved.
    OnlyBeyondBorder([f64; 2]),
}

impl NotFound {
    /// A short code for logs and JSON.
    pub fn code(&self) -> &'static str {
        match self {
            NotFound::NoColour => "no_colour",
            NotFound::NoneOfSize { .. } => "none_of_size",
            NotFound::OnlyCutByMask => "only_cut_by_mask",
            NotFound::OnlyExcluded => "only_excluded",
            NotFound::OnlyBeyondBorder(_) => "only_beyond_border",
        }
    }
}

impl std::fmt::Display for NotFound {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            NotFound::NoColour => write!(
                f,
                "no pixel of its colour in the track mask (check hsv_min/hsv_max, or `vpu teach`)"
            ),
            NotFound::NoneOfSize {
                closest_m,
                expected_m,
                tolerance,
            } => {
                write!(f, "blobs of its colour found, none of its size: ")?;
                match closest_m {
                    Some([l, w]) => write!(f, "closest {l:.3} x {w:.3} m")?,
                    None => write!(f, "all too small to measure")?,
                }
                write!(
                    f,
                    " (configured {:.3} x {:.3} m +-{:.0} %: set the apparent size, or `vpu teach`)",
                    expected_m[0],
                    expected_m[1],
                    tolerance * 100.0
                )
            }
            NotFound::OnlyCutByMask => write!(
                f,
                "blobs of its size found only where the track mask's edge cuts a larger \
                 object of its colour (not taken)"
            ),
            NotFound::OnlyExcluded => write!(
                f,
                "blobs of its size found only at spots ruled out as still objects"
            ),
            NotFound::OnlyBeyondBorder(p) => write!(
                f,
                "a candidate beyond the track's border at ({:.3}, {:.3}) m, not taken until it \
                 moves (put the car on the track)",
                p[0], p[1]
            ),
        }
    }
}

/// One target's health: confidence, stillness, rivals, switches, why it is not found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetHealth {
    /// See the module docs; 0 when lost.
    pub confidence: f64,
    /// Tracked, still and below [`SUSPECT_BELOW`].
    pub suspect: bool,
    /// Seconds since it last moved [`MOVED_M`] (0 when not tracked).
    pub still_for_s: f64,
    /// Rival candidates kept.
    pub rivals: usize,
    /// Switches to a rival so far.
    pub switches: u64,
    /// The last switch: from and to (track points, m) and the capture time, s.
    pub last_switch: Option<([f64; 2], [f64; 2], f64)>,
    /// Why it has not been measured for [`NOT_FOUND_AFTER_S`] (`None`: it has been).
    pub not_found: Option<NotFound>,
    /// Seconds without a measurement (since the start or since the last one).
    pub unseen_for_s: f64,
}

#[derive(Debug, Clone, Copy)]
struct Rival {
    first: [f64; 2],
    first_t: f64,
    last: [f64; 2],
    last_t: f64,
    seen: u32,
    moved: f64,
    updated: bool,
}

/// The tracker's per-target bookkeeping behind [`TargetHealth`].
#[derive(Debug, Clone, Copy)]
struct HealthState {
    confidence: f64,
    anchor: Option<([f64; 2], f64)>,
    moved_at: Option<f64>,
    frames_since_lock: u64,
    rivals: [Option<Rival>; MAX_RIVALS],
    excluded: [Option<([f64; 2], f64)>; MAX_EXCLUDED],
    /// A switch or a confirmed candidate: searched near here next frame and taken.
    force: Option<[f64; 2]>,
    /// The forced search of this frame (its measurement is taken whatever its place).
    forced_now: bool,
    switches: u64,
    last_switch: Option<([f64; 2], [f64; 2], f64)>,
    last_seen_t: Option<f64>,
    start_t: Option<f64>,
    not_found: Option<NotFound>,
    suspect: bool,
    now: f64,
}

impl Default for HealthState {
    fn default() -> Self {
        Self {
            confidence: 0.0,
            anchor: None,
            moved_at: None,
            frames_since_lock: 0,
            rivals: [None; MAX_RIVALS],
            excluded: [None; MAX_EXCLUDED],
            force: None,
            forced_now: false,
            switches: 0,
            last_switch: None,
            last_seen_t: None,
            start_t: None,
            not_found: None,
            suspect: false,
            now: 0.0,
        }
    }
}

impl HealthState {
    fn still_for(&self) -> f64 {
        match (self.moved_at, self.anchor) {
            (Some(m), _) => self.now - m,
            (None, Some((_, t))) => self.now - t,
            (None, None) => 0.0,
        }
    }

    fn rival_count(&self) -> usize {
        self.rivals.iter().flatten().count()
    }

    /// Updates the rivals from a scan's candidates (those not within a car length of
    /// `locked`); rivals not seen again are dropped.
    fn update_rivals(&mut self, candidates: &[Detection], locked: Option<[f64; 2]>, len: f64) {
        let t = self.now;
        for r in self.rivals.iter_mut().flatten() {
            r.updated = false;
        }
        for c in candidates {
            if locked.is_some_and(|p| dist(p, c.track) < len) {
                continue;
            }
            let mut best: Option<(usize, f64)> = None;
            for (k, r) in self.rivals.iter().enumerate() {
                if let Some(r) = r {
                    let gate = (0.05 + 4.0 * (t - r.last_t)).min(0.5);
                    let d = dist(r.last, c.track);
                    if !r.updated && d < gate && best.is_none_or(|(_, b)| d < b) {
                        best = Some((k, d));
                    }
                }
            }
            match best {
                Some((k, _)) => {
                    if let Some(r) = self.rivals[k].as_mut() {
                        r.last = c.track;
                        r.last_t = t;
                        r.seen += 1;
                        r.moved = r.moved.max(dist(r.first, c.track));
                        r.updated = true;
                    }
                }
                None => {
                    if let Some(slot) = self.rivals.iter_mut().find(|r| r.is_none()) {
                        *slot = Some(Rival {
                            first: c.track,
                            first_t: t,
                            last: c.track,
                            last_t: t,
                            seen: 1,
                            moved: 0.0,
                            updated: true,
                        });
                    }
                }
            }
        }
        for r in self.rivals.iter_mut() {
            if r.is_some_and(|r| !r.updated) {
                *r = None;
            }
        }
    }

    /// A rival that has moved while the locked target has not (see the module docs).
    fn rival_to_take(&self, locked_still_since: Option<f64>) -> Option<Rival> {
        self.rivals.iter().flatten().copied().find(|r| {
            r.seen >= 2
                && r.moved >= RIVAL_MOVED_M
                && locked_still_since.is_none_or(|s| s <= r.first_t)
        })
    }

    fn exclude(&mut self, p: [f64; 2]) {
        let t = self.now;
        let slot = match self.excluded.iter().position(|e| e.is_none()) {
            Some(k) => k,
            // Full: the oldest goes.
            None => self
                .excluded
                .iter()
                .enumerate()
                .min_by(|a, b| {
                    let ta = a.1.map_or(f64::NEG_INFINITY, |e| e.1);
                    let tb = b.1.map_or(f64::NEG_INFINITY, |e| e.1);
                    ta.total_cmp(&tb)
                })
                .map_or(0, |(k, _)| k),
        };
        self.excluded[slot] = Some((p, t));
    }

    /// Drops ruled-out spots older than [`EXCLUDED_FOR_S`]; the live ones, for the pipeline.
    fn live_excluded(&mut self, out: &mut [[f64; 2]; MAX_EXCLUDED]) -> usize {
        let t = self.now;
        let mut n = 0;
        for e in self.excluded.iter_mut() {
            if e.is_some_and(|(_, at)| t - at > EXCLUDED_FOR_S) {
                *e = None;
            }
            if let Some((p, _)) = e {
                out[n] = *p;
                n += 1;
            }
        }
        n
    }

    /// The position of a tracked target this frame: the motion bookkeeping.
    fn on_position(&mut self, p: [f64; 2]) {
        match self.anchor {
            Some((a, _)) if dist(a, p) < MOVED_M => {}
            Some(_) => {
                self.anchor = Some((p, self.now));
                self.moved_at = Some(self.now);
            }
            None => self.anchor = Some((p, self.now)),
        }
    }

    /// Forgets the target's lock (motion, rivals); keeps switches and ruled-out spots.
    fn unlock(&mut self) {
        self.anchor = None;
        self.moved_at = None;
        self.frames_since_lock = 0;
        self.rivals = [None; MAX_RIVALS];
        self.suspect = false;
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The frame's confidence of a measured target (see the module docs).
fn frame_confidence(d: &Detection, tol: f64, moved_recently: bool, rivals: bool) -> f64 {
    let q = &d.quality;
    let size = (-0.5 * (q.size_error / (0.5 * tol)).powi(2)).exp();
    let fill = ((q.fill - 0.5) / 0.35).clamp(0.0, 1.0);
    let mut place = 1.0;
    if q.beyond_border {
        place *= 0.3;
    }
    if q.truncated {
        place *= 0.3;
    }
    let motion = if moved_recently { 1.0 } else { 0.7 };
    let rivals = if rivals { 0.8 } else { 1.0 };
    size * fill * place * motion * rivals
}

/// Why a target is not found, from its last full-frame scan (see the module docs).
fn not_found_reason(
    scan: &Scan,
    beyond: Option<Detection>,
    expected_m: [f64; 2],
    tolerance: f64,
) -> NotFound {
    if let Some(d) = beyond {
        return NotFound::OnlyBeyondBorder(d.track);
    }
    if scan.colour_px == 0 && scan.blobs == 0 {
        return NotFound::NoColour;
    }
    if scan.truncated > 0 && scan.candidates == 0 {
        return NotFound::OnlyCutByMask;
    }
    if scan.excluded > 0 && scan.candidates == 0 {
        return NotFound::OnlyExcluded;
    }
    NotFound::NoneOfSize {
        closest_m: scan.closest_size_m,
        expected_m,
        tolerance,
    }
}

/// Pipeline and filters, with no I/O.
pub struct Tracker {
    pipeline: Pipeline,
    filters: Vec<KalmanFilter>,
    track: Track,
    last_time: Option<f64>,
    search: Vec<Search>,
    results: Vec<TargetResult>,
    car_index: usize,
    /// Whether target i is a controlled car (role = "car"; several in a race).
    is_car: Vec<bool>,
    hints: Vec<Option<f64>>,
    frame_count: u64,
    health: Vec<HealthState>,
}

/// The filter's first interval when no previous frame exists, s (only its sign matters:
/// the first measurement initialises the filter without predicting).
const FIRST_DT: f64 = 1e-3;

impl Tracker {
    /// A tracker for `width` x `height` frames.
    pub fn new(
        pipeline: PipelineConfig,
        kalman: KalmanConfig,
        targets: Vec<TargetConfig>,
        calibration: Calibration,
        track: Track,
        width: u32,
        height: u32,
    ) -> Result<Self, DetectError> {
        let n = targets.len();
        let car_index = targets
            .iter()
            .position(|t| t.role == Role::Car)
            .unwrap_or(0);
        let is_car: Vec<bool> = targets.iter().map(|t| t.role == Role::Car).collect();
        let pipeline = Pipeline::new(pipeline, targets, calibration, &track, width, height)?;
        let filter = KalmanFilter::new(kalman).map_err(|e| DetectError::Config {
            key: "kalman".into(),
            message: e.to_string(),
        })?;
        let blank = TargetResult {
            search: Search::Everywhere,
            detection: None,
            pending: None,
            measured_heading: None,
            estimate: filter.estimate(),
        };
        Ok(Self {
            pipeline,
            filters: vec![filter; n],
            track,
            last_time: None,
            search: vec![Search::Everywhere; n],
            results: vec![blank; n],
            car_index,
            is_car,
            hints: vec![None; n],
            frame_count: 0,
            health: vec![HealthState::default(); n],
        })
    }

    /// The pipeline (targets, calibration, track mask).
    pub fn pipeline(&self) -> &Pipeline {
        &self.pipeline
    }

    /// Index of the controlled car among the targets (the first of a race's cars).
    pub fn car_index(&self) -> usize {
        self.car_index
    }

    /// Indices of the controlled cars among the targets (one, or a race's cars): each has an
    /// estimate of its own ([`Tracker::state_estimate_of`]).
    pub fn car_indices(&self) -> impl Iterator<Item = usize> + '_ {
        self.is_car
            .iter()
            .enumerate()
            .filter_map(|(i, &c)| c.then_some(i))
    }

    /// The last frame's results, one per target.
    pub fn results(&self) -> &[TargetResult] {
        &self.results
    }

    /// Forgets every track (the next frame searches everywhere), with the health
    /// bookkeeping (ruled-out spots and switch counts included).
    pub fn reset(&mut self) {
        for f in &mut self.filters {
            f.reset();
        }
        for h in &mut self.health {
            *h = HealthState::default();
        }
        self.last_time = None;
    }

    /// Target `i`'s health after the last frame (see the module docs).
    pub fn health(&self, i: usize) -> TargetHealth {
        let h = self.health.get(i).copied().unwrap_or_default();
        let tracked = self.results.get(i).is_some_and(|r| {
            matches!(
                r.estimate.status,
                TrackStatus::Tracking | TrackStatus::Coasting(_)
            )
        });
        TargetHealth {
            confidence: if tracked { h.confidence } else { 0.0 },
            suspect: tracked && h.suspect,
            still_for_s: if tracked { h.still_for() } else { 0.0 },
            rivals: h.rival_count(),
            switches: h.switches,
            last_switch: h.last_switch,
            not_found: h.not_found,
            unseen_for_s: h.now - h.last_seen_t.or(h.start_t).unwrap_or(h.now),
        }
    }

    /// Processes one frame captured at `capture_time` (seconds, any monotonic origin).
    /// A frame not later than the previous one is refused (the filter cannot go back).
    pub fn process(
        &mut self,
        frame: &Mat,
        capture_time: f64,
        phases: &mut TrackerPhases,
    ) -> Result<&[TargetResult], DetectError> {
        if !capture_time.is_finite() {
            return Err(DetectError::Frame("capture time is not finite".into()));
        }
        let dt = match self.last_time {
            Some(t) if capture_time <= t => {
                return Err(DetectError::Frame(format!(
                    "capture time {capture_time} s is not after the previous frame's {t} s"
                )));
            }
            Some(t) => capture_time - t,
            None => FIRST_DT,
        };
        // Where to look, and the heading each measurement is compared with.
        let every = u64::from(self.pipeline.config().obstacle_search_every.max(1));
        let obstacle_full_frame = self.frame_count.is_multiple_of(every);
        self.frame_count += 1;
        let cfg = *self.pipeline.config();
        let mut spots = [[0.0; 2]; MAX_EXCLUDED];
        for (i, f) in self.filters.iter().enumerate() {
            let h = &mut self.health[i];
            h.now = capture_time;
            h.start_t.get_or_insert(capture_time);
            h.forced_now = false;
            let n = h.live_excluded(&mut spots);
            self.pipeline.set_excluded(i, &spots[..n]);
            if let Some(p) = h.force.take() {
                // A switch or a confirmed candidate: its region, with no heading to keep.
                h.forced_now = true;
                self.search[i] = Search::Near(p);
                self.hints[i] = None;
                continue;
            }
            let (search, hint) = match f.status() {
                TrackStatus::Tracking | TrackStatus::Coasting(_) => {
                    let e = f.estimate();
                    let p = [e.x + e.v_world[0] * dt, e.y + e.v_world[1] * dt];
                    let heading = wrap_angle(e.theta + e.yaw_rate * dt);
                    let every = if h.frames_since_lock < u64::from(cfg.recheck_fast_frames) {
                        cfg.recheck_fast_every
                    } else {
                        cfg.recheck_every
                    };
                    let scan = self.is_car[i]
                        && every > 0
                        && h.frames_since_lock > 0
                        && h.frames_since_lock.is_multiple_of(u64::from(every));
                    if scan {
                        (Search::NearAndScan(p), Some(heading))
                    } else {
                        (Search::Near(p), Some(heading))
                    }
                }
                TrackStatus::Uninitialised | TrackStatus::Lost
                    if !self.is_car[i] && !obstacle_full_frame =>
                {
                    (Search::Skip, None)
                }
                TrackStatus::Uninitialised | TrackStatus::Lost => (Search::Everywhere, None),
            };
            self.search[i] = search;
            self.hints[i] = hint;
        }
        let detections = self
            .pipeline
            .detect(frame, &self.search, &mut phases.detect)?;
        let t0 = Instant::now();
        let mut detections_now = [None; racecars_protocol::MAX_CARS];
        for (slot, d) in detections_now.iter_mut().zip(detections.iter()) {
            *slot = *d;
        }
        let n_targets = detections.len();
        let mut pending = [None; racecars_protocol::MAX_CARS];
        for (i, slot) in detections_now.iter_mut().enumerate().take(n_targets) {
            let taken = self.judge(i, *slot);
            if taken.is_none() {
                pending[i] = *slot;
            }
            *slot = taken;
        }
        for (i, d) in detections_now.iter().enumerate().take(n_targets) {
            let measured = d.map(|d| {
                let previous = self.hints[i].unwrap_or_else(|| {
                    let p = racecars_track::Vec2::new(d.track[0], d.track[1]);
                    let proj = self.track.project_global(p);
                    let t = self.track.tangent(proj.s);
                    t[1].atan2(t[0])
                });
                disambiguate_half_turn(d.axis, previous)
            });
            // A non-finite measurement (cannot come from a finite calibration, but the
            // filter refuses it) counts as a missed frame, so every filter steps together.
            let m = d
                .zip(measured)
                .map(|(d, theta)| Measurement {
                    x: d.track[0],
                    y: d.track[1],
                    theta,
                })
                .filter(|m| m.x.is_finite() && m.y.is_finite() && m.theta.is_finite());
            let was_locked = matches!(
                self.filters[i].status(),
                TrackStatus::Tracking | TrackStatus::Coasting(_)
            );
            let estimate = self.filters[i]
                .step(dt, m.as_ref())
                .map_err(|e| DetectError::Frame(e.to_string()))?;
            self.results[i] = TargetResult {
                search: self.search[i],
                detection: *d,
                pending: pending[i],
                measured_heading: measured,
                estimate,
            };
            self.after_step(i, was_locked, m.is_some());
        }
        phases.filter_s = t0.elapsed().as_secs_f64();
        self.last_time = Some(capture_time);
        Ok(&self.results)
    }

    /// Decides what to make of target `i`'s detection this frame (the module docs'
    /// acquisition rules and re-checks): the detection to feed to its filter, or `None`.
    fn judge(&mut self, i: usize, d: Option<Detection>) -> Option<Detection> {
        let locked = matches!(
            self.filters[i].status(),
            TrackStatus::Tracking | TrackStatus::Coasting(_)
        );
        let length = self.pipeline.targets()[i].length_m;
        let scanned = matches!(self.search[i], Search::Everywhere | Search::NearAndScan(_));
        let h = &mut self.health[i];
        let candidates = self.pipeline.candidates(i);
        if h.forced_now {
            return d;
        }
        // A tracked target found farther from its prediction than a car can go (the region
        // missed it and the full frame's fallback found something else: a jump) is not
        // taken: the filter coasts, and the target is lost if it stays away.
        let since = h.now - h.last_seen_t.unwrap_or(h.now);
        if locked
            && let (Some(found), Search::Near(p) | Search::NearAndScan(p)) = (d, self.search[i])
            && dist(found.track, p) > jump_gate(since.max(0.0), h.frames_since_lock)
        {
            return None;
        }
        if !self.is_car[i] {
            return d;
        }
        if !locked {
            // Acquisition: a find beyond the borders waits until a candidate has moved.
            let d = d?;
            if !d.quality.beyond_border {
                h.update_rivals(candidates, Some(d.track), length);
                return Some(d);
            }
            if scanned {
                h.update_rivals(candidates, None, length);
                if let Some(r) = h.rival_to_take(None) {
                    h.force = Some(r.last);
                    h.rivals = [None; MAX_RIVALS];
                }
            }
            return None;
        }
        if matches!(self.search[i], Search::NearAndScan(_)) {
            let e = self.filters[i].estimate();
            let here = [e.x, e.y];
            h.update_rivals(candidates, Some(here), length);
            let still_since = h.moved_at.or(h.anchor.map(|a| a.1));
            if let Some(r) = h.rival_to_take(still_since) {
                h.exclude(here);
                h.switches += 1;
                h.last_switch = Some((here, r.last, h.now));
                h.force = Some(r.last);
                // The filter restarts at the rival next frame.
                self.filters[i].reset();
                h.unlock();
                return None;
            }
        }
        d
    }

    /// Target `i`'s health after its filter stepped (`measured`: it was fed a detection).
    fn after_step(&mut self, i: usize, was_locked: bool, measured: bool) {
        let r = self.results[i];
        let tol = self.pipeline.targets()[i].size_tolerance;
        let locked = matches!(
            r.estimate.status,
            TrackStatus::Tracking | TrackStatus::Coasting(_)
        );
        let scan = self.pipeline.scan(i);
        let target = &self.pipeline.targets()[i];
        let expected = [target.length_m, target.width_m];
        let h = &mut self.health[i];
        if !locked {
            if was_locked {
                h.unlock();
            }
            h.confidence = 0.0;
            h.suspect = false;
        } else {
            if !was_locked {
                // A new lock: its motion starts afresh; the rivals its scan saw are kept.
                let rivals = h.rivals;
                h.unlock();
                h.rivals = rivals;
            }
            h.frames_since_lock += 1;
            h.on_position([r.estimate.x, r.estimate.y]);
            let c = match (measured, r.detection) {
                (true, Some(d)) => {
                    let recent = h.moved_at.is_some_and(|m| h.now - m <= 2.0 * STILL_AFTER_S);
                    let f = frame_confidence(&d, tol, recent, h.rival_count() > 0);
                    if was_locked {
                        h.confidence + 0.2 * (f - h.confidence)
                    } else {
                        f
                    }
                }
                _ => 0.8 * h.confidence,
            };
            h.confidence = c.clamp(0.0, 1.0);
            h.suspect = h.confidence < SUSPECT_BELOW && h.still_for() >= STILL_AFTER_S;
        }
        if measured {
            h.last_seen_t = Some(h.now);
            h.not_found = None;
        } else if !locked {
            let since = h.last_seen_t.or(h.start_t).unwrap_or(h.now);
            if h.now - since >= NOT_FOUND_AFTER_S {
                h.not_found = Some(not_found_reason(
                    &scan,
                    r.pending.filter(|d| d.quality.beyond_border),
                    expected,
                    tol,
                ));
            }
        }
    }

    /// The last frame as the VCU's message (body-frame velocities; see the module docs).
    pub fn state_estimate(
        &self,
        frame_seq: u64,
        capture_time: Timestamp,
        send_time: Timestamp,
    ) -> StateEstimate {
        self.state_estimate_of(self.car_index, frame_seq, capture_time, send_time)
    }

    /// The last frame as the message about car target `car` (an index of
    /// [`Tracker::car_indices`]): its `car_id` is the target's `id`, and every other target
    /// tracked, car or obstacle, is in its obstacles under its own id.
    pub fn state_estimate_of(
        &self,
        car_target: usize,
        frame_seq: u64,
        capture_time: Timestamp,
        send_time: Timestamp,
    ) -> StateEstimate {
        let car = &self.results[car_target].estimate;
        let health = self.health(car_target);
        let status = match car.status {
            _ if health.suspect => TrackingStatus::Suspect,
            TrackStatus::Tracking => TrackingStatus::Tracking,
            TrackStatus::Coasting(n) => TrackingStatus::Coasting(n),
            TrackStatus::Uninitialised | TrackStatus::Lost => TrackingStatus::Lost,
        };
        let lost = status == TrackingStatus::Lost;
        let finite = |v: f64| if lost || !v.is_finite() { 0.0 } else { v };
        let mut obstacles = ObstacleList::new();
        for (i, r) in self.results.iter().enumerate() {
            let t = &self.pipeline.targets()[i];
            if i == car_target || obstacles.len() >= MAX_OBSTACLES {
                continue;
            }
            let e = &r.estimate;
            let finite = [e.x, e.y, e.theta, e.v_world[0], e.v_world[1]]
                .iter()
                .all(|v| v.is_finite());
            if !finite || !matches!(e.status, TrackStatus::Tracking | TrackStatus::Coasting(_)) {
                continue;
            }
            let _ = obstacles.push(Obstacle {
                id: t.id,
                pose: Pose {
                    x: e.x,
                    y: e.y,
                    yaw: e.theta,
                },
                vx: e.v_world[0],
                vy: e.v_world[1],
                length: t.length_m,
                width: t.width_m,
                confidence: self.health(i).confidence,
            });
        }
        // A variance the filter lost (never seen; guarded all the same) is sent as huge, not
        // as NaN, which the encoder would refuse.
        let v = |x: f64| if x.is_finite() && x >= 0.0 { x } else { 1e6 };
        let var = car.variance.map(v);
        StateEstimate {
            frame_seq,
            capture_time,
            send_time,
            pose: Pose {
                x: finite(car.x),
                y: finite(car.y),
                yaw: finite(car.theta),
            },
            vx: finite(car.v_x_body),
            vy: finite(car.v_y_body),
            yaw_rate: finite(car.yaw_rate),
            variances: if lost {
                [0.0; 6]
            } else {
                [
                    var[0],
                    var[2],
                    var[4],
                    v(car.variance_v_body[0]),
                    v(car.variance_v_body[1]),
                    var[5],
                ]
            },
            status,
            obstacles,
            confidence: if lost { 0.0 } else { health.confidence },
            car_id: self.pipeline.targets()[car_target].id,
        }
    }
}
