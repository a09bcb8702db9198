//! The [`Stepper`] trait and the options common to the steppers.

use faer::Par;

use crate::basis::ReducedParams;
use crate::error::SolverError;
use crate::factor::DEFAULT_CACHE_ENTRIES;

/// Advances a state of the operator by one step.
///
/// `source_w` (W per state) is B w plus whatever per-cell sources the driver
/// adds, held constant over the step. Steps may vary in length (events).
pub trait Stepper {
    /// Advances `state` (deg C, `n_states()` entries) by `dt_s` seconds.
    fn step(&mut self, state: &mut [f64], dt_s: f64, source_w: &[f64]) -> Result<(), SolverError>;

    /// Forgets any history (multistep methods restart with a one-step
    /// method on the next call). One-step methods ignore it.
    fn reset(&mut self) {}

    /// Which method this is.
    fn method(&self) -> Method;
}

/// The time-stepping methods (the scenario's `solver.method`).
pub use plate_model::Method;

/// Options common to the steppers, with documented defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct StepperParams {
    /// Parallelism of the numeric factorizations (faer). Default
    /// `Par::Seq`: the solver never picks a thread count on its own. The
    /// triangular solves on the plate's (simplicial) factors are
    /// sequential whatever this says; parallel runs should parallelise
    /// over scenarios or grids at the top.
    pub par: Par,
    /// Number of numeric factors (distinct dt) kept. Default 8.
    pub factor_cache_entries: usize,
    /// Explicit Euler: fraction of the stability limit 2 / bound(C^-1 K)
    /// used as the largest sub-step. Default 0.9.
    pub explicit_safety: f64,
    /// BDF2: largest step ratio dt_n / dt_{n-1} for which the variable-step
    /// formula is used; a larger jump restarts with one backward Euler
    /// step. Default 2.0 (zero-stability needs < 1 + sqrt 2).
    pub bdf2_max_ratio: f64,
    /// Options of the reduced model behind [`Method::Reduced`].
    pub reduced: ReducedParams,
}

impl Default for StepperParams {
    fn default() -> Self {
        Self {
            par: Par::Seq,
            factor_cache_entries: DEFAULT_CACHE_ENTRIES,
            explicit_safety: 0.9,
            bdf2_max_ratio: 2.0,
            reduced: ReducedParams::default(),
        }
    }
}
