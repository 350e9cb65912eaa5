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

use crate::BoundedVec;

/// Nanoseconds on the sender's clock (see the module documentation).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    PartialOrd,
    Ord,
    Hash,
    Default,
    Encode,
    Decode,
    Serialize,
    Deserialize,
)]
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
    /// Seen, but doubted (since protocol version 3): the target's confidence is low and it
    /// has not moved for a while, so it may be a still object of the car's colour and size
    /// rather than the car. The state is what was seen; the VCU does not drive on it (it
    /// stops the car as for `Lost`, and says why).
    Suspect,
}

/// Another car (an obstacle) seen by the VPU.
///
/// `Default` (all zeros) only fills unused list storage: a zero length is not a valid obstacle.
#[derive(Debug, Clone, Copy, PartialEq, Default, Encode, Decode, Serialize, Deserialize)]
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
    /// How sure the VPU is that this is the obstacle, in [0, 1] (since protocol version 3;
    /// a version-2 datagram is read with 1).
    pub confidence: f64,
}

/// Largest number of obstacles one [`StateEstimate`] may carry.
pub const MAX_OBSTACLES: usize = 16;

/// Largest number of cars one [`Truth`] may carry: the controlled car and the obstacles.
pub const MAX_CARS: usize = MAX_OBSTACLES + 1;

/// The obstacles of a [`StateEstimate`], at most [`MAX_OBSTACLES`], stored inline.
pub type ObstacleList = BoundedVec<Obstacle, MAX_OBSTACLES>;

/// The cars of a [`Truth`], at most [`MAX_CARS`], stored inline.
pub type CarList = BoundedVec<CarTruth, MAX_CARS>;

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
    pub obstacles: ObstacleList,
    /// How sure the VPU is that what it reports is the car, in [0, 1] (since protocol
    /// version 3; a version-2 datagram is read with 1): the match of the found blob's colour
    /// coverage, size and shape, its place on the track, whether rival candidates exist and
    /// whether it has moved as a driven car does. 0 when `Lost`. The vision crate's tracker
    /// documents how it is made.
    pub confidence: f64,
    /// Which car this estimate is about (since protocol version 4; a version-2 or -3
    /// datagram is read with 0): with several cars on the track one VPU sends an estimate per
    /// car per frame, each with the others in `obstacles` under their own ids, and the VCU of
    /// car K (`vcu run --car-id K`) takes only the estimates of car K. One car alone is car 0.
    pub car_id: u32,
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
///
/// `Default` (all zeros) only fills unused list storage: a zero length is not a valid car.
#[derive(Debug, Clone, Copy, PartialEq, Default, Encode, Decode, Serialize, Deserialize)]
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
    /// Every car, the controlled one first; at most [`MAX_CARS`].
    pub cars: CarList,
}

/// Receiver -> sender, on keyed links only: "put this session in your datagrams to me".
///
/// A keyed [`crate::Receiver`] accepts a data datagram only when its header's session is the
/// receiver's own, a random number drawn when the receiver starts. A datagram with another
/// session (0 before a sender was ever challenged, or the session of an earlier receiver:
/// a recording) is rejected, and the receiver answers its source with a `Challenge` naming
/// the sender and the datagram it answers. The sender's [`crate::Encoder::take_challenge`]
/// takes it only when it names that encoder and a datagram it sent later than the one the
/// challenge it took before answered, so a recorded challenge is ignored too. The protocol
/// documentation has the whole exchange and what it protects against.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Encode, Decode, Serialize, Deserialize)]
pub struct Challenge {
    /// The sender id of the datagram this answers.
    pub sender_id: u64,
    /// The sequence number of the datagram this answers.
    pub answers_seq: u64,
    /// The receiver's session: non-zero.
    pub session: u64,
}

/// Any message the datagram format carries.
///
/// In a datagram the variant is the header's kind byte and the payload is the inner struct
/// alone (see the crate documentation).
#[derive(Debug, Clone, PartialEq, Encode, Decode, Serialize, Deserialize)]
pub enum Message {
    /// See [`StateEstimate`].
    StateEstimate(StateEstimate),
    /// See [`Command`].
    Command(Command),
    /// See [`Truth`].
    Truth(Truth),
    /// See [`Challenge`].
    Challenge(Challenge),
}

/// The kind byte of a datagram: which [`Message`] variant the payload holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum MessageKind {
    /// [`Message::StateEstimate`], byte 1.
    StateEstimate = 1,
    /// [`Message::Command`], byte 2.
    Command = 2,
    /// [`Message::Truth`], byte 3.
    Truth = 3,
    /// [`Message::Challenge`], byte 4.
    Challenge = 4,
}

impl MessageKind {
    /// Every kind, in byte order.
    pub const ALL: [MessageKind; 4] = [
        MessageKind::StateEstimate,
        MessageKind::Command,
        MessageKind::Truth,
        MessageKind::Challenge,
    ];

    /// The kind for a header byte, if there is one.
    pub fn from_byte(b: u8) -> Option<Self> {
        match b {
            1 => Some(MessageKind::StateEstimate),
            2 => Some(MessageKind::Command),
            3 => Some(MessageKind::Truth),
            4 => Some(MessageKind::Challenge),
            _ => None,
        }
    }

    /// The header byte.
    pub fn as_byte(self) -> u8 {
        self as u8
    }
}

impl Message {
    /// Which kind of message this is.
    pub fn kind(&self) -> MessageKind {
        match self {
            Message::StateEstimate(_) => MessageKind::StateEstimate,
            Message::Command(_) => MessageKind::Command,
            Message::Truth(_) => MessageKind::Truth,
            Message::Challenge(_) => MessageKind::Challenge,
        }
    }
}

impl From<StateEstimate> for Message {
    fn from(m: StateEstimate) -> Self {
        Message::StateEstimate(m)
    }
}

impl From<Command> for Message {
    fn from(m: Command) -> Self {
        Message::Command(m)
    }
}

impl From<Truth> for Message {
    fn from(m: Truth) -> Self {
        Message::Truth(m)
    }
}

impl From<Challenge> for Message {
    fn from(m: Challenge) -> Self {
        Message::Challenge(m)
    }
}
