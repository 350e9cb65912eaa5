//! Plans: the path with its speed, and the global (closed-lap) planner.

use std::time::Instant;

use racecars_track::{Track, Vec2};

use crate::config::{Lambda, PlannerConfig, SpeedMode};
use crate::error::PlanError;
use crate::geometry::{
    Corridor, GeometryOptimizer, GeometryReport, GeometryWeights, IterationSettings,
};
use crate::limits::VehicleLimits;
use crate::qp::{QpReport, QpSolver};
use crate::speed::{SpeedProfiler, limit_profile, travel_time};

/// The full state and inputs of a dynamic optimum at a vertex (the minimum-time planner's), as
/// feed-forward for the NMPC: it tracks these instead of the steady-state values it derives
/// from the path's curvature and speed.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FeedForward {
    /// Heading of the car's body from the x axis, unwrapped along the plan, rad.
    pub phi: f64,
    /// Body-frame velocities, m/s.
    pub vx: f64,
    /// Body-frame lateral velocity, m/s.
    pub vy: f64,
    /// Yaw rate, rad/s.
    pub omega: f64,
    /// Steering angle, rad.
    pub delta: f64,
    /// Duty cycle.
    pub duty: f64,
}

/// One vertex of a planned path.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlanPoint {
    /// Centre-line arc length of the sample, unwrapped (continuous along the plan), metres.
    pub s: f64,
    /// Lateral position (0 right border, 1 left border).
    pub alpha: f64,
    /// Position, metres.
    pub x: f64,
    /// Position, metres.
    pub y: f64,
    /// Heading of the path from the x axis (counter-clockwise), unwrapped, rad.
    pub psi: f64,
    /// Signed curvature of the path (positive turning left), 1/m.
    pub kappa: f64,
    /// Arc length along the path from the first vertex, metres.
    pub l: f64,
    /// Speed of the chosen profile, m/s.
    pub vx: f64,
    /// Longitudinal acceleration of the chosen profile, `(v_(i+1)^2 - v_i^2) / (2 dl)`, m/s^2.
    pub ax: f64,
    /// Speed of the minimum-time profile, m/s.
    pub v_limit: f64,
    /// The dynamic optimum's state here (minimum-time plans); `None` for the quasi-steady
    /// planner's paths.
    pub state: Option<FeedForward>,
}

/// How a plan was made.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlanReport {
    /// The geometry iteration.
    pub geometry: GeometryReport,
    /// The velocity QP (mode "qp").
    pub speed_qp: Option<QpReport>,
    /// Wall time of the geometry, seconds.
    pub geometry_seconds: f64,
    /// Wall time of the speed profiles, seconds.
    pub speed_seconds: f64,
    /// Wall time of the whole plan, seconds.
    pub total_seconds: f64,
}

/// A planned path with its speed profile.
#[derive(Debug, Clone, Default)]
pub struct Plan {
    /// The vertices.
    pub points: Vec<PlanPoint>,
    /// True for a closed lap (the last vertex joins the first).
    pub closed: bool,
    /// lambda used.
    pub lambda: f64,
    /// Path length (closed: including the closing segment), metres.
    pub length: f64,
    /// Time along the path at the minimum-time profile (a lap, when closed), seconds.
    pub limit_time: f64,
    /// Time along the path at the chosen profile, seconds.
    pub profile_time: f64,
    /// Which profile `vx` is.
    pub speed_mode: Option<SpeedMode>,
    /// Centre-line length of the track (the period of `s`), metres.
    pub track_length: f64,
    /// Timings and iteration counts.
    pub report: PlanReport,
}

impl Plan {
    /// Largest |kappa|, 1/m.
    pub fn max_curvature(&self) -> f64 {
        self.points.iter().fold(0.0, |a, p| a.max(p.kappa.abs()))
    }

    /// Segment length from vertex i to the next.
    pub fn segment_length(&self, i: usize) -> f64 {
        let n = self.points.len();
        if i + 1 < n {
            self.points[i + 1].l - self.points[i].l
        } else if self.closed {
            self.length - self.points[i].l
        } else {
            0.0
        }
    }

