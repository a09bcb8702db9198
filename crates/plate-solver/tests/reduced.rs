//! The reduced exponential integrator against the full finite-volume model.
// Tests may unwrap: a failure is a test failure with its message.
#![allow(clippy::unwrap_used)]
mod common;

use common::*;
use plate_model::RigParams;
use plate_solver::{
    ErrorBoundParams, Functional, Method, N_INPUTS, Operator, ReducedModel, ReducedParams, apply_functional,
    make_stepper, unit_responses,
};

const DT: f64 = 1.0 / 8.7;

/// A small deterministic generator (no dependency on rand's stream).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64) / ((1u64 << 53) as f64)
    }
}

/// Input signals, one w per camera frame, deviating from the rest inputs
/// by at most 1 W per patch (full actuator range) and 2 K in ambient.
fn signal(kind: &str, op: &Operator, frames: usize) -> Vec<[f64; N_INPUTS]> {
    let rest = op.rest_inputs();
    let mut rng = Lcg(42);
    let mut w = rest;
    let mut out = Vec::with_capacity(frames);
    for k in 0..frames {
        let t = k as f64 * DT;
        match kind {
            // PRBS-like: every patch toggles between -1 and +1 W with
            // probability 0.05 per frame.
            "prbs" => {
                for p in 0..16 {
                    if k == 0 {
                        w[p] = if rng.next() < 0.5 { 1.0 } else { -1.0 };
                    } else if rng.next() < 0.05 {
                        w[p] = -w[p];
                    }
                }
            }
            // One patch steps to +1 W at t = 0.
            "step5" => w[5] = 1.0,
            // The plate16 pattern at full range, reversed at t = 100 s.
            "steps" => {
                for p in 0..16 {
                    let s = if p < 8 { 1.0 } else { -1.0 };
                    w[p] = if t < 100.0 { s } else { -s };
                }
            }
            // Frame-wise quantized sines with ambient stepping by 2 K.
            "sines" => {
                for p in 0..16 {
                    w[p] = (2.0 * std::f64::consts::PI * t / (15.0 + 3.0 * p as f64)).sin();
                }
                w[16] = rest[16] + if t > 50.0 { 2.0 } else { 0.0 };
            }
            _ => unreachable!(),
        }
        out.push(w);
    }
    out
}

/// The full model's outputs after each frame: Crank-Nicolson with `sub`
/// steps per frame.
fn full_run(op: &Operator, outs: &[Functional], ws: &[[f64; N_INPUTS]], sub: usize) -> Vec<Vec<f64>> {
    let mut st = make_stepper(op, Method::CrankNicolson).unwrap();
    let mut s = op.initial_state();
    let mut src = vec![0.0; op.n_states()];
    let h = DT / sub as f64;
    ws.iter()
        .map(|w| {
            op.source_into(w, &mut src).unwrap();
            for _ in 0..sub {
                st.step(&mut s, h, &src).unwrap();
            }
            outs.iter().map(|f| apply_functional(f, &s)).collect()
        })
        .collect()
}

/// A reference for the exact semi-discrete solution: Richardson
/// extrapolation of Crank-Nicolson with 8 and 16 steps per frame (its own
/// error is then ~1e-7 K here).
fn reference(op: &Operator, outs: &[Functional], ws: &[[f64; N_INPUTS]]) -> Vec<Vec<f64>> {
    let a = full_run(op, outs, ws, 8);
    let b = full_run(op, outs, ws, 16);
    a.iter().zip(&b).map(|(a, b)| a.iter().zip(b).map(|(a, b)| (4.0 * b - a) / 3.0).collect()).collect()
}

fn reduced_run(op: &Operator, m: &ReducedModel, ws: &[[f64; N_INPUTS]]) -> Vec<Vec<f64>> {
    let mut z = m.init(&op.initial_state()).unwrap();
    let mut y = vec![0.0; m.n_outputs()];
    ws.iter()
        .map(|w| {
            m.step(&mut z, DT, w).unwrap();
            m.outputs(&z, &mut y);
            y.clone()
        })
        .collect()
}

