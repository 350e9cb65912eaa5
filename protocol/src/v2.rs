//! Reading version-2 datagrams (before the confidences and `Suspect`): the version-2 layouts
//! of the two payloads that changed, decoded and carried over to today's messages with a
//! confidence of 1 (a version-2 VPU reported none) as car 0. Every other payload is the same in both
//! versions.

use bincode::Decode;

use crate::{BoundedVec, MAX_OBSTACLES, Obstacle, Pose, StateEstimate, Timestamp, TrackingStatus};

/// Version 2's status: no `Suspect` (variant 3 is malformed there).
#[derive(Decode)]
enum TrackingStatusV2 {
    Tracking,
    Coasting(u32),
    Lost,
}

/// Version 2's obstacle: no confidence.
#[derive(Clone, Copy, Default, Decode)]
struct ObstacleV2 {
    id: u32,
    pose: Pose,
    vx: f64,
    vy: f64,
    length: f64,
    width: f64,
}

/// Version 2's estimate: no confidence, obstacles without one.
#[derive(Decode)]
pub(crate) struct StateEstimateV2 {
    frame_seq: u64,
    capture_time: Timestamp,
    send_time: Timestamp,
    pose: Pose,
    vx: f64,
    vy: f64,
    yaw_rate: f64,
    variances: [f64; 6],
    status: TrackingStatusV2,
    obstacles: BoundedVec<ObstacleV2, MAX_OBSTACLES>,
}

impl From<StateEstimateV2> for StateEstimate {
    fn from(e: StateEstimateV2) -> Self {
        let lost = matches!(e.status, TrackingStatusV2::Lost);
        let mut obstacles = crate::ObstacleList::new();
        for o in e.obstacles.iter() {
            // Same capacity: never full.
            let _ = obstacles.push(Obstacle {
                id: o.id,
                pose: o.pose,
                vx: o.vx,
                vy: o.vy,
                length: o.length,
                width: o.width,
                confidence: 1.0,
            });
        }
        StateEstimate {
            frame_seq: e.frame_seq,
            capture_time: e.capture_time,
            send_time: e.send_time,
            pose: e.pose,
            vx: e.vx,
            vy: e.vy,
            yaw_rate: e.yaw_rate,
            variances: e.variances,
            status: match e.status {
                TrackingStatusV2::Tracking => TrackingStatus::Tracking,
                TrackingStatusV2::Coasting(n) => TrackingStatus::Coasting(n),
                TrackingStatusV2::Lost => TrackingStatus::Lost,
            },
            obstacles,
            confidence: if lost { 0.0 } else { 1.0 },
            car_id: 0,
        }
    }
}
