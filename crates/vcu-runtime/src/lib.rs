//! The VCU without its command line: what the car depends on.
//!
//! Walk a state estimate through it: the socket ([`serve`]) -> the 100 Hz loop
//! ([`service`]) -> the control step ([`step`]: the estimator ([`estimator`]), the
//! controller) -> the step record ([`record`], to the recorder and the [`web`] view) -> the
//! car link ([`link`]). [`setup`] loads and checks what the controller is built from;
//! [`config`] is the service's TOML; [`alarms`] warns while it runs; [`realtime`] applies the
//! opt-in scheduling flags; [`predict`] compensates the latency.
//!
//! `vcu run` calls [`serve::run`]; `vcu simulate`, `vcu race` and `vcu replay` build their
//! controllers from a [`Setup`] and drive them through the same [`step::Driver`]. Nothing here
//! links the simulator or the lab's tools.

#![warn(missing_docs)]

pub mod alarms;
pub mod config;
pub mod estimator;
pub mod link;
pub mod predict;
pub mod realtime;
pub mod record;
pub mod serve;
pub mod service;
pub mod setup;
pub mod step;
pub mod web;

pub use setup::{Setup, SetupOptions};
pub use step::{Driver, StateInput};

// The unit tests' "allocates nothing" checks count the allocations of the thread that arms
// the counter (racecars_testkit); other threads are not disturbed.
#[cfg(test)]
#[global_allocator]
static GLOBAL: racecars_testkit::CountingAllocator = racecars_testkit::CountingAllocator;
