//! The controller of one control step: the car's state in, a command out.
//!
//! Per step: project the car on the track, sample the plan's reference at the tracker's Ts
//! from the car's progress on, let the tracker (the NMPC, or its 4-state baseline) prepare
//! and answer, clamp the answer into the car's bounds. The reference is anchored on the car's
//! progress every step (as the thesis replans from the car's actual state): the tracker follows
//! the planned path and speed profile from wherever the car is along it.
//!
//! E_rr (thesis Chapter 4) is measured at each step as the distance between the car's position
//! and the position the previous step's reference planned for this instant.

use crate::avoidance::{AvoidStep, Avoidance};
use crate::finish::{Finish, FinishPhase};
use crate::stats::RunStats;
use racecars_avoid::ObstacleState;
use racecars_model::{CarParams, DynamicModel};
use racecars_planner::{CatchUp, HorizonPlanner, HorizonStart, Plan, Reference, TrajectoryPoint};
use racecars_track::{Track, Vec2};

/// The measured (or estimated) state of the car as the controller takes it: the workspace's
/// one car state type ([`racecars_model::CarState`]); its actuators are the last command.
pub type CarMeasurement = racecars_model::CarState;

/// The car as a VPU estimated it (pose, body-frame velocities, yaw rate), with the actuator
/// state the VCU knows itself (the last command it applied).
pub fn state_from_estimate(
    e: &racecars_protocol::StateEstimate,
    steering: f64,
    duty_cycle: f64,
) -> CarMeasurement {
    CarMeasurement {
        x: e.pose.x,
        y: e.pose.y,
        yaw: e.pose.yaw,
        vx: e.vx,
        vy: e.vy,
        yaw_rate: e.yaw_rate,
        steering,
        duty_cycle,
    }
}

/// What a tracker answers in one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrackerAnswer {
    /// Steering command, rad.
    pub steering: f64,
    /// Duty cycle command.
    pub duty_cycle: f64,
    /// Preparation phase, s.
    pub prepare_s: f64,
    /// Feedback phase, s.
    pub feedback_s: f64,
    /// Thread CPU time of both phases, s (0 where not measured).
    pub cpu_s: f64,
    /// QP iterations.
    pub qp_iterations: u32,
    /// Whether the tracker is on a fallback (shifted previous solution or stop).
    pub fallback: bool,
    /// The largest border violation its plan accepts over the horizon, m (0: none, or a
    /// tracker without borders).
    pub border_slack_m: f64,
}

/// A trajectory tracker: the NMPC of thesis section 3.3, or its no-slip baseline.
pub trait Tracker {
    /// Horizon length N (the reference has N + 1 points).
    fn horizon(&self) -> usize;
    /// Sample time, s.
    fn ts(&self) -> f64;
    /// Preparation phase: linearise around the shifted previous solution for `reference`.
    fn prepare(&mut self, reference: &[TrajectoryPoint]);
    /// Feedback phase: embed the measured state, solve, answer.
    fn feedback(&mut self, state: &CarMeasurement) -> TrackerAnswer;
    /// Forget the previous solution (after a stop or a jump of the state).
    fn reset(&mut self);
    /// The track's borders at the stages of the coming [`Tracker::prepare`] (N + 1, where
    /// the stages are predicted to be); a tracker that does not constrain its plan to the
    /// track ignores them.
    fn set_borders(&mut self, borders: &[racecars_nmpc::StageBorder]) {
        let _ = borders;
    }
    /// The standard deviations of the state `[X, Y, phi, v_x, v_y, omega]` the coming step
    /// is given (the estimator's; `None`: it has none), for the borders' uncertainty margin.
    fn set_state_std(&mut self, std: Option<[f64; 6]>) {
        let _ = std;
    }
    /// The position block `[S_xx, S_xy, S_yy]` of the state covariance the tracker
    /// propagated to stage `k` (m^2; none for a tracker without an uncertainty margin).
    fn position_covariance(&self, k: usize) -> Option<[f64; 3]> {
        let _ = k;
        None
    }
    /// The predicted trajectory's stage `k = 0..=N` after the last feedback: x, y (m),
    /// heading (rad), forward speed (m/s); none for a tracker that does not predict (for the
    /// recordings).
    fn predicted(&self, k: usize) -> Option<[f64; 4]> {
        let _ = k;
        None
    }
}

