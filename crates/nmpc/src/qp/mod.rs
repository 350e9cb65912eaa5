//! The QP of one real-time iteration: a box-constrained LQ optimal control problem
//! ([`LqProblem`]) and its structure-exploiting interior-point solver ([`RiccatiIpm`]).

mod ipm;
mod problem;

pub use ipm::{QpOutcome, QpSettings, QpStatus, RiccatiIpm};
pub use problem::{LqProblem, LqStage, LqTerminal};
