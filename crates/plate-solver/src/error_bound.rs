//! The reduced model's a-posteriori error bound against the full
//! finite-volume model ([`ReducedModel::error_bound`]).

use plate_model::Method;

use crate::error::{SolverError, check_dt, check_len, positive};
use crate::multi_rhs::unit_responses_on_schedule;
use crate::operator::{N_INPUTS, Operator};
use crate::reduced::ReducedModel;
use crate::stepper::StepperParams;

impl ReducedModel {
    /// A-posteriori error bound against the full finite-volume model.
    ///
    /// Start both models from an equilibrium T_eq of inputs w_eq that the
    /// reduced model represents exactly (the plate at rest at ambient with
    /// the patches off always is: the uniform field is in every basis),
    /// and let the inputs change only at multiples of `params.dt_s` with
    /// |w_k(t) - w_eq,k| <= W_k. Then at every sample time up to the horizon
    ///
    ///   |y_o(t) - y_o,r(t)| <= sum_k W_k ||h_err,o,k||_L1,
    ///
    /// because the error is the discrete convolution of the input
    /// deviations with the sampled impulse-response error, whose l1 norm
    /// is the total variation of the step-response error
    /// S_err = S_full - S_reduced on the sample grid. [`ErrorBound::bound`]
    /// evaluates the right-hand side.
    ///
    /// S_full comes from the full model's unit responses: Crank-Nicolson
    /// on a step ladder (dt / `initial_substeps` at first, doubling while
    /// the step stays below `max_step_over_time` times the elapsed time,
    /// once the fast modes have died out), run twice with all steps halved
    /// the second time and Richardson-extrapolated (the estimated error of
    /// the reference is reported). The total variation is summed at every
    /// sample while the steps are shorter than dt, then at every step,
    /// where S_err is smooth. Expensive: about 7000 multi-right-hand-side
    /// steps of the full model for a 30-minute horizon.
    pub fn error_bound(&self, op: &Operator, params: &ErrorBoundParams) -> Result<ErrorBound, SolverError> {
        check_len("error_bound operator states", self.n, op.n_states())?;
        let dt = check_dt(params.dt_s)?;
        let horizon = positive("horizon_s", params.horizon_s)?;
        let sub = params.initial_substeps.max(1);
        let growth = params.max_step_over_time;
        if !(growth > 0.0 && growth < 1.0) {
            return Err(SolverError::InvalidParameter {
                name: "max_step_over_time".into(),
                value: growth,
                allowed: "0 < ratio < 1",
            });
        }
        // Step ladder in units of h0 = dt / (2 sub): every step an integer
        // number of h0, so the halved run lands on the same times.
        let unit = dt / (2 * sub) as f64;
        let total_units = (horizon / unit).ceil() as u64;
        let mut steps: Vec<u64> = Vec::new(); // coarse steps, in units
        let mut t_units = 0u64;
        let mut h_units = 2u64; // coarse h = dt / sub
        while t_units < total_units {
            // Grow while h/t stays below the ratio and t is a multiple of 2h.
            while (2 * h_units) as f64 <= growth * t_units as f64 && t_units.is_multiple_of(2 * h_units) {
                h_units *= 2;
            }
            steps.push(h_units);
            t_units += h_units;
        }
        let sample_units = 2 * sub as u64; // dt
        let mut sample_flags = Vec::with_capacity(steps.len());
        let mut t = 0u64;
        for &h in &steps {
            t += h;
            sample_flags.push(h >= sample_units || t.is_multiple_of(sample_units));
        }
        let coarse: Vec<f64> = steps.iter().map(|&h| h as f64 * unit).collect();
        let fine: Vec<f64> = steps.iter().flat_map(|&h| [h as f64 * unit * 0.5; 2]).collect();
        let fine_flags: Vec<bool> = sample_flags.iter().flat_map(|&f| [false, f]).collect();
        let sp = &params.stepper;
        let s_coarse =
            unit_responses_on_schedule(op, Method::CrankNicolson, &coarse, &sample_flags, &self.outputs, sp)?;
        let s_fine =
            unit_responses_on_schedule(op, Method::CrankNicolson, &fine, &fine_flags, &self.outputs, sp)?;
        let times = s_fine.times_s().to_vec();
        let s_red = self.step_responses(&times);
        let nt = times.len();
        let m = self.m;
        let mut l1 = vec![[0.0; N_INPUTS]; m];
        let mut max_err = vec![[0.0; N_INPUTS]; m];
        let mut richardson = vec![[0.0; N_INPUTS]; m];
        for k in 0..N_INPUTS {
            for o in 0..m {
                let a = s_coarse.response(k, o);
                let b = s_fine.response(k, o);
                let red = &s_red[(k * m + o) * nt..(k * m + o + 1) * nt];
                let mut prev = 0.0;
                let (mut tv, mut mx, mut rc) = (0.0f64, 0.0f64, 0.0f64);
                for ti in 0..nt {
                    let full = (4.0 * b[ti] - a[ti]) / 3.0;
                    rc = rc.max((full - b[ti]).abs());
                    let e = full - red[ti];
                    tv += (e - prev).abs();
                    mx = mx.max(e.abs());
                    prev = e;
                }
                l1[o][k] = tv;
                max_err[o][k] = mx;
                richardson[o][k] = rc;
            }
        }
        Ok(ErrorBound {
            dt_s: dt,
            horizon_s: times.last().copied().unwrap_or(0.0),
            times_s: times,
            l1,
            max_err,
            richardson,
        })
    }
}

/// Options of [`ReducedModel::error_bound`].
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorBoundParams {
    /// Sample period, s: inputs change and outputs are read on this grid.
    /// Default 1/8.7 s (the camera's frame period).
    pub dt_s: f64,
    /// Horizon of the bound, s (it holds for runs up to this long).
    /// Default 1800 s.
    pub horizon_s: f64,
    /// Reference steps per sample period at the start. Default 16.
    pub initial_substeps: usize,
    /// The reference step doubles while it stays below this fraction of
    /// the elapsed time. Default 0.005.
    pub max_step_over_time: f64,
    /// Options of the reference stepper (parallelism).
    pub stepper: StepperParams,
}

impl Default for ErrorBoundParams {
    fn default() -> Self {
        Self {
            dt_s: 1.0 / 8.7,
            horizon_s: 1800.0,
            initial_substeps: 16,
            max_step_over_time: 0.005,
            stepper: StepperParams::default(),
        }
    }
}

/// The result of [`ReducedModel::error_bound`].
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorBound {
    /// Sample period, s.
    pub dt_s: f64,
    /// Last time covered, s.
    pub horizon_s: f64,
    /// The times at which the step responses were compared, s.
    pub times_s: Vec<f64>,
    /// ||h_err,o,k||_L1 = total variation of the step-response error, K/W
    /// (K/K for the temperature inputs), per output o and input k.
    pub l1: Vec<[f64; N_INPUTS]>,
    /// max_t |S_err,o,k(t)|, per output and input.
    pub max_err: Vec<[f64; N_INPUTS]>,
    /// Estimated error of the reference itself (difference between the
    /// extrapolated and the finer run), per output and input.
    pub richardson: Vec<[f64; N_INPUTS]>,
}

impl ErrorBound {
    /// The bound on output `o`'s error for input deviations |w_k - w_k(0)|
    /// <= `w_range[k]`.
    pub fn bound(&self, o: usize, w_range: &[f64; N_INPUTS]) -> f64 {
        self.l1.get(o).map(|l| l.iter().zip(w_range).map(|(a, b)| a * b.abs()).sum()).unwrap_or(f64::NAN)
    }
}
