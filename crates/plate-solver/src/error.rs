//! The solver's error type.

use thiserror::Error;

/// Everything that can go wrong when building or running the solver.
///
/// Every variant names what was found and what is allowed, so that a caller
/// can turn it into one clear sentence for the user.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SolverError {
    /// A physical or numerical parameter is out of its allowed range.
    #[error("invalid parameter `{name}`: found {value}, allowed: {allowed}")]
    InvalidParameter {
        /// Name of the parameter (the parameter-file key where there is one).
        name: String,
        /// The value found.
        value: f64,
        /// What is allowed, in words.
        allowed: &'static str,
    },
    /// The grid does not span the plate it is used with.
    #[error(
        "grid {nx} x {ny} with cells {dx_m} m x {dy_m} m does not span the plate {length_x_m} m x {length_y_m} m"
    )]
    GridMismatch {
        /// Cells along x.
        nx: usize,
        /// Cells along y.
        ny: usize,
        /// Cell width, m.
        dx_m: f64,
        /// Cell height, m.
        dy_m: f64,
        /// Plate length along x, m.
        length_x_m: f64,
        /// Plate length along y, m.
        length_y_m: f64,
    },
    /// A per-patch list without one entry per patch.
    #[error("`{name}` has {found} entries; allowed: one number, or a list of 16 in patch order")]
    PerPatchLength {
        /// The parameter-file key.
        name: &'static str,
        /// Entries given.
        found: usize,
    },
    /// A patch footprint does not overlap the plate at all.
    #[error("patch {patch} lies entirely off the plate (its footprint overlaps no cell)")]
    PatchOffPlate {
        /// Patch index, 0..16.
        patch: usize,
    },
    /// A vector or matrix has the wrong size.
    #[error("{what}: expected length {expected}, found {found}")]
    DimensionMismatch {
        /// What was passed.
        what: &'static str,
        /// The length required.
        expected: usize,
        /// The length found.
        found: usize,
    },
    /// An output functional refers to a state that does not exist.
    #[error("output {output} refers to state {state}, but the operator has {n_states} states")]
    OutputOutOfRange {
        /// Index of the output functional.
        output: usize,
        /// The state index found.
        state: usize,
        /// Number of states of the operator.
        n_states: usize,
    },
    /// A time step that is not a positive finite number.
    #[error("invalid time step {dt_s} s: must be positive and finite")]
    InvalidTimeStep {
        /// The step found, s.
        dt_s: f64,
    },
    /// Output times must be finite, non-negative and non-decreasing.
    #[error("output time {index} is {time_s} s: output times must be finite, >= 0 and non-decreasing")]
    InvalidOutputTimes {
        /// Index of the offending time.
        index: usize,
        /// The time found, s.
        time_s: f64,
    },
    /// The matrix C/dt + K (or K + sigma C) is not numerically positive
    /// definite: some conductance or capacity is negative or not finite.
    #[error(
        "the system matrix {coef} C + K is not positive definite (check for negative conductances or capacities)"
    )]
    NotPositiveDefinite {
        /// The coefficient of C in the matrix that failed, 1/s.
        coef: f64,
    },
    /// The linear algebra backend failed (out of memory, no convergence).
    #[error("linear algebra failure: {0}")]
    LinearAlgebra(String),
    /// The reduced model was asked for something it was not built with.
    #[error("reduced model: {0}")]
    Reduced(&'static str),
}

/// Checks that `value` is finite and > 0.
pub(crate) fn positive(name: impl Into<String>, value: f64) -> Result<f64, SolverError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(SolverError::InvalidParameter { name: name.into(), value, allowed: "a finite number > 0" })
    }
}

/// Checks that `value` is finite and >= 0.
pub(crate) fn non_negative(name: impl Into<String>, value: f64) -> Result<f64, SolverError> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(SolverError::InvalidParameter { name: name.into(), value, allowed: "a finite number >= 0" })
    }
}

/// Checks that `value` is finite.
pub(crate) fn finite(name: impl Into<String>, value: f64) -> Result<f64, SolverError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(SolverError::InvalidParameter { name: name.into(), value, allowed: "a finite number" })
    }
}

/// Checks a time step.
pub(crate) fn check_dt(dt_s: f64) -> Result<f64, SolverError> {
    if dt_s.is_finite() && dt_s > 0.0 { Ok(dt_s) } else { Err(SolverError::InvalidTimeStep { dt_s }) }
}

/// Checks a length.
pub(crate) fn check_len(what: &'static str, expected: usize, found: usize) -> Result<(), SolverError> {
    if expected == found { Ok(()) } else { Err(SolverError::DimensionMismatch { what, expected, found }) }
}
