//! Speed along a planned path (thesis section 3.2.2, eq 3.29-3.30).
//!
//! The path is given by its vertex curvatures `kappa_i` and segment lengths `dl_i` (from
//! vertex i to i + 1; a closed lap has n segments, the last one closing it).
//!
//! - [`limit_profile`]: the minimum-time profile of a point mass with the car's limits
//!   ([`VehicleLimits`]): `V_max,i` of eq 3.30 caps every vertex, a forward pass accelerates
//!   with the motor, a backward pass decelerates with drag and rolling resistance (and motor
//!   braking where the duty cycle may go negative), each step `v'^2 = v^2 + 2 a dl`. With the
//!   friction ellipse, the motor's force is scaled by `sqrt(1 - (a_y / a_y,max)^2)`,
//!   `a_y = v^2 |kappa|`. On a closed lap the passes go round from the vertex with the lowest
//!   cap and are repeated until the profile closes on itself. This is the "limit lap time"
//!   that closed-loop laps are compared with.
//! - [`SpeedProfiler::qp_profile`]: the velocity-profile QP of eq 3.29,
//!   `min W_dv sum (V_(i+1) - V_i)^2 / dl_i + W_v sum ds_i (V_i - V_ss)^2`, `V_ss = V_limit`
//!   (the spacing-independent form of `|DeltaV|^2_W + |V - V_ss|^2_W`), subject to
//!   `0 <= V_i <= V_max,i` (eq 3.30 as corrected in docs/ERRATA.md) and speed increments bounded by
//!   the car: `-d(v) dl / v <= V_(i+1) - V_i <= a(v) dl / v`, which is `v dv = a dl`
//!   linearised at the reference speed v of the segment (the limit profile without the
//!   ellipse, at least 5 % of V_limit). The QP has no friction ellipse (the thesis's has none).
//!   In the receding horizon V_0 is the car's speed (lowered, if need be, to what the
//!   deceleration bounds can still bring down to the later caps, so the QP stays feasible)
//!   and the last speed is capped by the global profile there.
//! - Constant speed: every V_i the same (section 3.2.2).

use crate::config::SpeedConfig;
use crate::error::PlanError;
use crate::limits::VehicleLimits;
use crate::qp::{BandQp, PairRow, QpReport, QpSolver};

/// Largest number of backward/forward lap pairs of a closed [`limit_profile`].
pub const MAX_LAPS: usize = 200;

/// Minimum-time profile into `out` (see the module documentation). `start`: the speed at
/// vertex 0 of an open path (None: the cap); `end_cap`: a cap on the last vertex of an open
/// path. `ellipse`: apply the friction ellipse.
#[allow(clippy::too_many_arguments)]
pub fn limit_profile(
    limits: &VehicleLimits,
    kappa: &[f64],
    dl: &[f64],
    closed: bool,
    ellipse: bool,
    start: Option<f64>,
    end_cap: Option<f64>,
    out: &mut Vec<f64>,
) {
    let n = kappa.len();
    out.clear();
    out.extend(kappa.iter().map(|&k| limits.v_max(k)));
    if n == 0 {
        return;
    }
    if let (false, Some(c)) = (closed, end_cap) {
        out[n - 1] = out[n - 1].min(c.max(0.0));
    }
    let grip = |v: f64, k: f64| {
        if ellipse {
            limits.grip_share(v * v * k)
        } else {
            1.0
        }
    };
    let accel_step = |v: f64, k: f64, l: f64| {
        let a = limits.acceleration(v, grip(v, k));
        (v * v + 2.0 * a * l).max(0.0).sqrt()
    };
    let decel_step = |v: f64, k: f64, l: f64| {
        let d = limits.deceleration(v, grip(v, k));
        (v * v + 2.0 * d * l).sqrt()
    };
    if closed {
        let i0 = (0..n)
            .min_by(|&a, &b| out[a].total_cmp(&out[b]))
            .unwrap_or(0);
        // Backward laps (a vertex can be no faster than what lets it slow down to the next
        // one) and forward laps (no faster than what the previous one accelerates to), from
        // the slowest cap, repeated until nothing changes: the speed can only go down, so
        // this ends at the fastest profile that satisfies both everywhere, the seam included.
        // (One lap each is not enough where the car cannot hold the cap: on a ring at the
        // cornering limit the ellipse leaves the motor no grip and drag slows it down.)
        for _ in 0..MAX_LAPS {
            let mut changed = 0.0_f64;
            for k in 1..=n {
                let i = (i0 + n - k) % n;
                let next = (i + 1) % n;
                let v = out[i].min(decel_step(out[next], kappa[next], dl[i]));
                changed = changed.max(out[i] - v);
                out[i] = v;
            }
            for k in 1..=n {
                let i = (i0 + k) % n;
                let prev = (i + n - 1) % n;
                let v = out[i].min(accel_step(out[prev], kappa[prev], dl[prev]));
                changed = changed.max(out[i] - v);
                out[i] = v;
            }
            if changed <= 1e-12 * limits.v_limit {
                break;
            }
        }
    } else {
        for i in (0..n - 1).rev() {
            out[i] = out[i].min(decel_step(out[i + 1], kappa[i + 1], dl[i]));
        }
        if let Some(v0) = start {
            out[0] = out[0].min(v0.max(0.0));
        }
        for i in 1..n {
            out[i] = out[i].min(accel_step(out[i - 1], kappa[i - 1], dl[i - 1]));
        }
    }
}

