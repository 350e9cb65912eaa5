//! The reference the NMPC tracks: a plan sampled in time at the NMPC's Ts.
//!
//! Time along a plan: each segment is driven at constant acceleration from `v_i` to
//! `v_(i+1)` (speeds below `v_min` count as `v_min`), so it takes `2 dl / (v_i + v_(i+1))`
//! and the distance after `tau` is `v_i tau + a tau^2 / 2`. Positions, heading, curvature and s
//! are linear in that distance within the segment. A closed plan repeats every lap: past the
//! lap time the time wraps, s grows by the track length and phi by the heading change of one
//! lap (+-2 pi), so both stay continuous across the seam. An open plan (the receding
//! horizon) is extended past its end along its last heading at its last speed, and
//! [`Reference::sample_into`] says how many points were on the plan.

use crate::error::PlanError;
use crate::plan::{FeedForward, Plan};

/// One point of the reference.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrajectoryPoint {
    /// Time, seconds (the caller's clock: `t_start + k Ts`).
    pub t: f64,
    /// Centre-line arc length, unwrapped (continuous; track queries wrap it), metres.
    pub s: f64,
    /// Position, metres.
    pub x: f64,
    /// Position, metres.
    pub y: f64,
    /// Heading from the x axis, unwrapped (continuous along the path), rad.
    pub phi: f64,
    /// Forward speed, m/s.
    pub vx: f64,
    /// Path curvature (positive left), 1/m.
    pub kappa: f64,
    /// The dynamic optimum's state, interpolated like the rest (plans that carry one at every
    /// vertex: the minimum-time planner's).
    pub state: Option<FeedForward>,
}

/// What [`Reference::sample_catching_up`] needs of the car.
pub struct CatchUp<'a> {
    /// The car's largest forward acceleration at speed v, m/s^2 (the caller may keep a share
    /// of it in reserve).
    pub accel: &'a dyn Fn(f64) -> f64,
    /// Distance from the centre of gravity to the rear axle, m.
    pub lr_m: f64,
    /// Wheelbase, m.
    pub wheelbase_m: f64,
}

/// A plan prepared for sampling in time (buffers reused by [`Reference::update`]).
#[derive(Debug, Clone, Default)]
pub struct Reference {
    t: Vec<f64>,
    s: Vec<f64>,
    x: Vec<f64>,
    y: Vec<f64>,
    phi: Vec<f64>,
    v: Vec<f64>,
    kappa: Vec<f64>,
    dl: Vec<f64>,
    /// Per vertex, when every vertex of the plan has one.
    ff: Vec<FeedForward>,
    closed: bool,
    /// Lap time (closed) or the time to the last vertex (open).
    duration: f64,
    track_length: f64,
    phi_per_lap: f64,
    v_min: f64,
}

impl Reference {
    /// A reference from a plan; speeds below `v_min` (> 0) count as `v_min`.
    pub fn new(plan: &Plan, v_min: f64) -> Result<Self, PlanError> {
        let mut r = Reference::default();
        r.update(plan, v_min)?;
        Ok(r)
    }

    /// Refills from a plan without allocating when the capacity suffices (the horizon's).
    pub fn update(&mut self, plan: &Plan, v_min: f64) -> Result<(), PlanError> {
        if !(v_min.is_finite() && v_min > 0.0) {
            return Err(PlanError::invalid(
                "v_min",
                format!("must be > 0, got {v_min}"),
            ));
        }
        let n = plan.points.len();
        if n < 2 {
            return Err(PlanError::invalid(
                "reference",
                format!("{n} points, need 2"),
            ));
        }
        for v in [
            &mut self.t,
            &mut self.s,
            &mut self.x,
            &mut self.y,
            &mut self.phi,
            &mut self.v,
            &mut self.kappa,
            &mut self.dl,
        ] {
            v.clear();
        }
        self.ff.clear();
        let with_state = plan.points.iter().all(|p| p.state.is_some());
        self.closed = plan.closed;
        self.v_min = v_min;
        self.track_length = plan.track_length;
        let mut t = 0.0;
        for (i, p) in plan.points.iter().enumerate() {
            for (what, v) in [("plan x", p.x), ("plan y", p.y), ("plan speed", p.vx)] {
                PlanError::check_finite(what, v)?;
            }
            self.t.push(t);
            self.s.push(p.s);
            self.x.push(p.x);
            self.y.push(p.y);
            self.phi.push(p.psi);
            self.v.push(p.vx.max(v_min));
            self.kappa.push(p.kappa);
            if let (true, Some(f)) = (with_state, p.state) {
                for (what, v) in [
                    ("plan heading", f.phi),
                    ("plan v_x", f.vx),
                    ("plan v_y", f.vy),
                    ("plan yaw rate", f.omega),
                    ("plan steering", f.delta),
                    ("plan duty cycle", f.duty),
                ] {
                    PlanError::check_finite(what, v)?;
                }
                self.ff.push(f);
            }
            let d = plan.segment_length(i);
            self.dl.push(d);
            let next = if i + 1 < n { i + 1 } else { 0 };
            if i + 1 < n || plan.closed {
                t += 2.0 * d / (p.vx.max(v_min) + plan.points[next].vx.max(v_min));
            }
        }
        self.duration = t;
        if plan.closed {
            let first = &plan.points[0];
            let last = &plan.points[n - 1];
            // Heading change over a lap: the last vertex's psi plus the turn to the first.
            let close = crate::plan::wrap_pi(first.psi - last.psi);
            self.phi_per_lap = last.psi + close - first.psi;
        } else {
            self.phi_per_lap = 0.0;
        }
        Ok(())
    }

