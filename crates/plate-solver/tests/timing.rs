//! Timings (not tests: run with `--ignored --nocapture`; they never gate CI).
//! Ratios are measured side by side in one run, best of several rounds.
// Tests may unwrap: a failure is a test failure with its message.
#![allow(clippy::unwrap_used)]
mod common;

use std::time::Instant;

/// CPU time of this thread, s (from /proc/thread-self/schedstat, ns), so
/// that other jobs on the shared cores do not inflate the numbers; falls
/// back to wall time.
struct Clock(Option<u64>, Instant);
fn cpu_ns() -> Option<u64> {
    std::fs::read_to_string("/proc/thread-self/schedstat").ok()?.split_whitespace().next()?.parse().ok()
}
impl Clock {
    fn start() -> Self {
        Clock(cpu_ns(), Instant::now())
    }
    fn secs(&self) -> f64 {
        match (self.0, cpu_ns()) {
            (Some(a), Some(b)) => (b - a) as f64 * 1e-9,
            _ => self.1.elapsed().as_secs_f64(),
        }
    }
}

use common::*;
use faer::linalg::solvers::SolveCore;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMat, Triplet};
use faer::{Conj, MatMut, Side};
use plate_solver::{CrankNicolson, Stepper, StepperParams};

/// Crank-Nicolson on plate16 at 80x80, dt = 0.1 s, 600 s: time per step,
/// next to a plain faer sparse Cholesky solve of the same matrix.
#[test]
#[ignore]
fn time_crank_nicolson_plate16_80x80() {
    let rig = plate16_rig();
    let op = operator(&rig, 80, 80);
    let dt = 0.1;
    let mut cn = CrankNicolson::new(&op, &StepperParams::default()).unwrap();
    let w = plate16_inputs();
    let mut s = vec![0.0; op.n_states()];
    op.source_into(&w, &mut s).unwrap();
    let t0 = Instant::now();
    cn.prepare(dt).unwrap();
    let fact = t0.elapsed();

    // The same matrix 2C/dt + K through faer's high-level API.
    let k = op.stiffness();
    let mut trip = Vec::new();
    for j in 0..k.ncols() {
        for (i, v) in k.row_idx_of_col(j).zip(k.val_of_col(j)) {
            trip.push(Triplet::new(i, j, *v));
        }
        trip.push(Triplet::new(j, j, 2.0 / dt * op.capacity_j_per_k()[j]));
    }
    let m = SparseColMat::<usize, f64>::try_new_from_triplets(k.nrows(), k.ncols(), &trip).unwrap();
    let sym = SymbolicLlt::try_new(m.symbolic(), Side::Lower).unwrap();
    let llt = Llt::try_new_with_symbolic(sym, m.as_ref(), Side::Lower).unwrap();
    let mut x = s.clone();

    let steps = 6000;
    let (mut best_cn, mut best_faer) = (f64::INFINITY, f64::INFINITY);
    let mut t = op.initial_state();
    for _round in 0..3 {
        t = op.initial_state();
        let c = Clock::start();
        for _ in 0..steps {
            cn.step(&mut t, dt, &s).unwrap();
        }
        best_cn = best_cn.min(c.secs() / steps as f64);
        let c = Clock::start();
        for _ in 0..steps / 2 {
            llt.solve_in_place_with_conj(Conj::No, MatMut::from_column_major_slice_mut(&mut x, k.nrows(), 1));
        }
        best_faer = best_faer.min(c.secs() / (steps / 2) as f64);
    }
    let mean = t.iter().sum::<f64>() / t.len() as f64;
    println!(
        "CN 80x80 dt 0.1 s x 6000 steps: {:.1} us/step (best of 3; factorization {:.1} ms, factor {:?}); \
         faer Llt solve alone: {:.1} us; mean T at 600 s {mean:.6}",
        best_cn * 1e6,
        fact.as_secs_f64() * 1e3,
        cn.factor_structure(),
        best_faer * 1e6
    );
}

/// The reduced model's time loop: 16 patch-centre outputs, 30 minutes at
/// 8.7 Hz (15,660 steps), inputs changing at every frame (the worst case:
/// the forcing is recomputed every step) and held for 20 frames.
#[test]
#[ignore]
fn time_reduced_model_30_minutes() {
    use plate_model::RigParams;
    use plate_solver::{ReducedModel, ReducedParams};
    for n in [40usize, 80] {
        let rig = RigParams::default();
        let op = operator(&rig, n, n);
        let outs = centre_probes(&rig, &op);
        let c = Clock::start();
        let (m, info) = ReducedModel::build(&op, &outs, &ReducedParams::default()).unwrap();
        let build = c.secs();
        let steps = 15_660;
        let dt = 1.0 / 8.7;
        let ws: Vec<_> = (0..steps)
            .map(|k| {
                let mut w = op.rest_inputs();
                for p in 0..16 {
                    w[p] = ((k * 7 + p * 13) % 17) as f64 / 8.0 - 1.0;
                }
                w
            })
            .collect();
        let mut y = vec![0.0; 16];
        let mut acc = 0.0;
        for (label, hold) in [("every frame", 1usize), ("every 20 frames", 20)] {
            let mut best = f64::INFINITY;
            for _ in 0..5 {
                let mut z = m.init(&op.initial_state()).unwrap();
                let c = Clock::start();
                for k in 0..steps {
                    m.step(&mut z, dt, &ws[k / hold * hold]).unwrap();
                    m.outputs(&z, &mut y);
                    acc += y[k % 16];
                }
                best = best.min(c.secs());
            }
            println!(
                "reduced {n}x{n}: dim {}, build {:.0} ms; 15,660 steps with 16 outputs, inputs changing {label}: \
                 {:.2} ms ({:.0}x real time)",
                info.dim,
                build * 1e3,
                best * 1e3,
                1800.0 / best
            );
        }
        assert!(acc.is_finite());
    }
}
