//! Time-optimal trajectory planner of the RaceCars thesis, section 3.2 (eq 3.14-3.30).
//!
//! The path is `r(s) = r_right(s) + alpha(s) Delta(s)`, alpha in [0, 1] between the borders
//! (alpha = 0 the right border, docs/ERRATA.md), sampled along the centre line.
//!
//! - [`geometry`]: the convex QP in alpha mixing `lambda` x squared curvature (eq 3.27/3.28,
//!   with the true curvature linearised and iterated, see the module) and `(1 - lambda)` x
//!   path length (eq 3.25), inside the borders shrunk by half the car's width plus a margin
//!   ([`Corridor`], which callers may narrow).
//! - [`GlobalPlanner`]: the closed lap (periodic), at start-up and whenever borders change;
//!   lambda fixed or chosen automatically ([`GlobalPlanner::plan_auto`]).
//! - [`HorizonPlanner`]: the receding-horizon QP from the car's actual state, joined to the
//!   global line; allocation-free after construction.
//! - [`speed`]: the velocity-profile QP of eq 3.29/3.30, the constant-speed mode and the
//!   forward/backward minimum-time profile with a friction ellipse (the "limit lap time");
//!   [`VehicleLimits`] says how a_y,max and the acceleration limits come from the car file.
//! - [`Reference`]: a plan resampled in time at the NMPC's Ts ([`TrajectoryPoint`]).
//! - [`qp`]: the QP form, Clarabel (reference and global solver) and the banded
//!   interior-point solver of the receding horizon.
//! - [`raceline_csv`]: TUM's raceline columns.
//!
//! The library does no I/O except [`PlannerConfig::from_file`].
#![warn(missing_docs)]
// Index loops mirror the equations (vertices i - 1, i, i + 1; band offsets).
#![allow(clippy::needless_range_loop)]

pub mod config;
mod error;
pub mod geometry;
mod horizon;
mod limits;
mod output;
mod plan;
pub mod qp;
mod reference;
pub mod speed;

pub use config::{
    ConfigError, DEFAULT_TOML, GeometryConfig, HorizonConfig, Lambda, MinTimeConfig, PlannerConfig,
    SpeedConfig, SpeedMode,
};
pub use error::PlanError;
pub use geometry::{Corridor, GeometryReport, GeometryWeights};
pub use horizon::{HorizonPlanner, HorizonStart, Narrowing};
pub use limits::VehicleLimits;
pub use output::{RACELINE_HEADER, raceline_csv};
pub use plan::{AutoLambda, FeedForward, GlobalPlanner, Plan, PlanPoint, PlanReport, wrap_pi};
pub use qp::SolverKind;
pub use reference::{CatchUp, Reference, TrajectoryPoint};
