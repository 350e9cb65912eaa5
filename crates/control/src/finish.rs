//! Finish mode: how a run that ends (its laps are done, its duration is over, an operator asked
//! it to stop) brings the car to a standstill on its line instead of cutting the motor.
//!
//! Cutting the drive at the end of a run lets the car coast off its line: at D = 0 with the
//! steering of the last step the thesis car left a narrow track 0.2 s after its last lap. In
//! finish mode ([`crate::Controller::finish`]) the controller keeps steering, and its reference
//! becomes a braking profile along the path it was following:
//!
//! - **The path** is taken once, at the first finish step: the reference of the step before
//!   (the N + 1 stages the tracker was following then: the global plan, the replanner's or
//!   the avoidance's horizon plan), continued along the global plan beyond its last stage, as
//!   far as the braking needs (1.2 times the profile's distance plus 0.5 m), by arc length.
//!   Past its end the path goes straight on.
//! - **The speed** falls from the car's speed at that step, `v_0`, at a share
//!   ([`BRAKE_DECEL_SHARE`]) of what the car's model brakes on a straight at its lowest duty
//!   cycle (`limits.duty_cycle.lo`: the motor's braking where the car has one, else the
//!   rolling resistance and the drag alone), `v' = -ramp(t) share a(max(v, stop speed))`,
//!   down to 0; the ramp grows from 0 to 1 over the first [`BRAKE_RAMP_S`] (a jerk limit).
//!   The share keeps the rest of the car's braking for the tracker; below the stop speed the
//!   deceleration is the one at the stop speed, so the profile reaches 0 in finite time (the
//!   rolling resistance alone fades to nothing at rest).
//! - **Each step** the profile is advanced to the step's time; stage 0 is where the path passes
//!   the car's centre-line arc length (the reference is anchored on the car's progress, as
//!   [`racecars_planner::Reference::sample_into`] anchors the plan), at the lower of the
//!   profile's speed and the car's; stage k follows at `t + k Ts`, each stage's speed the
//!   previous one's braked over Ts, its position the distance those speeds cover. The
//!   stages carry no dynamic state (`TrajectoryPoint::state = None`): the NMPC tracks the
//!   steady-state values for the path's curvature and the braking speed.
//! - **The end**: the car is stopped ([`FinishPhase::Stopped`]) once its speed is below
//!   [`STOP_SPEED_MPS`]; the caller then sends D = 0 and ends. A car that is not stopped by
//!   the deadline ([`Finish::deadline`]: [`TIME_BOUND_FACTOR`] times the profile's own time to
//!   a standstill, at least [`MIN_TIME_BOUND_S`]) is [`FinishPhase::Overdue`]: the motor is cut
//!   anyway, and the caller says so loudly. In both phases the controller answers D = 0 (the
//!   car's lowest duty cycle clamped to 0).
//!
//! What finish mode is not: the watchdog's stop (stale or lost estimates) and the e-stop cut
//! the motor at once, as before; they do not go through here. Obstacle avoidance still runs
//! while braking (its stop before a blockage still cuts the drive), but the braking path is
//! the one taken at the first finish step. Nothing is allocated per step: the path's buffers
//! are sized when the controller is made.

use crate::controller::CarMeasurement;
use racecars_model::{CarParams, DynamicModel};
use racecars_planner::{PlanError, Reference, TrajectoryPoint};

/// Below this speed (of the car's centre of gravity, `hypot(v_x, v_y)`) a braking car counts
/// as stopped, m/s: 5 cm/s, under 1 mm per 100 Hz step, about what the estimate's speed noise
/// is at rest.
pub const STOP_SPEED_MPS: f64 = 0.05;

/// The share of the car's own braking (its model's deceleration at the lowest duty cycle) the
/// braking profile asks for.
pub const BRAKE_DECEL_SHARE: f64 = 0.9;

/// The profile's deceleration ramps up from 0 over this time, s: a jerk limit. Lifting off
/// at once from full drive in a turn at the limit set the NMPC's steering chattering at its rate
/// limit for about 0.2 s (the sum of the steering's step changes over the first 40 steps went
/// from 0.9-2.0 rad to 0.02-0.25 rad with this ramp, for 0.1-0.2 m more braking distance;
/// `min_time` preset, both cars, `limit/sweepers_cw_narrow` and `hairpins`).
pub const BRAKE_RAMP_S: f64 = 0.2;