fn max_err(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    a.iter().zip(b).map(|(a, b)| max_abs_diff(a, b)).fold(0.0, f64::max)
}

/// Physics (accuracy target): the reduced model (default parameters, about
/// 100 modes) stays within 5 mK of the full model at the 16 patch centres
/// over 30 minutes at 8.7 Hz with full-range PRBS inputs on the default rig
/// (sink conductance 200 W/(m^2 K), h = 10), 40x40 grid; and its
/// a-posteriori bound for 1 W deviations certifies it (error <= bound < 5 mK).
#[test]
fn reduced_model_within_5_mk_over_30_minutes_40x40() {
    check_30_minutes(40);
}

/// The same target on the 80x80 grid (about a minute: run with --ignored).
#[test]
#[ignore]
fn reduced_model_within_5_mk_over_30_minutes_80x80() {
    check_30_minutes(80);
}

fn check_30_minutes(n: usize) {
    let rig = RigParams::default();
    let op = operator(&rig, n, n);
    let outs = centre_probes(&rig, &op);
    let (m, info) = ReducedModel::build(&op, &outs, &ReducedParams::default()).unwrap();
    let ws = signal("prbs", &op, (1800.0 / DT).round() as usize);
    let yf = reference(&op, &outs, &ws);
    let yr = reduced_run(&op, &m, &ws);
    let err = max_err(&yf, &yr);
    // The a-posteriori bound over the same 30 minutes, for deviations of
    // 1 W per patch from rest.
    let clock = std::time::Instant::now();
    let eb = m.error_bound(&op, &ErrorBoundParams::default()).unwrap();
    let bound_s = clock.elapsed().as_secs_f64();
    let mut range = [0.0; N_INPUTS];
    range[..16].fill(1.0);
    let bound = (0..16).map(|o| eb.bound(o, &range)).fold(0.0, f64::max);
    eprintln!(
        "{n}x{n}: reduced dim {}, max error over 30 min of PRBS at the patch centres {err:.2e} K, \
         bound {bound:.2e} K (computed in {bound_s:.1} s)",
        info.dim
    );
    assert!(err < 5e-3, "{n}x{n}: reduced model off by {err} K");
    assert!(err <= bound + 1e-6 && bound < 5e-3, "{n}x{n}: error {err} K, bound {bound} K");
    assert!(info.dim <= 150, "dimension {}", info.dim);
}

/// Physics: the a-posteriori bound sum_k W_k ||h_err,o,k||_L1 holds: for
/// steps, full-range PRBS and quantized sines with an ambient step (all
/// changing on the frame grid and starting from rest), the reduced model's
/// error at every patch centre and frame over 10 minutes stays below the
/// bound evaluated with each signal's deviation from the rest inputs. It
/// is tight enough to be useful: below 5 mK, and within a factor 10 of the
/// worst error actually seen.
#[test]
fn error_bound_holds_and_is_useful() {
    let rig = RigParams::default();
    let op = operator(&rig, 40, 40);
    let outs = centre_probes(&rig, &op);
    let (m, _) = ReducedModel::build(&op, &outs, &ReducedParams::default()).unwrap();
    let horizon = 600.0;
    let eb =
        m.error_bound(&op, &ErrorBoundParams { horizon_s: horizon, ..ErrorBoundParams::default() }).unwrap();
    let rich = eb.richardson.iter().flat_map(|r| r.iter()).fold(0.0f64, |a, &b| a.max(b));
    assert!(rich < 1e-5, "the bound's reference is not converged: {rich}");
    let frames = (horizon / DT).floor() as usize;
    let rest = op.rest_inputs();
    let mut worst_seen = 0.0f64;
    let mut worst_bound = 0.0f64;
    for kind in ["step5", "steps", "prbs", "sines"] {
        let ws = signal(kind, &op, frames);
        let mut range = [0.0; N_INPUTS];
        for w in &ws {
            for k in 0..N_INPUTS {
                range[k] = f64::max(range[k], (w[k] - rest[k]).abs());
            }
        }
        let yf = reference(&op, &outs, &ws);
        let yr = reduced_run(&op, &m, &ws);
        for o in 0..outs.len() {
            let seen = yf.iter().zip(&yr).map(|(a, b)| (a[o] - b[o]).abs()).fold(0.0, f64::max);
            let bound = eb.bound(o, &range);
            assert!(seen <= bound + 1e-6, "{kind}, output {o}: error {seen} K above the bound {bound} K");
            worst_seen = worst_seen.max(seen);
            worst_bound = worst_bound.max(bound);
        }
        eprintln!(
            "{kind}: worst bound so far {worst_bound:.2e} K, worst error seen so far {worst_seen:.2e} K"
        );
    }
    assert!(worst_bound < 5e-3, "bound {worst_bound} K is too loose to certify the 5 mK target");
    assert!(worst_bound < 10.0 * worst_seen, "bound {worst_bound} K vs worst error {worst_seen} K");
}

