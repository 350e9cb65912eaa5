//! The minimum-time lap of the car's dynamic model on a known track (not in the
//! thesis, whose planner, section 3.2, is the quasi-steady curvature/length QP with a velocity
//! profile).
//!
//! # The problem
//!
//! The spatial model of [`spatial`] (states `[n, mu, v_x, v_y, omega, delta, D]`, inputs the
//! rates `[d delta/dt, dD/dt]`; the car file's model, pure or combined slip) on `N` equal
//! intervals of the centre line, `h = L / N` (`spacing_m` rounded), periodic:
//!
//! ```text
//! minimise    sum_k T_k(x_k, u_k) + w_u sum_k h ((u_k,0 / r_delta)^2 + (u_k,1 / r_D)^2)
//! subject to  x_(k+1 mod N) = Phi_k(x_k, u_k)             (one RK4 step in s, spatial.rs)
//!             every corner of the body box (length x width of the car file) inside the
//!             borders less `margin_m`:  n + W/2 cos mu +- L/2 sin mu <= w_left(s_k) - margin
//!                                       n - W/2 cos mu +- L/2 sin mu >= -w_right(s_k) + margin
//!             1 - n kappa(s_k) >= min_radius_ratio     (the car stays off the centre of
//!                                                        curvature where an inner border folds)
//!             |alpha_f| <= alpha_f,max, |alpha_r| <= alpha_r,max   (eq 2.44-2.45)
//!             v_x >= v_min,  delta, D within the car file's bounds,
//!             |d delta/dt| <= steering_rate_radps, |dD/dt| <= duty_rate_per_s
//! ```
//!
//! `T_k` is the time of interval k (integrated with the states), so the objective is the lap
//! time plus a small regularisation of the rates (`rate_weight`, default 1e-4 s/m: at most
//! 2e-4 s per metre of track, all of it at full rate). `alpha_max` is the slip angle of the
//! tyre's peak force (`Pacejka::peak_slip_angle`), or for a curve without a peak (C <= 1) the
//! angle at which it reaches 95 % of its supremum: beyond it the tyre gives little and the
//! model is least trustworthy.
//!
//! # The solver
//!
//! Sequential quadratic programming on Clarabel (the project's sparse interior-point QP solver):
//! each iteration linearises the dynamics and the constraints (exact Jacobians by dual numbers),
//! takes the Hessian of the Lagrangian per node (forward differences of its exact gradient,
//! with the multipliers of the previous QP), projects each 9 x 9 block onto the positive
//! definite matrices (eigenvalues floored at `hessian_floor` in scaled variables) and adds a
//! small proximal term; the step is accepted by a backtracking line search on the l1 merit
//! function `f + nu (|c|_1 + |max(g, 0)|_1)`. It starts from the quasi-steady plan
//! (racecars_planner, speed mode "limit") or from a previous solution ([`solve_from`]: a changed
//! car file or track), and stops when the scaled step is below `tolerance` with the constraints
//! met to 1e-9.
//!
//! The library does no I/O.
#![warn(missing_docs)]
#![allow(clippy::needless_range_loop)]

pub mod spatial;
mod sqp;
mod verify;

pub use sqp::{MinTimeError, MinTimeProblem, Multipliers, NG, ProblemData};
pub use verify::{Resimulation, resimulate};

use racecars_model::CarParams;
pub use racecars_planner::MinTimeConfig;
use racecars_planner::{FeedForward, Plan, PlanPoint, wrap_pi};
use racecars_track::Track;
use serde::Serialize;

/// The minimum-time lap.
#[derive(Debug, Clone)]
pub struct MinTimeSolution {
    /// Centre-line arc length of each node, m (`k h`).
    pub s: Vec<f64>,
    /// Interval length, m.
    pub h: f64,
    /// Centre-line length of the lap, m.
    pub track_length: f64,
    /// Node variables `[n, mu, v_x, v_y, omega, delta, D, d delta/dt, dD/dt]`.
    pub z: Vec<[f64; spatial::NZ]>,
    /// Time of each interval, s.
    pub interval_time: Vec<f64>,
    /// The lap time, s.
    pub lap_time: f64,
    /// Largest |atan(v_y / v_x)| over the lap, rad.
    pub max_sideslip: f64,
    /// SQP iterations.
    pub iterations: usize,
    /// Wall time of the solve, s (without the initial guess).
    pub solve_s: f64,
    /// Wall time of the initial guess, s.
    pub init_s: f64,
    /// True when the tolerance was met.
    pub converged: bool,
    /// Largest constraint violation at the end.
    pub max_violation: f64,
    /// Largest scaled step of the last iteration.
    pub last_step: f64,
    /// Lap time after each iteration, s.
    pub history: Vec<f64>,
    /// Each iteration.
    pub log: Vec<IterationLog>,
    /// Why the SQP stopped.
    pub stop: StopReason,
    /// The final multipliers (none for a solution read back from its nodes).
    pub multipliers: Option<Multipliers>,
    /// "pure" or "ellipse".
    pub model: &'static str,
}

