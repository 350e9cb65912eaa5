//! The SQP of the minimum-time problem (see the crate documentation for the formulation).

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{SMatrix, SymmetricEigen};
use racecars_model::{CarParams, Dual, DynamicModel, Pacejka, Real};
use racecars_planner::{GlobalPlanner, PlannerConfig, SpeedMode, VehicleLimits, wrap_pi};
use racecars_track::Track;

use crate::spatial::{self, DDELTA, DDUTY, MU, N, NU, NX, NZ, VX, VY};
use crate::{IterationLog, MinTimeConfig, MinTimeSolution, StopReason};

/// Why no minimum-time lap was found.
#[derive(Debug, thiserror::Error)]
pub enum MinTimeError {
    /// A setting out of range.
    #[error("min-time setting {key}: {problem}")]
    Setting {
        /// The setting's key.
        key: &'static str,
        /// What is wrong.
        problem: String,
    },
    /// The initial guess could not be made.
    #[error("min-time initial guess: {0}")]
    Init(String),
    /// A QP of the SQP failed.
    #[error("min-time SQP iteration {iteration}: the QP ended {status}")]
    Qp {
        /// The SQP iteration.
        iteration: usize,
        /// Clarabel's status.
        status: String,
    },
    /// The line search found no decrease.
    #[error(
        "min-time SQP iteration {iteration}: no step decreases the merit function (violation {violation:.3e})"
    )]
    LineSearch {
        /// The SQP iteration.
        iteration: usize,
        /// The constraint violation there.
        violation: f64,
    },
}

/// Nonlinear inequalities per node (`g <= 0`): 4 body corners, 4 slip-angle bounds,
/// 1 - n kappa bound.
pub const NG: usize = 9;

/// The discretised problem, every number an independent solver needs (the crate documentation
/// states the formulation; scripts/mintime_check.py builds it from this in CasADi). Infinite
/// bounds are written as +-1e20. Curvature at interval k: `kappa_start[k]` at s_k,
/// `kappa_mid[k]` at s_k + h/2, `kappa_start[k + 1 mod N]` at s_k + h.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ProblemData {
    /// N.
    pub intervals: usize,
    /// h, m.
    pub h_m: f64,
    /// Curvature at the nodes, 1/m.
    pub kappa_start: Vec<f64>,
    /// Curvature at the intervals' middles, 1/m.
    pub kappa_mid: Vec<f64>,
    /// Widths at the nodes, m.
    pub width_left_m: Vec<f64>,
    /// Widths at the nodes, m.
    pub width_right_m: Vec<f64>,
    /// The body's margin, m.
    pub margin_m: f64,
    /// Lower bound of 1 - n kappa.
    pub min_radius_ratio: f64,
    /// Lower bound of v_x.
    pub v_min_mps: f64,
    /// (front, rear), rad.
    pub slip_bounds_rad: (f64, f64),
    /// s/m.
    pub rate_weight: f64,
    /// Bounds of the 9 node variables `[n, mu, v_x, v_y, omega, delta, D, d delta/dt, dD/dt]`.
    pub lower: [f64; NZ],
    /// Bounds of the 9 node variables.
    pub upper: [f64; NZ],
    /// The car.
    pub mass_kg: f64,
    /// The car.
    pub yaw_inertia_kgm2: f64,
    /// The car.
    pub lf_m: f64,
    /// The car.
    pub lr_m: f64,
    /// Drivetrain, N (racecars_model's form).
    pub cm1: f64,
    /// N s/m.
    pub cm2: f64,
    /// N.
    pub cr0: f64,
    /// N s^2/m^2.
    pub cr2: f64,
    /// Pacejka B, C, D of the front axle.
    pub front_bcd: [f64; 3],
    /// Pacejka B, C, D of the rear axle.
    pub rear_bcd: [f64; 3],
    /// F_x,max of the friction ellipse, N; none: pure slip.
    pub longitudinal_peak_n: Option<f64>,
    /// The low-speed treatment (racecars_model's crate documentation).
    pub blend_lo_mps: f64,
    /// See `blend_lo_mps`.
    pub blend_hi_mps: f64,
    /// See `blend_lo_mps`.
    pub rolling_eps_mps: f64,
    /// See `blend_lo_mps`.
    pub kinematic_tau_s: f64,
    /// Body box, m.
    pub body_length_m: f64,
    /// Body box, m.
    pub body_width_m: f64,
}