    /// alpha of the plan at centre-line arc length `s` (wrapped onto the lap for a closed plan;
    /// clamped to the ends of an open one), linear between vertices.
    pub fn alpha_at(&self, s: f64) -> f64 {
        self.interpolate(s, |p| p.alpha)
    }

    /// Speed of the chosen profile at `s` (as [`Plan::alpha_at`]).
    pub fn speed_at(&self, s: f64) -> f64 {
        self.interpolate(s, |p| p.vx)
    }

    /// Speed of the minimum-time profile at `s` (as [`Plan::alpha_at`]).
    pub fn limit_speed_at(&self, s: f64) -> f64 {
        self.interpolate(s, |p| p.v_limit)
    }

    fn interpolate(&self, s: f64, f: impl Fn(&PlanPoint) -> f64) -> f64 {
        let n = self.points.len();
        if n == 0 {
            return f64::NAN;
        }
        let s0 = self.points[0].s;
        if self.closed {
            let l = self.track_length;
            let u = (s - s0).rem_euclid(l);
            // Samples are equally spaced in s on a closed plan.
            let h = l / n as f64;
            let x = u / h;
            let i = (x.floor() as usize).min(n - 1);
            let t = (x - i as f64).clamp(0.0, 1.0);
            let j = if i + 1 == n { 0 } else { i + 1 };
            (1.0 - t) * f(&self.points[i]) + t * f(&self.points[j])
        } else {
            let last = self.points[n - 1].s;
            if s <= s0 {
                return f(&self.points[0]);
            }
            if s >= last {
                return f(&self.points[n - 1]);
            }
            let i = self.points.partition_point(|p| p.s <= s).clamp(1, n - 1) - 1;
            let (a, b) = (&self.points[i], &self.points[i + 1]);
            let t = ((s - a.s) / (b.s - a.s)).clamp(0.0, 1.0);
            (1.0 - t) * f(a) + t * f(b)
        }
    }

    /// Fills the points' geometry (x, y, psi, kappa, l, s, alpha) from a corridor and alpha, and
    /// returns the segment lengths in `dl`. `kappa` are the vertex curvatures (open ends: 0,
    /// replaced by the neighbour's).
    pub(crate) fn fill_geometry(
        &mut self,
        corridor: &Corridor,
        alpha: &[f64],
        kappa: &[f64],
        dl: &mut Vec<f64>,
    ) {
        let n = corridor.len();
        let closed = corridor.is_closed();
        self.closed = closed;
        self.points.clear();
        for (i, t) in corridor.samples().iter().enumerate() {
            let p = t.point_at(alpha[i]);
            self.points.push(PlanPoint {
                s: corridor.arc_lengths()[i],
                alpha: alpha[i],
                x: p.x,
                y: p.y,
                kappa: kappa[i],
                ..PlanPoint::default()
            });
        }
        if !closed && n >= 3 {
            self.points[0].kappa = self.points[1].kappa;
            self.points[n - 1].kappa = self.points[n - 2].kappa;
        }
        dl.clear();
        let segments = if closed { n } else { n - 1 };
        let mut l = 0.0;
        for i in 0..segments {
            let j = if i + 1 == n { 0 } else { i + 1 };
            let d =
                (self.points[j].x - self.points[i].x).hypot(self.points[j].y - self.points[i].y);
            self.points[i].l = l;
            l += d;
            dl.push(d);
        }
        if !closed {
            self.points[n - 1].l = l;
        }
        self.length = l;
        // Heading: central differences (one-sided at open ends), unwrapped.
        let mut prev = 0.0;
        for i in 0..n {
            let (a, b) = if closed {
                ((i + n - 1) % n, (i + 1) % n)
            } else {
                (i.saturating_sub(1), (i + 1).min(n - 1))
            };
            let d = Vec2::new(
                self.points[b].x - self.points[a].x,
                self.points[b].y - self.points[a].y,
            );
            let raw = d.y.atan2(d.x);
            let psi = if i == 0 {
                raw
            } else {
                prev + wrap_pi(raw - prev)
            };
            self.points[i].psi = psi;
            prev = psi;
        }
    }