/// Time to drive the path at speeds `v` (each at least `v_min`), trapezoidal in 1/v:
/// `sum 2 dl_i / (v_i + v_(i+1))` (exact for constant acceleration along each segment).
pub fn travel_time(v: &[f64], dl: &[f64], closed: bool, v_min: f64) -> f64 {
    let n = v.len();
    let segments = if closed { n } else { n.saturating_sub(1) };
    (0..segments)
        .map(|i| {
            let j = if i + 1 == n { 0 } else { i + 1 };
            2.0 * dl[i] / (v[i].max(v_min) + v[j].max(v_min))
        })
        .sum()
}

/// Tolerance of the banded solver on the velocity QP: its result is polished on the active
/// set, so 1e-8 gives the same optimum as 1e-11 (to 1e-9 m/s on the benchmark's horizons)
/// with fewer iterations.
pub const SPEED_QP_TOLERANCE: f64 = 1e-8;

/// Workspace of the velocity QP (reused: no allocation once sized).
#[derive(Debug)]
pub struct SpeedProfiler {
    caps: Vec<f64>,
    reference: Vec<f64>,
    acc: Vec<f64>,
    dec: Vec<f64>,
    qp: BandQp,
    solver: QpSolver,
    x: Vec<f64>,
}

impl SpeedProfiler {
    /// A profiler with the given solver, sized for `n` vertices. (The banded solver could
    /// start from the feasible linearised forward/backward profile it computes, but measured
    /// that takes 25-30 interior-point iterations instead of 11-14 from CVXOPT's start.)
    pub fn new(mut solver: QpSolver, n: usize, closed: bool) -> Self {
        solver.set_tolerance(SPEED_QP_TOLERANCE);
        SpeedProfiler {
            caps: Vec::with_capacity(n),
            reference: Vec::with_capacity(n),
            acc: Vec::with_capacity(n),
            dec: Vec::with_capacity(n),
            qp: BandQp::new(n, 1, closed),
            solver,
            x: Vec::with_capacity(n),
        }
    }