/// The multipliers of a solution: of the dynamics (7 per interval) and of the nonlinear
/// inequalities (9 per node), for a warm start.
#[derive(Debug, Clone)]
pub struct Multipliers {
    /// Per interval.
    pub dynamics: Vec<[f64; NX]>,
    /// Per node.
    pub constraints: Vec<[f64; NG]>,
}
/// Linear bound rows per node: v_min, and both sides of delta, D and the two rates.
const NB: usize = 9;
/// Variable scales for the Hessian floor, the proximal term and the step test.
const SCALE: [f64; NZ] = [0.05, 0.2, 1.0, 0.3, 3.0, 0.2, 0.5, 10.0, 10.0];
/// Proximal weight in scaled variables (objective units, s).
const PROX: f64 = 1e-7;

/// One track and car, discretised.
pub struct MinTimeProblem<'a> {
    track: &'a Track,
    car: &'a CarParams,
    model: DynamicModel,
    config: MinTimeConfig,
    n: usize,
    h: f64,
    /// Curvature at s_k, s_k + h/2 (index 2k, 2k + 1).
    kappa: Vec<f64>,
    wl: Vec<f64>,
    wr: Vec<f64>,
    alpha_max: (f64, f64),
    lo: [f64; NZ],
    hi: [f64; NZ],
}

/// The slip angle beyond which the bound applies: the peak's, or where a curve without a peak
/// reaches 95 % of its supremum.
fn slip_limit(t: &Pacejka) -> f64 {
    if let Some(a) = t.peak_slip_angle() {
        return a;
    }
    let target = 0.95 * t.peak_force();
    let (mut lo, mut hi) = (0.0, 1.0);
    while t.force(hi) < target && hi < 1e6 {
        hi *= 2.0;
    }
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if t.force(mid) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    hi
}

struct Eval {
    /// Dynamics defects c_k = x_(k+1) - Phi_k, and their Jacobian w.r.t. z_k (-dPhi/dz).
    c: Vec<[f64; NX]>,
    dphi: Vec<[[f64; NZ]; NX]>,
    /// Interval times and their gradients.
    t: Vec<f64>,
    dt: Vec<[f64; NZ]>,
    /// Nonlinear inequalities and gradients.
    g: Vec<[f64; NG]>,
    dg: Vec<[[f64; NZ]; NG]>,
}

impl<'a> MinTimeProblem<'a> {
    /// Discretises `track` for `car`.
    pub fn new(
        track: &'a Track,
        car: &'a CarParams,
        config: &MinTimeConfig,
    ) -> Result<Self, MinTimeError> {
        let bad = |key, problem: String| Err(MinTimeError::Setting { key, problem });
        if !(config.spacing_m.is_finite() && config.spacing_m >= 0.001) {
            return bad(
                "spacing_m",
                format!("must be >= 0.001 m, got {}", config.spacing_m),
            );
        }
        if !(config.margin_m.is_finite() && config.margin_m >= 0.0) {
            return bad("margin_m", format!("must be >= 0, got {}", config.margin_m));
        }
        if !(config.min_radius_ratio > 0.0 && config.min_radius_ratio < 1.0) {
            return bad(
                "min_radius_ratio",
                format!("must be in (0, 1), got {}", config.min_radius_ratio),
            );
        }
        if !(config.v_min_mps > 0.0 && config.v_min_mps.is_finite()) {
            return bad(
                "v_min_mps",
                format!("must be > 0, got {}", config.v_min_mps),
            );
        }
        if !(config.slip_bound_scale > 0.0 && config.slip_bound_scale.is_finite()) {
            return bad(
                "slip_bound_scale",
                format!("must be > 0, got {}", config.slip_bound_scale),
            );
        }
        if !(config.rate_weight >= 0.0 && config.rate_weight.is_finite()) {
            return bad(
                "rate_weight",
                format!("must be >= 0, got {}", config.rate_weight),
            );
        }
        let len = track.length();
        let n = ((len / config.spacing_m).round() as usize).max(20);
        let h = len / n as f64;
        let mut kappa = Vec::with_capacity(2 * n);
        let (mut wl, mut wr) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for k in 0..n {
            let s = k as f64 * h;
            kappa.push(track.curvature(s));
            kappa.push(track.curvature(s + 0.5 * h));
            wl.push(track.width_left(s));
            wr.push(track.width_right(s));
        }
        let l = &car.limits;
        let lo = [
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
            config.v_min_mps,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
            l.steering_rad.lo,
            l.duty_cycle.lo,
            -l.steering_rate_radps,
            -l.duty_rate_per_s,
        ];
        let hi = [
            f64::INFINITY,
            f64::INFINITY,
            f64::INFINITY,
            f64::INFINITY,
            f64::INFINITY,
            l.steering_rad.hi,
            l.duty_cycle.hi,
            l.steering_rate_radps,
            l.duty_rate_per_s,
        ];
        Ok(MinTimeProblem {
            track,
            car,
            model: DynamicModel::new(car),
            config: *config,
            n,
            h,
            kappa,
            wl,
            wr,
            alpha_max: match config.slip_angle_max_rad {
                Some(v) => (v, v),
                None => (
                    config.slip_bound_scale * slip_limit(&car.tyres.front),
                    config.slip_bound_scale * slip_limit(&car.tyres.rear),
                ),
            },
            lo,
            hi,
        })
    }