    /// Sets `vx`, `ax`, `v_limit` and the times from the two profiles.
    pub(crate) fn fill_speed(&mut self, v: &[f64], v_lim: &[f64], dl: &[f64], v_min: f64) {
        let n = self.points.len();
        for i in 0..n {
            self.points[i].vx = v[i];
            self.points[i].v_limit = v_lim[i];
        }
        let segments = if self.closed { n } else { n - 1 };
        for i in 0..segments {
            let j = if i + 1 == n { 0 } else { i + 1 };
            self.points[i].ax = if dl[i] > 0.0 {
                (v[j] * v[j] - v[i] * v[i]) / (2.0 * dl[i])
            } else {
                0.0
            };
        }
        if !self.closed && n >= 2 {
            self.points[n - 1].ax = self.points[n - 2].ax;
        }
        self.profile_time = travel_time(v, dl, self.closed, v_min);
        self.limit_time = travel_time(v_lim, dl, self.closed, v_min);
    }
}

/// Wraps an angle into (-pi, pi].
pub fn wrap_pi(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let r = (a + std::f64::consts::PI).rem_euclid(two_pi) - std::f64::consts::PI;
    if r <= -std::f64::consts::PI {
        r + two_pi
    } else {
        r
    }
}

/// A global plan without a starting line first solves the problem on every 4th sample (a
/// QP a quarter the size, about 4x faster) and starts the full problem from that line: on the
/// default track this halves the full-size QPs (10 to 4-5 at lambda = 0.5).
pub const COARSE_FACTOR: usize = 4;
/// The coarse start is used when the coarse problem has at least this many samples.
pub const COARSE_MIN_SAMPLES: usize = 48;

/// The result of the lambda search.
#[derive(Debug, Clone)]
pub struct AutoLambda {
    /// The best plan.
    pub plan: Plan,
    /// Every (lambda, minimum-time lap) evaluated, in order.
    pub evaluations: Vec<(f64, f64)>,
}

/// The global planner: a closed lap at start-up and whenever the borders change.
#[derive(Debug)]
pub struct GlobalPlanner {
    config: PlannerConfig,
    limits: VehicleLimits,
    optimizer: GeometryOptimizer,
    coarse: GeometryOptimizer,
    speed: SpeedProfiler,
    alpha: Vec<f64>,
    dl: Vec<f64>,
    v: Vec<f64>,
    v_lim: Vec<f64>,
}

impl GlobalPlanner {
    /// A planner with the given settings and car limits.
    pub fn new(config: &PlannerConfig, limits: &VehicleLimits) -> Self {
        GlobalPlanner {
            config: config.clone(),
            limits: limits.clone(),
            optimizer: GeometryOptimizer::new(QpSolver::new(config.geometry.solver), 0, true),
            coarse: GeometryOptimizer::new(QpSolver::new(config.geometry.solver), 0, true),
            speed: SpeedProfiler::new(QpSolver::new(config.speed.solver), 0, true),
            alpha: Vec::new(),
            dl: Vec::new(),
            v: Vec::new(),
            v_lim: Vec::new(),
        }
    }

    /// The settings.
    pub fn config(&self) -> &PlannerConfig {
        &self.config
    }

    /// The car limits.
    pub fn limits(&self) -> &VehicleLimits {
        &self.limits
    }

    /// The margin kept from each border: half the car's width plus the safety margin.
    pub fn margin(&self) -> f64 {
        0.5 * self.limits.car_width + self.config.geometry.safety_margin_m
    }

    /// The closed corridor of `track` at the configured spacing and margin.
    pub fn corridor(&self, track: &Track) -> Result<Corridor, PlanError> {
        Corridor::closed(track, self.config.geometry.spacing_m, self.margin())
    }

    /// Plans a closed lap on `track` with the configured lambda (a fixed value, or the search
    /// of [`GlobalPlanner::plan_auto`]).
    pub fn plan_track(&mut self, track: &Track) -> Result<Plan, PlanError> {
        let corridor = self.corridor(track)?;
        match self.config.geometry.lambda {
            Lambda::Fixed(l) => self.plan(track, &corridor, l, None),
            Lambda::Auto => Ok(self.plan_auto(track, &corridor)?.plan),
        }
    }