    /// True when every vertex carries a dynamic optimum's state (a minimum-time plan).
    pub fn has_state(&self) -> bool {
        !self.ff.is_empty()
    }

    /// As [`Reference::sample_into`], for a car slower than the plan: a plan at the limit
    /// starts at the speed of a flying lap, and a car from rest (or slowed down) that is asked
    /// for it falls behind the reference and is pulled off its line. Here the stages run along
    /// the plan's path at the speed the car can reach, `v_0 = max(v_now, v_min)`, `v_(k+1) =
    /// min(v_k + accel(v_k) ts, plan speed)`, and the plan time advances by `ts v_k / v_plan`.
    /// Below the plan's speed, at `r = v_k / v_plan`, the optimum's state is scaled to the
    /// same path at the lower speed: the yaw rate by r; the steering and the sideslip beyond
    /// their no-slip values (`atan(l kappa)`, `v_y = l_r omega`) by r^2, as the lateral
    /// acceleration; the heading turned to the path's heading less that sideslip. Once the
    /// car has caught up the stages are the plan's, as `sample_into` gives them. Allocates
    /// nothing within `out`'s capacity.
    // sample_into's five plus the car's speed and model: grouping them would only rename them.
    #[allow(clippy::too_many_arguments)]
    pub fn sample_catching_up(
        &self,
        s_start: f64,
        t_start: f64,
        ts: f64,
        count: usize,
        v_now: f64,
        car: &CatchUp<'_>,
        out: &mut Vec<TrajectoryPoint>,
    ) -> Result<usize, PlanError> {
        let on_plan = self.sample_into(s_start, t_start, ts, count, out)?;
        PlanError::check_finite("car speed", v_now)?;
        let Some(first) = out.first() else {
            return Ok(on_plan);
        };
        if v_now.max(self.v_min) >= first.vx || !self.closed {
            return Ok(on_plan);
        }
        let tau0 = self.time_at_s(s_start);
        let s_shift = out[0].s - self.at_time(tau0).s;
        let mut tau = tau0;
        let mut v = v_now.max(self.v_min);
        for (k, slot) in out.iter_mut().enumerate() {
            let mut p = self.at_time(tau);
            let v_plan = p.vx.max(self.v_min);
            if v >= v_plan {
                v = v_plan;
            } else {
                let r = v / v_plan;
                p.vx = v;
                if let Some(f) = &mut p.state {
                    let omega = f.omega * r;
                    let vy_ns = car.lr_m * f.omega;
                    let vy = r * (vy_ns + r * r * (f.vy - vy_ns));
                    let delta_ns = (car.wheelbase_m * p.kappa).atan();
                    f.delta = delta_ns + r * r * (f.delta - delta_ns);
                    let vx = (v * v - vy * vy).max(0.0).sqrt();
                    // The body's heading: the path's, less the sideslip at this speed.
                    f.phi = p.phi - vy.atan2(vx.max(1e-6));
                    (f.vx, f.vy, f.omega) = (vx, vy, omega);
                }
            }
            p.t = t_start + k as f64 * ts;
            p.s += s_shift;
            *slot = p;
            tau += ts * v / v_plan;
            let a = (car.accel)(v);
            v += if a.is_finite() { a.max(0.0) * ts } else { 0.0 };
        }
        Ok(on_plan)
    }

    /// Lap time (closed) or the time to the end of the plan (open), seconds.
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// True when the plan is a closed lap.
    pub fn closed(&self) -> bool {
        self.closed
    }

    /// Time along the plan at centre-line arc length `s` (closed: in [0, lap time); open:
    /// clamped to the plan).
    pub fn time_at_s(&self, s: f64) -> f64 {
        let n = self.s.len();
        let (i, f) = if self.closed {
            let l = self.track_length;
            let u = (s - self.s[0]).rem_euclid(l) + self.s[0];
            let i = self.s.partition_point(|&x| x <= u).clamp(1, n) - 1;
            let end = if i + 1 < n {
                self.s[i + 1]
            } else {
                self.s[0] + l
            };
            (i, ((u - self.s[i]) / (end - self.s[i])).clamp(0.0, 1.0))
        } else {
            if s <= self.s[0] {
                return 0.0;
            }
            if s >= self.s[n - 1] {
                return self.duration;
            }
            let i = self.s.partition_point(|&x| x <= s).clamp(1, n - 1) - 1;
            (
                i,
                ((s - self.s[i]) / (self.s[i + 1] - self.s[i])).clamp(0.0, 1.0),
            )
        };
        let j = if i + 1 < n { i + 1 } else { 0 };
        let (v0, v1, d) = (self.v[i], self.v[j], self.dl[i]);
        // Speed after f of the segment at constant acceleration, then the time to get there.
        let vf = (v0 * v0 + f * (v1 * v1 - v0 * v0)).max(0.0).sqrt();
        self.t[i] + 2.0 * f * d / (v0 + vf)
    }