/// Physics: the reduced model on the plate16 problem (80x80) reproduces
/// the Fourier-series reference at the 16 patch centres within 0.01 K at
/// every frame of validation/plate16/reference_points.csv (0.115 s apart,
/// 600 s), and at t = 60, 300, 600 s taken as single long steps (the
/// integrator is exact for any step length).
#[test]
fn reduced_plate16_matches_the_fourier_reference() {
    let rig = plate16_rig();
    let op = operator(&rig, 80, 80);
    let outs = centre_probes(&rig, &op);
    let (m, info) = ReducedModel::build(&op, &outs, &ReducedParams::default()).unwrap();
    let w = plate16_inputs();
    let mut y = vec![0.0; 16];

    let frames = plate16_reference_points();
    assert!(frames.len() > 5000);
    let mut z = m.init(&op.initial_state()).unwrap();
    let mut worst = 0.0f64;
    let frame_s = frames[1].0 - frames[0].0;
    for (k, (t_csv, row)) in frames.iter().enumerate() {
        assert!((t_csv - k as f64 * frame_s).abs() < 1e-6, "frame {k} at {t_csv} s");
        if k > 0 {
            m.step(&mut z, frame_s, &w).unwrap();
        }
        m.outputs(&z, &mut y);
        worst = worst.max(max_abs_diff(&y, row));
    }

    let (times, reference) = plate16_reference_centres();
    let mut z = m.init(&op.initial_state()).unwrap();
    let mut worst_long = 0.0f64;
    let mut t = 0.0;
    for (ti, &t_out) in times.iter().enumerate() {
        m.step(&mut z, t_out - t, &w).unwrap();
        t = t_out;
        m.outputs(&z, &mut y);
        worst_long = worst_long.max(max_abs_diff(&y, &reference[ti]));
    }
    eprintln!(
        "plate16 80x80 reduced (dim {}): max error vs reference over {} frames {worst:.2e} K, at 60/300/600 s {worst_long:.2e} K",
        info.dim,
        frames.len()
    );
    assert!(
        worst < 0.01 && worst_long < 0.01,
        "reduced plate16 off the reference by {worst} / {worst_long} K"
    );
}