    /// Plans a closed lap in `corridor` (which the caller may have narrowed) with `lambda`,
    /// starting from `init` (alpha per sample) or the middle of the corridor.
    pub fn plan(
        &mut self,
        track: &Track,
        corridor: &Corridor,
        lambda: f64,
        init: Option<&[f64]>,
    ) -> Result<Plan, PlanError> {
        let weights = GeometryWeights::for_track(track, lambda, corridor.spacing())?;
        self.plan_with_weights(corridor, &weights, init, track.length())
    }

    /// As [`GlobalPlanner::plan`] with given weights (`track_length` is the period of s).
    pub fn plan_with_weights(
        &mut self,
        corridor: &Corridor,
        weights: &GeometryWeights,
        init: Option<&[f64]>,
        track_length: f64,
    ) -> Result<Plan, PlanError> {
        let t0 = Instant::now();
        if !corridor.is_closed() {
            return Err(PlanError::invalid(
                "global plan",
                "needs a closed corridor (Corridor::closed)",
            ));
        }
        let n = corridor.len();
        self.alpha.clear();
        match init {
            Some(a) if a.len() == n => self.alpha.extend_from_slice(a),
            Some(a) => {
                return Err(PlanError::invalid(
                    "initial alpha",
                    format!("{} values for {n} samples", a.len()),
                ));
            }
            None => self.alpha.extend(
                corridor
                    .lower()
                    .iter()
                    .zip(corridor.upper())
                    .map(|(l, h)| 0.5 * (l + h)),
            ),
        }
        let settings = IterationSettings {
            max_qps: self.config.geometry.max_qps,
            step_tolerance: self.config.geometry.step_tolerance,
            objective_tolerance: crate::geometry::OBJECTIVE_TOLERANCE,
        };
        if init.is_none() && n >= COARSE_FACTOR * COARSE_MIN_SAMPLES {
            // Coarse start: the same problem on every COARSE_FACTOR-th sample, interpolated.
            let coarse = corridor.subsampled(COARSE_FACTOR);
            let mut a: Vec<f64> = (0..coarse.len())
                .map(|i| self.alpha[i * COARSE_FACTOR])
                .collect();
            self.coarse
                .optimize(&coarse, weights, None, &settings, &mut a)?;
            let m = a.len();
            for i in 0..n {
                let k = i / COARSE_FACTOR;
                let t = (i % COARSE_FACTOR) as f64 / COARSE_FACTOR as f64;
                // Catmull-Rom: a smooth line, so no curvature spikes at the coarse samples.
                let (am, a0, a1, a2) = (a[(k + m - 1) % m], a[k], a[(k + 1) % m], a[(k + 2) % m]);
                let v = a0
                    + 0.5
                        * t
                        * (a1 - am
                            + t * (2.0 * am - 5.0 * a0 + 4.0 * a1 - a2
                                + t * (3.0 * (a0 - a1) + a2 - am)));
                self.alpha[i] = v.clamp(corridor.lower()[i], corridor.upper()[i]);
            }
        }
        let geometry =
            self.optimizer
                .optimize(corridor, weights, None, &settings, &mut self.alpha)?;
        let t1 = Instant::now();
        let mut plan = Plan {
            lambda: weights.lambda,
            track_length,
            ..Plan::default()
        };
        plan.fill_geometry(
            corridor,
            &self.alpha,
            self.optimizer.curvature(),
            &mut self.dl,
        );
        let kappa: Vec<f64> = plan.points.iter().map(|p| p.kappa).collect();
        let (speed_qp, mode) = self.speed_profile(&kappa, true, None, None)?;
        plan.fill_speed(&self.v, &self.v_lim, &self.dl, self.config.speed.v_min_mps);
        plan.speed_mode = Some(mode);
        let t2 = Instant::now();
        plan.report = PlanReport {
            geometry,
            speed_qp,
            geometry_seconds: (t1 - t0).as_secs_f64(),
            speed_seconds: (t2 - t1).as_secs_f64(),
            total_seconds: (t2 - t0).as_secs_f64(),
        };
        Ok(plan)
    }

