//! The identification experiments' driver: a [`Tracker`] that ignores the plan and drives
//! the track's centre line (feed-forward of its curvature, feedback on the heading and
//! lateral errors), with a speed schedule held by a
//! proportional-integral feedback on the duty cycle (the thesis's "proportional feedback ...
//! to guarantee a constant value", with an integral so that a wrong drivetrain guess does not
//! leave an offset). It knows only the car's nominal parameters and the track, so it runs on
//! a real car as on the simulator (`vcu identify run`).
//!
//! **Steady state on a track.** The thesis ramps the steering at 0.1 rad/s at constant speed
//! (ISO 4138's constant-speed method), which needs an open floor several metres across. A
//! table-top track has none, so here the car holds steady turns on the track's own bends
//! (ISO 4138's constant-radius method): eq 2.46-2.47 hold in any steady state. Each level is
//! a lateral acceleration a, a fraction of the nominal car's limit from 40 % to 110 % (or of
//! what 90 % of its top speed gives in the tightest bend, if that is less): the
//! speed target along the track is `sqrt(a / |kappa(s)|)`, capped at 1.2 times the speed of
//! the tightest bend, with the braking before each bend planned at 60 % of what the car's
//! lowest duty cycle and its resistances give (a backward pass; a forward pass at its
//! acceleration), looked up 0.1 s ahead of the car. Every bend is then at the same lateral
//! acceleration and the levels walk the force curves up to the limit. Both turning directions: the track is
//! driven both ways (`vcu identify run` writes the reversed track).
//!
//! **Longitudinal.** Duty-cycle steps from rest-ish speed to a cap where every bend is safe,
//! each followed by a coast-down with D = 0 (C_r0, C_r2 from the coasts; C_m1, C_m2 from the
//! steps).
//!
//! **On the track, always.** When the car's body comes within [`BORDER_MARGIN_M`] of a
//! border, or will at its present lateral drift within [`PREVIEW_S`], or its rear slip angle stays past [`MAX_SIDESLIP_RAD`] (or half the nominal rear
//! tyre's peak slip angle, if more) for [`SLIDE_SAMPLES`] steps, the level is abandoned: the car brakes
//! (the lowest duty cycle of the car file: ORCA's -0.1, the thesis car's 0 is a coast) and the
//! steering keeps following the centre line until the car has slowed; the next level starts
//! after that. Two abandoned levels in a
//! row end the experiment (the levels beyond are faster still). The car is never asked to
//! leave the track; a level that ends this way is the one where an axle saturated, which is
//! the data the fit most needs.

use racecars_control::{CarMeasurement, Tracker, TrackerAnswer};
use racecars_model::CarParams;
use racecars_planner::TrajectoryPoint;
use racecars_track::Track;

/// Speed levels of the steady-state experiment (`vcu identify`, `vcu run` driving one).
pub const SPEED_LEVELS: usize = 6;

/// The body's distance to a border that abandons a level, m.
pub const BORDER_MARGIN_M: f64 = 0.02;
/// Rear slip angle (eq 2.44) that abandons a level (a slide beginning), at least, rad; more
/// where the nominal rear tyre peaks later: half its peak slip angle.
pub const MAX_SIDESLIP_RAD: f64 = 0.25;
/// How far ahead the border test looks along the car's lateral drift, s.
pub const PREVIEW_S: f64 = 0.3;
/// Samples in a row over the slip angle that make a slide (one is noise).
pub const SLIDE_SAMPLES: u32 = 3;

/// Which experiment.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Kind {
    /// Constant speeds on the bends.
    SteadyState,
    /// Duty steps and coast-downs.
    Longitudinal,
}

/// One level of a schedule.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Level {
    /// This lateral acceleration (m/s^2) in the bends, for this long (s), with its speed
    /// profile (index into `profiles`).
    Lateral(f64, f64, usize),
    /// This duty cycle until the speed cap or this long, then coast to `coast_to` m/s.
    Step(f64, f64),
}

/// How a level ended.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct LevelOutcome {
    /// The level's lateral acceleration (m/s^2) or duty cycle.
    pub target: f64,
    /// Abandoned near a border.
    pub abandoned: bool,
    /// Why: `border`, `slide` (the rear slip angle), or empty when it ran its time.
    pub reason: &'static str,
    /// Start and end, s of the experiment's clock.
    pub t_start: f64,
    /// See `t_start`.
    pub t_end: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    Run,
    /// Coasting after a level (abandoned, or a step's coast-down) until the speed is below
    /// this, or the time.
    Coast {
        below: f64,
        until: f64,
    },
    Done,
}