/// The braking's time bound is at least this, s.
pub const MIN_TIME_BOUND_S: f64 = 3.0;

/// ... and at least this many times the profile's own time from the car's speed to 0.
pub const TIME_BOUND_FACTOR: f64 = 1.5;

/// Points of the braking path at most (beyond the horizon's N + 1).
const PATH_POINTS: usize = 1024;

/// Spacing of the braking path's points beyond the horizon, m (wider when the braking distance
/// needs more than [`PATH_POINTS`] of them).
const PATH_SPACING_M: f64 = 0.02;

/// Where a run is in its finish.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FinishPhase {
    /// Racing: the plan is followed (no finish asked for).
    #[default]
    Off,
    /// Braking along the path to a standstill.
    Braking,
    /// Below [`STOP_SPEED_MPS`]: the controller answers D = 0; the run may end.
    Stopped,
    /// Not stopped by the deadline: the controller answers D = 0 (the motor is cut).
    Overdue,
}

impl FinishPhase {
    /// Stopped or overdue: the controller answers D = 0 and the caller ends the run.
    pub fn is_over(self) -> bool {
        matches!(self, FinishPhase::Stopped | FinishPhase::Overdue)
    }
}

/// The braking at the end of a run: see the module docs. Owned by [`crate::Controller`].
#[derive(Debug, Clone)]
pub struct Finish {
    model: DynamicModel,
    duty_lo: f64,
    phase: FinishPhase,
    /// False from [`Finish::request`] until the first finish step took the path.
    started: bool,
    t0: f64,
    v0: f64,
    deadline: f64,
    /// The profile's distance from `v0` to 0, m.
    planned_distance: f64,
    t_prof: f64,
    v_prof: f64,
    /// The car's centre-line arc length, unwrapped along the path.
    s_car: f64,
    // The path, by arc length `d` from its first point.
    d: Vec<f64>,
    s: Vec<f64>,
    x: Vec<f64>,
    y: Vec<f64>,
    phi: Vec<f64>,
    kappa: Vec<f64>,
}

/// `x` wrapped into `[-l/2, l/2)`.
fn wrap_half(x: f64, l: f64) -> f64 {
    if l > 0.0 {
        (x + 0.5 * l).rem_euclid(l) - 0.5 * l
    } else {
        x
    }
}

fn not_finite(what: &str, value: f64) -> PlanError {
    PlanError::NotFinite {
        what: what.to_string(),
        value,
    }
}

impl Finish {
    /// Finish mode for `car`, with room for a reference of `stages` (N + 1) points.
    pub fn new(car: &CarParams, stages: usize) -> Self {
        let cap = PATH_POINTS + stages;
        Finish {
            model: DynamicModel::new(car),
            duty_lo: car.limits.duty_cycle.lo,
            phase: FinishPhase::Off,
            started: false,
            t0: 0.0,
            v0: 0.0,
            deadline: 0.0,
            planned_distance: 0.0,
            t_prof: 0.0,
            v_prof: 0.0,
            s_car: 0.0,
            d: Vec::with_capacity(cap),
            s: Vec::with_capacity(cap),
            x: Vec::with_capacity(cap),
            y: Vec::with_capacity(cap),
            phi: Vec::with_capacity(cap),
            kappa: Vec::with_capacity(cap),
        }
    }

    /// Brake from the next step on (a second call changes nothing).
    pub fn request(&mut self) {
        if self.phase == FinishPhase::Off {
            self.phase = FinishPhase::Braking;
            self.started = false;
        }
    }

    /// The phase.
    pub fn phase(&self) -> FinishPhase {
        self.phase
    }

    /// Whether finish mode was asked for (braking, stopped or overdue).
    pub fn is_on(&self) -> bool {
        self.phase != FinishPhase::Off
    }

    /// The time of the first finish step, s (0 before it).
    pub fn start_time(&self) -> f64 {
        self.t0
    }

    /// The car's speed at the first finish step, m/s.
    pub fn start_speed(&self) -> f64 {
        self.v0
    }

    /// The step time after which a car not yet stopped is [`FinishPhase::Overdue`], s.
    pub fn deadline(&self) -> f64 {
        self.deadline
    }

    /// The braking profile's distance from the start speed to 0, m.
    pub fn planned_distance(&self) -> f64 {
        self.planned_distance
    }

