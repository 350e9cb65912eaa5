//! One avoidance step: threats (eq 5.1), the grid and its population (eq 5.2-5.5), the new
//! optimal path ([`crate::dp`], eq 5.6-5.20) and the new borders (section 5.1.5) as narrowed
//! alpha intervals of the receding-horizon planner's samples.
//!
//! Choices the thesis leaves open or makes differently, and why:
//! - **Grid lines** are straight lines across the track at `line_spacing_m` apart along the
//!   centre line from the car on (eq 5.2 finds the centre points nearest the predicted
//!   trajectory; lines at fixed arc lengths are the same lines without the search). Nodes are
//!   spread across the corridor the planner may use (the track less half the car's width and
//!   the planner's margin each side).
//! - **Population** (eq 5.3-5.5): an obstacle's box is grown by the controlled car's half
//!   extents plus `margin_m`, so that a node outside it is a place where the car's centre may
//!   be without the two bodies touching: the car at up to `heading_allowance_deg` to the
//!   obstacle (swerving past), whose half extent across is `l/2 sin a + w/2 cos a`. Where each
//!   grown box crosses each line is computed exactly (a slab clip); a node is occupied when it
//!   lies in a crossing.
//! - **Moving obstacles** (`prediction = "along_track"`, beyond the thesis, which repeats the
//!   current position): an obstacle moves along the track at its estimated speed, drifting
//!   sideways at its estimated sideways speed (but not off the track); line k is populated
//!   where it is when the car reaches line k (the car's speed
//!   along the plan, capped by `accel_mps2` from its speed now); the box is stretched along the
//!   track by speed x (`time_margin_s` + `time_growth` x time) for the timing's uncertainty.
//! - **New borders** (section 5.1.5 scans from the new path to the first occupied node on each
//!   side): the side the path takes is decided per obstacle (the first line it crosses), and
//!   every planner sample that the obstacle's grown box crosses is narrowed to that side of the
//!   exact crossing: the same borders at the grid's resolution limit, and consistent between
//!   lines, so the planner cannot be led through an obstacle between two lines. An obstacle
//!   that crosses no line (alongside the car, or just behind it) is kept on the side of the
//!   car it is on now.
//! - **No way through**: the path ends at the last line it reaches; samples up to there are
//!   narrowed, and [`Blockage`] says where the car must stop (and how fast the blockage moves).
//! - **From the car** the path may reach line 1 only as far sideways as it may move between
//!   lines: a side the car can no longer get to is not chosen (the corridor is blocked
//!   instead, and the car stops).
//! - **Old path** (eq 5.15): the global plan's line. A near-tie between two sides is broken by
//!   `hysteresis_weight` towards the previous step's new path, and a node beside an occupied
//!   one costs `clearance_weight` (a one-node gap is a squeeze the car may not make at speed).
//! - **Behind and alongside**: an obstacle behind the car that is slower than it is no threat;
//!   one so close alongside that the car's own position lies in its grown box is grown by the
//!   bare half extents only (the bodies touching, parallel), so that the car may drive on past
//!   it instead of finding its own place occupied.
//!
//! After [`Avoider::new`] a step allocates nothing.

use crate::config::{AvoidConfig, Prediction};
use crate::dp::{Dp, DpOutcome, DpProblem};
use crate::geometry::Rect;
use racecars_planner::{Narrowing, Plan};
use racecars_track::{Track, TrackSample, Vec2};
use std::time::Instant;

/// Most obstacles a step considers (the protocol's limit).
pub const MAX_OBSTACLES: usize = 16;

/// An obstacle as the VCU knows it: pose, world-frame velocity, body.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ObstacleState {
    /// Identifier (the VPU's).
    pub id: u32,
    /// Centre x, m.
    pub x: f64,
    /// Centre y, m.
    pub y: f64,
    /// Heading of the body's length axis, rad.
    pub yaw: f64,
    /// World-frame velocity x, m/s.
    pub vx: f64,
    /// World-frame velocity y, m/s.
    pub vy: f64,
    /// Body length, m.
    pub length: f64,
    /// Body width, m.
    pub width: f64,
}