/// The driver.
pub struct ExperimentDriver {
    kind: Kind,
    car: CarParams,
    track: Track,
    ts: f64,
    horizon: usize,
    levels: Vec<Level>,
    level: usize,
    level_start: f64,
    phase: Phase,
    t: f64,
    integral: f64,
    s_car: f64,
    abandoned_in_row: u32,
    outcomes: Vec<LevelOutcome>,
    v_cap: f64,
    offset: f64,
    max_slip: f64,
    slip_run: u32,
    offset_rate: f64,
    understeer: f64,
    /// Per steady-state level: the speed target every [`PROFILE_STEP_M`] of arc length.
    profiles: Vec<Vec<f64>>,
}

/// Laps of the tightest bend's speed each steady-state level lasts (its data is the fit's:
/// the pose noise averages out over the laps).
pub const LAPS_PER_LEVEL: f64 = 6.0;

/// Spacing of the speed profiles, m.
pub const PROFILE_STEP_M: f64 = 0.02;

/// The speed target of a steady-state level (see the module docs).
fn speed_profile(car: &CarParams, track: &Track, a: f64, v_cap: f64) -> Vec<f64> {
    let n = (track.length() / PROFILE_STEP_M).ceil().max(3.0) as usize;
    let ds = track.length() / n as f64;
    let v_top = 0.9 * car.max_speed(car.limits.duty_cycle.hi);
    let mut v: Vec<f64> = (0..n)
        .map(|i| {
            let k = track.curvature(i as f64 * ds).abs().max(1e-3);
            (a / k).sqrt().min(v_cap).min(v_top)
        })
        .collect();
    let m = car.chassis.mass_kg;
    let brake = |v: f64| {
        let f = -car.longitudinal_force(v, car.limits.duty_cycle.lo.min(0.0));
        0.6 * (f / m).max(0.3)
    };
    let accel = |v: f64| 0.6 * (car.longitudinal_force(v, car.limits.duty_cycle.hi) / m).max(0.1);
    // Two rounds of each pass: the lap is closed.
    for _ in 0..2 {
        for i in (0..2 * n).rev() {
            let (j, k) = (i % n, (i + 1) % n);
            v[j] = v[j].min((v[k] * v[k] + 2.0 * brake(v[k]) * ds).sqrt());
        }
        for i in 0..2 * n {
            let (j, k) = (i % n, (i + 1) % n);
            v[k] = v[k].min((v[j] * v[j] + 2.0 * accel(v[j]) * ds).sqrt());
        }
    }
    v
}

/// Largest |curvature| of the centre line, 1/m.
fn max_curvature(track: &Track) -> f64 {
    let n = (track.length() / 0.01).ceil() as usize;
    (0..n)
        .map(|i| track.curvature(i as f64 * track.length() / n as f64).abs())
        .fold(1e-3, f64::max)
}

impl ExperimentDriver {
    /// The experiment `kind` for the nominal `car` on `track`, stepping every `ts` with a
    /// reference of `horizon + 1` points (the controller's). Steady state: `speeds` levels
    /// from 35 % to 110 % of `sqrt(a_lat R_min)` (the nominal car's lateral limit in the
    /// tightest bend), each for [`LAPS_PER_LEVEL`] laps at the speed of the tightest bend. Longitudinal: steps
    /// of D = 0.15 ... 1.0, each to a speed cap of `sqrt(0.5 a_lat R_min)`, then a coast-down.
    pub fn new(
        kind: Kind,
        car: &CarParams,
        track: &Track,
        ts: f64,
        horizon: usize,
        levels: usize,
    ) -> Self {
        // The limit the levels climb to: the tyres' (nominal) or, for a car whose tyres hold
        // more than its top speed can ask for in the tightest bend, what 90 % of the top
        // speed gives there.
        let r_min = 1.0 / max_curvature(track);
        let v_top = 0.9 * car.max_speed(car.limits.duty_cycle.hi);
        let a_lat = car.lateral_acceleration_limit().min(v_top * v_top / r_min);
        let mut profiles = Vec::new();
        let levels: Vec<Level> = match kind {
            Kind::SteadyState => {
                let n = levels.max(2);
                (0..n)
                    .map(|k| {
                        let a = a_lat * (0.4 + 0.7 * k as f64 / (n - 1) as f64);
                        let v = (a * r_min).sqrt().max(0.3);
                        profiles.push(speed_profile(car, track, a, 1.2 * v));
                        Level::Lateral(a, 2.0 + LAPS_PER_LEVEL * track.length() / v, k)
                    })
                    .collect()
            }
            Kind::Longitudinal => [0.15, 0.25, 0.4, 0.6, 0.8, 1.0]
                .iter()
                .filter(|d| **d <= car.limits.duty_cycle.hi)
                .map(|&d| Level::Step(d, 2.0))
                .collect(),
        };
        ExperimentDriver {
            kind,
            car: car.clone(),
            track: track.clone(),
            ts,
            horizon,
            levels,
            level: 0,
            level_start: 0.0,
            phase: Phase::Run,
            t: 0.0,
            integral: 0.0,
            s_car: 0.0,
            abandoned_in_row: 0,
            outcomes: Vec::with_capacity(16),
            v_cap: (0.5 * a_lat * r_min).sqrt(),
            offset: 0.0,
            max_slip: car
                .tyres
                .rear
                .peak_slip_angle()
                .map_or(MAX_SIDESLIP_RAD, |a| (0.5 * a).max(MAX_SIDESLIP_RAD)),
            slip_run: 0,
            offset_rate: 0.0,
            understeer: car.understeer_gradient(),
            profiles,
        }
    }