    /// The braking profile's deceleration at speed `v`, m/s^2 (> 0): the share of the model's
    /// on a straight at the lowest duty cycle, at `max(v, STOP_SPEED_MPS)`.
    pub fn deceleration(&self, v: f64) -> f64 {
        let v = v.max(STOP_SPEED_MPS);
        let a = -self.model.rhs(0.0, v, 0.0, 0.0, 0.0, self.duty_lo)[DynamicModel::VX];
        // A model that does not brake (a defect the car file's checks keep out) still stops
        // the profile: 1 cm/s^2.
        BRAKE_DECEL_SHARE * if a.is_finite() { a.max(0.01) } else { 0.01 }
    }

    /// The share of the profile's deceleration at time `t`: from 0 at the first finish step
    /// to 1 after [`BRAKE_RAMP_S`].
    pub fn ramp(&self, t: f64) -> f64 {
        ((t - self.t0) / BRAKE_RAMP_S).clamp(0.0, 1.0)
    }

    /// The profile's speed `dt` after speed `v` at time `t` (Euler steps of at most `ts`, each
    /// at the ramp of its end).
    fn brake(&self, mut v: f64, mut t: f64, mut dt: f64, ts: f64) -> f64 {
        while dt > 0.0 && v > 0.0 {
            let h = dt.min(ts);
            t += h;
            v = (v - self.ramp(t) * self.deceleration(v) * h).max(0.0);
            dt -= h;
        }
        v
    }

    /// The braking path's arc length where the path passes the centre-line arc length `s`
    /// (unwrapped), m.
    fn d_at_s(&self, s: f64) -> f64 {
        let n = self.s.len();
        if s <= self.s[0] {
            return 0.0;
        }
        if s >= self.s[n - 1] {
            return self.d[n - 1] + (s - self.s[n - 1]);
        }
        let i = self.s.partition_point(|&x| x <= s).clamp(1, n - 1) - 1;
        let ds = self.s[i + 1] - self.s[i];
        let f = if ds > 0.0 { (s - self.s[i]) / ds } else { 0.0 };
        self.d[i] + f * (self.d[i + 1] - self.d[i])
    }

    /// The path's point at arc length `d` (beyond its end: straight on), without t and v.
    pub fn point_at(&self, d: f64) -> TrajectoryPoint {
        let n = self.d.len();
        let (x, y, phi, kappa, s) = if n == 1 || d >= self.d[n - 1] {
            let k = n - 1;
            let extra = (d - self.d[k]).max(0.0);
            (
                self.x[k] + extra * self.phi[k].cos(),
                self.y[k] + extra * self.phi[k].sin(),
                self.phi[k],
                0.0,
                self.s[k] + extra,
            )
        } else {
            let d = d.max(0.0);
            let i = self.d.partition_point(|&x| x <= d).clamp(1, n - 1) - 1;
            let dl = self.d[i + 1] - self.d[i];
            let f = if dl > 0.0 { (d - self.d[i]) / dl } else { 0.0 };
            let lerp = |v: &[f64]| v[i] + f * (v[i + 1] - v[i]);
            (
                lerp(&self.x),
                lerp(&self.y),
                lerp(&self.phi),
                lerp(&self.kappa),
                lerp(&self.s),
            )
        };
        TrajectoryPoint {
            t: 0.0,
            s,
            x,
            y,
            phi,
            vx: 0.0,
            kappa,
            state: None,
        }
    }

    /// The path's length, m (0 before the first finish step).
    pub fn path_length(&self) -> f64 {
        self.d.last().copied().unwrap_or(0.0)
    }

    fn push(&mut self, p: &TrajectoryPoint) {
        if self.d.len() == self.d.capacity() {
            return;
        }
        let d = match (self.x.last(), self.y.last(), self.d.last()) {
            (Some(&x), Some(&y), Some(&d)) => d + (p.x - x).hypot(p.y - y),
            _ => 0.0,
        };
        self.d.push(d);
        self.s.push(p.s);
        self.x.push(p.x);
        self.y.push(p.y);
        self.phi.push(p.phi);
        self.kappa.push(p.kappa);
    }