/// The controlled car.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EgoState {
    /// Centre x, m.
    pub x: f64,
    /// Centre y, m.
    pub y: f64,
    /// Heading, rad.
    pub yaw: f64,
    /// Forward speed, m/s.
    pub vx: f64,
    /// Arc length of its projection on the centre line, m (the planner's sample 0).
    pub s: f64,
    /// Its offset to the right of the centre line at `s`, m (the same projection).
    pub offset: f64,
}

/// The receding-horizon planner's samples: `s + i spacing_m`, i in 0..samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HorizonSpec {
    /// Samples.
    pub samples: usize,
    /// Spacing along the centre line, m.
    pub spacing_m: f64,
}

/// Where the car must stop: the corridor is blocked across its width ahead.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Blockage {
    /// Arc length (the car's s plus the distance) of the last place the car's centre may be, m.
    pub stop_s: f64,
    /// Distance from the car to there along the centre line, m.
    pub distance_m: f64,
    /// Speed along the track of the fastest obstacle in the blockage moving away from the car
    /// (0 when all are parked or coming towards it), m/s: the car may follow at this speed.
    pub speed_mps: f64,
}

/// What one step found.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct AvoidOutcome {
    /// Obstacles within the threat radius and ahead (eq 5.1).
    pub threats: usize,
    /// Whether any grid node is occupied: the borders are narrowed and the planner must
    /// replan. False: follow the global plan as without obstacles.
    pub active: bool,
    /// The narrowed planner samples (only those that changed).
    pub narrowings: Vec<Narrowing>,
    /// The corridor is blocked ahead.
    pub blocked: Option<Blockage>,
    /// Grid lines the new path reaches.
    pub path_lines: usize,
    /// Wall time of the step, s.
    pub seconds: f64,
}

/// Per-line data of the last step (for plots and tests).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GridLine {
    /// Arc length, m (unwrapped: the car's s plus the distance).
    pub s: f64,
    /// Corridor bounds (alpha) the nodes span.
    pub lo: f64,
    /// See `lo`.
    pub hi: f64,
    /// Time at which the car is expected here, s from now.
    pub t: f64,
    /// Free nodes (bit j: node j).
    pub free: u32,
    /// The new path's node on this line (valid for lines below `path_lines`).
    pub path_node: usize,
    /// The old path (global plan) at this line, alpha.
    pub old_alpha: f64,
}

#[derive(Debug, Clone, Copy, Default)]
struct Threat {
    s: f64,
    offset: f64,
    yaw_rel: f64,
    v_along: f64,
    /// Sideways speed, to the right, m/s.
    v_side: f64,
    /// alpha of its centre now.
    alpha: f64,
    half_length: f64,
    half_width: f64,
    side: i8,
    /// The box when it does not move (computed once a step).
    fixed: Option<Rect>,
    /// First and last grid line it crosses (lines are 0-based; none: `first > last`).
    first_line: usize,
    last_line: usize,
}

/// The avoidance block and its buffers.
#[derive(Debug, Clone)]
pub struct Avoider {
    cfg: AvoidConfig,
    /// The car's half extents along and across an obstacle, heading allowance included.
    car_half_along: f64,
    car_half_across: f64,
    /// Half the car's length and width (no allowance).
    car_half_length_min: f64,
    car_half_width_min: f64,
    corridor_margin: f64,
    threats: Vec<Threat>,
    hints: Vec<(u32, f64)>,
    lines: Vec<GridLine>,
    samples: Vec<TrackSample>,
    /// Where threat `i` crosses line `k`: `crossings[k * MAX_OBSTACLES + i]` (NaN: it does not).
    crossings: Vec<(f64, f64)>,
    positions: Vec<Vec2>,
    node_cost: Vec<f64>,
    free: Vec<u32>,
    max_turn: Vec<f64>,
    lateral_accel: f64,
    path: Vec<usize>,
    prev: Vec<(f64, f64)>,
    prev_active: bool,
    dp: Dp,
    out: AvoidOutcome,
}

/// Heading of the track's tangent at a sample.
fn heading(t: &TrackSample) -> f64 {
    t.tangent.y.atan2(t.tangent.x)
}

