//! Obstacle avoidance in the control step (thesis Chapter 5): every step the avoider
//! ([`racecars_avoid::Avoider`]) looks for threats; where one occupies the grid, the
//! receding-horizon planner replans from the car's state inside the narrowed borders and the
//! tracker follows that plan instead of the global one. With no obstacle within the threat
//! radius (and none on the grid in the last [`RECOVERY_S`]), nothing changes: the global plan
//! is followed as without obstacles, at no cost in lap time.
//!
//! No way through: the horizon plan's speeds are capped so that the car, coasting (it has no
//! brakes: D >= 0), stops at the avoider's stop point, or follows a blockage that moves away at
//! its speed; once the car is within its coasting distance of the stop point (plus 3 cm) the
//! duty cycle is held at 0. When the blockage clears, the cap goes and the car drives on.
//! A horizon plan that fails while a threat is on the grid also holds D = 0 (following the
//! global line through an obstacle is never the fallback).
//!
//! While a threat is within the threat radius but off the grid, and for [`RECOVERY_S`] after
//! the last step with one on the grid, the car also follows a horizon plan from its own state
//! (without narrowings) towards the global line: after a pass it may be far beside that line,
//! and following the global plan from there would swerve it across the track at speed. If
//! such a plan fails, the global plan is followed.

use racecars_avoid::{AvoidOutcome, Avoider, EgoState, HorizonSpec, ObstacleState};
use racecars_model::CarParams;
use racecars_planner::{HorizonPlanner, HorizonStart, Plan, Reference};
use racecars_track::Track;

/// Counters of the avoidance over a run.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct AvoidStats {
    /// Steps with a threat on the grid (the horizon plan in narrowed borders was followed).
    pub avoidance_steps: u64,
    /// Steps with the corridor blocked ahead.
    pub blocked_steps: u64,
    /// Steps with the duty cycle held at 0 to stop before a blockage (or after a failed plan).
    pub stop_steps: u64,
    /// Steps whose horizon plan failed while a threat was on the grid.
    pub plan_failures: u64,
}

/// What avoidance did in one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AvoidStep {
    /// A threat was on the grid.
    pub active: bool,
    /// The corridor was blocked ahead.
    pub blocked: bool,
    /// D was held at 0.
    pub stop: bool,
    /// Time of the avoider's step (threats, grid, DP, borders), s.
    pub avoid_s: f64,
    /// Time of the horizon plan in the narrowed borders (0 when none was made), s.
    pub plan_s: f64,
}

/// The avoider, its horizon planner and the buffers of the plan it makes.
pub struct Avoidance {
    avoider: Avoider,
    planner: HorizonPlanner,
    global: Plan,
    plan: Plan,
    reference: Reference,
    horizon: HorizonSpec,
    v_min: f64,
    coast_decel: f64,
    held: Option<(f64, racecars_avoid::Blockage)>,
    last_active: Option<f64>,
    stats: AvoidStats,
}

/// How long a blockage is still obeyed after the avoider last saw it, s: a blockage that
/// flickers (a moving car and a parked one that only just leave room) must not let the car
/// accelerate between two sightings into a place where it can no longer stop.
pub const BLOCKAGE_HOLD_S: f64 = 0.5;

/// How long after the last step with a threat on the grid the car still replans from its own
/// state (towards the global line) before it follows the global plan again, s.
pub const RECOVERY_S: f64 = 1.0;

impl Avoidance {
    /// Avoidance with `avoider` and `planner` (the horizon planner, made for the same track)
    /// towards the closed lap `global`; `car` gives the coasting deceleration; plan speeds
    /// below `v_min` count as `v_min` when the plan is timed.
    pub fn new(
        avoider: Avoider,
        planner: HorizonPlanner,
        horizon: HorizonSpec,
        global: Plan,
        car: &CarParams,
        v_min: f64,
    ) -> Self {
        // Coasting at D = 0 from 0.5 m/s: rolling resistance and drag only (no brakes).
        let d0 = car.limits.duty_cycle.clamp(0.0);
        let coast = (-car.longitudinal_force(0.5, d0) / car.chassis.mass_kg).max(0.05);
        let reference = Reference::new(&global, v_min).unwrap_or_default();
        let plan = Plan {
            points: Vec::with_capacity(horizon.samples),
            ..Plan::default()
        };
        Avoidance {
            avoider,
            planner,
            global,
            plan,
            reference,
            horizon,
            v_min,
            coast_decel: coast,
            held: None,
            last_active: None,
            stats: AvoidStats::default(),
        }
    }

    /// The counters so far.
    pub fn stats(&self) -> &AvoidStats {
        &self.stats
    }

    /// The avoider (its grid and last outcome).
    pub fn avoider(&self) -> &Avoider {
        &self.avoider
    }

    /// The last horizon plan made in narrowed borders (with its capped speeds).
    pub fn last_plan(&self) -> &Plan {
        &self.plan
    }

    /// The spacing of the avoider's horizon samples (of its narrowings' indices), m.
    pub fn spacing_m(&self) -> f64 {
        self.horizon.spacing_m
    }

    /// The coasting deceleration the stop uses, m/s^2.
    pub fn coast_decel(&self) -> f64 {
        self.coast_decel
    }

    /// Forget the previous path (after a stop by the watchdog or a jump).
    pub fn reset(&mut self) {
        self.avoider.reset();
        self.planner.reset();
        self.held = None;
        self.last_active = None;
    }