    /// The discretised problem as data (`vcu plan --problem-out`), for an independent solver to
    /// solve the same problem (scripts/mintime_check).
    pub fn export(&self) -> ProblemData {
        let c = self.car;
        let t = &c.tyres;
        ProblemData {
            intervals: self.n,
            h_m: self.h,
            kappa_start: (0..self.n).map(|k| self.kappa[2 * k]).collect(),
            kappa_mid: (0..self.n).map(|k| self.kappa[2 * k + 1]).collect(),
            width_left_m: self.wl.clone(),
            width_right_m: self.wr.clone(),
            margin_m: self.config.margin_m,
            min_radius_ratio: self.config.min_radius_ratio,
            v_min_mps: self.config.v_min_mps,
            slip_bounds_rad: self.alpha_max,
            rate_weight: self.config.rate_weight,
            lower: self.lo.map(|v| if v.is_finite() { v } else { -1e20 }),
            upper: self.hi.map(|v| if v.is_finite() { v } else { 1e20 }),
            mass_kg: c.chassis.mass_kg,
            yaw_inertia_kgm2: c.chassis.yaw_inertia_kgm2,
            lf_m: c.chassis.lf_m,
            lr_m: c.chassis.lr_m,
            cm1: c.drivetrain.cm1,
            cm2: c.drivetrain.cm2,
            cr0: c.drivetrain.cr0,
            cr2: c.drivetrain.cr2,
            front_bcd: [t.front.b, t.front.c, t.front.d],
            rear_bcd: [t.rear.b, t.rear.c, t.rear.d],
            longitudinal_peak_n: match t.combined {
                racecars_model::CombinedSlip::Pure => None,
                racecars_model::CombinedSlip::Ellipse {
                    longitudinal_peak_n,
                } => Some(longitudinal_peak_n),
            },
            blend_lo_mps: c.low_speed.blend_lo_mps,
            blend_hi_mps: c.low_speed.blend_hi_mps,
            rolling_eps_mps: c.low_speed.rolling_eps_mps,
            kinematic_tau_s: c.low_speed.kinematic_tau_s,
            body_length_m: c.body.length_m,
            body_width_m: c.body.width_m,
        }
    }

    /// Number of intervals.
    pub fn intervals(&self) -> usize {
        self.n
    }

    /// Interval length, m.
    pub fn spacing(&self) -> f64 {
        self.h
    }

    /// Slip-angle bounds (front, rear), rad.
    pub fn slip_bounds(&self) -> (f64, f64) {
        self.alpha_max
    }

    fn kappas(&self, k: usize) -> [f64; 3] {
        [
            self.kappa[2 * k],
            self.kappa[2 * k + 1],
            self.kappa[(2 * k + 2) % (2 * self.n)],
        ]
    }

