//! The lab's tools' work, apart from the on-car runtime: what `vcu simulate`, `vcu replay`,
//! `vcu plot`, `vcu report` and `vcu identify` do, without their command lines.
//!
//! - [`lockstep`]: a [`lockstep::Scenario`] (the VCU's `Setup` beside a simulated world) and
//!   the lock-step loop that drives it through the VCU's own control step;
//! - [`replay`]: a recording's inputs through that control step again, compared bit for bit;
//! - [`charts`] and [`plots`]: PNG and SVG charts of runs, recordings and optima;
//! - [`identify`]: the identification experiments, the logs, the fits and their validation;
//! - [`experiment`]: the thesis's chapter-4 cases beside its figures;
//! - [`bench`]: benchmark scenarios that run in-process.
//!
//! Files are read and written here (the lab's tools are about files); sockets and the
//! command line are not.

#![warn(missing_docs)]

pub mod bench;
pub mod calibration;
pub mod charts;
pub mod experiment;
pub mod identify;
pub mod lockstep;
pub mod plots;
pub mod replay;