    /// One step: `Some(reference)` to follow instead of the global plan, and what happened.
    pub(crate) fn step(
        &mut self,
        t: f64,
        track: &Track,
        car: &HorizonStart,
        s: f64,
        offset: f64,
        obstacles: &[ObstacleState],
    ) -> (Option<&Reference>, AvoidStep) {
        let ego = EgoState {
            x: car.x,
            y: car.y,
            yaw: car.phi,
            vx: car.vx,
            s,
            offset,
        };
        let out: &AvoidOutcome =
            self.avoider
                .step(track, &ego, &self.global, obstacles, &self.horizon);
        let mut step = AvoidStep {
            active: out.active,
            blocked: out.blocked.is_some(),
            avoid_s: out.seconds,
            ..AvoidStep::default()
        };
        // A blockage seen now, or one seen within BLOCKAGE_HOLD_S, its stop point moved on at
        // its own speed (and kept where it is seen again nearer).
        let blocked = match (out.blocked, self.held) {
            (Some(b), _) => {
                self.held = Some((t, b));
                Some(b)
            }
            (None, Some((t0, b))) if t - t0 <= BLOCKAGE_HOLD_S && t >= t0 => {
                let stop_s = b.stop_s + b.speed_mps * (t - t0);
                Some(racecars_avoid::Blockage {
                    stop_s,
                    distance_m: stop_s - s,
                    ..b
                })
            }
            _ => {
                self.held = None;
                None
            }
        };
        step.blocked = blocked.is_some();
        if step.blocked {
            self.stats.blocked_steps += 1;
        }
        if let Some(b) = blocked {
            // Coasting from v to the blockage's own speed takes (v^2 - v_b^2) / (2 a).
            let v = car.vx.max(0.0);
            let need = (v * v - b.speed_mps * b.speed_mps).max(0.0) / (2.0 * self.coast_decel);
            if b.distance_m <= need + 0.03 {
                step.stop = true;
            }
        }
        // Replan from the car's state while a threat is about or the car is still finding
        // its way back after a pass: the global line may be far to the side of the car then,
        // and jumping onto it would swerve the car towards it at speed.
        if out.active {
            self.last_active = Some(t);
        }
        let recovering = self
            .last_active
            .is_some_and(|t0| t >= t0 && t - t0 <= RECOVERY_S);
        if !(out.active || out.threats > 0 || recovering) {
            if step.stop {
                self.stats.stop_steps += 1;
            }
            return (None, step);
        }
        if out.active {
            self.stats.avoidance_steps += 1;
        }
        let narrowings: &[racecars_planner::Narrowing] =
            if out.active { &out.narrowings } else { &[] };
        let planned = match self.planner.plan(track, &self.global, car, narrowings) {
            Ok(plan) => {
                step.plan_s = plan.report.total_seconds;
                self.plan.points.clear();
                self.plan.points.extend_from_slice(&plan.points);
                self.plan.closed = false;
                self.plan.length = plan.length;
                self.plan.track_length = plan.track_length;
                self.plan.lambda = plan.lambda;
                if let Some(b) = blocked {
                    // Coast to the stop point (80 % of the coasting deceleration, which the
                    // tracker can follow), or follow the blockage at its speed. Never slower
                    // than the car itself coasts from its speed now: with no brakes it cannot
                    // be, and a reference that stops short of the car pulls its steering
                    // towards a point it passes.
                    let a = 0.8 * self.coast_decel;
                    let v0 = car.vx.max(0.0);
                    for p in &mut self.plan.points {
                        let d = (b.stop_s - p.s).max(0.0);
                        let cap = (b.speed_mps * b.speed_mps + 2.0 * a * d).sqrt();
                        let coast =
                            (v0 * v0 - 2.0 * self.coast_decel * (p.s - s).max(0.0)).max(0.0);
                        p.vx = p.vx.min(cap.max(coast.sqrt()));
                    }
                }
                // Timed with the capped speeds down to 1 cm/s (not the plan's v_min): a reference
                // that creeps on at v_min past the stop point would lead the car into the
                // blockage it is stopping for.
                let v_min = if blocked.is_some() { 0.01 } else { self.v_min };
                self.reference.update(&self.plan, v_min).is_ok()
            }
            Err(_) => false,
        };
        if !planned && step.active {
            // No plan around the obstacles: D = 0 rather than the global line through them.
            self.stats.plan_failures += 1;
            step.stop = true;
        }
        // A failed plan with no threat on the grid (recovering after a pass) falls back to
        // the global plan, as without obstacles.
        if step.stop {
            self.stats.stop_steps += 1;
        }
        (planned.then_some(&self.reference), step)
    }
}

/// The obstacles of an estimate (or of the simulator's truth) as the avoider takes them,
/// written into `out` (cleared first; at most [`racecars_avoid::MAX_OBSTACLES`], so a buffer
/// of that capacity never reallocates).
pub fn obstacles_into(list: &racecars_protocol::ObstacleList, out: &mut Vec<ObstacleState>) {
    out.clear();
    for o in list.iter().take(racecars_avoid::MAX_OBSTACLES) {
        out.push(ObstacleState {
            id: o.id,
            x: o.pose.x,
            y: o.pose.y,
            yaw: o.pose.yaw,
            vx: o.vx,
            vy: o.vy,
            length: o.length,
            width: o.width,
        });
    }
}
