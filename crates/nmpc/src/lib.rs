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
//!     *st = StageReference { x: 0.005 * k as f64, y: 0.0, phi: 0.0, v: 0.5, kappa: 0.0, full: None };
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
//! - [`qp`]: the LQ problem of one iteration (boxes, and general rows `C x + D u` per stage,
//!   hard or soft) and [`qp::RiccatiIpm`], a primal-dual interior-point method whose Newton
//!   steps are Riccati recursions (classical, or square-root by Householder reflections when
//!   the barrier terms grow large).
//! - [`StageBorder`]: the track's borders at each stage, soft rows of the QP shrunk by the
//!   body's footprint at its heading and an optional margin from the state's uncertainty
//!   (preset `[track]`; see [`Nmpc`]).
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
//!
//! # Measured
//!
//! `cargo run --release -p racecars-vcu -- bench nmpc` (2-vCPU AMD EPYC under KVM, shared;
//! thesis car, default track's centre line at 1.0 m/s, preset `constant_mid` with N varied,
//! 1000 closed-loop steps per row; times of `prepare` + `feedback`):
//!
//! | model | N | median | p99 (wall) | p99 (thread CPU) | QP iterations (median / max) |
//! | --- | --- | --- | --- | --- | --- |
//! | slip | 20 | 0.131 ms | 0.49 ms | 0.170 ms | 4 / 5 |
//! | slip | 40 | 0.260 ms | 0.33 ms | 0.327 ms | 4 / 5 |
//! | slip | 50 | 0.325 ms | 0.65 ms | 0.427 ms | 4 / 5 |
//! | no-slip | 40 | 0.165 ms | 0.22 ms | 0.221 ms | 4 / 5 |
//!
//! For scale: acados SQP-RTI with HPIPM took 1.0-1.3 ms median at N = 40 on this kind of
//! machine, the thesis's ACADO/qpOASES code 6.5-11.5 ms at N = 20-35. At N = 40 about 30 %
//! of a step is the preparation (40 RK4 steps with sensitivities, 1.8 us each) and 70 % the
//! QP. Tests (`cargo test -p racecars-nmpc`, about 10 s in the dev profile): three laps at
//! 0.5 m/s with N = 40 give a mean E_rr of 0.24 mm (thesis car, default track) and 0.51 mm
//! (ORCA car and track), no step off the track.
#![warn(missing_docs)]

pub mod config;
mod controller;
pub mod model;
pub mod qp;
pub mod reference;

pub use config::{ActuatorReference, ConfigError, Preset, RateBounds, SpeedProfile, TrackRows};
pub use controller::{
    Command, KinematicNmpc, NG, Nmpc, ReferenceError, SlipNmpc, StepReport, StepStatus, Timings,
};
pub use model::{KinematicTracking, Measurement, SlipModel, TrackingModel};
pub use reference::{PathPoint, Reference, StageBorder, StageReference};