    fn clamp_bounds(&self, z: &mut [f64; NZ]) {
        for i in 0..NZ {
            z[i] = z[i].clamp(self.lo[i], self.hi[i]);
        }
    }

    /// The quasi-steady plan (racecars_planner's defaults, speed mode "limit") on the nodes:
    /// its offset and heading, its speed, the no-slip yaw rate and steering for its curvature,
    /// the duty cycle that holds the speed.
    pub fn initial_guess(&self) -> Result<Vec<[f64; NZ]>, MinTimeError> {
        let mut pc = PlannerConfig::default();
        pc.speed.mode = SpeedMode::Limit;
        pc.geometry.safety_margin_m = self.config.margin_m + 0.01;
        let limits = VehicleLimits::new(self.car, &pc.speed)
            .map_err(|e| MinTimeError::Init(e.to_string()))?;
        let mut gp = GlobalPlanner::new(&pc, &limits);
        let plan = gp
            .plan_track(self.track)
            .map_err(|e| MinTimeError::Init(e.to_string()))?;
        let len = self.track.length();
        // Plan points by wrapped s, sorted.
        let mut pts: Vec<(f64, usize)> = plan
            .points
            .iter()
            .enumerate()
            .map(|(i, p)| (self.track.wrap(p.s), i))
            .collect();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        let wheelbase = self.car.chassis.wheelbase_m();
        let mut z = Vec::with_capacity(self.n);
        for k in 0..self.n {
            let s = k as f64 * self.h;
            let j = pts.partition_point(|p| p.0 <= s);
            let (a, b) = if j == 0 || j == pts.len() {
                (pts[pts.len() - 1], pts[0])
            } else {
                (pts[j - 1], pts[j])
            };
            let span = (b.0 - a.0).rem_euclid(len).max(1e-9);
            let f = ((s - a.0).rem_euclid(len) / span).clamp(0.0, 1.0);
            let (pa, pb) = (&plan.points[a.1], &plan.points[b.1]);
            let lerp = |u: f64, v: f64| u + (v - u) * f;
            let alpha = lerp(pa.alpha, pb.alpha);
            let psi = pa.psi + wrap_pi(pb.psi - pa.psi) * f;
            let kap = lerp(pa.kappa, pb.kappa);
            let v = lerp(pa.v_limit, pb.v_limit).max(self.config.v_min_mps + 0.1);
            let t = self.track.tangent(s);
            let n = -self.track.offset_of_alpha(s, alpha);
            let mu = wrap_pi(psi - t.y.atan2(t.x));
            let duty = self.car.duty_for_speed(v).unwrap_or(1.0);
            let mut zk = [
                n,
                mu,
                v,
                0.0,
                v * kap,
                (wheelbase * kap).atan(),
                duty,
                0.0,
                0.0,
            ];
            self.clamp_bounds(&mut zk);
            z.push(zk);
        }
        Ok(z)
    }

    /// A previous solution resampled on these nodes (same fraction of the lap), inputs clamped.
    pub fn resample(&self, prev: &MinTimeSolution) -> Vec<[f64; NZ]> {
        let m = prev.z.len();
        (0..self.n)
            .map(|k| {
                let pos = k as f64 / self.n as f64 * m as f64;
                let i = (pos.floor() as usize).min(m - 1);
                let f = pos - i as f64;
                let (a, b) = (&prev.z[i], &prev.z[(i + 1) % m]);
                let mut z = [0.0; NZ];
                for j in 0..NZ {
                    z[j] = a[j] + (b[j] - a[j]) * f;
                }
                self.clamp_bounds(&mut z);
                z
            })
            .collect()
    }

