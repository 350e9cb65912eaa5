//! The messages carried between the processes.
//!
//! Times are [`Timestamp`]s: nanoseconds on the sender's clock. The services use
//! `CLOCK_REALTIME` (nanoseconds since the UNIX epoch) so that two machines kept in step by
//! NTP or PTP can compare them; a lock-step simulation uses its own simulated clock, which
//! starts at zero.
//!
//! Angles are in radians, lengths in metres, speeds in metres per second, all in the track
//! (world) frame unless the field says body frame: x forward, y to the left, yaw counted
//! counter-clockwise from the world x axis.

use bincode::{Decode, Encode};
use serde::{Deserialize, Serialize};

/// Nanoseconds on the sender's clock (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Encode, Decode, Serialize, Deserialize)]
pub struct Timestamp(pub u64);

impl Timestamp {
    /// The time in seconds, as a float.
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-9
    }
    /// A timestamp from seconds; negative and non-finite values give zero.
    pub fn from_secs_f64(s: f64) -> Self {
        if s.is_finite() && s > 0.0 {
            Timestamp((s * 1e9).round() as u64)
        } else {
            Timestamp(0)
        }
    }
    /// `self - earlier` in seconds (negative when `earlier` is later).
    pub fn seconds_since(self, earlier: Timestamp) -> f64 {
        (self.0 as i128 - earlier.0 as i128) as f64 * 1e-9
    }
}

/// A planar pose in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Encode, Decode, Serialize, Deserialize)]
pub struct Pose {
    /// X position, m.
    pub x: f64,
    /// Y position, m.
    pub y: f64,
    /// Yaw, rad, counter-clockwise from the world x axis.
    pub yaw: f64,
}

/// How sure the VPU is of the car it reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Encode, Decode, Serialize, Deserialize)]
pub enum TrackingStatus {
    /// Seen in this frame.
    Tracking,
    /// Not seen for this many consecutive frames: the state is the filter's prediction.
    Coasting(u32),
    /// Not seen for too long: the state means nothing and the car must be stopped.
    Lost,
}

/// Another car (an obstacle) seen by the VPU.
#[derive(Debug, Clone, Copy, PartialEq, Encode, Decode, Serialize, Deserialize)]
pub struct Obstacle {
    /// Identifier, stable while the obstacle is tracked.
    pub id: u32,
    /// Pose of the obstacle's centre.
    pub pose: Pose,
    /// World-frame velocity along x, m/s.
    pub vx: f64,
    /// World-frame velocity along y, m/s.
    pub vy: f64,
    /// Body length, m.
    pub length: f64,
    /// Body width, m.
    pub width: f64,
}

/// Largest number of obstacles one [`StateEstimate`] may carry.
pub const MAX_OBSTACLES: usize = 16;

/// VPU -> VCU: the filtered state of the controlled car and what else is on the track.
#[derive(Debug, Clone, PartialEq, Encode, Decode, Serialize, Deserialize)]
pub struct StateEstimate {
    /// Camera frame counter.
    pub frame_seq: u64,
    /// When the frame was exposed.
    pub capture_time: Timestamp,
    /// When this estimate left the VPU.
    pub send_time: Timestamp,
    /// Pose of the car's centre of gravity.
    pub pose: Pose,
    /// Body-frame longitudinal velocity, m/s.
    pub vx: f64,
    /// Body-frame lateral velocity (to the left), m/s.
    pub vy: f64,
    /// Yaw rate, rad/s, counter-clockwise positive.
    pub yaw_rate: f64,
    /// Variances of [x, y, yaw, vx, vy, yaw_rate] in the units above, squared.
    pub variances: [f64; 6],
    /// Whether the car was seen.
    pub status: TrackingStatus,
    /// The other cars, at most [`MAX_OBSTACLES`].
    pub obstacles: Vec<Obstacle>,
}

/// VCU -> car link: what the car must do now.
#[derive(Debug, Clone, Copy, PartialEq, Encode, Decode, Serialize, Deserialize)]
pub struct Command {
    /// Command counter of the VCU.
    pub seq: u64,
    /// Steering angle, rad, positive to the left.
    pub steering: f64,
    /// Motor duty cycle, dimensionless (the car's bounds, e.g. [0, 1]).
    pub duty_cycle: f64,
    /// `frame_seq` of the estimate this command answers (0 when none, e.g. a stop).
    pub estimate_seq: u64,
    /// When the VCU issued it.
    pub issue_time: Timestamp,
}

/// The pose of one simulated car, as the synthetic camera needs it.
#[derive(Debug, Clone, Copy, PartialEq, Encode, Decode, Serialize, Deserialize)]
pub struct CarTruth {
    /// 0 is the controlled car; obstacles count from 1.
    pub id: u32,
    /// Pose of the car's centre.
    pub pose: Pose,
    /// World-frame velocity along x, m/s.
    pub vx: f64,
    /// World-frame velocity along y, m/s.
    pub vy: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate: f64,
    /// Body length, m.
    pub length: f64,
    /// Body width, m.
    pub width: f64,
}

/// Simulator -> synthetic camera: the true poses of all cars.
#[derive(Debug, Clone, PartialEq, Encode, Decode, Serialize, Deserialize)]
pub struct Truth {
    /// Simulation time of the snapshot.
    pub sim_time: Timestamp,
    /// Every car, the controlled one first; at most [`MAX_OBSTACLES`] + 1.
    pub cars: Vec<CarTruth>,
}

/// Any message the datagram format carries.
#[derive(Debug, Clone, PartialEq, Encode, Decode, Serialize, Deserialize)]
pub enum Message {
    /// See [`StateEstimate`].
    StateEstimate(StateEstimate),
    /// See [`Command`].
    Command(Command),
    /// See [`Truth`].
    Truth(Truth),
}