impl Avoider {
    /// An avoider for a car of `car_length` x `car_width` whose planner keeps
    /// `corridor_margin` (half the car's width plus its safety margin) from each border and
    /// plans with the lateral acceleration limit `lateral_accel` (m/s^2; the planner's
    /// a_y,max), for horizons of up to `max_samples` samples.
    pub fn new(
        cfg: &AvoidConfig,
        car_length: f64,
        car_width: f64,
        corridor_margin: f64,
        lateral_accel: f64,
        max_samples: usize,
    ) -> Self {
        let (nl, nn) = (cfg.lines, cfg.nodes.clamp(2, 32));
        let (l, w) = (0.5 * car_length, 0.5 * car_width);
        // The largest half extents for headings in [0, allowance] (each is a sinusoid in the
        // angle: its maximum is at an end or where its derivative vanishes).
        let a = cfg.heading_allowance_deg.to_radians();
        let extent = |p: f64, q: f64| {
            let peak = q.atan2(p);
            let at = |t: f64| p * t.cos() + q * t.sin();
            if peak <= a {
                at(peak)
            } else {
                at(0.0).max(at(a))
            }
        };
        Avoider {
            cfg: cfg.clone(),
            car_half_along: extent(l, w),
            car_half_across: extent(w, l),
            car_half_length_min: l,
            car_half_width_min: w,
            corridor_margin,
            threats: Vec::with_capacity(MAX_OBSTACLES),
            hints: Vec::with_capacity(MAX_OBSTACLES),
            lines: Vec::with_capacity(nl),
            samples: Vec::with_capacity(nl),
            crossings: vec![(f64::NAN, f64::NAN); nl * MAX_OBSTACLES],
            positions: Vec::with_capacity(nl * nn),
            node_cost: Vec::with_capacity(nl * nn),
            free: Vec::with_capacity(nl),
            max_turn: Vec::with_capacity(nl),
            lateral_accel: lateral_accel.max(0.0),
            path: vec![0; nl],
            prev: Vec::with_capacity(nl),
            prev_active: false,
            dp: Dp::new(nl, nn),
            out: AvoidOutcome {
                narrowings: Vec::with_capacity(max_samples),
                ..AvoidOutcome::default()
            },
        }
    }

    /// The settings.
    pub fn config(&self) -> &AvoidConfig {
        &self.cfg
    }

    /// The grid of the last step.
    pub fn lines(&self) -> &[GridLine] {
        &self.lines
    }

    /// Node positions of the last step, line-major (`nodes` per line).
    pub fn node_positions(&self) -> &[Vec2] {
        &self.positions
    }

    /// The last outcome.
    pub fn outcome(&self) -> &AvoidOutcome {
        &self.out
    }

    /// Forget the previous path (after a jump of the car or a stop).
    pub fn reset(&mut self) {
        self.prev.clear();
        self.prev_active = false;
        self.hints.clear();
    }

    /// The obstacle's grown box at the predicted arc length `s` (time `t` from now).
    fn grown_box(&self, track: &Track, th: &Threat, t: f64) -> Rect {
        if let Some(r) = th.fixed {
            return r;
        }
        let sp = th.s + th.v_along * t;
        let smp = track.sample(sp);
        let stretch = th.v_along.abs() * (self.cfg.time_margin_s + self.cfg.time_growth * t);
        // Sideways it keeps drifting as it does now, but not off the track.
        let half = 0.5 * (smp.width_left + smp.width_right);
        let offset =
            (th.offset + th.v_side * t).clamp(-smp.width_left.max(half), smp.width_right.max(half));
        Rect {
            centre: smp.position + smp.normal * offset,
            yaw: heading(&smp) + th.yaw_rel,
            half_length: th.half_length + stretch,
            half_width: th.half_width,
        }
    }

    fn hint(&self, id: u32) -> Option<f64> {
        self.hints.iter().find(|(i, _)| *i == id).map(|(_, s)| *s)
    }

    fn set_hint(&mut self, id: u32, s: f64) {
        if let Some(h) = self.hints.iter_mut().find(|(i, _)| *i == id) {
            h.1 = s;
        } else if self.hints.len() < MAX_OBSTACLES {
            self.hints.push((id, s));
        }
    }

