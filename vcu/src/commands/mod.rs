//! One module per subcommand.

pub mod bench;
pub mod estimates;
pub mod experiment;
pub mod export;
pub mod identify;
pub mod plan;
pub mod plot;
pub mod race;
pub mod replay;
pub mod report;
pub mod run;
pub mod scenes;
pub mod simulate;
pub mod track_info;

pub use crate::output::{init_tracing, print_json};
