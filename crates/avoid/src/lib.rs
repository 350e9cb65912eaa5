//! Obstacle avoidance of the RaceCars thesis, Chapter 5 (eq 5.1-5.20, with eq 5.9 and 5.17 read
//! as docs/ERRATA.md says): the threat check, the grid across the track ahead and its
//! population with the obstacles' boxes, the new optimal path by dynamic programming over node
//! pairs, and the new borders, which the receding-horizon planner
//! ([`racecars_planner::HorizonPlanner`]) takes as narrowed alpha intervals
//! ([`racecars_planner::Narrowing`]); it replans from the car's state and the NMPC tracks the
//! result.
//!
//! - [`config`]: the `[avoidance]` settings and their file.
//! - [`dp`]: the dynamic programme (exact for its cost, O(N n W^2)).
//! - [`geometry`]: obstacle boxes and their crossings with a grid line.
//! - [`Avoider`]: one step, allocation-free after construction.
//!
//! Pure computation: no I/O except [`AvoidConfig::from_file`].
#![warn(missing_docs)]

pub mod avoider;
pub mod config;
pub mod dp;
pub mod geometry;

pub use avoider::{
    AvoidOutcome, Avoider, Blockage, EgoState, GridLine, HorizonSpec, MAX_OBSTACLES, ObstacleState,
};
pub use config::{AvoidConfig, ConfigError, Prediction};
pub use dp::{Dp, DpOutcome, DpProblem};
pub use geometry::Rect;