    /// The nonlinear inequalities of node k, generic.
    fn constraints<T: Real>(&self, k: usize, x: &[T; NX]) -> [T; NG] {
        let b = &self.car.body;
        let (hw, hl) = (0.5 * b.width_m, 0.5 * b.length_m);
        let (n, mu) = (x[N], x[MU]);
        let (smu, cmu) = (mu.sin(), mu.cos());
        let wl = self.wl[k] - self.config.margin_m;
        let wr = self.wr[k] - self.config.margin_m;
        let (af, ar) =
            self.model
                .slip_angles_of(x[VX], x[VY], x[spatial::OMEGA], x[spatial::DELTA]);
        let (fa, ra) = self.alpha_max;
        [
            n + cmu * hw + smu * hl - wl,
            n + cmu * hw - smu * hl - wl,
            -(n - cmu * hw + smu * hl) - wr,
            -(n - cmu * hw - smu * hl) - wr,
            af - fa,
            -af - fa,
            ar - ra,
            -ar - ra,
            n * self.kappa[2 * k] - (1.0 - self.config.min_radius_ratio),
        ]
    }

    fn rate_reg<T: Real>(&self, u: &[T; NU]) -> T {
        let l = &self.car.limits;
        let a = u[0] * (1.0 / l.steering_rate_radps);
        let b = u[1] * (1.0 / l.duty_rate_per_s);
        (a * a + b * b) * (self.config.rate_weight * self.h)
    }

    fn evaluate(&self, z: &[[f64; NZ]], ev: &mut Eval) {
        for k in 0..self.n {
            let (x, u) = spatial::seed(&z[k]);
            let (phi, t) = spatial::step(&self.model, &x, &u, self.h, self.kappas(k));
            let next = &z[(k + 1) % self.n];
            for i in 0..NX {
                ev.c[k][i] = next[i] - phi[i].re;
                ev.dphi[k][i] = phi[i].du;
            }
            let r = self.rate_reg(&u);
            let tt = t + r;
            ev.t[k] = t.re;
            ev.dt[k] = tt.du;
            let g = self.constraints(k, &x);
            for i in 0..NG {
                ev.g[k][i] = g[i].re;
                ev.dg[k][i] = g[i].du;
            }
        }
    }

    /// Objective (with the regularisation) and the l1 violation of the nonlinear constraints.
    fn merit_parts(&self, z: &[[f64; NZ]]) -> (f64, f64, f64) {
        let mut f = 0.0;
        let mut viol = 0.0;
        let mut time = 0.0;
        for k in 0..self.n {
            let x: [f64; NX] = core::array::from_fn(|i| z[k][i]);
            let u = [z[k][DDELTA], z[k][DDUTY]];
            let (phi, t) = spatial::step(&self.model, &x, &u, self.h, self.kappas(k));
            time += t;
            f += t + self.rate_reg(&u);
            let next = &z[(k + 1) % self.n];
            for i in 0..NX {
                viol += (next[i] - phi[i]).abs();
            }
            for g in self.constraints(k, &x) {
                viol += g.max(0.0);
            }
            if !t.is_finite() || t <= 0.0 {
                return (f64::INFINITY, f64::INFINITY, f64::INFINITY);
            }
        }
        (f, viol, time)
    }

    /// Gradient of the node's Lagrangian term `T_k + reg - y^T Phi_k + yg^T g_k` at `zk`.
    fn lagrangian_gradient(
        &self,
        k: usize,
        zk: &[f64; NZ],
        y: &[f64; NX],
        yg: &[f64; NG],
    ) -> [f64; NZ] {
        let (x, u) = spatial::seed(zk);
        let (phi, t) = spatial::step(&self.model, &x, &u, self.h, self.kappas(k));
        let mut acc: Dual<NZ> = t + self.rate_reg(&u);
        for i in 0..NX {
            acc = acc - phi[i] * y[i];
        }
        let g = self.constraints(k, &x);
        for i in 0..NG {
            acc = acc + g[i] * yg[i];
        }
        acc.du
    }