    /// The experiment is over (the car is coasting to rest).
    pub fn done(&self) -> bool {
        self.phase == Phase::Done
    }

    /// How each level ended.
    pub fn outcomes(&self) -> &[LevelOutcome] {
        &self.outcomes
    }

    /// Which experiment.
    pub fn kind(&self) -> Kind {
        self.kind
    }

    /// Longest time the schedule can take, s (for a run's time limit).
    pub fn max_duration_s(&self) -> f64 {
        self.levels
            .iter()
            .map(|l| match l {
                Level::Lateral(_, hold, _) => hold + 4.0,
                Level::Step(_, t) => t + 6.0,
            })
            .sum::<f64>()
            + 2.0
    }

    fn end_level(&mut self, reason: &'static str) {
        let abandoned = !reason.is_empty();
        let target = match self.levels[self.level] {
            Level::Lateral(a, _, _) => a,
            Level::Step(d, _) => d,
        };
        self.outcomes.push(LevelOutcome {
            target,
            abandoned,
            reason,
            t_start: self.level_start,
            t_end: self.t,
        });
        self.abandoned_in_row = if abandoned {
            self.abandoned_in_row + 1
        } else {
            0
        };
        self.level += 1;
        self.integral = 0.0;
        let next_done = self.level >= self.levels.len() || self.abandoned_in_row >= 2;
        let coast_below = match self.kind {
            Kind::SteadyState if !abandoned => f64::INFINITY,
            Kind::SteadyState => 0.5,
            Kind::Longitudinal => 0.4,
        };
        self.phase = if next_done && !abandoned && self.kind == Kind::SteadyState {
            Phase::Done
        } else {
            Phase::Coast {
                below: coast_below,
                until: self.t + 4.0,
            }
        };
        if next_done {
            self.level = self.levels.len();
        }
    }

    /// Steering along the centre line: the bend's own angle `atan(l kappa)` plus the nominal
    /// car's understeer `K v^2 kappa` (feed-forward, `kappa` looked up 0.08 s ahead for the
    /// servo and the latency), and a feedback on the heading and lateral errors `e_phi`,
    /// `e_y` that makes the kinematic error dynamics per unit distance
    /// `e_y'' + 7.2 e_y' + 16 e_y = 0` (0.9 damped, 1.6 m to settle: gentle at any speed).
    fn steer(&self, m: &CarMeasurement) -> f64 {
        let l = self.car.chassis.wheelbase_m();
        let v = m.vx.max(0.1);
        let kappa = self.track.curvature(self.s_car + 0.08 * v);
        let t = self.track.tangent(self.s_car);
        let e_phi = racecars_planner::wrap_pi(m.yaw - t.y.atan2(t.x));
        let e_y = -self.offset;
        (l * kappa).atan() + self.understeer * v * v * kappa - l * (7.2 * e_phi + 16.0 * e_y)
    }

    /// The duty cycle that holds `v` in a turn at `steering` (nominal car): the straight-line
    /// resistances plus the front tyre's drag `F_fy sin(delta)`, `F_fy` being its share
    /// `l_r / l` of the turn's `m v^2 kappa`, `kappa = tan(delta) / l`.
    fn hold_speed(&self, v: f64, steering: f64) -> f64 {
        let c = &self.car.chassis;
        let l = c.wheelbase_m();
        let ffy = c.mass_kg * v * v * (steering.tan() / l).abs() * c.lr_m / l;
        let d = &self.car.drivetrain;
        let gain = (d.cm1 - d.cm2 * v).max(1e-3);
        let straight = self
            .car
            .duty_for_speed(v)
            .unwrap_or(self.car.limits.duty_cycle.hi);
        straight + ffy * steering.sin().abs() / gain
    }