    /// The first finish step: the profile from the car's speed, the deadline, and the path from
    /// `previous` (the last step's reference) on along `global`.
    // reference_into's inputs, taken apart: grouping them would only rename them.
    #[allow(clippy::too_many_arguments)]
    fn start(
        &mut self,
        t: f64,
        speed: f64,
        s_car: f64,
        ts: f64,
        track_length: f64,
        previous: &[TrajectoryPoint],
        global: &Reference,
    ) {
        self.started = true;
        self.t0 = t;
        self.v0 = speed;
        self.t_prof = t;
        self.v_prof = speed;
        // The profile's time and distance to 0 (Euler steps of Ts, as the stages are made).
        let (mut v, mut time, mut dist) = (speed, 0.0, 0.0);
        while v > 0.0 && time < 600.0 {
            let next = self.brake(v, t + time, ts, ts);
            dist += 0.5 * (v + next) * ts;
            time += ts;
            v = next;
        }
        self.planned_distance = dist;
        self.deadline = t + MIN_TIME_BOUND_S.max(TIME_BOUND_FACTOR * time);
        let needed = 1.2 * dist + 0.5;
        for v in [
            &mut self.d,
            &mut self.s,
            &mut self.x,
            &mut self.y,
            &mut self.phi,
            &mut self.kappa,
        ] {
            v.clear();
        }
        // The reference the tracker was following: its stages, as far as needed (unless it
        // is not where the car is: a reference from before a stop).
        let fits = previous
            .first()
            .is_some_and(|p| (-0.5..=0.1).contains(&wrap_half(p.s - s_car, track_length)));
        for p in previous.iter().take_while(|_| fits) {
            if self.path_length() > needed {
                break;
            }
            self.push(p);
        }
        let room = (self.d.capacity() - self.d.len()).max(1);
        let spacing = PATH_SPACING_M.max((needed - self.path_length()) / room as f64);
        // On along the global plan, from one spacing past the last stage's arc length (the
        // horizon plan of a replanner ends on the global line) or from the car.
        let (s_from, phi_near) = match (self.s.last(), self.phi.last()) {
            (Some(&s), Some(&phi)) => (s + spacing, Some(phi)),
            _ => (s_car, None),
        };
        let mut tau = global.time_at_s(s_from);
        let first = global.at_time(tau);
        let s_shift = s_from - first.s - wrap_half(s_from - first.s, track_length);
        let phi_shift = phi_near.map_or(0.0, |phi| {
            let tau2 = std::f64::consts::TAU;
            ((phi - first.phi) / tau2).round() * tau2
        });
        let mut guard = 0;
        while self.path_length() <= needed && self.d.len() < self.d.capacity() && guard < 100_000 {
            let mut p = global.at_time(tau);
            p.s += s_shift;
            p.phi += phi_shift;
            self.push(&p);
            tau += spacing / p.vx.max(1e-3);
            guard += 1;
        }
        if self.d.is_empty() {
            // An empty global plan (a defect): stand where the car is.
            self.push(&TrajectoryPoint {
                s: s_car,
                ..Default::default()
            });
        }
        self.s_car = self.s[0] + wrap_half(s_car - self.s[0], track_length);
    }