    /// One step for the car `car` on `track`, the global plan `global` (the old path and the
    /// speeds that time the car's arrival), the obstacles now, and the planner's horizon.
    pub fn step(
        &mut self,
        track: &Track,
        car: &EgoState,
        global: &Plan,
        obstacles: &[ObstacleState],
        horizon: &HorizonSpec,
    ) -> &AvoidOutcome {
        let t0 = Instant::now();
        // The car's lateral position, from the projection the caller made.
        let car_alpha = track.alpha_of_offset(car.s, car.offset);
        let n = self.cfg.nodes;
        let nl = self.cfg.lines;
        let h_line = self.cfg.line_spacing_m;
        self.out.narrowings.clear();
        self.out.blocked = None;
        self.out.active = false;
        self.out.path_lines = 0;
        self.threats.clear();
        self.lines.clear();
        self.samples.clear();
        self.positions.clear();
        self.node_cost.clear();
        self.free.clear();
        self.max_turn.clear();
        if obstacles.is_empty() {
            // Nothing about: no grid to build (the empty-track step stays as cheap as before).
            self.prev_active = false;
            self.out.threats = 0;
            self.out.seconds = t0.elapsed().as_secs_f64();
            return &self.out;
        }

        // Arrival times at the lines: the plan's speed, reached from the car's speed with
        // at most accel_mps2, never below 0.2 m/s (a stopped car still looks ahead).
        let v_floor = 0.2;
        let mut v_prev = car.vx.max(v_floor);
        let mut t_prev = 0.0;
        for k in 1..=nl {
            let s = car.s + k as f64 * h_line;
            let smp = track.sample(s);
            let w = smp.width_left + smp.width_right;
            let (mut lo, mut hi) = (self.corridor_margin / w, 1.0 - self.corridor_margin / w);
            if lo > hi || lo.is_nan() || hi.is_nan() {
                (lo, hi) = (0.5, 0.5);
            }
            let v_plan = global.speed_at(s).max(v_floor);
            let v = v_plan
                .min((v_prev * v_prev + 2.0 * self.cfg.accel_mps2 * h_line).sqrt())
                .max(v_floor);
            let t = t_prev + 2.0 * h_line / (v_prev + v);
            // The turn the car can take here: curvature a_y / v^2 over a line spacing, at the
            // faster of its speeds there: the plan's, or its own now slowed by at most
            // accel_mps2 over the distance.
            let d = k as f64 * h_line;
            let v_now = car.vx.max(0.0);
            let v_slowed = (v_now * v_now - 2.0 * self.cfg.accel_mps2 * d)
                .max(0.0)
                .sqrt();
            let v_turn = v.max(v_slowed);
            let a_y = self.cfg.turn_accel_scale * self.lateral_accel;
            self.max_turn
                .push((a_y / (v_turn * v_turn) * h_line).min(std::f64::consts::PI));
            (v_prev, t_prev) = (v, t);
            self.samples.push(smp);
            self.lines.push(GridLine {
                s,
                lo,
                hi,
                t,
                free: if n >= 32 { u32::MAX } else { (1u32 << n) - 1 },
                path_node: 0,
                old_alpha: global.alpha_at(s).clamp(lo, hi),
            });
        }
        let t_horizon = t_prev;

        // Threats (eq 5.1): within d-bar, and on the track ahead over the horizon's time.
        let p_car = Vec2::new(car.x, car.y);
        for o in obstacles.iter().take(MAX_OBSTACLES) {
            let p = Vec2::new(o.x, o.y);
            let finite = [o.x, o.y, o.yaw, o.vx, o.vy, o.length, o.width]
                .iter()
                .all(|v| v.is_finite());
            if !finite || o.length <= 0.0 || o.width <= 0.0 {
                continue;
            }
            if (p - p_car).norm() > self.cfg.threat_radius_m {
                continue;
            }
            let hint = self.hint(o.id);
            let pr = track.project(p, hint);
            self.set_hint(o.id, pr.s);
            let smp = track.sample(pr.s);
            let (v_along, v_side) = match self.cfg.prediction {
                Prediction::Static => (0.0, 0.0),
                Prediction::AlongTrack => (
                    o.vx * smp.tangent.x + o.vy * smp.tangent.y,
                    o.vx * smp.normal.x + o.vy * smp.normal.y,
                ),
            };
            let half_length = 0.5 * o.length + self.car_half_along + self.cfg.margin_m;
            // Ahead of the car now or at some time over the horizon (behind it: the other
            // car's business). Beyond the grid's reach it is a threat that occupies nothing.
            // Relative to the car moving on at its speed now: an obstacle behind the car that
            // is slower than it stays behind (its box, stretched for the timing's
            // uncertainty, would otherwise reach the first lines and stop the car for a car
            // it is leaving behind).
            let ds = track.delta_s(car.s, pr.s);
            let closing = v_along - car.vx.max(0.0);
            let ahead = ds.max(ds + closing * t_horizon);
            let stretch = if ds < 0.0 && closing <= 0.0 {
                0.0
            } else {
                v_along.abs() * (self.cfg.time_margin_s + self.cfg.time_growth * t_horizon)
            };
            if ahead + half_length + stretch < 0.0 {
                continue;
            }
            self.threats.push(Threat {
                s: car.s + ds,
                offset: pr.offset,
                yaw_rel: o.yaw - heading(&smp),
                v_along,
                v_side,
                alpha: track.alpha_of_offset(pr.s, pr.offset),
                half_length,
                half_width: 0.5 * o.width + self.car_half_across + self.cfg.margin_m,
                side: 0,
                fixed: None,
                first_line: usize::MAX,
                last_line: 0,
            });
            let last = self.threats.len() - 1;
            let mut th = self.threats[last];
            // The car already inside the grown box (alongside the obstacle, closer than the
            // heading allowance and the margin ask): the box shrinks to the two bodies
            // touching, parallel, so that the car may drive on beside it and out, rather than
            // find its own place occupied and stop there (with a car that waits for it to go,
            // for ever).
            let mut now = self.grown_box(track, &th, 0.0);
            if now.contains(p_car) {
                th.half_length = 0.5 * o.length + self.car_half_length_min;
                th.half_width = 0.5 * o.width + self.car_half_width_min;
                now = self.grown_box(track, &th, 0.0);
            }
            if th.v_along.abs() < 1e-6 && th.v_side.abs() < 1e-6 {
                th.fixed = Some(now);
            }
            self.threats[last] = th;
        }
        self.out.threats = self.threats.len();
        if self.cfg.yield_to_faster {
            // A faster car alongside: let it by (see the setting).
            for th in &self.threats {
                let along = track.delta_s(car.s, th.s).abs();
                if along < th.half_length && th.v_along > car.vx.max(0.0) + 0.05 {
                    self.out.blocked = Some(Blockage {
                        stop_s: car.s,
                        distance_m: 0.0,
                        speed_mps: th.v_along,
                    });
                }
            }
        }

        // Population (eq 5.3-5.5): the nodes inside a grown box.
        let mut occupied_any = false;
        for k in 0..nl {
            let smp = self.samples[k];
            let line = self.lines[k];
            let a = smp.point_at(0.0);
            let d = smp.point_at(1.0) - a;
            let mut free = line.free;
            for ti in 0..self.threats.len() {
                let th = self.threats[ti];
                let rect = self.grown_box(track, &th, line.t);
                let cross = rect.clip(a, d);
                self.crossings[k * MAX_OBSTACLES + ti] = cross.unwrap_or((f64::NAN, f64::NAN));
                if let Some((c_lo, c_hi)) = cross {
                    let t = &mut self.threats[ti];
                    t.first_line = t.first_line.min(k);
                    t.last_line = t.last_line.max(k);
                    for j in 0..n {
                        let al = node_alpha(&line, j, n);
                        if al >= c_lo && al <= c_hi {
                            free &= !(1u32 << j);
                        }
                    }
                }
            }
            occupied_any |= free != line.free;
            self.lines[k].free = free;
            self.free.push(free);
            for j in 0..n {
                self.positions.push(smp.point_at(node_alpha(&line, j, n)));
            }
        }
        if !occupied_any {
            self.prev_active = false;
            self.out.seconds = t0.elapsed().as_secs_f64();
            return &self.out;
        }
        self.out.active = true;

        // Node costs: gamma |q - q_old| (eq 5.15) + hysteresis towards the previous path.
        for k in 0..nl {
            let line = self.lines[k];
            let q_old = node_index(&line, line.old_alpha, n);
            let q_prev = if self.prev_active {
                prev_alpha(&self.prev, line.s).map(|a| node_index(&line, a, n))
            } else {
                None
            };
            let free = self.free[k];
            let occupied = |j: usize| free & (1u32 << j) == 0;
            for j in 0..n {
                let jf = j as f64;
                let mut c = self.cfg.deviation_weight * (jf - q_old).abs();
                if let Some(q) = q_prev {
                    c += self.cfg.hysteresis_weight * (jf - q).abs();
                }
                // Beside an occupied node: a gap one or two nodes wide is a squeeze the car
                // may not make at speed; the wide side is preferred where there is one.
                if (j > 0 && occupied(j - 1)) || (j + 1 < n && occupied(j + 1)) {
                    c += self.cfg.clearance_weight;
                }
                self.node_cost.push(c);
            }
        }
        // The path may move `window` nodes between lines: the narrowest node spacing decides.
        let mut delta_min = f64::INFINITY;
        for (k, line) in self.lines.iter().enumerate() {
            let w = self.samples[k].width_left + self.samples[k].width_right;
            delta_min = delta_min.min((line.hi - line.lo) * w / (n - 1) as f64);
        }
        let lateral = h_line * self.cfg.max_path_angle_deg.to_radians().tan();
        let window = if delta_min > 1e-9 {
            ((lateral / delta_min).ceil() as usize).clamp(1, n - 1)
        } else {
            n - 1
        };
        // From the car to line 1 the path moves no more than between lines: nodes beyond that
        // reach of the car (its alpha clamped into the corridor) are out for the recursion.
        {
            let line = self.lines[0];
            let smp = self.samples[0];
            let w = smp.width_left + smp.width_right;
            let a_car = car_alpha.clamp(line.lo, line.hi);
            let reach = h_line * self.cfg.max_path_angle_deg.to_radians().tan()
                + 0.5 * (line.hi - line.lo) * w / (n - 1) as f64;
            for j in 0..n {
                if (node_alpha(&line, j, n) - a_car).abs() * w > reach {
                    self.free[0] &= !(1u32 << j);
                }
            }
        }
        let problem = DpProblem {
            start: p_car,
            heading: Vec2::new(car.yaw.cos(), car.yaw.sin()),
            lines: nl,
            nodes: n,
            positions: &self.positions,
            free: &self.free,
            node_cost: &self.node_cost,
            window,
            max_turn: &self.max_turn,
            turn_weight: self.cfg.turn_weight,
            angle_weight: self.cfg.angle_weight,
            distance_weight: self.cfg.distance_weight,
        };
        let reached = match self.dp.solve(&problem, &mut self.path) {
            DpOutcome::Solved { .. } => nl,
            DpOutcome::Blocked { first_blocked } => first_blocked,
        };
        self.out.path_lines = reached;
        self.prev.clear();
        for k in 0..reached {
            self.lines[k].path_node = self.path[k];
            let line = self.lines[k];
            self.prev.push((line.s, node_alpha(&line, self.path[k], n)));
        }
        self.prev_active = reached > 0;
        if reached < nl {
            let stop_s = if reached == 0 {
                car.s
            } else {
                self.lines[reached - 1].s
            };
            let blocked_line = self.lines[reached];
            let (a, d) = {
                let smp = self.samples[reached];
                (smp.point_at(0.0), smp.point_at(1.0) - smp.point_at(0.0))
            };
            // The blockage moves on with its fastest car: a car that drives away will clear
            // the line it blocks with a parked one (the stop point is found again each step).
            let mut speed = 0.0_f64;
            for th in &self.threats {
                if self
                    .grown_box(track, th, blocked_line.t)
                    .clip(a, d)
                    .is_some()
                {
                    speed = speed.max(th.v_along.max(0.0));
                }
            }
            let b = Blockage {
                stop_s,
                distance_m: stop_s - car.s,
                speed_mps: speed,
            };
            // The nearer of this and a faster car let by (`yield_to_faster`).
            self.out.blocked = Some(match self.out.blocked {
                Some(y) if y.stop_s <= b.stop_s => y,
                _ => b,
            });
        }

        // Sides: each obstacle is passed on the side the path takes at the first line it crosses.
        for ti in 0..self.threats.len() {
            let th = self.threats[ti];
            let mut side = 0i8;
            for k in th.first_line..=th.last_line.min(reached.saturating_sub(1)) {
                let (c_lo, c_hi) = self.crossings[k * MAX_OBSTACLES + ti];
                if c_lo.is_nan() {
                    continue;
                }
                let al = node_alpha(&self.lines[k], self.path[k], n);
                if al > c_hi {
                    side = 1;
                } else if al < c_lo {
                    side = -1;
                }
                if side != 0 {
                    break;
                }
            }
            if side == 0 {
                // On no line (alongside the car, or behind it): the side the car is on now.
                side = if car_alpha >= th.alpha { 1 } else { -1 };
            }
            self.threats[ti].side = side;
        }

        // New borders at the planner's samples up to the path's reach.
        let reach_s = if reached == 0 {
            car.s
        } else {
            self.lines[reached - 1].s
        };
        let margin = self.corridor_margin;
        // Only where an obstacle may cross: from a line before the first it crosses to one
        // after the last (an obstacle on no line: from the car to line 1, it is alongside).
        let (mut s_from, mut s_to) = (f64::INFINITY, f64::NEG_INFINITY);
        for th in &self.threats {
            if th.side == 0 {
                continue;
            }
            let (a, b) = if th.first_line <= th.last_line {
                (th.first_line, th.last_line + 1)
            } else {
                (0, 0)
            };
            let s_line = |k: usize| car.s + k as f64 * h_line;
            s_from = s_from.min(s_line(a));
            s_to = s_to.max(s_line(b + 1));
        }
        for i in 1..horizon.samples {
            let s = car.s + i as f64 * horizon.spacing_m;
            if s > reach_s + 1e-9 {
                break;
            }
            if s < s_from || s > s_to {
                continue;
            }
            let t = self.time_at(car.s, s);
            let smp = track.sample(s);
            let w = smp.width_left + smp.width_right;
            let (lo0, hi0) = (margin / w, 1.0 - margin / w);
            let (mut lo, mut hi) = (lo0, hi0);
            let a = smp.point_at(0.0);
            let d = smp.point_at(1.0) - a;
            for th in &self.threats {
                if th.side == 0 {
                    continue;
                }
                if let Some((c_lo, c_hi)) = self.grown_box(track, th, t).clip(a, d) {
                    if th.side > 0 {
                        lo = lo.max(c_hi);
                    } else {
                        hi = hi.min(c_lo);
                    }
                }
            }
            if lo > hi {
                // No room at this sample after all (between two lines): stop before it.
                let stop_s = s - horizon.spacing_m;
                if self.out.blocked.is_none_or(|b| stop_s < b.stop_s) {
                    self.out.blocked = Some(Blockage {
                        stop_s,
                        distance_m: stop_s - car.s,
                        speed_mps: 0.0,
                    });
                }
                break;
            }
            if lo > lo0 || hi < hi0 {
                self.out.narrowings.push(Narrowing { index: i, lo, hi });
            }
        }
        self.out.seconds = t0.elapsed().as_secs_f64();
        &self.out
    }