    fn speed_profile(
        &mut self,
        kappa: &[f64],
        closed: bool,
        start: Option<f64>,
        end_cap: Option<f64>,
    ) -> Result<(Option<QpReport>, SpeedMode), PlanError> {
        limit_profile(
            &self.limits,
            kappa,
            &self.dl,
            closed,
            true,
            start,
            end_cap,
            &mut self.v_lim,
        );
        let mode = self.config.speed.mode;
        let report = match mode {
            SpeedMode::Limit => {
                self.v.clone_from(&self.v_lim);
                None
            }
            SpeedMode::Constant => {
                self.v.clear();
                self.v
                    .resize(kappa.len(), self.config.speed.constant_speed_mps);
                if self.config.speed.constant_capped {
                    for (v, lim) in self.v.iter_mut().zip(&self.v_lim) {
                        *v = v.min(*lim);
                    }
                }
                None
            }
            SpeedMode::Qp => Some(self.speed.qp_profile(
                &self.limits,
                &self.config.speed,
                kappa,
                &self.dl,
                closed,
                start,
                end_cap,
                &mut self.v,
            )?),
        };
        Ok((report, mode))
    }

    /// lambda chosen automatically: the value in [0, 1] whose plan has the shortest
    /// minimum-time lap. A grid of 11 values, then a golden-section search in the best
    /// interval (6 more plans), each plan starting from the nearest one already made.
    pub fn plan_auto(
        &mut self,
        track: &Track,
        corridor: &Corridor,
    ) -> Result<AutoLambda, PlanError> {
        let mut evaluations = Vec::new();
        let mut best: Option<Plan> = None;
        let mut alphas: Vec<(f64, Vec<f64>)> = Vec::new();
        let mut eval = |this: &mut Self,
                        lambda: f64,
                        best: &mut Option<Plan>,
                        alphas: &mut Vec<(f64, Vec<f64>)>|
         -> Result<f64, PlanError> {
            let init = alphas
                .iter()
                .min_by(|a, b| (a.0 - lambda).abs().total_cmp(&(b.0 - lambda).abs()))
                .map(|(_, a)| a.clone());
            let plan = this.plan(track, corridor, lambda, init.as_deref())?;
            let t = plan.limit_time;
            evaluations.push((lambda, t));
            alphas.push((lambda, plan.points.iter().map(|p| p.alpha).collect()));
            if best.as_ref().is_none_or(|b| t < b.limit_time) {
                *best = Some(plan);
            }
            Ok(t)
        };
        let grid: Vec<f64> = (0..=10).map(|k| k as f64 / 10.0).collect();
        let mut times = Vec::with_capacity(grid.len());
        for &l in &grid {
            times.push(eval(self, l, &mut best, &mut alphas)?);
        }
        let k = (0..grid.len())
            .min_by(|&a, &b| times[a].total_cmp(&times[b]))
            .unwrap_or(0);
        let (mut a, mut b) = (grid[k.saturating_sub(1)], grid[(k + 1).min(grid.len() - 1)]);
        let phi = 0.5 * (5.0_f64.sqrt() - 1.0);
        let mut c = b - phi * (b - a);
        let mut d = a + phi * (b - a);
        let mut fc = eval(self, c, &mut best, &mut alphas)?;
        let mut fd = eval(self, d, &mut best, &mut alphas)?;
        for _ in 0..4 {
            if fc < fd {
                b = d;
                d = c;
                fd = fc;
                c = b - phi * (b - a);
                fc = eval(self, c, &mut best, &mut alphas)?;
            } else {
                a = c;
                c = d;
                fc = fd;
                d = a + phi * (b - a);
                fd = eval(self, d, &mut best, &mut alphas)?;
            }
        }
        let plan = best.ok_or_else(|| PlanError::invalid("lambda search", "no plan was made"))?;
        Ok(AutoLambda { plan, evaluations })
    }
}