    /// A finish step at time `t` for the car in state `m` at centre-line arc length `s_car`:
    /// takes the path on the first one (from `out`, the last step's reference, and `global`),
    /// advances the profile, updates the phase and writes the `count` stages at `t + k ts` into
    /// `out` (no allocation within its capacity). Returns the number of stages.
    // The step's time, state and progress, the tracker's Ts and N + 1, the track's length, the
    // plan and the buffer: grouping them would only rename them.
    #[allow(clippy::too_many_arguments)]
    pub fn reference_into(
        &mut self,
        t: f64,
        m: &CarMeasurement,
        s_car: f64,
        ts: f64,
        count: usize,
        track_length: f64,
        global: &Reference,
        out: &mut Vec<TrajectoryPoint>,
    ) -> Result<usize, PlanError> {
        let speed = m.vx.hypot(m.vy);
        for (what, v) in [("finish time", t), ("car speed", speed), ("car s", s_car)] {
            if !v.is_finite() {
                return Err(not_finite(what, v));
            }
        }
        if !(ts.is_finite() && ts > 0.0) {
            return Err(not_finite("Ts", ts));
        }
        if self.phase == FinishPhase::Off {
            self.request();
        }
        if !self.started {
            self.start(t, speed, s_car, ts, track_length, out, global);
        }
        if t > self.t_prof {
            self.v_prof = self.brake(self.v_prof, self.t_prof, t - self.t_prof, ts);
            self.t_prof = t;
        }
        if self.phase == FinishPhase::Braking {
            if speed < STOP_SPEED_MPS {
                self.phase = FinishPhase::Stopped;
            } else if t > self.deadline {
                self.phase = FinishPhase::Overdue;
            }
        }
        self.s_car += wrap_half(s_car - self.s_car, track_length);
        let mut d = self.d_at_s(self.s_car);
        let mut v = if self.phase.is_over() {
            0.0
        } else {
            self.v_prof.min(speed)
        };
        out.clear();
        for k in 0..count {
            let mut p = self.point_at(d);
            p.t = t + k as f64 * ts;
            p.vx = v;
            out.push(p);
            let next = self.brake(v, p.t, ts, ts);
            d += 0.5 * (v + next) * ts;
            v = next;
        }
        Ok(count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use racecars_planner::{Plan, PlanPoint};

    /// A closed anticlockwise circle of radius `r` about the origin, its centre line the path,
    /// at `v` m/s, from (r, 0).
    fn circle(r: f64, v: f64) -> (Plan, f64) {
        let n = 600;
        let length = std::f64::consts::TAU * r;
        let points = (0..n)
            .map(|i| {
                let th = std::f64::consts::TAU * i as f64 / n as f64;
                PlanPoint {
                    s: r * th,
                    alpha: 0.5,
                    x: r * th.cos(),
                    y: r * th.sin(),
                    psi: th + std::f64::consts::FRAC_PI_2,
                    kappa: 1.0 / r,
                    l: r * th,
                    vx: v,
                    ax: 0.0,
                    v_limit: v,
                    state: None,
                }
            })
            .collect();
        let plan = Plan {
            points,
            closed: true,
            length,
            track_length: length,
            ..Default::default()
        };
        (plan, length)
    }

    fn car_at(r: f64, th: f64, v: f64) -> CarMeasurement {
        CarMeasurement {
            x: r * th.cos(),
            y: r * th.sin(),
            yaw: th + std::f64::consts::FRAC_PI_2,
            vx: v,
            ..Default::default()
        }
    }

    /// The profile of one finish step: speeds fall stage by stage (never rise) at the share of
    /// the model's braking, the positions lie on the path the distance those speeds cover,
    /// and no stage carries the plan's dynamic state.
    #[test]
    fn a_braking_reference_slows_along_the_path() {
        let (r, v0, ts, n) = (1.0, 2.0, 0.01, 41);
        let (plan, length) = circle(r, v0);
        let global = Reference::new(&plan, 0.05).unwrap();
        for car in [CarParams::thesis(), CarParams::orca()] {
            let mut f = Finish::new(&car, n);
            let mut out = Vec::with_capacity(n);
            let th = 0.3;
            let m = car_at(r, th, v0);
            let k = f
                .reference_into(1.0, &m, r * th, ts, n, length, &global, &mut out)
                .unwrap();
            assert_eq!((k, out.len()), (n, n));
            assert_eq!(f.phase(), FinishPhase::Braking);
            assert!((out[0].vx - v0).abs() < 1e-12, "stage 0 at the car's speed");
            for w in out.windows(2) {
                assert!(w[1].vx <= w[0].vx, "{} then {}", w[0].vx, w[1].vx);
                let dv = w[0].vx - w[1].vx;
                // At the share of the model's braking, ramped up over BRAKE_RAMP_S.
                let ramp = ((w[1].t - 1.0) / BRAKE_RAMP_S).clamp(0.0, 1.0);
                let a = ramp * f.deceleration(w[0].vx) * ts;
                assert!((dv - a).abs() < 1e-12, "braked by {dv}, not {a}");
                // Along the circle: the chord between stages is the distance their speeds
                // cover (to the chord's sagitta).
                let chord = (w[1].x - w[0].x).hypot(w[1].y - w[0].y);
                let dist = 0.5 * (w[0].vx + w[1].vx) * ts;
                assert!((chord - dist).abs() < 1e-4, "{chord} vs {dist}");
                assert!((w[1].t - w[0].t - ts).abs() < 1e-12);
            }
            for p in &out {
                assert!(p.state.is_none());
                assert!(((p.x.hypot(p.y)) - r).abs() < 2e-4, "off the path: {p:?}");
                assert!((p.kappa - 1.0 / r).abs() < 1e-9);
                // s on the centre line matches the position's angle.
                let ang = p.y.atan2(p.x).rem_euclid(std::f64::consts::TAU);
                assert!((p.s.rem_euclid(length) - r * ang).abs() < 1e-3, "{p:?}");
            }
            assert!((out[0].s - r * th).abs() < 1e-9, "stage 0 where the car is");
            assert!(
                out[n - 1].vx < out[0].vx - 0.1,
                "it brakes within the horizon"
            );
            // The deceleration is a share of the model's at the lowest duty cycle.
            let model = DynamicModel::new(&car);
            let lo = car.limits.duty_cycle.lo;
            let a_model = -model.rhs(0.0, 1.0, 0.0, 0.0, 0.0, lo)[DynamicModel::VX];
            assert!((f.deceleration(1.0) - BRAKE_DECEL_SHARE * a_model).abs() < 1e-12);
            assert!(f.deadline() >= 1.0 + MIN_TIME_BOUND_S);
        }
    }

    /// A car that follows the braking reference exactly (each step it is where stage 1 said,
    /// at stage 1's speed): its speed falls without ever rising, it stays on the path, it stops
    /// before the deadline and after about the profile's planned distance, and from then on
    /// the reference stands still.
    #[test]
    fn a_car_on_the_braking_reference_comes_to_a_standstill_on_the_path() {
        let (r, v0, ts, n) = (0.8, 2.5, 0.01, 41);
        let (plan, length) = circle(r, v0);
        let global = Reference::new(&plan, 0.05).unwrap();
        for car in [CarParams::thesis(), CarParams::orca()] {
            let mut f = Finish::new(&car, n);
            // The last step's reference: the plan ahead of the car (the global path here).
            let mut out = Vec::with_capacity(n);
            global.sample_into(0.0, 0.0, ts, n, &mut out).unwrap();
            let mut m = car_at(r, 0.0, v0);
            let (mut t, mut s, mut prev_v) = (ts, 0.0_f64, f64::INFINITY);
            let mut travelled = 0.0;
            let stopped_at = loop {
                f.reference_into(
                    t,
                    &m,
                    s.rem_euclid(length),
                    ts,
                    n,
                    length,
                    &global,
                    &mut out,
                )
                .unwrap();
                if f.phase() == FinishPhase::Stopped {
                    break t;
                }
                assert_eq!(f.phase(), FinishPhase::Braking, "t = {t}");
                assert!(out[0].vx <= prev_v + 1e-12, "the speed rose at t = {t}");
                prev_v = out[0].vx;
                let next = out[1];
                travelled += (next.x - m.x).hypot(next.y - m.y);
                let th = next.y.atan2(next.x);
                m = car_at(r, th, next.vx);
                assert!((m.x.hypot(m.y) - r).abs() < 2e-4);
                s = next.s;
                t += ts;
                assert!(t < 60.0, "never stopped");
            };
            assert!(
                stopped_at <= f.deadline(),
                "{} > {}",
                stopped_at,
                f.deadline()
            );
            let planned = f.planned_distance();
            assert!(
                (travelled - planned).abs() < 0.02 + 0.02 * planned,
                "{}: travelled {travelled} m, planned {planned} m",
                car.name
            );
            // Stopped: the reference stands at the car, at speed 0.
            assert!(out.iter().all(|p| p.vx == 0.0));
            assert!(
                out.iter()
                    .all(|p| (p.x - out[0].x).hypot(p.y - out[0].y) < 1e-12)
            );
        }
    }

    /// Past the deadline without stopping (a car that does not brake), the phase is overdue.
    #[test]
    fn a_car_that_does_not_stop_is_overdue_at_the_deadline() {
        let (r, v0, ts, n) = (1.0, 2.0, 0.01, 11);
        let (plan, length) = circle(r, v0);
        let global = Reference::new(&plan, 0.05).unwrap();
        let mut f = Finish::new(&CarParams::orca(), n);
        let mut out = Vec::with_capacity(n);
        let mut t = 0.0;
        loop {
            let th = (v0 * t / r) % std::f64::consts::TAU;
            let m = car_at(r, th, v0);
            f.reference_into(t, &m, r * th, ts, n, length, &global, &mut out)
                .unwrap();
            if f.phase() != FinishPhase::Braking {
                break;
            }
            t += ts;
        }
        assert_eq!(f.phase(), FinishPhase::Overdue);
        assert!(t > f.deadline() && t < f.deadline() + 2.0 * ts);
        assert!(out.iter().all(|p| p.vx == 0.0));
    }
}