    /// The velocity QP of eq 3.29 into `out` (see the module documentation).
    #[allow(clippy::too_many_arguments)]
    pub fn qp_profile(
        &mut self,
        limits: &VehicleLimits,
        config: &SpeedConfig,
        kappa: &[f64],
        dl: &[f64],
        closed: bool,
        start: Option<f64>,
        end_cap: Option<f64>,
        out: &mut Vec<f64>,
    ) -> Result<QpReport, PlanError> {
        let n = kappa.len();
        let segments = if closed { n } else { n.saturating_sub(1) };
        if n < 4 || dl.len() < segments {
            return Err(PlanError::invalid(
                "speed profile",
                format!("{n} vertices and {} segments", dl.len()),
            ));
        }
        if let Some(v0) = start {
            PlanError::check_finite("car speed", v0)?;
        }
        let stage = if closed { "speed" } else { "horizon speed" };
        if self.qp.periodic() != closed {
            self.qp = BandQp::new(n, 1, closed);
        }
        limit_profile(
            limits,
            kappa,
            dl,
            closed,
            false,
            None,
            end_cap,
            &mut self.reference,
        );
        self.caps.clear();
        self.caps.extend(kappa.iter().map(|&k| limits.v_max(k)));
        if let (false, Some(c)) = (closed, end_cap) {
            self.caps[n - 1] = self.caps[n - 1].min(c.max(0.0));
        }
        let v_floor = config.v_min_mps.max(0.05 * limits.v_limit);
        let tiny = 1e-6 * limits.v_limit;
        self.acc.clear();
        self.dec.clear();
        for i in 0..segments {
            let j = if i + 1 == n { 0 } else { i + 1 };
            let vbar = (0.5 * (self.reference[i] + self.reference[j])).max(v_floor);
            self.acc
                .push((limits.acceleration(vbar, 1.0) * dl[i] / vbar).max(tiny));
            self.dec
                .push((limits.deceleration(vbar, 1.0) * dl[i] / vbar).max(tiny));
        }
        self.qp.reset(n);
        let v_ss = limits.v_limit;
        for i in 0..segments {
            let j = if i + 1 == n { 0 } else { i + 1 };
            let w = 2.0 * config.w_dv / dl[i].max(1e-12);
            self.qp.add_outer(&[i, j], &[-1.0, 1.0], w);
            self.qp.push_row(PairRow {
                i,
                a: -1.0,
                b: 1.0,
                lo: -self.dec[i],
                hi: self.acc[i],
            });
        }
        for i in 0..n {
            let prev = if i == 0 {
                if closed { dl[n - 1] } else { 0.0 }
            } else {
                dl[i - 1]
            };
            let next = if i < segments { dl[i] } else { 0.0 };
            let ds = 0.5 * (prev + next);
            self.qp.add_diagonal(i, 2.0 * config.w_v * ds);
            self.qp.add_gradient(i, -2.0 * config.w_v * ds * v_ss);
            // V >= 0 needs no row: W_v pulls every speed up to V_limit.
            self.qp.set_bounds(i, f64::NEG_INFINITY, self.caps[i]);
        }
        if !closed {
            // Feasible start: no faster than the deceleration bounds can bring down to the
            // later caps (a backward pass with the QP's own linear bounds).
            let mut b = self.caps[n - 1];
            for i in (0..n - 1).rev() {
                b = self.caps[i].min(b + self.dec[i]);
            }
            let v0 = start.unwrap_or(self.caps[0]).clamp(0.0, b);
            self.qp.set_bounds(0, v0, v0);
            // A feasible start for the banded solver: forward from v0 with the linear
            // increments, under the linear backward bound.
            let mut bwd = self.caps[n - 1];
            self.x.clear();
            self.x.resize(n, 0.0);
            self.x[n - 1] = bwd;
            for i in (0..n - 1).rev() {
                bwd = self.caps[i].min(bwd + self.dec[i]);
                self.x[i] = bwd;
            }
            self.x[0] = v0;
            for i in 1..n {
                self.x[i] = self.x[i].min(self.x[i - 1] + self.acc[i - 1]);
            }
        } else {
            self.x.clear();
            self.x.extend_from_slice(&self.reference);
        }
        // Scale so that the largest diagonal entry is 1.
        let w = 2;
        let dmax = (0..n)
            .map(|i| self.qp.band_values()[i * w])
            .fold(0.0_f64, f64::max);
        if dmax > 0.0 {
            self.qp
                .band_values_mut()
                .iter_mut()
                .for_each(|v| *v /= dmax);
            self.qp.gradient_mut().iter_mut().for_each(|v| *v /= dmax);
        }
        let report = self
            .solver
            .solve(&self.qp, &mut self.x)
            .map_err(|source| PlanError::Qp { stage, source })?;
        out.clear();
        for i in 0..n {
            out.push(self.x[i].clamp(0.0, self.qp.upper()[i]));
        }
        Ok(report)
    }
}
