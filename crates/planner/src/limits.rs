//! The point-mass limits of eq 3.21-3.23, derived from the car's parameter set.
//!
//! - Lateral: `a_y,max = a_y_scale * CarParams::lateral_acceleration_limit()` (the axle that
//!   reaches its Pacejka peak force first in a steady turn: 8.8 m/s^2 for ORCA, 24 m/s^2 for the
//!   thesis's Table 2.3, which docs/ERRATA.md explains is about 3 g), or `a_y_max_mps2` from the
//!   planner file when given.
//! - Speed: `V_limit` from the planner file, else the car's top speed at full duty,
//!   `CarParams::max_speed(D_max)` (4.20 m/s ORCA, 3.00 m/s thesis).
//! - Acceleration at speed v: the longitudinal force at full duty over the mass,
//!   `a(v) = (accel_scale F_motor(v, D_max) - R(v)) / m`, where
//!   `F_motor(v, D) = longitudinal_force(v, D) - longitudinal_force(v, 0)` is the motor's
//!   share (C_m1 D - C_m2 D v, eq 2.43) and `R(v) = -longitudinal_force(v, 0)` the drag and
//!   rolling resistance (C_r0 + C_r2 v^2).
//! - Deceleration: the thesis's car has no brake (D >= 0): it slows down by drag and rolling
//!   resistance only, `d(v) = decel_scale (R(v) + F_brake(v)) / m` with
//!   `F_brake(v) = -F_motor(v, D_min)`. For the thesis set D_min = 0, so `F_brake = 0`. The ORCA
//!   set allows D down to -0.1: that is used as what it is, the motor driven backwards
//!   (0.1 C_m1 - 0.1 C_m2 v, about 0.02 N at 1 m/s, 40 % more deceleration than drag alone);
//!   a file that wants drag only sets `duty_cycle = [0, ...]`.
//! - Friction ellipse (minimum-time profile only): the motor's force goes through the tyres
//!   and shares their grip with the lateral force, drag and rolling resistance do not:
//!   the motor (and motor-braking) force is scaled by `sqrt(1 - (a_y / a_y,max)^2)`.

use racecars_model::CarParams;

use crate::config::SpeedConfig;
use crate::error::PlanError;

/// The car's limits as the planner uses them.
#[derive(Debug, Clone)]
pub struct VehicleLimits {
    /// a_y,max, m/s^2 (eq 3.22, 3.24, 3.30).
    pub a_y_max: f64,
    /// V_limit, m/s (eq 3.23, 3.30).
    pub v_limit: f64,
    /// Scale of the motor force in the acceleration limit.
    pub accel_scale: f64,
    /// Scale of the deceleration limit.
    pub decel_scale: f64,
    /// Largest and smallest duty cycle used.
    pub duty_max: f64,
    /// Smallest duty cycle used (negative: motor braking).
    pub duty_min: f64,
    /// Car width, metres (for the corridor margin).
    pub car_width: f64,
    car: CarParams,
}

impl VehicleLimits {
    /// Limits of `car` with the planner file's speed settings.
    pub fn new(car: &CarParams, speed: &SpeedConfig) -> Result<Self, PlanError> {
        let a_y_max = match speed.a_y_max_mps2 {
            Some(a) => a,
            None => speed.a_y_scale * car.lateral_acceleration_limit(),
        };
        let duty_max = car.limits.duty_cycle.hi;
        let v_limit = speed.v_limit_mps.unwrap_or_else(|| car.max_speed(duty_max));
        let limits = VehicleLimits {
            a_y_max,
            v_limit,
            accel_scale: speed.accel_scale,
            decel_scale: speed.decel_scale,
            duty_max,
            duty_min: car.limits.duty_cycle.lo.min(0.0),
            car_width: car.body.width_m,
            car: car.clone(),
        };
        for (what, v) in [
            ("a_y,max", limits.a_y_max),
            ("V_limit", limits.v_limit),
            ("car mass", car.chassis.mass_kg),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(PlanError::invalid(what, format!("must be > 0, got {v}")));
            }
        }
        Ok(limits)
    }

    /// The car parameters.
    pub fn car(&self) -> &CarParams {
        &self.car
    }

    fn mass(&self) -> f64 {
        self.car.chassis.mass_kg
    }

    /// Drag and rolling resistance R(v) >= 0, N.
    pub fn resistance(&self, v: f64) -> f64 {
        -self.car.longitudinal_force(v, 0.0)
    }

    /// The motor's force at full duty, N (may be negative above C_m1 / C_m2).
    pub fn motor_force(&self, v: f64) -> f64 {
        self.car.longitudinal_force(v, self.duty_max) - self.car.longitudinal_force(v, 0.0)
    }

    /// The motor's braking force at the lowest duty (0 when D_min = 0), N, >= 0.
    pub fn motor_brake_force(&self, v: f64) -> f64 {
        (self.car.longitudinal_force(v, 0.0) - self.car.longitudinal_force(v, self.duty_min))
            .max(0.0)
    }

    /// Longitudinal acceleration available at speed v with the tyres' grip share `grip` in
    /// [0, 1] left for the motor (1 on a straight), m/s^2.
    pub fn acceleration(&self, v: f64, grip: f64) -> f64 {
        (self.accel_scale * self.motor_force(v) * grip - self.resistance(v)) / self.mass()
    }

    /// Deceleration available at speed v (positive), with grip share `grip` for motor
    /// braking, m/s^2.
    pub fn deceleration(&self, v: f64, grip: f64) -> f64 {
        (self.decel_scale * (self.resistance(v) + self.motor_brake_force(v) * grip) / self.mass())
            .max(0.0)
    }

    /// V_max,i of eq 3.30 as corrected in docs/ERRATA.md: `min(sqrt(a_y,max / |kappa|), V_limit)`.
    pub fn v_max(&self, kappa: f64) -> f64 {
        let k = kappa.abs();
        if k * self.v_limit * self.v_limit <= self.a_y_max {
            self.v_limit
        } else {
            (self.a_y_max / k).sqrt()
        }
    }

    /// The share of grip left for the motor at lateral acceleration a_y (friction ellipse).
    pub fn grip_share(&self, a_y: f64) -> f64 {
        let r = a_y.abs() / self.a_y_max;
        (1.0 - r * r).max(0.0).sqrt()
    }
}