    /// Level `k`'s speed target 0.1 s ahead of the car.
    fn speed_for(&self, k: usize, v: f64) -> f64 {
        let p = &self.profiles[k];
        let s = self.track.wrap(self.s_car + 0.1 * v.max(0.0));
        let i = ((s / self.track.length()) * p.len() as f64) as usize;
        p[i.min(p.len() - 1)]
    }

    /// Why the level must be abandoned now: `border` (the body within the margin of a
    /// border) or `slide` (the rear axle's slip angle past [`MAX_SIDESLIP_RAD`]: zero when the
    /// car rolls without slip, whatever the steering); empty when neither.
    fn danger(&mut self, m: &CarMeasurement) -> &'static str {
        let lr = self.car.chassis.lr_m;
        let slipping = m.vx > 0.5 && ((m.yaw_rate * lr - m.vy) / m.vx).atan().abs() > self.max_slip;
        self.slip_run = if slipping { self.slip_run + 1 } else { 0 };
        if self.slip_run >= SLIDE_SAMPLES {
            return "slide";
        }
        let s = self.s_car;
        // Where the car will be in PREVIEW_S at its present drift (the offset's rate,
        // smoothed): a car drifting out at the limit is caught while braking still helps.
        let right = self.offset + self.offset_rate * PREVIEW_S;
        let half = 0.5 * self.car.body.length_m.hypot(self.car.body.width_m);
        let room = if right >= 0.0 {
            self.track.width_right(s)
        } else {
            self.track.width_left(s)
        } - half
            - BORDER_MARGIN_M;
        if right.abs() > room { "border" } else { "" }
    }
}

impl Tracker for ExperimentDriver {
    fn horizon(&self) -> usize {
        self.horizon
    }

    fn ts(&self) -> f64 {
        self.ts
    }

    fn prepare(&mut self, _reference: &[TrajectoryPoint]) {}

    fn feedback(&mut self, m: &CarMeasurement) -> TrackerAnswer {
        self.t += self.ts;
        // The car's own place on the centre line (the plan's reference is not followed).
        let hint = if self.t <= self.ts {
            None
        } else {
            Some(self.s_car)
        };
        let pr = self
            .track
            .project(racecars_track::Vec2::new(m.x, m.y), hint);
        if hint.is_some() {
            let rate = (pr.offset - self.offset) / self.ts;
            self.offset_rate += 0.2 * (rate - self.offset_rate);
        }
        self.s_car = pr.s;
        self.offset = pr.offset;
        let steering = self.steer(m);
        let lim = self.car.limits;
        if self.phase == Phase::Run && self.level < self.levels.len() {
            let why = self.danger(m);
            if !why.is_empty() {
                self.end_level(why);
            }
        }
        if let Phase::Coast { below, until } = self.phase
            && (m.vx < below || self.t >= until)
        {
            self.phase = if self.level >= self.levels.len() {
                Phase::Done
            } else {
                Phase::Run
            };
            self.level_start = self.t;
        }
        let duty = match (self.phase, self.levels.get(self.level).copied()) {
            (Phase::Run, Some(Level::Lateral(_, hold, k))) => {
                if self.t - self.level_start >= hold {
                    self.end_level("");
                }
                let v = self.speed_for(k, m.vx);
                let e = v - m.vx;
                self.integral = (self.integral + e * self.ts).clamp(-0.5, 0.5);
                self.hold_speed(v, steering) + 0.5 * e + 1.0 * self.integral
            }
            (Phase::Run, Some(Level::Step(d, t_max))) => {
                if m.vx >= self.v_cap || self.t - self.level_start >= t_max {
                    self.end_level("");
                    0.0
                } else {
                    d
                }
            }
            _ => 0.0,
        };
        // Coasting after a level: brake with the lowest duty cycle (0 where the car has no
        // brake); done: roll to rest.
        let duty = match self.phase {
            Phase::Run => duty,
            Phase::Coast { .. } if self.outcomes.last().is_some_and(|o| o.abandoned) => {
                lim.duty_cycle.lo
            }
            _ => 0.0,
        };
        TrackerAnswer {
            steering: lim.steering_rad.clamp(steering),
            duty_cycle: lim.duty_cycle.clamp(duty),
            ..Default::default()
        }
    }

    fn reset(&mut self) {
        self.integral = 0.0;
    }
}
