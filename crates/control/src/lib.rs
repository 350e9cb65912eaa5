//! The VCU's control step without I/O: the watchdog that stops a car whose state is stale or
//! lost, the statistics a run is judged by, and (with the planner, the obstacle avoidance and
//! the NMPC) the controller that `vcu simulate` runs in lock-step and `vcu run` runs as a
//! service, with its finish mode: the braking to a standstill on the line when a run ends.
#![warn(missing_docs)]

pub mod avoidance;
pub mod controller;
pub mod finish;
pub mod histogram;
pub mod nmpc_tracker;
pub mod stats;
pub mod watchdog;

pub use avoidance::{AvoidStats, AvoidStep, Avoidance, obstacles_into};
pub use controller::{
    CarMeasurement, Controller, Replanner, StepOutcome, Tracker, TrackerAnswer, stage_border,
    state_from_estimate,
};
pub use finish::{Finish, FinishPhase, STOP_SPEED_MPS};
pub use histogram::{Histogram, Percentiles};
pub use nmpc_tracker::{NmpcTracker, thread_cpu_seconds};
pub use stats::{
    BrakingEnd, BrakingReport, JUMP_GAP_S, JUMP_SPEED_MPS, LapRecord, RunReport, RunStats,
};
pub use watchdog::{Health, Watchdog};
