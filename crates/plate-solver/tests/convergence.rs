//! Observed orders of convergence in space and in time.
// Tests may unwrap: a failure is a test failure with its message.
#![allow(clippy::unwrap_used)]
mod common;

use common::*;
use plate_model::{Grid, RigParams};
use plate_solver::{
    BackwardEuler, Bdf2, CrankNicolson, ExplicitEuler, Method, Operator, Stepper, StepperParams, make_stepper,
};

const L: f64 = 0.1;

fn sci(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x:.3e}")).collect::<Vec<_>>().join(" ")
}
const ALPHA: f64 = 167.0 / (2700.0 * 896.0);
const MU: f64 = 15.0 / (2700.0 * 896.0 * 0.003);
const SIGMA0: f64 = 0.012;
const X0: [f64; 2] = [0.041, 0.058];

/// The exact continuous solution for a Gaussian bump on the insulated
/// square with uniform face loss: the free-space heat kernel, reflected in
/// the edges (method of images gives the Neumann problem exactly),
/// damped by the loss: 25 + 3 e^{-mu t} (s0^2/s^2) sum_images
/// exp(-|x - x_img|^2 / (2 s^2)), s^2 = s0^2 + 2 alpha t.
fn gaussian(x: f64, y: f64, t: f64) -> f64 {
    let s2 = SIGMA0 * SIGMA0 + 2.0 * ALPHA * t;
    let axis = |u: f64, u0: f64| -> f64 {
        let mut acc = 0.0;
        for k in -3i32..=3 {
            let shift = 2.0 * L * k as f64;
            acc += (-(u - u0 - shift).powi(2) / (2.0 * s2)).exp()
                + (-(u + u0 - shift).powi(2) / (2.0 * s2)).exp();
        }
        acc
    };
    25.0 + 3.0 * (-MU * t).exp() * (SIGMA0 * SIGMA0 / s2) * axis(x, X0[0]) * axis(y, X0[1])
}

/// Physics: the 5-point finite-volume operator with harmonic face
/// conductances is second order in space: a smooth Gaussian bump spreading
/// and decaying on the insulated plate (exact image solution above) is
/// reproduced at 5 fixed points with an error that falls by 4 per halving
/// of dx (observed order 2 +- 0.1 on 20, 40, 80 cells; 10 cells, under
/// one bump width, are not yet asymptotic). The time error
/// is kept negligible (BDF2, dt = 0.005 s, order 2 in time).
#[test]
fn observed_order_in_space_is_two() {
    let rig = plate16_rig();
    let t_end: f64 = 20.0;
    let points = [[0.041, 0.058], [0.0125, 0.0125], [0.07, 0.03], [0.09, 0.09], [0.05, 0.05]];
    let mut errs = Vec::new();
    for n in [20usize, 40, 80] {
        let op = operator(&rig, n, n);
        let g = *op.grid();
        let mut s: Vec<f64> = (0..g.n_cells())
            .map(|c| {
                let [x, y] = g.cell_centre_m(c % n, c / n);
                gaussian(x, y, 0.0)
            })
            .collect();
        let mut st = make_stepper(&op, Method::Bdf2).unwrap();
        let mut src = vec![0.0; op.n_states()];
        op.source_into(&op.rest_inputs(), &mut src).unwrap();
        let dt: f64 = 0.005;
        for _ in 0..(t_end / dt).round() as usize {
            st.step(&mut s, dt, &src).unwrap();
        }
        let e = points
            .iter()
            .map(|p| (g.interpolate(&s, p[0], p[1]) - gaussian(p[0], p[1], t_end)).abs())
            .fold(0.0, f64::max);
        errs.push(e);
    }
    for w in 0..2 {
        let p = order(errs[w], errs[w + 1], 2.0, 1.0);
        eprintln!(
            "space: n {} -> {}: errors {:.3e} -> {:.3e}, order {p:.3}",
            20 << w,
            40 << w,
            errs[w],
            errs[w + 1]
        );
        assert!((p - 2.0).abs() < 0.1, "observed order in space {p} (errors {errs:?})");
    }
}

/// Cell-centred cosine vector: an exact eigenvector of the insulated-edge
/// 5-point operator with uniform k and h (a discrete cosine mode).
fn mode(g: &Grid, m: usize, k: usize) -> Vec<f64> {
    use std::f64::consts::PI;
    (0..g.n_cells())
        .map(|c| {
            let (i, j) = (c % g.nx, c / g.nx);
            (m as f64 * PI * (i as f64 + 0.5) / g.nx as f64).cos()
                * (k as f64 * PI * (j as f64 + 0.5) / g.ny as f64).cos()
        })
        .collect()
}

