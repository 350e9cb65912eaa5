//! Reading version-3 datagrams (before the estimate's `car_id`): the version-3 layout of the
//! StateEstimate, decoded and carried over to today's message as car 0 (a version-3 VPU knew
//! one controlled car). Every other payload is the same in versions 3 and 4.

use bincode::Decode;

use crate::{ObstacleList, Pose, StateEstimate, Timestamp, TrackingStatus};

/// Version 3's estimate: today's without `car_id`.
#[derive(Decode)]
pub(crate) struct StateEstimateV3 {
    frame_seq: u64,
    capture_time: Timestamp,
    send_time: Timestamp,
    pose: Pose,
    vx: f64,
    vy: f64,
    yaw_rate: f64,
    variances: [f64; 6],
    status: TrackingStatus,
    obstacles: ObstacleList,
    confidence: f64,
}

impl From<StateEstimateV3> for StateEstimate {
    fn from(e: StateEstimateV3) -> Self {
        StateEstimate {
            frame_seq: e.frame_seq,
            capture_time: e.capture_time,
            send_time: e.send_time,
            pose: e.pose,
            vx: e.vx,
            vy: e.vy,
            yaw_rate: e.yaw_rate,
            variances: e.variances,
            status: e.status,
            obstacles: e.obstacles,
            confidence: e.confidence,
            car_id: 0,
        }
    }
}
