//! Messages and wire format of racecars.
#![warn(missing_docs)]

pub mod messages;
pub use messages::*;
