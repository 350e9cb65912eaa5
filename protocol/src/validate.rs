//! What makes a message valid: every float finite, variances not negative, car and obstacle
//! sizes positive. The encoder refuses invalid messages and the decoder reports them as
//! [`crate::DecodeError::Malformed`], so every decoded message passes these checks.

use crate::{CarTruth, Challenge, Command, Message, Obstacle, Pose, StateEstimate, Truth};

/// Why a message is invalid: the field that is wrong and how.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct ValidationError(pub &'static str);

fn finite(v: f64, err: &'static str) -> Result<(), ValidationError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ValidationError(err))
    }
}

fn unit(v: f64, err: &'static str) -> Result<(), ValidationError> {
    // False for NaN.
    if (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(ValidationError(err))
    }
}

fn positive(v: f64, err: &'static str) -> Result<(), ValidationError> {
    // `> 0` is false for NaN; the finite check drops +inf.
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ValidationError(err))
    }
}

impl Pose {
    fn check(&self, err: &'static str) -> Result<(), ValidationError> {
        finite(self.x, err)?;
        finite(self.y, err)?;
        finite(self.yaw, err)
    }
}

impl Obstacle {
    /// Pose and velocity finite, length and width finite and positive, confidence in [0, 1].
    pub fn validate(&self) -> Result<(), ValidationError> {
        self.pose.check("obstacle pose is not finite")?;
        finite(self.vx, "obstacle vx is not finite")?;
        finite(self.vy, "obstacle vy is not finite")?;
        positive(self.length, "obstacle length is not finite and positive")?;
        positive(self.width, "obstacle width is not finite and positive")?;
        unit(self.confidence, "obstacle confidence is not in [0, 1]")
    }
}

impl StateEstimate {
    /// Pose, velocities and yaw rate finite, variances finite and not negative, confidence in
    /// [0, 1], every obstacle valid.
    pub fn validate(&self) -> Result<(), ValidationError> {
        self.pose.check("state estimate pose is not finite")?;
        finite(self.vx, "state estimate vx is not finite")?;
        finite(self.vy, "state estimate vy is not finite")?;
        finite(self.yaw_rate, "state estimate yaw_rate is not finite")?;
        for &v in &self.variances {
            // -0.0 >= 0.0 holds, which is what a variance of zero computed as -0.0 needs.
            if !(v.is_finite() && v >= 0.0) {
                return Err(ValidationError(
                    "state estimate variance is negative or not finite",
                ));
            }
        }
        unit(
            self.confidence,
            "state estimate confidence is not in [0, 1]",
        )?;
        self.obstacles.iter().try_for_each(Obstacle::validate)
    }
}

impl Command {
    /// Steering and duty cycle finite. Their bounds are the car's, not the protocol's: the
    /// car link clamps them.
    pub fn validate(&self) -> Result<(), ValidationError> {
        finite(self.steering, "command steering is not finite")?;
        finite(self.duty_cycle, "command duty_cycle is not finite")
    }
}

impl CarTruth {
    /// Pose, velocities and yaw rate finite, length and width finite and positive.
    pub fn validate(&self) -> Result<(), ValidationError> {
        self.pose.check("car pose is not finite")?;
        finite(self.vx, "car vx is not finite")?;
        finite(self.vy, "car vy is not finite")?;
        finite(self.yaw_rate, "car yaw_rate is not finite")?;
        positive(self.length, "car length is not finite and positive")?;
        positive(self.width, "car width is not finite and positive")
    }
}

impl Truth {
    /// Every car valid.
    pub fn validate(&self) -> Result<(), ValidationError> {
        self.cars.iter().try_for_each(CarTruth::validate)
    }
}

impl Challenge {
    /// A session of 0 means "none", so a challenge cannot name it.
    pub fn validate(&self) -> Result<(), ValidationError> {
        if self.session == 0 {
            return Err(ValidationError("challenge session is 0"));
        }
        Ok(())
    }
}

impl Message {
    /// The checks of the inner message.
    pub fn validate(&self) -> Result<(), ValidationError> {
        match self {
            Message::StateEstimate(m) => m.validate(),
            Message::Command(m) => m.validate(),
            Message::Truth(m) => m.validate(),
            Message::Challenge(m) => m.validate(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CarList, ObstacleList, Timestamp, TrackingStatus};

    fn obstacle() -> Obstacle {
        Obstacle {
            id: 1,
            pose: Pose {
                x: 1.0,
                y: 2.0,
                yaw: 0.5,
            },
            vx: 0.3,
            vy: -0.1,
            length: 0.1,
            width: 0.05,
            confidence: 1.0,
        }
    }

    fn estimate() -> StateEstimate {
        StateEstimate {
            frame_seq: 3,
            capture_time: Timestamp(10),
            send_time: Timestamp(12),
            pose: Pose::default(),
            vx: 1.0,
            vy: 0.0,
            yaw_rate: 0.2,
            variances: [0.0, -0.0, 1e-6, 1.0, 2.0, 3.0],
            status: TrackingStatus::Tracking,
            obstacles: ObstacleList::try_from_slice(&[obstacle(); 2]).unwrap(),
            confidence: 1.0,
            car_id: 0,
        }
    }

    fn car() -> CarTruth {
        CarTruth {
            id: 0,
            pose: Pose::default(),
            vx: 0.0,
            vy: 0.0,
            yaw_rate: 0.0,
            length: 0.1,
            width: 0.05,
        }
    }

    #[test]
    fn valid_messages_pass() {
        assert_eq!(estimate().validate(), Ok(()));
        assert_eq!(obstacle().validate(), Ok(()));
        assert_eq!(car().validate(), Ok(()));
        let truth = Truth {
            sim_time: Timestamp(0),
            cars: CarList::try_from_slice(&[car(); 3]).unwrap(),
        };
        assert_eq!(Message::Truth(truth).validate(), Ok(()));
    }

    #[test]
    fn each_rule_rejects() {
        let bad_floats = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY];
        for bad in bad_floats {
            let mut e = estimate();
            e.pose.yaw = bad;
            assert!(e.validate().is_err());
            let mut e = estimate();
            e.yaw_rate = bad;
            assert!(e.validate().is_err());
            let mut e = estimate();
            e.variances[5] = bad;
            assert!(e.validate().is_err());
            let mut e = estimate();
            e.obstacles[1].vy = bad;
            assert!(e.validate().is_err());
            let c = Command {
                seq: 0,
                steering: bad,
                duty_cycle: 0.0,
                estimate_seq: 0,
                issue_time: Timestamp(0),
            };
            assert!(c.validate().is_err());
            let c = Command {
                steering: 0.0,
                duty_cycle: bad,
                ..c
            };
            assert!(c.validate().is_err());
            let mut t = car();
            t.yaw_rate = bad;
            assert!(t.validate().is_err());
        }
        let mut e = estimate();
        e.variances[0] = -1e-300;
        assert_eq!(
            e.validate(),
            Err(ValidationError(
                "state estimate variance is negative or not finite"
            ))
        );
        for size in [0.0, -0.1, f64::NAN, f64::INFINITY] {
            let mut o = obstacle();
            o.length = size;
            assert!(o.validate().is_err());
            let mut o = obstacle();
            o.width = size;
            assert!(o.validate().is_err());
            let mut t = car();
            t.length = size;
            assert!(t.validate().is_err());
            let mut t = car();
            t.width = size;
            assert!(t.validate().is_err());
        }
    }
}
