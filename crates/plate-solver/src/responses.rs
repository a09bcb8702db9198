//! Unit step responses of all 18 inputs: the [`UnitResponses`] table that
//! [`crate::unit_responses`] (full model) and
//! [`crate::ReducedModel::unit_responses`] (reduced, exact) fill.
//!
//! The model is linear in w, so from a zero state the response to any
//! input is the superposition sum_k w_k S_k(t) of the unit step responses,
//! and for inputs that switch at step boundaries, of time-shifted ones
//! (exactly so for the one-step methods, whose discrete map is time
//! invariant). Calibration and identification use this.

use plate_model::Method;

use crate::operator::N_INPUTS;

/// Step responses: output `o`'s response to a unit step of input `k`
/// (w_k = 1 from t = 0, all other inputs 0, zero initial state).
#[derive(Debug, Clone, PartialEq)]
pub struct UnitResponses {
    pub(crate) times_s: Vec<f64>,
    pub(crate) n_outputs: usize,
    /// `[k][o][t]` flattened.
    pub(crate) data: Vec<f64>,
    method: Method,
    pub(crate) dt_s: f64,
}

impl UnitResponses {
    pub(crate) fn from_parts(
        times_s: Vec<f64>,
        n_outputs: usize,
        data: Vec<f64>,
        method: Method,
        dt_s: f64,
    ) -> Self {
        Self { times_s, n_outputs, data, method, dt_s }
    }

    /// The output times, s.
    pub fn times_s(&self) -> &[f64] {
        &self.times_s
    }

    /// Number of outputs.
    pub fn n_outputs(&self) -> usize {
        self.n_outputs
    }

    /// The method that computed them.
    pub fn method(&self) -> Method {
        self.method
    }

    /// The regular time step used, s (0 for the exact reduced responses).
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// Output `output`'s response to a unit step of input `input`, one
    /// value per output time (K per W, or K per K for the temperature
    /// inputs). Empty for indices out of range.
    pub fn response(&self, input: usize, output: usize) -> &[f64] {
        if input >= N_INPUTS || output >= self.n_outputs {
            return &[];
        }
        let nt = self.times_s.len();
        let start = (input * self.n_outputs + output) * nt;
        &self.data[start..start + nt]
    }

    /// The response of output `output` to inputs held at `w` from t = 0 and
    /// a zero initial state, by superposition; `out` gets one value per
    /// output time.
    pub fn superpose(&self, w: &[f64; N_INPUTS], output: usize, out: &mut [f64]) {
        out.fill(0.0);
        for (k, &wk) in w.iter().enumerate() {
            for (y, s) in out.iter_mut().zip(self.response(k, output)) {
                *y += wk * s;
            }
        }
    }
}
