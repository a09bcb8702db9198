//! The factory over all methods.

use super::full::{BackwardEuler, Bdf2, CrankNicolson, ExplicitEuler};
use super::interface::{Method, Stepper, StepperParams};
use super::reduced::ReducedStepper;
use crate::error::SolverError;
use crate::operator::Operator;

/// A stepper for `method` with default [`StepperParams`] (sequential).
///
/// ```
/// use plate_model::{Grid, RigParams};
/// use plate_solver::{Method, Operator, make_stepper};
/// let rig = RigParams::default();
/// let op = Operator::new(&rig, &Grid::new(&rig.plate, 20, 20)).unwrap();
/// let mut stepper = make_stepper(&op, Method::CrankNicolson).unwrap();
/// let mut state = op.initial_state();
/// let mut w = op.rest_inputs();
/// w[5] = 0.5; // 0.5 W into patch 5
/// let mut source = vec![0.0; op.n_states()];
/// op.source_into(&w, &mut source).unwrap();
/// for _ in 0..10 {
///     stepper.step(&mut state, 0.1, &source).unwrap();
/// }
/// assert!(op.patch_mean(&state, 5) > 25.0);
/// ```
pub fn make_stepper(op: &Operator, method: Method) -> Result<Box<dyn Stepper + Send>, SolverError> {
    make_stepper_with(op, method, &StepperParams::default())
}

/// A stepper for `method` with explicit options.
pub fn make_stepper_with(
    op: &Operator,
    method: Method,
    params: &StepperParams,
) -> Result<Box<dyn Stepper + Send>, SolverError> {
    Ok(match method {
        Method::BackwardEuler => Box::new(BackwardEuler::new(op, params)?),
        Method::CrankNicolson => Box::new(CrankNicolson::new(op, params)?),
        Method::Bdf2 => Box::new(Bdf2::new(op, params)?),
        Method::ExplicitEuler => Box::new(ExplicitEuler::new(op, params)?),
        Method::Reduced => Box::new(ReducedStepper::new(op, &params.reduced)?),
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use plate_model::{Grid, RigParams};

    #[test]
    fn bad_steps_and_sizes_are_typed_errors_for_every_method() {
        let rig = RigParams::default();
        let op = Operator::new(&rig, &Grid::new(&rig.plate, 5, 5)).unwrap();
        for m in [
            Method::BackwardEuler,
            Method::CrankNicolson,
            Method::Bdf2,
            Method::ExplicitEuler,
            Method::Reduced,
        ] {
            let mut st = make_stepper(&op, m).unwrap();
            let mut s = op.initial_state();
            let src = vec![0.0; 25];
            for dt in [0.0, -1.0, f64::NAN, f64::INFINITY] {
                assert!(
                    matches!(st.step(&mut s, dt, &src), Err(SolverError::InvalidTimeStep { .. })),
                    "{m:?} dt {dt}"
                );
            }
            let short = vec![0.0; 24];
            assert!(
                matches!(st.step(&mut s, 0.1, &short), Err(SolverError::DimensionMismatch { .. })),
                "{m:?}"
            );
            assert_eq!(st.method(), m);
        }
    }

    #[test]
    fn method_names_are_snake_case() {
        let names: Vec<String> = [
            Method::BackwardEuler,
            Method::CrankNicolson,
            Method::Bdf2,
            Method::ExplicitEuler,
            Method::Reduced,
        ]
        .iter()
        .map(|m| serde_json::to_string(m).unwrap())
        .collect();
        assert_eq!(
            names,
            ["\"backward_euler\"", "\"crank_nicolson\"", "\"bdf2\"", "\"explicit_euler\"", "\"reduced\""]
        );
    }

    #[test]
    fn the_factor_cache_reuses_factors_per_dt() {
        let rig = RigParams::default();
        let op = Operator::new(&rig, &Grid::new(&rig.plate, 6, 6)).unwrap();
        let mut cn =
            CrankNicolson::new(&op, &StepperParams { factor_cache_entries: 2, ..StepperParams::default() })
                .unwrap();
        let mut s = op.initial_state();
        let src = vec![0.0; 36];
        for dt in [0.1, 0.1, 0.05, 0.1, 0.05, 0.02, 0.1] {
            cn.step(&mut s, dt, &src).unwrap();
        }
        // 0.1, 0.05 cached; 0.02 evicts 0.1 (least recent), which is refactored.
        assert_eq!(cn.factorizations(), 4);
    }
}