/// One step's outcome.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepOutcome {
    /// The tracker's answer, clamped into the car's bounds.
    pub answer: TrackerAnswer,
    /// Car's arc length on the centre line, m.
    pub s: f64,
    /// Car's offset to the right of the centre line, m.
    pub offset: f64,
    /// E_rr of this step, m (0 on the first step).
    pub e_rr: f64,
    /// Planned speed now, m/s.
    pub v_ref: f64,
    /// What obstacle avoidance did (all false without it).
    pub avoid: AvoidStep,
    /// Finish mode's phase after this step (off while racing; see [`crate::finish`]).
    pub finish: FinishPhase,
}

/// The receding-horizon planner of thesis section 3.2 in the loop: every step the geometry
/// and velocity QPs over the next samples from the car's actual state, joined to the global
/// line at their end ([`HorizonPlanner`]); its plan is what the tracker follows.
pub struct Replanner {
    planner: HorizonPlanner,
    global: Plan,
    reference: Reference,
    v_min: f64,
    failures: u64,
}

impl Replanner {
    /// Replan every step with `planner` towards the closed lap `global`; speeds below `v_min`
    /// count as `v_min` when the plan is timed.
    pub fn new(planner: HorizonPlanner, global: Plan, v_min: f64) -> Self {
        // Sized for the horizon plan: updates then reuse the buffers.
        let reference = Reference::new(&global, v_min).unwrap_or_default();
        Replanner {
            planner,
            global,
            reference,
            v_min,
            failures: 0,
        }
    }

    /// Steps whose horizon plan failed (the global plan was followed instead).
    pub fn failures(&self) -> u64 {
        self.failures
    }
}

/// The share of the car's largest forward acceleration at which a plan at the limit is caught
/// up from below its speed (a standing start): the rest is the tracker's authority to hold the
/// line while the car accelerates.
const LAUNCH_ACCEL_SHARE: f64 = 0.9;

/// Planner reference + tracker + bounds: one control step at a time, no allocation per step.
pub struct Controller<T: Tracker> {
    tracker: T,
    reference: Reference,
    replanner: Option<Replanner>,
    avoidance: Option<Avoidance>,
    car: CarParams,
    /// The car's model, for its acceleration when a plan is followed from below its speed.
    model: DynamicModel,
    buf: Vec<TrajectoryPoint>,
    /// The track's borders at the stages of the step (sized at start).
    borders: Vec<racecars_nmpc::StageBorder>,
    /// Whether the tracker's prediction is of this run since the last reset (its stages are
    /// where the borders are taken).
    predicted_ok: bool,
    /// Whether the avoidance's narrowed corridor replaces the borders the tracker gets.
    narrowed_borders: bool,
    planned_next: Option<Vec2>,
    s_hint: Option<f64>,
    /// The braking to a standstill at the end of a run ([`Controller::finish`]).
    finish: Finish,
}

impl<T: Tracker> Controller<T> {
    /// A controller tracking `reference` (a closed lap plan) with `tracker`.
    pub fn new(tracker: T, reference: Reference, car: &CarParams) -> Self {
        let n = tracker.horizon() + 1;
        Controller {
            tracker,
            reference,
            replanner: None,
            avoidance: None,
            car: car.clone(),
            model: DynamicModel::new(car),
            buf: Vec::with_capacity(n),
            borders: Vec::with_capacity(n),
            predicted_ok: false,
            narrowed_borders: false,
            planned_next: None,
            s_hint: None,
            finish: Finish::new(car, n),
        }
    }

    /// Follow a horizon plan made every step from the car's state instead of the global
    /// plan alone.
    pub fn with_replanner(mut self, replanner: Replanner) -> Self {
        self.replanner = Some(replanner);
        self
    }

    /// Avoid obstacles (thesis Chapter 5): where one is on the grid, follow the horizon plan
    /// in the narrowed borders (see [`crate::avoidance`]).
    pub fn with_avoidance(mut self, avoidance: Avoidance) -> Self {
        self.avoidance = Some(avoidance);
        self
    }

    /// Give the tracker the avoidance's narrowed corridor as its borders where it is
    /// narrower than the track (off by default: measured on the obstacle scenes, the rows
    /// that the narrowing moves at once, when an obstacle comes onto the grid, made contacts
    /// more frequent than the horizon plan alone; see docs/control.md).
    pub fn with_narrowed_borders(mut self, on: bool) -> Self {
        self.narrowed_borders = on;
        self
    }

    /// The avoidance, when there is one.
    pub fn avoidance(&self) -> Option<&Avoidance> {
        self.avoidance.as_ref()
    }

    /// The replanner, when there is one.
    pub fn replanner(&self) -> Option<&Replanner> {
        self.replanner.as_ref()
    }

    /// The tracker.
    pub fn tracker(&self) -> &T {
        &self.tracker
    }

    /// The reference of the last step (N + 1 points from the car's progress on).
    pub fn last_reference(&self) -> &[TrajectoryPoint] {
        &self.buf
    }

