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

use opencv::core::Mat;
use racecars_protocol::{
    MAX_OBSTACLES, Obstacle, ObstacleList, Pose, StateEstimate, Timestamp, TrackingStatus,
};
use racecars_track::Track;
use serde::Serialize;
use std::time::Instant;

use crate::calibration::Calibration;
use crate::detect::{
    DetectError, DetectPhases, Detection, Pipeline, PipelineConfig, Role, Search, TargetConfig,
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
    /// What was found (`None`: not seen this frame).
    pub detection: Option<Detection>,
    /// The measured heading after disambiguation, rad.
    pub measured_heading: Option<f64>,
    /// The filter's estimate after this frame.
    pub estimate: Estimate,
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
    hints: Vec<Option<f64>>,
    frame_count: u64,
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
        let pipeline = Pipeline::new(pipeline, targets, calibration, &track, width, height)?;
        let filter = KalmanFilter::new(kalman).map_err(|e| DetectError::Config {
            key: "kalman".into(),
            message: e.to_string(),
        })?;
        let blank = TargetResult {
            search: Search::Everywhere,
            detection: None,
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
            hints: vec![None; n],
            frame_count: 0,
        })
    }

    /// The pipeline (targets, calibration, track mask).
    pub fn pipeline(&self) -> &Pipeline {
        &self.pipeline
    }

    /// Index of the controlled car among the targets.
    pub fn car_index(&self) -> usize {
        self.car_index
    }

    /// The last frame's results, one per target.
    pub fn results(&self) -> &[TargetResult] {
        &self.results
    }

    /// Forgets every track (the next frame searches everywhere).
    pub fn reset(&mut self) {
        for f in &mut self.filters {
            f.reset();
        }
        self.last_time = None;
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
        for (i, f) in self.filters.iter().enumerate() {
            let (search, hint) = match f.status() {
                TrackStatus::Tracking | TrackStatus::Coasting(_) => {
                    let e = f.estimate();
                    let p = [e.x + e.v_world[0] * dt, e.y + e.v_world[1] * dt];
                    let heading = wrap_angle(e.theta + e.yaw_rate * dt);
                    (Search::Near(p), Some(heading))
                }
                TrackStatus::Uninitialised | TrackStatus::Lost
                    if i != self.car_index && !obstacle_full_frame =>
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
        for (i, d) in detections.iter().enumerate() {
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
            let estimate = self.filters[i]
                .step(dt, m.as_ref())
                .map_err(|e| DetectError::Frame(e.to_string()))?;
            self.results[i] = TargetResult {
                search: self.search[i],
                detection: *d,
                measured_heading: measured,
                estimate,
            };
        }
        phases.filter_s = t0.elapsed().as_secs_f64();
        self.last_time = Some(capture_time);
        Ok(&self.results)
    }

    /// The last frame as the VCU's message (body-frame velocities; see the module docs).
    pub fn state_estimate(
        &self,
        frame_seq: u64,
        capture_time: Timestamp,
        send_time: Timestamp,
    ) -> StateEstimate {
        let car = &self.results[self.car_index].estimate;
        let status = match car.status {
            TrackStatus::Tracking => TrackingStatus::Tracking,
            TrackStatus::Coasting(n) => TrackingStatus::Coasting(n),
            TrackStatus::Uninitialised | TrackStatus::Lost => TrackingStatus::Lost,
        };
        let lost = status == TrackingStatus::Lost;
        let finite = |v: f64| if lost || !v.is_finite() { 0.0 } else { v };
        let mut obstacles = ObstacleList::new();
        for (i, r) in self.results.iter().enumerate() {
            let t = &self.pipeline.targets()[i];
            if i == self.car_index || obstacles.len() >= MAX_OBSTACLES {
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
        }
    }
}