    /// The node's Hessian block, projected (in scaled variables) onto eigenvalues >= floor.
    fn hessian_block(
        &self,
        k: usize,
        zk: &[f64; NZ],
        y: &[f64; NX],
        yg: &[f64; NG],
    ) -> SMatrix<f64, NZ, NZ> {
        let g0 = self.lagrangian_gradient(k, zk, y, yg);
        let mut hs = SMatrix::<f64, NZ, NZ>::zeros();
        for j in 0..NZ {
            let step = 1e-6 * SCALE[j];
            let mut zp = *zk;
            zp[j] += step;
            let gp = self.lagrangian_gradient(k, &zp, y, yg);
            for i in 0..NZ {
                // Scaled: d2 / (dz_i/s_i)(dz_j/s_j).
                hs[(i, j)] = (gp[i] - g0[i]) / step * SCALE[i] * SCALE[j];
            }
        }
        let sym = (hs + hs.transpose()) * 0.5;
        let eig = SymmetricEigen::new(sym);
        let mut d = eig.eigenvalues;
        for v in d.iter_mut() {
            *v = v.max(self.config.hessian_floor);
        }
        let q = eig.eigenvectors;
        let mut hp = q * SMatrix::<f64, NZ, NZ>::from_diagonal(&d) * q.transpose();
        for i in 0..NZ {
            hp[(i, i)] += PROX;
        }
        // Back to unscaled variables.
        for i in 0..NZ {
            for j in 0..NZ {
                hp[(i, j)] /= SCALE[i] * SCALE[j];
            }
        }
        hp
    }

    /// Solves from `z` (one entry per node).
    pub fn solve(&self, z: Vec<[f64; NZ]>) -> Result<MinTimeSolution, MinTimeError> {
        self.solve_with_multipliers(z, None)
    }

    /// The multipliers of a previous solution resampled on these nodes (as [`Self::resample`]),
    /// when it has them.
    pub fn resample_multipliers(&self, prev: &MinTimeSolution) -> Option<Multipliers> {
        let m = prev.multipliers.as_ref()?;
        let len = m.dynamics.len();
        if len == 0 || m.constraints.len() != len {
            return None;
        }
        let pick = |k: usize| -> (usize, usize, f64) {
            let pos = k as f64 / self.n as f64 * len as f64;
            let i = (pos.floor() as usize).min(len - 1);
            (i, (i + 1) % len, pos - i as f64)
        };
        // A multiplier is a price per unit of its constraint over an interval: scaled by the
        // ratio of the interval lengths when the grid changes.
        let scale = self.h / prev.h;
        let mut out = Multipliers {
            dynamics: Vec::with_capacity(self.n),
            constraints: Vec::with_capacity(self.n),
        };
        for k in 0..self.n {
            let (i, j, f) = pick(k);
            let (a, b) = (&m.dynamics[i], &m.dynamics[j]);
            out.dynamics
                .push(core::array::from_fn(|r| (a[r] + (b[r] - a[r]) * f) * scale));
            let (a, b) = (&m.constraints[i], &m.constraints[j]);
            out.constraints
                .push(core::array::from_fn(|r| (a[r] + (b[r] - a[r]) * f) * scale));
        }
        Some(out)
    }