/// A smooth problem with an exact semi-discrete solution: the initial
/// field and a per-cell source are combinations of discrete cosine modes
/// v (K v = lambda C v), so each mode amplitude obeys a' = -lambda a + b:
/// a(t) = a0 e^{-lambda t} + b/lambda (1 - e^{-lambda t}).
struct ModeProblem {
    op: Operator,
    modes: Vec<(Vec<f64>, f64, f64, f64)>, // (v, lambda, a0, b)
}

impl ModeProblem {
    fn new() -> Self {
        let rig = plate16_rig();
        let op = operator(&rig, 16, 12);
        let g = *op.grid();
        let cap = op.capacity_j_per_k().to_vec();
        let mut modes = Vec::new();
        for (m, k, a0, b) in
            [(1usize, 0usize, 2.0, 0.0), (1, 2, 1.5, 0.01), (2, 1, 0.0, 0.02), (0, 1, -1.0, 0.0)]
        {
            let v = mode(&g, m, k);
            let mut kv = vec![0.0; v.len()];
            op.apply_stiffness(&v, &mut kv).unwrap();
            let lambda = v.iter().zip(&kv).map(|(a, b)| a * b).sum::<f64>()
                / v.iter().zip(&cap).map(|(a, c)| a * a * c).sum::<f64>();
            // It really is an eigenvector of C^-1 K.
            let res = kv
                .iter()
                .zip(&v)
                .zip(&cap)
                .map(|((kv, v), c)| (kv - lambda * c * v).abs())
                .fold(0.0, f64::max);
            assert!(
                res < 1e-10 * kv.iter().map(|x| x.abs()).fold(0.0, f64::max),
                "mode ({m},{k}) residual {res}"
            );
            modes.push((v, lambda, a0, b));
        }
        Self { op, modes }
    }

    fn initial(&self) -> Vec<f64> {
        let mut s = vec![25.0; self.op.n_states()];
        for (v, _, a0, _) in &self.modes {
            s.iter_mut().zip(v).for_each(|(s, v)| *s += a0 * v);
        }
        s
    }

    /// B w at rest (ambient 25 holds the uniform part) plus C v b.
    fn source(&self) -> Vec<f64> {
        let mut src = vec![0.0; self.op.n_states()];
        self.op.source_into(&self.op.rest_inputs(), &mut src).unwrap();
        let cap = self.op.capacity_j_per_k();
        for (v, _, _, b) in &self.modes {
            for i in 0..src.len() {
                src[i] += cap[i] * v[i] * b;
            }
        }
        src
    }

    fn exact(&self, t: f64) -> Vec<f64> {
        let mut s = vec![25.0; self.op.n_states()];
        for (v, l, a0, b) in &self.modes {
            let a = a0 * (-l * t).exp() + b / l * (-(-l * t).exp_m1());
            s.iter_mut().zip(v).for_each(|(s, v)| *s += a * v);
        }
        s
    }

    fn error(&self, st: &mut dyn Stepper, dt: f64, t_end: f64) -> f64 {
        let mut s = self.initial();
        let src = self.source();
        for _ in 0..(t_end / dt).round() as usize {
            st.step(&mut s, dt, &src).unwrap();
        }
        max_abs_diff(&s, &self.exact(t_end))
    }
}

/// Physics: on a smooth problem (exact semi-discrete solution above) the
/// time error falls as dt^p with p = 1 for backward Euler, 2 for
/// Crank-Nicolson and 2 for BDF2 (its backward Euler start does not spoil
/// the order), observed over dt = 2, 1, 0.5, 0.25 s to t = 20 s.
#[test]
fn observed_orders_in_time_of_the_implicit_steppers() {
    let pb = ModeProblem::new();
    let params = StepperParams::default();
    for (name, expected) in [("backward_euler", 1.0), ("crank_nicolson", 2.0), ("bdf2", 2.0)] {
        let mut errs = Vec::new();
        let dts = [2.0, 1.0, 0.5, 0.25];
        for &dt in &dts {
            let mut st: Box<dyn Stepper> = match name {
                "backward_euler" => Box::new(BackwardEuler::new(&pb.op, &params).unwrap()),
                "crank_nicolson" => Box::new(CrankNicolson::new(&pb.op, &params).unwrap()),
                _ => Box::new(Bdf2::new(&pb.op, &params).unwrap()),
            };
            errs.push(pb.error(st.as_mut(), dt, 20.0));
        }
        let p = order(errs[2], errs[3], dts[2], dts[3]);
        let p0 = order(errs[0], errs[1], dts[0], dts[1]);
        eprintln!("time: {name}: errors {}, orders {p0:.3} .. {p:.3}", sci(&errs));
        assert!((p - expected).abs() < 0.1, "{name}: observed order {p}, expected {expected} ({errs:?})");
    }
}

