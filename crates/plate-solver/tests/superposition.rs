//! Unit responses: superposition reproduces direct runs.
// Tests may unwrap: a failure is a test failure with its message.
#![allow(clippy::unwrap_used)]
mod common;

use common::*;
use plate_model::RigParams;
use plate_solver::{
    Functional, INPUT_SINK, Method, N_INPUTS, Operator, apply_functional, make_stepper, unit_responses,
};

/// Piecewise-constant inputs switching every few steps.
fn schedule(k: usize) -> [f64; N_INPUTS] {
    let mut w = [0.0; N_INPUTS];
    let seg = k / 7;
    for p in 0..16 {
        w[p] = (((p * 13 + seg * 5) % 11) as f64 - 5.0) * 0.2;
    }
    w[16] = 25.0 + (seg % 3) as f64;
    w[INPUT_SINK] = if seg.is_multiple_of(2) { 24.0 } else { 26.5 };
    w
}

fn outputs(rig: &RigParams, op: &Operator) -> Vec<Functional> {
    let mut f = centre_probes(rig, op);
    f.push(op.patch_mean_functional(3).unwrap());
    if let Some(s) = op.sink_index() {
        f.push(vec![(s, 1.0)]);
    }
    f
}

fn direct(
    op: &Operator,
    method: Method,
    dt: f64,
    steps: usize,
    outs: &[Functional],
    w_of: impl Fn(usize) -> [f64; N_INPUTS],
) -> Vec<Vec<f64>> {
    let mut st = make_stepper(op, method).unwrap();
    let mut s = vec![0.0; op.n_states()];
    let mut src = vec![0.0; op.n_states()];
    let mut y = vec![Vec::new(); outs.len()];
    for k in 0..steps {
        op.source_into(&w_of(k), &mut src).unwrap();
        st.step(&mut s, dt, &src).unwrap();
        for (o, f) in outs.iter().enumerate() {
            y[o].push(apply_functional(f, &s));
        }
    }
    y
}

/// Physics: the model is linear and time invariant, and so are the
/// one-step schemes' discrete maps: from a zero state the response to
/// inputs that switch at step boundaries is the sum of time-shifted unit
/// step responses weighted by the input increments. Checked to 1e-10
/// relative for Crank-Nicolson and backward Euler, with a constant and
/// with a lumped sink, outputs at points, a patch mean and the sink node.
#[test]
fn shifted_unit_responses_reproduce_a_direct_run() {
    for (rig, method) in [
        (RigParams::default(), Method::CrankNicolson),
        (lumped_rig(), Method::CrankNicolson),
        (lumped_rig(), Method::BackwardEuler),
    ] {
        let op = operator(&rig, 23, 19);
        let outs = outputs(&rig, &op);
        let (dt, steps) = (0.2, 120);
        let times: Vec<f64> = (1..=steps).map(|k| k as f64 * dt).collect();
        let s = unit_responses(&op, method, dt, &times, &outs).unwrap();
        let y = direct(&op, method, dt, steps, &outs, schedule);
        for (o, yo) in y.iter().enumerate() {
            let scale = yo.iter().map(|v| v.abs()).fold(1.0, f64::max);
            for k in 0..steps {
                // y(t_k) = sum_j S(t_k - t_j) (w_j - w_{j-1}), w_{-1} = 0.
                let mut acc = 0.0;
                for j in 0..=k {
                    let prev = if j == 0 { [0.0; N_INPUTS] } else { schedule(j - 1) };
                    let cur = schedule(j);
                    for i in 0..N_INPUTS {
                        let dw = cur[i] - prev[i];
                        if dw != 0.0 {
                            acc += dw * s.response(i, o)[k - j];
                        }
                    }
                }
                assert!(
                    (acc - yo[k]).abs() < 1e-10 * scale,
                    "{method:?} output {o} step {k}: {acc} vs {}",
                    yo[k]
                );
            }
        }
    }
}

/// Physics: for inputs held constant from t = 0 the superposition
/// sum_k w_k S_k(t) is exact for every method, BDF2 and explicit Euler
/// included; output times off the step grid are hit by shortened steps.
#[test]
fn constant_input_superposition_for_every_method() {
    let rig = lumped_rig();
    let op = operator(&rig, 15, 15);
    let outs = outputs(&rig, &op);
    let w = schedule(0);
    let times = [0.0, 0.35, 1.0, 2.45, 5.0, 5.0, 7.9];
    for method in [Method::Bdf2, Method::ExplicitEuler, Method::BackwardEuler, Method::CrankNicolson] {
        let dt = 0.5;
        let s = unit_responses(&op, method, dt, &times, &outs).unwrap();
        assert_eq!(s.times_s(), &times);
        // Direct run on the same step schedule.
        let mut st = make_stepper(&op, method).unwrap();
        let mut state = vec![0.0; op.n_states()];
        let mut src = vec![0.0; op.n_states()];
        op.source_into(&w, &mut src).unwrap();
        let mut t = 0.0f64;
        let mut sup = vec![0.0; times.len()];
        for o in 0..outs.len() {
            s.superpose(&w, o, &mut sup);
            assert_eq!(sup[0], 0.0);
        }
        for (ti, &t_out) in times.iter().enumerate() {
            while t_out - t > 1e-12 {
                let h = (t_out - t).min(dt);
                st.step(&mut state, h, &src).unwrap();
                t = if h < dt { t_out } else { t + h };
            }
            for (o, f) in outs.iter().enumerate() {
                s.superpose(&w, o, &mut sup);
                let y = apply_functional(f, &state);
                assert!(
                    (sup[ti] - y).abs() < 1e-10 * y.abs().max(1.0),
                    "{method:?} t {t_out} output {o}: {} vs {y}",
                    sup[ti]
                );
            }
        }
    }
}
