//! The car's state: one type for the controller's input, the simulator's truth and the
//! recordings (as `[f64; 8]` in a file, [`CarState::to_array`]).

use nalgebra::Vector2;

/// The car's state: world-frame position and heading of the centre of gravity, body-frame
/// velocities (x forward, y left), yaw rate, and the actuators' state.
///
/// As the controller's input it is measured or estimated (the actuators are then the last
/// command the VCU sent); as the simulator's truth the actuators are what the servo has
/// reached and what the motor applies.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CarState {
    /// World X of the centre of gravity, m.
    pub x: f64,
    /// World Y, m.
    pub y: f64,
    /// Yaw, rad (any branch: the simulator keeps it continuous, so laps add 2 pi; the tracker
    /// unwraps it against its reference).
    pub yaw: f64,
    /// Body-frame longitudinal velocity, m/s.
    pub vx: f64,
    /// Body-frame lateral velocity, m/s.
    pub vy: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate: f64,
    /// Steering angle, rad.
    pub steering: f64,
    /// Duty cycle, dimensionless.
    pub duty_cycle: f64,
}

impl CarState {
    /// `[x, y, yaw, vx, vy, yaw_rate, steering, duty_cycle]`: a recording's `state`.
    pub fn to_array(&self) -> [f64; 8] {
        [
            self.x,
            self.y,
            self.yaw,
            self.vx,
            self.vy,
            self.yaw_rate,
            self.steering,
            self.duty_cycle,
        ]
    }

    /// The state of a recording's array (see [`CarState::to_array`]).
    pub fn from_array(s: &[f64; 8]) -> CarState {
        CarState {
            x: s[0],
            y: s[1],
            yaw: s[2],
            vx: s[3],
            vy: s[4],
            yaw_rate: s[5],
            steering: s[6],
            duty_cycle: s[7],
        }
    }

    /// World-frame velocity of the centre of gravity.
    pub fn world_velocity(&self) -> Vector2<f64> {
        let (s, c) = self.yaw.sin_cos();
        Vector2::new(self.vx * c - self.vy * s, self.vx * s + self.vy * c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_array_round_trips_in_the_recorded_order() {
        let c = CarState {
            x: 1.0,
            y: 2.0,
            yaw: 3.0,
            vx: 4.0,
            vy: 5.0,
            yaw_rate: 6.0,
            steering: 7.0,
            duty_cycle: 8.0,
        };
        assert_eq!(c.to_array(), [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]);
        assert_eq!(CarState::from_array(&c.to_array()), c);
    }

    #[test]
    fn the_world_velocity_turns_the_body_velocity_by_the_yaw() {
        let c = CarState {
            yaw: std::f64::consts::FRAC_PI_2,
            vx: 1.0,
            vy: 0.5,
            ..Default::default()
        };
        let v = c.world_velocity();
        assert!(
            (v.x + 0.5).abs() < 1e-12 && (v.y - 1.0).abs() < 1e-12,
            "{v}"
        );
    }
}
