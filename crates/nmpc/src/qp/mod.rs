//! The QP of one real-time iteration: an LQ optimal control problem with boxes and general,
//! hard or soft, rows per stage ([`LqProblem`]) and its structure-exploiting interior-point
//! solver ([`RiccatiIpm`]).

mod ipm;
mod problem;
mod rows;

pub use ipm::{QpOutcome, QpSettings, QpStatus, RiccatiIpm};
pub use problem::{LqProblem, LqStage, LqTerminal};