    /// The run is over: from the next step on, brake to a standstill along the path followed
    /// now instead of following the plan (see [`crate::finish`]); [`Controller::finish_phase`]
    /// says when the car is stopped. Not for the watchdog's or an e-stop's stop, which cut
    /// the drive at once. A second call changes nothing.
    pub fn finish(&mut self) {
        self.finish.request();
    }

    /// Finish mode's phase (off until [`Controller::finish`]).
    pub fn finish_phase(&self) -> FinishPhase {
        self.finish.phase()
    }

    /// Finish mode: its start, deadline and path.
    pub fn finisher(&self) -> &Finish {
        &self.finish
    }

    /// The standard deviations of the state the coming steps are given (the estimator's;
    /// `None`: none), for the tracker's uncertainty margin on the borders.
    pub fn set_state_std(&mut self, std: Option<[f64; 6]>) {
        self.tracker.set_state_std(std);
    }

    /// The track's borders at the stages of the last step (what the tracker was given).
    pub fn last_borders(&self) -> &[racecars_nmpc::StageBorder] {
        &self.borders
    }

    /// The borders at each stage of the coming step: where the stage is predicted to be
    /// (the tracker's last plan, one sample on; the reference's point before there is one),
    /// projected on the track, with the track's widths there, or the avoidance's narrowed
    /// corridor where it is narrower (its bounds are for the car's centre: half the body's
    /// width is added back, as the tracker takes its footprint off again).
    fn fill_borders(&mut self, track: &Track, s_car: f64, avoiding: bool) {
        let n = self.buf.len();
        self.borders.clear();
        let half_width = 0.5 * self.car.body.width_m;
        let narrow = self
            .avoidance
            .as_ref()
            .filter(|_| avoiding && self.narrowed_borders)
            .map(|a| (a.avoider().outcome().narrowings.as_slice(), a.spacing_m()));
        let mut hint = s_car;
        for k in 0..n {
            let predicted = self
                .tracker
                .predicted((k + 1).min(n - 1))
                .filter(|p| self.predicted_ok && p[0].is_finite() && p[1].is_finite());
            let q = &self.buf[k];
            let p = predicted.map_or(Vec2::new(q.x, q.y), |p| Vec2::new(p[0], p[1]));
            let (mut b, s) = stage_border(track, p, hint);
            hint = s;
            if let Some((nw, spacing)) = narrow {
                let d = track.delta_s(s_car, s).max(0.0) / spacing;
                let (i0, i1) = (d.floor() as usize, d.ceil() as usize);
                // Never narrower than the stage's reference point needs: the horizon plan
                // leads from wherever the car is into the gap (with the planner's re-entry
                // funnel), and a row that the reference itself breaks asks the NMPC for a
                // lateral jump, which it answers at full drive.
                let v_ref = b.nx * (q.x - b.x) + b.ny * (q.y - b.y);
                let (track_left, track_right) = (b.left, b.right);
                for w in nw.iter().filter(|w| w.index == i0 || w.index == i1) {
                    let right =
                        (track.offset_of_alpha(s, w.lo) + half_width).max(half_width - v_ref);
                    let left =
                        (-track.offset_of_alpha(s, w.hi) + half_width).max(v_ref + half_width);
                    b.right = b.right.min(right.min(track_right));
                    b.left = b.left.min(left.min(track_left));
                }
            }
            self.borders.push(b);
        }
    }

    /// Forget the warm start and the E_rr anchor (after the watchdog stopped the car).
    pub fn reset(&mut self) {
        self.tracker.reset();
        self.predicted_ok = false;
        self.planned_next = None;
        if let Some(a) = &mut self.avoidance {
            a.reset();
        }
    }

