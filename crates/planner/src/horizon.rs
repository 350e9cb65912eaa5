//! The receding-horizon planner: the geometry QP over the next samples from the car's actual
//! state, as the thesis uses it, then the velocity profile over the same samples.
//!
//! - Sample 0 is the car's projection on the centre line, its alpha the car's lateral
//!   position (fixed, even outside the corridor: the path starts where the car is).
//! - Heading continuity with the car is soft: `heading_weight * c * (n_car x (p_1 - p_0) / h)^2`
//!   (the sine of the heading error; c makes weight 1 cost as much as the same kink inside).
//! - The last two samples are fixed to the global line (clamped into their bounds), so the
//!   end joins it in position and direction.
//! - A car outside the shrunk corridor (far off the line, or off the track) is led back: the
//!   bounds of sample k are widened to include `alpha_car + f (bound - alpha_car)`,
//!   `f = min(1, k h / reentry_m)`, a funnel that closes at `reentry_m`. Narrowed samples
//!   (obstacles) are narrowed after the funnel: it never opens a way into an obstacle.
//! - The linearisation starts from the global line blended into the car's position over
//!   `reentry_m`; `max_qps` Gauss-Newton steps follow (each one QP).
//!
//! After [`HorizonPlanner::new`] no call allocates: the corridor, the QP, the solver's
//! workspace (the banded solver; Clarabel allocates inside its own `solve`) and the plan are
//! reused.

use std::time::Instant;

use racecars_track::{Track, Vec2};

use crate::config::{PlannerConfig, SpeedMode};
use crate::error::PlanError;
use crate::geometry::{
    Corridor, GeometryOptimizer, GeometryWeights, HorizonEnds, IterationSettings,
};
use crate::limits::VehicleLimits;
use crate::plan::{Plan, PlanReport};
use crate::qp::QpSolver;
use crate::speed::{SpeedProfiler, limit_profile};

/// Where the horizon plan starts: the car's position, heading and forward speed (what the
/// horizon planner needs of its state).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HorizonStart {
    /// Position, metres.
    pub x: f64,
    /// Position, metres.
    pub y: f64,
    /// Heading from the x axis, rad.
    pub phi: f64,
    /// Forward speed, m/s.
    pub vx: f64,
}

/// A narrowed corridor interval: sample `index` of the horizon keeps alpha in `[lo, hi]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Narrowing {
    /// Horizon sample index.
    pub index: usize,
    /// Lowest alpha allowed.
    pub lo: f64,
    /// Highest alpha allowed.
    pub hi: f64,
}

/// The receding-horizon planner and its buffers.
#[derive(Debug)]
pub struct HorizonPlanner {
    config: PlannerConfig,
    limits: VehicleLimits,
    weights: GeometryWeights,
    margin: f64,
    corridor: Corridor,
    optimizer: GeometryOptimizer,
    speed: SpeedProfiler,
    alpha: Vec<f64>,
    kappa: Vec<f64>,
    dl: Vec<f64>,
    v: Vec<f64>,
    v_lim: Vec<f64>,
    plan: Plan,
    s_hint: Option<f64>,
}

impl HorizonPlanner {
    /// A planner for `track` with the settings' horizon (all buffers allocated here). The
    /// weights are the global plan's (same lambda and normalisation).
    pub fn new(
        track: &Track,
        config: &PlannerConfig,
        limits: &VehicleLimits,
        weights: GeometryWeights,
    ) -> Result<Self, PlanError> {
        let m = config.horizon.samples;
        let margin = 0.5 * limits.car_width + config.geometry.safety_margin_m;
        let corridor = Corridor::open(track, 0.0, config.horizon.spacing_m, m, margin)?;
        let mut plan = Plan {
            points: Vec::with_capacity(m),
            track_length: track.length(),
            lambda: weights.lambda,
            ..Plan::default()
        };
        plan.closed = false;
        Ok(HorizonPlanner {
            config: config.clone(),
            limits: limits.clone(),
            weights,
            margin,
            corridor,
            optimizer: GeometryOptimizer::new(QpSolver::new(config.horizon.solver), m, false),
            speed: SpeedProfiler::new(QpSolver::new(config.horizon.solver), m, false),
            alpha: Vec::with_capacity(m),
            kappa: Vec::with_capacity(m),
            dl: Vec::with_capacity(m),
            v: Vec::with_capacity(m),
            v_lim: Vec::with_capacity(m),
            plan,
            s_hint: None,
        })
    }

    /// Replaces the QP solver of both horizon QPs (benchmarks compare them).
    pub fn set_solver(&mut self, solver: crate::qp::SolverKind) {
        *self.optimizer.solver_mut() = QpSolver::new(solver);
        let m = self.config.horizon.samples;
        self.speed = SpeedProfiler::new(QpSolver::new(solver), m, false);
    }

    /// Forgets the projection hint (after a jump of the car, or a new lap).
    pub fn reset(&mut self) {
        self.s_hint = None;
    }

    /// The last plan.
    pub fn last_plan(&self) -> &Plan {
        &self.plan
    }

    /// The corridor of the last plan.
    pub fn corridor(&self) -> &Corridor {
        &self.corridor
    }

