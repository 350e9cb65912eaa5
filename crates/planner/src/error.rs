//! Errors of the planner: bad input and corridors without room are typed, so that callers
//! (obstacle avoidance, the VCU loop) can handle them.

use crate::qp::QpError;

/// Why a plan could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// The corridor leaves no room at a sample: its (shrunk, possibly narrowed) lower alpha
    /// bound is above the upper one.
    #[error(
        "no room at sample {index} (s = {s:.4} m): the corridor's alpha bounds cross \
         ({lo:.4} > {hi:.4}); the car needs {needed_m:.4} m of the {width_m:.4} m there"
    )]
    NoRoom {
        /// Sample index in the corridor.
        index: usize,
        /// Centre-line arc length of the sample.
        s: f64,
        /// Lower alpha bound.
        lo: f64,
        /// Upper alpha bound.
        hi: f64,
        /// Track width there.
        width_m: f64,
        /// Width the car needs there (2 x margin), or the part of the track the narrowing left
        /// out (then the reason is the narrowing).
        needed_m: f64,
    },
    /// A NaN or infinite value where a finite one is needed.
    #[error("{what} is not finite ({value})")]
    NotFinite {
        /// What it was (e.g. "car x", "narrowed bound of sample 3").
        what: String,
        /// The value.
        value: f64,
    },
    /// A value outside its range (lambda outside [0, 1], a horizon of fewer than 4 samples, ...).
    #[error("{what}: {problem}")]
    Invalid {
        /// What it was.
        what: String,
        /// What is wrong.
        problem: String,
    },
    /// A QP failed.
    #[error("{stage} QP: {source}")]
    Qp {
        /// Which QP ("geometry", "speed", "horizon geometry", "horizon speed").
        stage: &'static str,
        /// The solver's error.
        source: QpError,
    },
}

impl PlanError {
    pub(crate) fn invalid(what: impl Into<String>, problem: impl Into<String>) -> Self {
        PlanError::Invalid {
            what: what.into(),
            problem: problem.into(),
        }
    }

    pub(crate) fn check_finite(what: &str, value: f64) -> Result<f64, PlanError> {
        if value.is_finite() {
            Ok(value)
        } else {
            Err(PlanError::NotFinite {
                what: what.to_string(),
                value,
            })
        }
    }
}