/// Physics: the reduced field (`reconstruct`) approximates the whole plate,
/// not only the outputs: after 5 minutes of PRBS the field is within 5 mK
/// of the full model's in every cell; and the exact integrator is
/// consistent with itself: one step of 2 dt equals two steps of dt.
#[test]
fn reconstructed_field_and_step_consistency() {
    let rig = RigParams::default();
    let op = operator(&rig, 30, 30);
    let (m, _) = ReducedModel::build(&op, &[], &ReducedParams::default()).unwrap();
    let ws = signal("prbs", &op, (300.0 / DT) as usize);
    let mut st = make_stepper(&op, Method::CrankNicolson).unwrap();
    let mut s = op.initial_state();
    let mut src = vec![0.0; op.n_states()];
    let mut z = m.init(&s).unwrap();
    for w in &ws {
        op.source_into(w, &mut src).unwrap();
        for _ in 0..16 {
            st.step(&mut s, DT / 16.0, &src).unwrap();
        }
        m.step(&mut z, DT, w).unwrap();
    }
    let mut field = vec![0.0; op.n_states()];
    m.reconstruct(&z, &mut field).unwrap();
    let err = max_abs_diff(&field, &s);
    assert!(err < 5e-3, "reconstructed field off by {err} K");

    let w = ws[10];
    let (mut a, mut b) = (z.clone(), z.clone());
    m.step(&mut a, 2.0 * DT, &w).unwrap();
    m.step(&mut b, DT, &w).unwrap();
    m.step(&mut b, DT, &w).unwrap();
    assert!(max_abs_diff(a.coords(), b.coords()) < 1e-12);
}

/// Physics: the reduced model is exactly linear and time invariant, so its
/// unit responses (Method::Reduced) superpose to its direct run; and they
/// agree with the full model's unit responses to within the model error.
#[test]
fn reduced_unit_responses_superpose_and_match_the_full_ones() {
    let rig = lumped_rig();
    let op = operator(&rig, 24, 24);
    let outs = centre_probes(&rig, &op);
    let times: Vec<f64> = (1..=200).map(|k| k as f64 * 0.5).collect();
    let sr = unit_responses(&op, Method::Reduced, 0.5, &times, &outs).unwrap();
    let sf = unit_responses(&op, Method::Bdf2, 0.01, &times, &outs).unwrap();
    let (m, _) = ReducedModel::build(&op, &outs, &ReducedParams::default()).unwrap();
    let mut w = [0.0; N_INPUTS];
    w[3] = 0.7;
    w[12] = -0.4;
    w[16] = 2.0;
    w[17] = 0.3;
    let mut z = m.init(&vec![0.0; op.n_states()]).unwrap();
    let mut y = vec![0.0; outs.len()];
    let mut sup = vec![0.0; times.len()];
    for (ti, _) in times.iter().enumerate() {
        m.step(&mut z, 0.5, &w).unwrap();
        m.outputs(&z, &mut y);
        for o in 0..outs.len() {
            sr.superpose(&w, o, &mut sup);
            assert!((sup[ti] - y[o]).abs() < 1e-10);
        }
    }
    let mut worst = 0.0f64;
    for k in 0..N_INPUTS {
        for o in 0..outs.len() {
            worst = worst.max(max_abs_diff(sr.response(k, o), sf.response(k, o)));
        }
    }
    assert!(worst < 2e-3, "reduced vs full unit responses differ by {worst}");
}

/// The reduced method behind the full-state Stepper interface follows the
/// full model on a run of PRBS inputs.
#[test]
fn reduced_stepper_follows_the_full_model() {
    let rig = RigParams::default();
    let op = operator(&rig, 20, 20);
    let mut red = make_stepper(&op, Method::Reduced).unwrap();
    let mut full = make_stepper(&op, Method::Bdf2).unwrap();
    let ws = signal("prbs", &op, 600);
    let (mut a, mut b) = (op.initial_state(), op.initial_state());
    let mut src = vec![0.0; op.n_states()];
    for w in &ws {
        op.source_into(w, &mut src).unwrap();
        red.step(&mut a, DT, &src).unwrap();
        for _ in 0..8 {
            full.step(&mut b, DT / 8.0, &src).unwrap();
        }
    }
    let err = max_abs_diff(&a, &b);
    assert!(err < 5e-3, "reduced stepper off by {err} K");
}