/// One SQP iteration.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct IterationLog {
    /// Step length of the line search.
    pub alpha: f64,
    /// Largest scaled step taken.
    pub step: f64,
    /// l1 violation of the constraints after it.
    pub violation: f64,
    /// Lap time after it, s.
    pub lap_time: f64,
    /// Clarabel's iterations on its QP.
    pub qp_iterations: u32,
}

/// Why the SQP stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The largest scaled step fell below the tolerance with the constraints met to 1e-9
    /// (converged).
    Step,
    /// The lap time changed by less than 1e-6 of itself over three iterations with the
    /// l1 constraint violation below 1e-4 over all nodes (converged).
    Objective,
    /// No step decreased the merit function, with the constraints met to 1e-6: rounding
    /// level (not counted as converged).
    LineSearch,
    /// The iteration limit (not converged).
    Iterations,
}

impl StopReason {
    /// The name used in reports.
    pub fn name(&self) -> &'static str {
        match self {
            StopReason::Step => "step",
            StopReason::Objective => "objective",
            StopReason::LineSearch => "line_search",
            StopReason::Iterations => "iterations",
        }
    }
}

/// Per node of a solution, for reports and plots.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct NodeReport {
    /// Centre-line s, m.
    pub s_m: f64,
    /// Time since the start line, s.
    pub t_s: f64,
    /// Lateral offset, positive left, m.
    pub n_m: f64,
    /// Speed |v| of the centre of gravity, m/s.
    pub speed_mps: f64,
    /// v_x, m/s.
    pub vx_mps: f64,
    /// Sideslip atan(v_y / v_x), rad.
    pub sideslip_rad: f64,
    /// Steering angle, rad.
    pub delta_rad: f64,
    /// Duty cycle.
    pub duty: f64,
}

impl MinTimeSolution {
    /// A solution from node variables alone (a saved optimum, for [`solve_from`]); the
    /// interval times and figures are not known (NaN, 0).
    pub fn from_nodes(s: Vec<f64>, z: Vec<[f64; spatial::NZ]>) -> Self {
        let n = z.len();
        let h = if n >= 2 { s[1] - s[0] } else { f64::NAN };
        MinTimeSolution {
            h,
            track_length: h * n as f64,
            s,
            interval_time: vec![f64::NAN; n],
            z,
            lap_time: f64::NAN,
            max_sideslip: f64::NAN,
            iterations: 0,
            solve_s: 0.0,
            init_s: 0.0,
            converged: false,
            max_violation: f64::NAN,
            last_step: f64::NAN,
            history: Vec::new(),
            log: Vec::new(),
            stop: StopReason::Iterations,
            multipliers: None,
            model: "unknown",
        }
    }

    /// Node reports along the lap.
    pub fn nodes(&self) -> Vec<NodeReport> {
        let mut t = 0.0;
        self.z
            .iter()
            .enumerate()
            .map(|(k, z)| {
                let r = NodeReport {
                    s_m: self.s[k],
                    t_s: t,
                    n_m: z[spatial::N],
                    speed_mps: z[spatial::VX].hypot(z[spatial::VY]),
                    vx_mps: z[spatial::VX],
                    sideslip_rad: z[spatial::VY].atan2(z[spatial::VX]),
                    delta_rad: z[spatial::DELTA],
                    duty: z[spatial::DUTY],
                };
                t += self.interval_time[k];
                r
            })
            .collect()
    }

