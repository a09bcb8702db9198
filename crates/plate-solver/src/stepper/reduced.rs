//! [`Method::Reduced`] behind the full-state [`Stepper`] interface.

use plate_model::Method;

use super::interface::Stepper;
use crate::basis::{ReducedParams, c_dot};
use crate::error::{SolverError, check_dt, check_len};
use crate::operator::Operator;
use crate::reduced::{ReducedModel, phi};

/// [`Method::Reduced`] behind the full-state [`Stepper`] interface.
///
/// Each step projects the state and the source onto the reduced basis
/// (Galerkin: a source outside the span the basis was built for is only
/// approximated), integrates exactly, and writes the reconstructed state
/// back. The projection is skipped while the state is the one this
/// stepper returned last. O(n r) per step: use [`ReducedModel`] directly
/// for speed.
#[derive(Debug)]
pub struct ReducedStepper {
    model: ReducedModel,
    q: Vec<f64>,
    qs: Vec<f64>,
    last: Vec<f64>,
}

impl ReducedStepper {
    /// Builds the reduced model of `op` (without outputs) for stepping full states.
    pub fn new(op: &Operator, params: &ReducedParams) -> Result<Self, SolverError> {
        let (model, _) = ReducedModel::build(op, &[], params)?;
        let r = model.r;
        Ok(Self { model, q: vec![0.0; r], qs: vec![0.0; r], last: Vec::new() })
    }

    /// The reduced model behind the stepper.
    pub fn model(&self) -> &ReducedModel {
        &self.model
    }
}

impl Stepper for ReducedStepper {
    fn step(&mut self, state: &mut [f64], dt_s: f64, source_w: &[f64]) -> Result<(), SolverError> {
        let md = &self.model;
        let n = md.n;
        check_len("state", n, state.len())?;
        check_len("source_w", n, source_w.len())?;
        check_dt(dt_s)?;
        if self.last.as_slice() != &*state {
            for i in 0..md.r {
                self.q[i] = c_dot(&md.capacity, &md.basis[i * n..(i + 1) * n], state);
            }
        }
        for i in 0..md.r {
            let col = &md.basis[i * n..(i + 1) * n];
            self.qs[i] = col.iter().zip(source_w).map(|(a, b)| a * b).sum();
        }
        for i in 0..md.r {
            let l = md.lambda[i];
            self.q[i] = (-l * dt_s).exp() * self.q[i] + phi(l, dt_s) * self.qs[i];
        }
        state.fill(0.0);
        for (i, &qi) in self.q.iter().enumerate() {
            let col = &md.basis[i * n..(i + 1) * n];
            state.iter_mut().zip(col).for_each(|(y, c)| *y += c * qi);
        }
        self.last.resize(n, 0.0);
        self.last.copy_from_slice(state);
        Ok(())
    }

    fn reset(&mut self) {
        self.last.clear();
    }

    fn method(&self) -> Method {
        Method::Reduced
    }
}