    /// Plans from the car's state over the horizon, joining `global` at the end; `narrow`
    /// restricts samples (obstacle avoidance). Errors: non-finite state,
    /// [`PlanError::NoRoom`] when a narrowed interval leaves no room, a failed QP.
    pub fn plan(
        &mut self,
        track: &Track,
        global: &Plan,
        car: &HorizonStart,
        narrow: &[Narrowing],
    ) -> Result<&Plan, PlanError> {
        let t0 = Instant::now();
        for (what, v) in [
            ("car x", car.x),
            ("car y", car.y),
            ("car heading", car.phi),
            ("car speed", car.vx),
        ] {
            PlanError::check_finite(what, v)?;
        }
        if global.points.is_empty() {
            return Err(PlanError::invalid("global plan", "is empty"));
        }
        let proj = track.project(Vec2::new(car.x, car.y), self.s_hint);
        self.s_hint = Some(proj.s);
        let s0 = proj.s;
        let alpha_car = track.alpha_of_offset(s0, proj.offset);
        let m = self.config.horizon.samples;
        let h = self.config.horizon.spacing_m;
        self.corridor.fill_open(track, s0, h, m, self.margin)?;
        let reentry = self.config.horizon.reentry_m;
        for k in 1..m {
            let f = (k as f64 * h / reentry).min(1.0);
            let (lo, hi) = (self.corridor.lower()[k], self.corridor.upper()[k]);
            if alpha_car < lo {
                self.corridor.include(k, alpha_car + f * (lo - alpha_car));
            }
            if alpha_car > hi {
                self.corridor.include(k, alpha_car + f * (hi - alpha_car));
            }
        }
        // Narrowings (obstacles) after the re-entry funnel: the funnel leads a car back from
        // beyond the borders' margin, never into an obstacle.
        for nw in narrow {
            self.corridor.narrow(nw.index, nw.lo, nw.hi)?;
        }
        let s = self.corridor.arc_lengths();
        let end = |k: usize| {
            global
                .alpha_at(s[k])
                .clamp(self.corridor.lower()[k], self.corridor.upper()[k])
        };
        let ends = HorizonEnds {
            alpha_start: alpha_car,
            heading: Vec2::new(car.phi.cos(), car.phi.sin()),
            heading_weight: self.config.horizon.heading_weight,
            alpha_end: [end(m - 2), end(m - 1)],
        };
        let offset0 = alpha_car - global.alpha_at(s0);
        self.alpha.clear();
        for k in 0..m {
            let blend = (1.0 - k as f64 * h / reentry).max(0.0);
            let a = global.alpha_at(s[k]) + offset0 * blend;
            self.alpha
                .push(a.clamp(self.corridor.lower()[k], self.corridor.upper()[k]));
        }
        let settings = IterationSettings {
            max_qps: self.config.horizon.max_qps,
            step_tolerance: self.config.geometry.step_tolerance,
            objective_tolerance: crate::geometry::OBJECTIVE_TOLERANCE,
        };
        let geometry = self.optimizer.optimize(
            &self.corridor,
            &self.weights,
            Some(&ends),
            &settings,
            &mut self.alpha,
        )?;
        let t1 = Instant::now();
        self.plan.fill_geometry(
            &self.corridor,
            &self.alpha,
            self.optimizer.curvature(),
            &mut self.dl,
        );
        self.kappa.clear();
        self.kappa.extend(self.plan.points.iter().map(|p| p.kappa));
        let s_end = self.corridor.arc_lengths()[m - 1];
        // The profile starts at the global plan's speed where the car lags it a little:
        // started at the car's own speed, a profile that accelerates at the car's limit is
        // one the car can never catch up with, and it falls further behind every step (the
        // global plan pulls a lagging car forward; so does this). Where the car lags more
        // than `catch_up_mps` (after a stop, or a pass behind a slower car) the profile starts
        // that much above the car's speed: a reference far ahead of what the motor can reach
        // makes the tracker cut across the track towards it. A car faster than the plan
        // starts at its speed.
        let catch_up = self.config.horizon.catch_up_mps;
        let v0 = car
            .vx
            .max(global.speed_at(s0).min(car.vx + catch_up))
            .max(0.0);
        limit_profile(
            &self.limits,
            &self.kappa,
            &self.dl,
            false,
            true,
            Some(v0),
            Some(global.limit_speed_at(s_end)),
            &mut self.v_lim,
        );
        let mode = self.config.speed.mode;
        let speed_qp = match mode {
            SpeedMode::Limit => {
                self.v.clear();
                self.v.extend_from_slice(&self.v_lim);
                None
            }
            SpeedMode::Constant => {
                self.v.clear();
                self.v.resize(m, self.config.speed.constant_speed_mps);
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
                &self.kappa,
                &self.dl,
                false,
                Some(v0),
                Some(global.speed_at(s_end)),
                &mut self.v,
            )?),
        };
        self.plan
            .fill_speed(&self.v, &self.v_lim, &self.dl, self.config.speed.v_min_mps);
        self.plan.speed_mode = Some(mode);
        self.plan.lambda = self.weights.lambda;
        let t2 = Instant::now();
        self.plan.report = PlanReport {
            geometry,
            speed_qp,
            geometry_seconds: (t1 - t0).as_secs_f64(),
            speed_seconds: (t2 - t1).as_secs_f64(),
            total_seconds: (t2 - t0).as_secs_f64(),
        };
        Ok(&self.plan)
    }
}
