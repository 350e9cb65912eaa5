//! NMPC tracker of the RaceCars thesis (sections 3.1 and 3.3, eq 3.31-3.47): real-time
//! iteration on the lateral-slip model, the no-slip baseline, and the structure-exploiting
//! QP solver they share. No I/O except [`Preset::from_file`].
//!
//! # Use
//!
//! ```no_run
//! use racecars_model::CarParams;
//! use racecars_nmpc::{Measurement, Preset, Reference, SlipNmpc, StageReference};
//!
//! let car = CarParams::orca();
//! let preset = Preset::from_file("configs/controllers/constant_low.toml").unwrap();
//! let mut nmpc = SlipNmpc::new(&car, &preset).unwrap();
//! let mut reference = Reference::new(nmpc.horizon());
//! // Every sample: fill the reference (stage k for t_0 + k Ts) ...
//! for (k, st) in reference.stages_mut().iter_mut().enumerate() {
//!     *st = StageReference { x: 0.005 * k as f64, y: 0.0, phi: 0.0, v: 0.5, kappa: 0.0 };
//! }
//! // ... prepare before the state arrives, then feed it back.
//! nmpc.prepare(&reference).unwrap();
//! let report = nmpc.feedback(&Measurement { vx: 0.5, ..Default::default() });
//! let (steering, duty) = (report.command.steering, report.command.duty_cycle);
//! # let _ = (steering, duty);
//! ```
//!
//! # Parts
//!
//! - [`qp`]: the box-constrained LQ problem of one iteration and [`qp::RiccatiIpm`], a
//!   primal-dual interior-point method whose Newton steps are Riccati recursions (classical,
//!   or square-root by Householder reflections when the barrier terms grow large).
//! - [`Nmpc`] ([`SlipNmpc`], [`KinematicNmpc`]): the real-time iteration, fallback and
//!   timings; [`TrackingModel`] maps references and measurements onto a model's states.
//! - [`Reference`]: the per-stage reference buffer; [`reference::fill_along_path`] builds
//!   one from a path and a speed.
//! - [`Preset`]: the presets of `configs/controllers/*.toml`.
//!
//! # Choices (where the thesis leaves them open)
//!
//! - The baseline appends delta and D to the no-slip model's `[X, Y, phi, v]` as the slip
//!   model does, with the rates as inputs: both controllers then have the same bounds, rate
//!   limits and cost, and differ only in the model.
//! - References for delta and D: the thesis uses zero (section 3.3), which with its weights on
//!   delta pulls the car off the path in a steady turn; presets choose
//!   (`actuator_reference = "zero"` or `"feedforward"`, the no-slip steering for the curvature
//!   and the duty cycle that holds the speed).
//! - The command is the plan's actuator state at the end of the first sample,
//!   `delta_0 + Ts u_0`: the servo and motor controller take set points, not rates.
#![warn(missing_docs)]

pub mod config;
mod controller;
pub mod model;
pub mod qp;
pub mod reference;

pub use config::{ActuatorReference, ConfigError, Preset, RateBounds, SpeedProfile};
pub use controller::{
    Command, KinematicNmpc, Nmpc, ReferenceError, SlipNmpc, StepReport, StepStatus, Timings,
};
pub use model::{KinematicTracking, Measurement, SlipModel, TrackingModel};
pub use reference::{PathPoint, Reference, StageReference};