/// Physics: explicit Euler is first order in its sub-step h (the step the
/// stability limit forces), observed by shrinking the safety factor,
/// which shrinks h at fixed dt.
#[test]
fn observed_order_in_time_of_explicit_euler() {
    let pb = ModeProblem::new();
    let mut errs = Vec::new();
    let mut hs = Vec::new();
    for safety in [0.8, 0.4, 0.2, 0.1] {
        let params = StepperParams { explicit_safety: safety, ..StepperParams::default() };
        let mut st = ExplicitEuler::new(&pb.op, &params).unwrap();
        let dt = 1.0;
        hs.push(dt / st.substeps(dt) as f64);
        errs.push(pb.error(&mut st, dt, 20.0));
    }
    let p = order(errs[2], errs[3], hs[2], hs[3]);
    eprintln!("time: explicit_euler: sub-steps {hs:.4?}, errors {}, order {p:.3}", sci(&errs));
    assert!((p - 1.0).abs() < 0.1, "explicit Euler observed order {p}");
}

/// Physics: explicit Euler with the automatic sub-step stays stable for a
/// step far beyond the stability limit (and so agrees with an implicit
/// solution), which a single step of that size would not.
#[test]
fn explicit_euler_substeps_keep_it_stable() {
    let rig = RigParams::default();
    let op = operator(&rig, 40, 40);
    let mut ex = ExplicitEuler::new(&op, &StepperParams::default()).unwrap();
    let mut be = BackwardEuler::new(&op, &StepperParams::default()).unwrap();
    let dt = 2.0;
    assert!(ex.substeps(dt) >= 50, "the test needs a step far above the limit");
    let mut w = op.rest_inputs();
    w[5] = 1.0;
    let mut src = vec![0.0; op.n_states()];
    op.source_into(&w, &mut src).unwrap();
    let (mut a, mut b) = (op.initial_state(), op.initial_state());
    for _ in 0..30 {
        ex.step(&mut a, dt, &src).unwrap();
    }
    for _ in 0..3000 {
        be.step(&mut b, dt / 100.0, &src).unwrap();
    }
    let diff = max_abs_diff(&a, &b);
    assert!(diff < 0.01, "explicit vs fine implicit: {diff} K");
}

/// Physics: the variable-step BDF2 formula keeps second order when the
/// step changes at every step (steps alternating 1.2 h and 0.8 h, ratios
/// 2/3 and 3/2); a fixed-coefficient BDF2 would drop to first order here.
#[test]
fn variable_step_bdf2_keeps_second_order() {
    let pb = ModeProblem::new();
    let mut errs = Vec::new();
    let hs = [1.0, 0.5, 0.25];
    for &h in &hs {
        let mut st = Bdf2::new(&pb.op, &StepperParams::default()).unwrap();
        let mut s = pb.initial();
        let src = pb.source();
        let pairs = (20.0 / (2.0 * h)) as usize;
        for _ in 0..pairs {
            st.step(&mut s, 1.2 * h, &src).unwrap();
            st.step(&mut s, 0.8 * h, &src).unwrap();
        }
        errs.push(max_abs_diff(&s, &pb.exact(20.0)));
    }
    let p = order(errs[1], errs[2], hs[1], hs[2]);
    eprintln!("time: bdf2 variable steps: errors {}, order {p:.3}", sci(&errs));
    assert!((p - 2.0).abs() < 0.1, "variable-step BDF2 observed order {p}");
}

/// Guards the BDF2 restart on a new source. Physics: under a zero-order
/// hold a source that changes at a step boundary puts a kink in T; BDF2's
/// two-step difference across the kink is first order (error half the jump
/// in dT/dt times dt), which cost ~8 mK at the patch centres for patches
/// switched by 1 W at 8.7 Hz with 8 steps per frame. With the restart
/// BDF2 agrees with Crank-Nicolson (16 steps per frame) within 1 mK.
#[test]
fn bdf2_restarts_when_the_source_changes() {
    let rig = RigParams::default();
    let op = operator(&rig, 20, 20);
    let outs = centre_probes(&rig, &op);
    let dt = 1.0 / 8.7;
    let mut cn = make_stepper(&op, Method::CrankNicolson).unwrap();
    let mut bdf = make_stepper(&op, Method::Bdf2).unwrap();
    let (mut a, mut b) = (op.initial_state(), op.initial_state());
    let mut src = vec![0.0; op.n_states()];
    let mut w = op.rest_inputs();
    let mut worst = 0.0f64;
    for k in 0..300 {
        for p in 0..16 {
            w[p] = if (k / 20 + p) % 3 == 0 { 1.0 } else { -1.0 };
        }
        op.source_into(&w, &mut src).unwrap();
        for _ in 0..16 {
            cn.step(&mut a, dt / 16.0, &src).unwrap();
        }
        for _ in 0..8 {
            bdf.step(&mut b, dt / 8.0, &src).unwrap();
        }
        for f in &outs {
            worst = worst
                .max((plate_solver::apply_functional(f, &a) - plate_solver::apply_functional(f, &b)).abs());
        }
    }
    assert!(worst < 1e-3, "BDF2 vs Crank-Nicolson at the patch centres: {worst} K");
}