    /// Arrival time at `s`, linear between the lines (0 at the car).
    fn time_at(&self, s0: f64, s: f64) -> f64 {
        let h = self.cfg.line_spacing_m;
        let x = (s - s0) / h;
        let k = x.floor();
        let f = x - k;
        let t_of = |k: isize| -> f64 {
            if k <= 0 {
                0.0
            } else {
                let i = (k as usize - 1).min(self.lines.len().saturating_sub(1));
                self.lines.get(i).map_or(0.0, |l| l.t)
            }
        };
        let k = k as isize;
        (1.0 - f) * t_of(k) + f * t_of(k + 1)
    }
}

/// alpha of node j of a line.
fn node_alpha(line: &GridLine, j: usize, n: usize) -> f64 {
    line.lo + (line.hi - line.lo) * j as f64 / (n - 1) as f64
}

/// The (fractional) node index of an alpha on a line.
fn node_index(line: &GridLine, alpha: f64, n: usize) -> f64 {
    if line.hi - line.lo < 1e-12 {
        0.0
    } else {
        ((alpha - line.lo) / (line.hi - line.lo) * (n - 1) as f64).clamp(0.0, (n - 1) as f64)
    }
}

/// The previous path's alpha at arc length `s`, linear between its lines; `None` outside.
fn prev_alpha(prev: &[(f64, f64)], s: f64) -> Option<f64> {
    let (first, last) = (prev.first()?, prev.last()?);
    if s < first.0 || s > last.0 {
        return None;
    }
    let i = prev
        .partition_point(|(ps, _)| *ps <= s)
        .clamp(1, prev.len() - 1);
    let (a, b) = (prev[i - 1], prev[i]);
    let f = if b.0 > a.0 {
        (s - a.0) / (b.0 - a.0)
    } else {
        0.0
    };
    Some(a.1 + f.clamp(0.0, 1.0) * (b.1 - a.1))
}
