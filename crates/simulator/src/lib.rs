//! The simulated plant of racecars: the car behind its actuators, the other cars, the contacts
//! with the borders and between cars, and a fake VPU. Pure computation on an injected clock:
//! the `racecars-sim` binary adds the sockets and decides how simulation time follows the wall
//! clock (real time, or lock-step as fast as the controller answers).
#![warn(missing_docs)]

pub mod config;
pub mod delay;
pub mod fake_vpu;
/// The car bodies as oriented rectangles (the box type lives in `racecars_model::body`, which
/// the VCU uses without the simulator).
pub mod geometry {
    pub use racecars_model::body::*;
}
pub mod noise;
pub mod plant;
pub mod race;
pub mod racing_line;
pub mod world;

pub use config::{ObstacleLine, RaceConfig, SceneConfig, SimConfig};
pub use plant::{CarState, CommandOutcome, Plant};
pub use race::{CarResult, RaceDirector, RaceResult};
pub use racing_line::RacingLine;
pub use world::{ObstacleCar, PairContacts, SimError, SimStats, World};
