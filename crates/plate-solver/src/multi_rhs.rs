//! The full model's unit step responses in one multi-right-hand-side
//! pass: the 18 unit-input columns stepped together.

use crate::error::{SolverError, check_dt};
use crate::operator::{Functional, N_INPUTS, Operator, apply_functional};
use crate::reduced::ReducedModel;
use crate::responses::UnitResponses;
use crate::stepper::{Method, StepperParams, make_block_stepper};

/// [`unit_responses_with`] with default (sequential) stepper options.
///
/// ```
/// use plate_model::{Grid, RigParams};
/// use plate_solver::{Method, Operator, unit_responses};
/// let rig = RigParams::default();
/// let op = Operator::new(&rig, &Grid::new(&rig.plate, 16, 16)).unwrap();
/// let probe = op.point_functional(0.0125, 0.0125);
/// let times: Vec<f64> = (1..=10).map(|i| i as f64).collect();
/// let s = unit_responses(&op, Method::Bdf2, 0.25, &times, &[probe]).unwrap();
/// assert!(s.response(0, 0)[9] > s.response(0, 0)[0]); // patch 0 warms its centre
/// ```
pub fn unit_responses(
    op: &Operator,
    method: Method,
    dt_s: f64,
    output_times_s: &[f64],
    outputs: &[Functional],
) -> Result<UnitResponses, SolverError> {
    unit_responses_with(op, method, dt_s, output_times_s, outputs, &StepperParams::default())
}

/// The unit step responses of all 18 inputs at `output_times_s` for the
/// output functionals `outputs`, computed with `method` in one pass: the
/// 18 columns are stepped together (one multi-right-hand-side solve per
/// step). Steps are `dt_s` long, shortened where needed to land exactly on
/// each output time. [`Method::Reduced`] builds a reduced model with
/// `params.reduced` and evaluates its responses exactly.
pub fn unit_responses_with(
    op: &Operator,
    method: Method,
    dt_s: f64,
    output_times_s: &[f64],
    outputs: &[Functional],
    params: &StepperParams,
) -> Result<UnitResponses, SolverError> {
    let dt = check_dt(dt_s)?;
    op.check_functionals(outputs)?;
    let mut prev = 0.0;
    for (i, &t) in output_times_s.iter().enumerate() {
        if !(t.is_finite() && t >= prev) {
            return Err(SolverError::InvalidOutputTimes { index: i, time_s: t });
        }
        prev = t;
    }
    if method == Method::Reduced {
        let (model, _) = ReducedModel::build(op, outputs, &params.reduced)?;
        let mut r = model.unit_responses(output_times_s);
        r.dt_s = dt;
        return Ok(r);
    }
    // The step schedule: dt, shortened to land on output times; a
    // remainder within 1e-9 dt of dt is taken as dt (so it reuses the
    // cached factor), and one below 1e-9 dt is skipped.
    let mut steps = Vec::new();
    let mut flags = Vec::new();
    let mut zero_times = 0usize;
    let mut t = 0.0f64;
    for &t_out in output_times_s {
        let mut any = false;
        loop {
            let rem = t_out - t;
            if rem <= 1e-9 * dt {
                break;
            }
            let (h, t_next) = if (rem - dt).abs() <= 1e-9 * dt {
                (dt, t_out)
            } else if rem > dt {
                (dt, t + dt)
            } else {
                (rem, t_out)
            };
            steps.push(h);
            flags.push(false);
            t = t_next;
            any = true;
        }
        if any {
            if let Some(f) = flags.last_mut() {
                *f = true;
            }
        } else if steps.is_empty() {
            zero_times += 1;
        } else {
            // Several output times within 1e-9 dt of each other.
            flags.push(true);
            steps.push(0.0);
        }
    }
    let mut r = unit_responses_on_schedule(op, method, &steps, &flags, outputs, params)?;
    // Output times at t = 0 (before any step): zero response.
    if zero_times > 0 {
        let nt = r.times_s.len() + zero_times;
        let m = r.n_outputs;
        let mut data = vec![0.0; N_INPUTS * m * nt];
        for km in 0..N_INPUTS * m {
            let old = &r.data[km * (nt - zero_times)..(km + 1) * (nt - zero_times)];
            data[km * nt + zero_times..(km + 1) * nt].copy_from_slice(old);
        }
        r.data = data;
    }
    r.times_s = output_times_s.to_vec();
    r.dt_s = dt;
    Ok(r)
}

/// Steps the 18 unit-input columns through `steps` (a step of 0 repeats
/// the previous output), recording the outputs after every step whose flag
/// is set.
pub(crate) fn unit_responses_on_schedule(
    op: &Operator,
    method: Method,
    steps: &[f64],
    record: &[bool],
    outputs: &[Functional],
    params: &StepperParams,
) -> Result<UnitResponses, SolverError> {
    let n = op.n_states();
    let m = outputs.len();
    let mut stepper = make_block_stepper(op, method, params)?;
    let b = op.input_dense();
    let mut sources = vec![0.0; n * N_INPUTS];
    for k in 0..N_INPUTS {
        sources[k * n..(k + 1) * n].copy_from_slice(b.col_as_slice(k));
    }
    let mut states = vec![0.0; n * N_INPUTS];
    let n_rec = record.iter().filter(|&&f| f).count();
    let mut rec: Vec<Vec<f64>> = Vec::with_capacity(n_rec);
    let mut times = Vec::with_capacity(n_rec);
    let mut t = 0.0;
    for (&h, &flag) in steps.iter().zip(record) {
        if h > 0.0 {
            stepper.step_block(&mut states, N_INPUTS, h, &sources)?;
            t += h;
        }
        if flag {
            let mut row = vec![0.0; N_INPUTS * m];
            for k in 0..N_INPUTS {
                let col = &states[k * n..(k + 1) * n];
                for (o, f) in outputs.iter().enumerate() {
                    row[k * m + o] = apply_functional(f, col);
                }
            }
            rec.push(row);
            times.push(t);
        }
    }
    let nt = rec.len();
    let mut data = vec![0.0; N_INPUTS * m * nt];
    for (ti, row) in rec.iter().enumerate() {
        for km in 0..N_INPUTS * m {
            data[km * nt + ti] = row[km];
        }
    }
    let dt = steps.iter().copied().fold(0.0, f64::max);
    Ok(UnitResponses::from_parts(times, m, data, method, dt))
}
