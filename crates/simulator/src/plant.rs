//! The simulated car: the dynamic bicycle model behind its actuators.
//!
//! What the real car has between a command and the road, in the order it acts:
//! 1. the link's dead time (`input_delay_s`): a command takes effect that long after arrival;
//! 2. the receiver's failsafe: without a command for `failsafe_timeout_s` the motor is cut
//!    (D = 0) and the steering is held, as an RC receiver does when it loses its transmitter;
//! 3. actuator limits: steering and duty cycle are clamped into the car's bounds, and the steering
//!    servo turns at most `limits.steering_rate_radps`; the motor controller follows the duty cycle
//!    at once (its time constant is far below the 1 ms plant step);
//! 4. the battery factor, which scales the motor's voltage term C_m1;
//! 5. the dynamic model (thesis eq 2.35-2.45, read as docs/ERRATA.md says), integrated with RK4 at
//!    the plant rate (>= 1 kHz).

use crate::config::PlantConfig;
use crate::delay::DelayLine;
use nalgebra::SVector;
use racecars_model::{CarParams, DynamicModel, rk4_step};

/// The true state of the simulated car (the workspace's one car state type).
pub use racecars_model::CarState;

/// The pose and velocities of a state as the model's integration vector.
fn to_vector(c: CarState) -> SVector<f64, 6> {
    SVector::<f64, 6>::from([c.x, c.y, c.yaw, c.vx, c.vy, c.yaw_rate])
}

/// What happened to a command handed to the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandOutcome {
    /// Queued; takes effect after the input delay.
    Accepted,
    /// Had a non-finite value: ignored (the previous command stays).
    RejectedNonFinite,
}

/// The car with its actuators.
#[derive(Debug, Clone)]
pub struct Plant {
    model: DynamicModel,
    params: CarParams,
    dt: f64,
    t: f64,
    state: CarState,
    target_steering: f64,
    target_duty: f64,
    pending: DelayLine<(f64, f64)>,
    input_delay: f64,
    failsafe_timeout: f64,
    last_command_at: Option<f64>,
    failsafe_engaged: bool,
    failsafe_events: u64,
}

/// Commands that can wait in the delay line at once: a 1 s delay at 1 kHz of commands.
const DELAY_CAPACITY: usize = 1024;

impl Plant {
    /// A car at `start` (its steering and duty cycle are taken as the actuators' state) with the
    /// parameters `params` and plant settings `cfg`. The time starts at 0.
    pub fn new(params: &CarParams, cfg: &PlantConfig, start: CarState) -> Self {
        let mut params = params.clone();
        params.drivetrain.cm1 *= cfg.battery;
        let model = DynamicModel::new(&params);
        let steering = params.limits.steering_rad.clamp(start.steering);
        let duty = params.limits.duty_cycle.clamp(start.duty_cycle);
        Plant {
            model,
            dt: 1.0 / cfg.rate_hz,
            t: 0.0,
            state: CarState {
                steering,
                duty_cycle: duty,
                ..start
            },
            target_steering: steering,
            target_duty: duty,
            pending: DelayLine::with_capacity(DELAY_CAPACITY, (0.0, 0.0)),
            input_delay: cfg.input_delay_s,
            failsafe_timeout: cfg.failsafe_timeout_s,
            last_command_at: None,
            failsafe_engaged: false,
            failsafe_events: 0,
            params,
        }
    }

    /// The parameters in use (with the battery factor applied to C_m1).
    pub fn params(&self) -> &CarParams {
        &self.params
    }

    /// Simulation time, s.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// The integration step, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The true state now.
    pub fn state(&self) -> CarState {
        self.state
    }

    /// Whether the failsafe holds the motor off now.
    pub fn failsafe_engaged(&self) -> bool {
        self.failsafe_engaged
    }

    /// How often the failsafe has cut the motor.
    pub fn failsafe_events(&self) -> u64 {
        self.failsafe_events
    }

    /// A command arrives now: clamped into the car's bounds, effective after the input delay.
    pub fn command(&mut self, steering: f64, duty_cycle: f64) -> CommandOutcome {
        if !steering.is_finite() || !duty_cycle.is_finite() {
            return CommandOutcome::RejectedNonFinite;
        }
        let lim = &self.params.limits;
        let cmd = (
            lim.steering_rad.clamp(steering),
            lim.duty_cycle.clamp(duty_cycle),
        );
        // A full line drops its oldest entry: a later command supersedes it anyway.
        let _ = self.pending.push(self.t + self.input_delay, cmd);
        self.last_command_at = Some(self.t);
        CommandOutcome::Accepted
    }

    /// Integrate one plant step.
    pub fn step(&mut self) {
        while let Some((_, (steer, duty))) = self.pending.pop_due(self.t + 1e-12) {
            self.target_steering = steer;
            self.target_duty = duty;
        }
        let silent = match self.last_command_at {
            Some(at) => self.t - at > self.failsafe_timeout,
            None => true,
        };
        if silent && !self.failsafe_engaged && self.last_command_at.is_some() {
            self.failsafe_events += 1;
        }
        self.failsafe_engaged = silent;
        // Servo: rate-limited towards the target.
        let max_turn = self.params.limits.steering_rate_radps * self.dt;
        let d = (self.target_steering - self.state.steering).clamp(-max_turn, max_turn);
        let steering = self.state.steering + d;
        let duty = if silent { 0.0 } else { self.target_duty };
        let u = SVector::<f64, 2>::new(steering, duty);
        let x = rk4_step(&self.model, &to_vector(self.state), &u, self.dt);
        self.t += self.dt;
        self.state = CarState {
            x: x[0],
            y: x[1],
            yaw: x[2],
            vx: x[3],
            vy: x[4],
            yaw_rate: x[5],
            steering,
            duty_cycle: duty,
        };
    }
}
