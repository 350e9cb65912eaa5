//! Simulator.
#![warn(missing_docs)]