    /// The point at plan time `tau` (closed: any tau; open: extrapolated past the end).
    pub fn at_time(&self, tau: f64) -> TrajectoryPoint {
        let n = self.t.len();
        let (tau, laps) = if self.closed && self.duration > 0.0 {
            let laps = (tau / self.duration).floor();
            (tau - laps * self.duration, laps)
        } else {
            (tau, 0.0)
        };
        if !self.closed && tau >= self.duration {
            // Past the end of an open plan: straight on at the last speed.
            let k = n - 1;
            let extra = (tau - self.duration) * self.v[k];
            let (c, s) = (self.phi[k].cos(), self.phi[k].sin());
            return TrajectoryPoint {
                t: tau,
                s: self.s[k] + extra,
                x: self.x[k] + extra * c,
                y: self.y[k] + extra * s,
                phi: self.phi[k],
                vx: self.v[k],
                kappa: 0.0,
                state: None,
            };
        }
        let tau = tau.max(0.0);
        let i = self.t.partition_point(|&x| x <= tau).clamp(1, n) - 1;
        let j = if i + 1 < n { i + 1 } else { 0 };
        let (v0, v1, d) = (self.v[i], self.v[j], self.dl[i]);
        let a = if d > 0.0 {
            (v1 * v1 - v0 * v0) / (2.0 * d)
        } else {
            0.0
        };
        let dt = tau - self.t[i];
        let dist = (v0 * dt + 0.5 * a * dt * dt).clamp(0.0, d);
        let f = if d > 0.0 { dist / d } else { 0.0 };
        let v = (v0 + a * dt).clamp(v0.min(v1), v0.max(v1));
        // Values of the next vertex, continued across the seam of a closed lap.
        let (s1, phi1) = if j == 0 {
            (
                self.s[0] + self.track_length,
                self.phi[0] + self.phi_per_lap,
            )
        } else {
            (self.s[j], self.phi[j])
        };
        let lerp = |a: f64, b: f64| a + f * (b - a);
        let state = (self.ff.len() == n).then(|| {
            let (a, b) = (&self.ff[i], &self.ff[j]);
            let phi_b = if j == 0 {
                b.phi + self.phi_per_lap
            } else {
                b.phi
            };
            FeedForward {
                phi: lerp(a.phi, phi_b) + laps * self.phi_per_lap,
                vx: lerp(a.vx, b.vx),
                vy: lerp(a.vy, b.vy),
                omega: lerp(a.omega, b.omega),
                delta: lerp(a.delta, b.delta),
                duty: lerp(a.duty, b.duty),
            }
        });
        TrajectoryPoint {
            t: tau,
            s: lerp(self.s[i], s1) + laps * self.track_length,
            x: lerp(self.x[i], self.x[j]),
            y: lerp(self.y[i], self.y[j]),
            phi: lerp(self.phi[i], phi1) + laps * self.phi_per_lap,
            vx: v,
            kappa: lerp(self.kappa[i], self.kappa[j]),
            state,
        }
    }

    /// Samples `count` points at `t_start + k ts`, starting where the plan passes the
    /// centre-line arc length `s_start`, into `out` (cleared; no allocation within its
    /// capacity). Each point's `t` is the caller's time `t_start + k ts`. s and phi are
    /// continuous, also across the lap seam. Returns how many points lie on the plan (all of
    /// them for a closed lap).
    pub fn sample_into(
        &self,
        s_start: f64,
        t_start: f64,
        ts: f64,
        count: usize,
        out: &mut Vec<TrajectoryPoint>,
    ) -> Result<usize, PlanError> {
        PlanError::check_finite("reference start s", s_start)?;
        PlanError::check_finite("reference start time", t_start)?;
        if !(ts.is_finite() && ts > 0.0) {
            return Err(PlanError::invalid("Ts", format!("must be > 0, got {ts}")));
        }
        out.clear();
        let tau0 = self.time_at_s(s_start);
        // The closed plan's s at tau0 lies on the lap that contains s_start: shift it there.
        let base = self.at_time(tau0);
        let s_shift = if self.closed {
            let l = self.track_length;
            ((s_start - base.s) / l).round() * l
        } else {
            0.0
        };
        let mut on_plan = 0;
        for k in 0..count {
            let tau = tau0 + k as f64 * ts;
            let mut p = self.at_time(tau);
            if self.closed || tau <= self.duration {
                on_plan += 1;
            }
            p.t = t_start + k as f64 * ts;
            p.s += s_shift;
            out.push(p);
        }
        Ok(on_plan)
    }
}