    /// One control step at time `t` for the car in state `m` on `track` among `obstacles`
    /// (ignored without [`Controller::with_avoidance`]).
    pub fn step(
        &mut self,
        t: f64,
        m: &CarMeasurement,
        track: &Track,
        obstacles: &[ObstacleState],
    ) -> StepOutcome {
        let p = Vec2::new(m.x, m.y);
        let pr = track.project(p, self.s_hint);
        self.s_hint = Some(pr.s);
        let e_rr = self.planned_next.map_or(0.0, |q| (p - q).norm());
        let n = self.tracker.horizon() + 1;
        let ts = self.tracker.ts();
        let mut reference = &self.reference;
        // The path starts in the direction the car moves (its course: the heading plus the
        // sideslip angle), which at the limit differs from where its nose points.
        let slip = if m.vx > 0.3 { m.vy.atan2(m.vx) } else { 0.0 };
        let car = HorizonStart {
            x: m.x,
            y: m.y,
            phi: m.yaw + slip,
            vx: m.vx,
        };
        let mut avoid = AvoidStep::default();
        let mut avoided = false;
        if let Some(a) = &mut self.avoidance {
            let (r, step) = a.step(t, track, &car, pr.s, pr.offset, obstacles);
            avoid = step;
            if let Some(r) = r {
                reference = r;
                avoided = true;
            }
        }
        if let (Some(r), false) = (&mut self.replanner, avoided || avoid.active) {
            let planned = match r.planner.plan(track, &r.global, &car, &[]) {
                Ok(plan) => r.reference.update(plan, r.v_min).is_ok(),
                Err(_) => false,
            };
            if planned {
                reference = &r.reference;
            } else {
                r.failures += 1;
            }
        }
        // Every plan is followed from the car's own speed up to the plan's (see
        // Reference::sample_catching_up): a plan at the limit starts at flying-lap speed, and a
        // standing start asked for it falls behind its reference and cuts across the track to
        // catch up (a plan with a dynamic optimum's state has it scaled to the lower speed).
        let sampled = if self.finish.is_on() {
            // The run is over: the braking profile along the path followed until now.
            let (len, global) = (track.length(), &self.reference);
            self.finish
                .reference_into(t, m, pr.s, ts, n, len, global, &mut self.buf)
        } else {
            let (model, duty) = (&self.model, self.car.limits.duty_cycle.hi);
            // The model's own v_x' on a straight at full duty (drive force after the friction
            // ellipse, rolling resistance and drag).
            let accel = move |v: f64| {
                LAUNCH_ACCEL_SHARE * model.rhs(0.0, v, 0.0, 0.0, 0.0, duty)[DynamicModel::VX]
            };
            let speed = m.vx.hypot(m.vy);
            let catch_up = CatchUp {
                accel: &accel,
                lr_m: self.car.chassis.lr_m,
                wheelbase_m: self.car.chassis.wheelbase_m(),
            };
            reference.sample_catching_up(pr.s, t, ts, n, speed, &catch_up, &mut self.buf)
        };
        if sampled.is_err() {
            // Only non-finite input fails; the state was checked by the caller, so this is
            // a defect: stop the car rather than track garbage.
            return StepOutcome {
                s: pr.s,
                offset: pr.offset,
                e_rr,
                avoid,
                finish: self.finish.phase(),
                ..Default::default()
            };
        }
        self.fill_borders(track, pr.s, avoid.active);
        self.tracker.set_borders(&self.borders);
        self.tracker.prepare(&self.buf);
        self.predicted_ok = true;
        let mut a = self.tracker.feedback(m);
        let lim = &self.car.limits;
        a.steering = if a.steering.is_finite() {
            lim.steering_rad.clamp(a.steering)
        } else {
            0.0
        };
        a.duty_cycle = if a.duty_cycle.is_finite() && !avoid.stop && !self.finish.phase().is_over()
        {
            lim.duty_cycle.clamp(a.duty_cycle)
        } else {
            // Not finite, stopping before a blockage, or stopped or overdue at the end: no drive.
            0.0_f64.clamp(lim.duty_cycle.lo, lim.duty_cycle.hi)
        };
        self.planned_next = self.buf.get(1).map(|q| Vec2::new(q.x, q.y));
        StepOutcome {
            answer: a,
            s: pr.s,
            offset: pr.offset,
            e_rr,
            v_ref: self.buf[0].vx,
            avoid,
            finish: self.finish.phase(),
        }
    }
}

/// The track's border slab where `p` projects on `track` (searching from arc length `hint`):
/// the centre-line point, the normal to the left, the widths and the curvature there; and the
/// arc length.
pub fn stage_border(track: &Track, p: Vec2, hint: f64) -> (racecars_nmpc::StageBorder, f64) {
    let pr = track.project(p, Some(hint));
    let smp = track.sample(pr.s);
    // The track's normal points right; the tracker's to the left.
    let b = racecars_nmpc::StageBorder {
        x: smp.position.x,
        y: smp.position.y,
        nx: -smp.normal.x,
        ny: -smp.normal.y,
        left: smp.width_left,
        right: smp.width_right,
        kappa: smp.curvature,
        margin: 0.0,
    };
    (b, pr.s)
}

/// Feed one step's outcome into the run statistics.
pub fn record(stats: &mut RunStats, t: f64, o: &StepOutcome, off_track: bool, collisions: u64) {
    let step = o.answer.prepare_s + o.answer.feedback_s;
    stats.record(t, o.s, o.offset, o.e_rr, off_track, collisions, step);
}
