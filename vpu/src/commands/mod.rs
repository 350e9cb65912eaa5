//! One module per subcommand.

pub mod bench;
pub mod calibrate;
pub mod eval;
pub mod run;
pub mod teach;