    /// The solution as a [`Plan`] for the NMPC's reference: the centre of gravity's path, its
    /// speed |v| (so that the reference's time along the path is the optimum's), the path's
    /// heading and curvature from its points. `limit_time` and `profile_time` are the
    /// optimum's lap time; `v_limit` is the speed too.
    pub fn to_plan(&self, track: &Track) -> Plan {
        let nn = self.z.len();
        let mut points: Vec<PlanPoint> = Vec::with_capacity(nn);
        // The centre line's heading, unwrapped along the lap (the body heading theta + mu
        // then is too).
        let mut theta_prev: Option<f64> = None;
        for (k, z) in self.z.iter().enumerate() {
            let s = self.s[k];
            let smp = track.sample(s);
            let n = z[spatial::N];
            // The track's normal points right; n is positive left.
            let p = smp.position - smp.normal * n;
            let offset = -n;
            let mut theta = smp.tangent.y.atan2(smp.tangent.x);
            if let Some(prev) = theta_prev {
                theta = prev + wrap_pi(theta - prev);
            }
            theta_prev = Some(theta);
            points.push(PlanPoint {
                s,
                alpha: (smp.width_right - offset) / (smp.width_right + smp.width_left),
                x: p.x,
                y: p.y,
                psi: 0.0,
                kappa: 0.0,
                l: 0.0,
                vx: z[spatial::VX].hypot(z[spatial::VY]),
                ax: 0.0,
                v_limit: z[spatial::VX].hypot(z[spatial::VY]),
                state: Some(FeedForward {
                    phi: theta + z[spatial::MU],
                    vx: z[spatial::VX],
                    vy: z[spatial::VY],
                    omega: z[spatial::OMEGA],
                    delta: z[spatial::DELTA],
                    duty: z[spatial::DUTY],
                }),
            });
        }
        // Heading and curvature of the path from its points (central differences on the closed
        // polygon), arc length along it.
        let mut l = 0.0;
        let mut psi_prev: Option<f64> = None;
        for k in 0..nn {
            let a = points[(k + nn - 1) % nn];
            let b = points[k];
            let c = points[(k + 1) % nn];
            let (dx, dy) = (c.x - a.x, c.y - a.y);
            let mut psi = dy.atan2(dx);
            if let Some(prev) = psi_prev {
                psi = prev + wrap_pi(psi - prev);
            }
            psi_prev = Some(psi);
            let (d1, d2) = ((b.x - a.x).hypot(b.y - a.y), (c.x - b.x).hypot(c.y - b.y));
            let h1 = (b.y - a.y).atan2(b.x - a.x);
            let h2 = (c.y - b.y).atan2(c.x - b.x);
            points[k].psi = psi;
            points[k].kappa = wrap_pi(h2 - h1) / (0.5 * (d1 + d2)).max(1e-9);
            points[k].l = l;
            l += d2;
        }
        for k in 0..nn {
            let (v0, v1) = (points[k].vx, points[(k + 1) % nn].vx);
            let dl = if k + 1 < nn {
                points[k + 1].l - points[k].l
            } else {
                l - points[k].l
            };
            points[k].ax = (v1 * v1 - v0 * v0) / (2.0 * dl.max(1e-9));
        }
        Plan {
            points,
            closed: true,
            lambda: f64::NAN,
            length: l,
            limit_time: self.lap_time,
            profile_time: self.lap_time,
            speed_mode: None,
            track_length: self.track_length,
            report: Default::default(),
        }
    }
}

/// The minimum-time lap of `car` on `track`, from the quasi-steady plan.
pub fn solve(
    track: &Track,
    car: &CarParams,
    config: &MinTimeConfig,
) -> Result<MinTimeSolution, MinTimeError> {
    let problem = MinTimeProblem::new(track, car, config)?;
    let t0 = std::time::Instant::now();
    let init = problem.initial_guess()?;
    let init_s = t0.elapsed().as_secs_f64();
    let mut sol = problem.solve(init)?;
    sol.init_s = init_s;
    Ok(sol)
}

/// The minimum-time lap from a previous solution (for another car file, or another track: the
/// previous nodes are resampled at the same fraction of the lap).
pub fn solve_from(
    track: &Track,
    car: &CarParams,
    config: &MinTimeConfig,
    previous: &MinTimeSolution,
) -> Result<MinTimeSolution, MinTimeError> {
    let problem = MinTimeProblem::new(track, car, config)?;
    let init = problem.resample(previous);
    let multipliers = problem.resample_multipliers(previous);
    problem.solve_with_multipliers(init, multipliers)
}
