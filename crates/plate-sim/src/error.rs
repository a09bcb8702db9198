//! Why a run could not start or go on.

use crate::recorder::RecorderError;
use plate_model::FaultKind;
use plate_solver::SolverError;

/// Why a run could not start or go on.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The scenario has values outside what is allowed.
    #[error("invalid scenario: {}", .0.iter().map(|e| e.to_string()).collect::<Vec<_>>().join("; "))]
    Invalid(Vec<plate_model::ValidationError>),
    /// The solver failed.
    #[error(transparent)]
    Solver(#[from] SolverError),
    /// The scenario's controller could not be built (its file, its design).
    #[error(transparent)]
    Control(#[from] plate_control::ControlError),
    /// The reduced method cannot represent this scenario.
    #[error("solver.method = \"reduced\" needs a linear model: {0}; use crank_nicolson or bdf2")]
    NotLinear(&'static str),
    /// A fault injected at run time would start before the present.
    #[error("a `{kind}` fault cannot start at t = {t_start_s} s: the run is already at t = {now_s} s")]
    FaultInPast {
        /// The fault's kind.
        kind: FaultKind,
        /// Its requested start, s.
        t_start_s: f64,
        /// Simulated time now, s.
        now_s: f64,
    },
    /// The recorder failed; what it wrote so far is kept.
    #[error("recording failed at t = {t_s:.3} s: {source}")]
    Recorder {
        /// Simulated time of the failure, s.
        t_s: f64,
        /// The recorder's error.
        source: RecorderError,
    },
}