    /// Solves from `z` (one entry per node) and, when given, the multipliers of a previous
    /// solution (a warm start: the first QP then has the Lagrangian's curvature).
    pub fn solve_with_multipliers(
        &self,
        mut z: Vec<[f64; NZ]>,
        multipliers: Option<Multipliers>,
    ) -> Result<MinTimeSolution, MinTimeError> {
        let t0 = Instant::now();
        let nn = self.n;
        assert_eq!(z.len(), nn, "one initial value per node");
        let mut ev = Eval {
            c: vec![[0.0; NX]; nn],
            dphi: vec![[[0.0; NZ]; NX]; nn],
            t: vec![0.0; nn],
            dt: vec![[0.0; NZ]; nn],
            g: vec![[0.0; NG]; nn],
            dg: vec![[[0.0; NZ]; NG]; nn],
        };
        let (mut y, mut yg) = match multipliers {
            Some(m) if m.dynamics.len() == nn && m.constraints.len() == nn => {
                (m.dynamics, m.constraints)
            }
            _ => (vec![[0.0; NX]; nn], vec![[0.0; NG]; nn]),
        };
        let mut nu: f64 = 1.0;
        let nvar = NZ * nn;
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .tol_gap_abs(1e-8)
            .tol_gap_rel(1e-8)
            .tol_feas(1e-8)
            .max_iter(200)
            .build()
            .unwrap_or_default();
        let mut history = Vec::new();
        let mut recent: Vec<(f64, f64)> = Vec::with_capacity(6);
        let mut log = Vec::new();
        let mut stop = StopReason::Iterations;
        let mut converged = false;
        let mut last_step = f64::INFINITY;
        let mut iterations = 0;
        for it in 0..self.config.max_iterations as usize {
            iterations = it + 1;
            self.evaluate(&z, &mut ev);
            // P: upper triangles of the node blocks.
            let mut pcol = Vec::with_capacity(nvar + 1);
            let mut prow = Vec::with_capacity(nn * 45);
            let mut pval = Vec::with_capacity(nn * 45);
            pcol.push(0);
            for k in 0..nn {
                let hb = self.hessian_block(k, &z[k], &y[k], &yg[k]);
                for j in 0..NZ {
                    for i in 0..=j {
                        prow.push(NZ * k + i);
                        pval.push(hb[(i, j)]);
                    }
                    pcol.push(prow.len());
                }
            }
            let q: Vec<f64> = ev.dt.iter().flat_map(|g| g.iter().copied()).collect();
            // A: equalities (7 per node), nonlinear inequalities (9), bounds.
            let mut trip: Vec<(usize, usize, f64)> = Vec::with_capacity(nn * 120);
            let mut b = Vec::with_capacity(nn * (NX + NG + 2 * NB));
            for k in 0..nn {
                let kn = (k + 1) % nn;
                for i in 0..NX {
                    let row = b.len();
                    trip.push((NZ * kn + i, row, 1.0));
                    for j in 0..NZ {
                        let v = -ev.dphi[k][i][j];
                        if v != 0.0 {
                            trip.push((NZ * k + j, row, v));
                        }
                    }
                    b.push(-ev.c[k][i]);
                }
            }
            let n_eq = b.len();
            for k in 0..nn {
                for i in 0..NG {
                    let row = b.len();
                    for j in 0..NZ {
                        let v = ev.dg[k][i][j];
                        if v != 0.0 {
                            trip.push((NZ * k + j, row, v));
                        }
                    }
                    b.push(-ev.g[k][i]);
                }
                for j in 0..NZ {
                    if self.hi[j].is_finite() {
                        trip.push((NZ * k + j, b.len(), 1.0));
                        b.push(self.hi[j] - z[k][j]);
                    }
                    if self.lo[j].is_finite() {
                        trip.push((NZ * k + j, b.len(), -1.0));
                        b.push(z[k][j] - self.lo[j]);
                    }
                }
            }
            let rows = b.len();
            trip.sort_unstable_by_key(|&(c, r, _)| (c, r));
            let mut acol = vec![0usize; nvar + 1];
            let mut arow = Vec::with_capacity(trip.len());
            let mut aval = Vec::with_capacity(trip.len());
            for &(c, r, v) in &trip {
                acol[c + 1] += 1;
                arow.push(r);
                aval.push(v);
            }
            for c in 0..nvar {
                acol[c + 1] += acol[c];
            }
            let pm = CscMatrix::new(nvar, nvar, pcol, prow, pval);
            let am = CscMatrix::new(rows, nvar, acol, arow, aval);
            let cones = [
                SupportedConeT::ZeroConeT(n_eq),
                SupportedConeT::NonnegativeConeT(rows - n_eq),
            ];
            let mut solver = DefaultSolver::new(&pm, &q, &am, &b, &cones, settings.clone())
                .map_err(|e| MinTimeError::Qp {
                    iteration: it,
                    status: format!("{e:?}"),
                })?;
            solver.solve();
            let sol = &solver.solution;
            if !matches!(
                sol.status,
                SolverStatus::Solved | SolverStatus::AlmostSolved
            ) {
                return Err(MinTimeError::Qp {
                    iteration: it,
                    status: format!("{:?}", sol.status),
                });
            }
            let dz = &sol.x;
            let duals = &sol.z;
            // Merit penalty: above the largest multiplier.
            let ymax = duals.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            nu = nu.max(1.5 * ymax + 1e-3);
            let (f0, v0, _) = self.merit_parts(&z);
            let phi0 = f0 + nu * v0;
            // Non-monotone reference: the largest merit of the last few iterates (at this
            // penalty), so that a full step that trades a little violation for the objective
            // (the Maratos effect of the l1 merit) is not cut.
            recent.push((f0, v0));
            if recent.len() > 5 {
                recent.remove(0);
            }
            let phi_ref = recent.iter().map(|(f, v)| f + nu * v).fold(phi0, f64::max);
            let dfd: f64 = q.iter().zip(dz.iter()).map(|(a, b)| a * b).sum();
            let dir = dfd - nu * v0;
            let mut alpha = 1.0;
            let mut accepted = None;
            for _ in 0..30 {
                let trial: Vec<[f64; NZ]> = (0..nn)
                    .map(|k| {
                        let mut t = z[k];
                        for j in 0..NZ {
                            t[j] += alpha * dz[NZ * k + j];
                        }
                        self.clamp_bounds(&mut t);
                        t
                    })
                    .collect();
                let (f1, v1, _) = self.merit_parts(&trial);
                let phi1 = f1 + nu * v1;
                if phi1.is_finite() && phi1 <= phi_ref + 1e-4 * alpha * dir.min(0.0) {
                    accepted = Some(trial);
                    break;
                }
                alpha *= 0.5;
            }
            let Some(trial) = accepted else {
                // No decrease: at rounding level near a solution this is where it ends; away
                // from one it is a failure.
                if v0 < 1e-6 && it > 0 {
                    stop = StopReason::LineSearch;
                    break;
                }
                return Err(MinTimeError::LineSearch {
                    iteration: it,
                    violation: v0,
                });
            };
            z = trial;
            // Multipliers: the QP's, blended by the step.
            for k in 0..nn {
                for i in 0..NX {
                    let yn = duals[NX * k + i];
                    y[k][i] += alpha * (yn - y[k][i]);
                }
                for i in 0..NG {
                    let yn = duals[n_eq + (NG + NB) * k + i];
                    yg[k][i] += alpha * (yn - yg[k][i]);
                }
            }
            last_step = (0..nvar)
                .map(|i| (alpha * dz[i] / SCALE[i % NZ]).abs())
                .fold(0.0, f64::max);
            let (_, viol, time) = self.merit_parts(&z);
            history.push(time);
            log.push(IterationLog {
                alpha,
                step: last_step,
                violation: viol,
                lap_time: time,
                qp_iterations: solver.info.iterations,
            });
            if last_step < self.config.tolerance && viol < 1e-9 {
                converged = true;
                stop = StopReason::Step;
                break;
            }
            // The lap time still to 1e-6 of itself over three iterations, constraints met to
            // 1e-4 (l1 over all nodes and constraints: 0.1 mm, a few microradians): the SQP's linear tail (its Hessian is modified where the Lagrangian's is
            // not convex) would only move the digits below microseconds.
            if history.len() > 3 {
                let old = history[history.len() - 4];
                if (old - time).abs() < 1e-6 * time && viol < 1e-4 {
                    converged = true;
                    stop = StopReason::Objective;
                    break;
                }
            }
        }
        let (_, viol, lap) = self.merit_parts(&z);
        self.evaluate(&z, &mut ev);
        let max_violation =
            ev.c.iter()
                .flat_map(|c| c.iter().map(|v| v.abs()))
                .chain(ev.g.iter().flat_map(|g| g.iter().map(|v| v.max(0.0))))
                .fold(0.0, f64::max);
        let _ = viol;
        let max_sideslip = z
            .iter()
            .map(|z| z[VY].atan2(z[VX]).abs())
            .fold(0.0, f64::max);
        Ok(MinTimeSolution {
            s: (0..nn).map(|k| k as f64 * self.h).collect(),
            h: self.h,
            track_length: self.track.length(),
            interval_time: ev.t.clone(),
            z,
            lap_time: lap,
            max_sideslip,
            iterations,
            solve_s: t0.elapsed().as_secs_f64(),
            init_s: 0.0,
            converged,
            max_violation,
            last_step,
            history,
            log,
            stop,
            multipliers: Some(Multipliers {
                dynamics: y,
                constraints: yg,
            }),
            model: self.car.tyres.combined.name(),
        })
    }
}
