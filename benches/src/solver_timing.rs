//! `--solver-timing`: the solver's own timings (moved here from
//! crates/plate-solver/tests/timing.rs, where they were ignored tests):
//! Crank-Nicolson on plate16 at 80 x 80 next to a plain faer sparse
//! Cholesky solve of the same matrix, and the reduced model's time loop
//! over 30 minutes at camera rate. Best of several rounds, on this
//! thread's CPU time, so that other jobs on shared cores inflate them
//! less. Printed only; they never gate anything.

use std::time::Instant;

use faer::linalg::solvers::SolveCore;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMat, Triplet};
use faer::{Conj, MatMut, Side};
use plate_model::{Grid, RigParams};
use plate_solver::{CrankNicolson, Operator, ReducedModel, ReducedParams, Stepper, StepperParams};

use crate::twin::{inputs_at, operator, scenario};
use crate::{Ctx, Res};

/// CPU time of this thread, s (from /proc/thread-self/schedstat, ns);
/// falls back to wall time.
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

/// Both timings.
pub fn run(ctx: &Ctx) -> Res<()> {
    crank_nicolson_80x80(ctx)?;
    reduced_30_minutes(ctx)
}

/// Crank-Nicolson on plate16 at 80x80, dt = 0.1 s, 600 s: time per step,
/// next to a plain faer sparse Cholesky solve of the same matrix.
fn crank_nicolson_80x80(ctx: &Ctx) -> Res<()> {
    let sc = scenario(&ctx.root.join("scenarios/plate16.toml"), &[])?;
    let op = operator(&sc, 80)?;
    let dt = 0.1;
    let mut cn = CrankNicolson::new(&op, &StepperParams::default())?;
    let w = inputs_at(&sc, &op, 0.0);
    let mut s = vec![0.0; op.n_states()];
    op.source_into(&w, &mut s)?;
    let t0 = Instant::now();
    cn.prepare(dt)?;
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
    let m = SparseColMat::<usize, f64>::try_new_from_triplets(k.nrows(), k.ncols(), &trip)
        .map_err(|e| format!("faer matrix: {e:?}"))?;
    let sym = SymbolicLlt::try_new(m.symbolic(), Side::Lower).map_err(|e| format!("faer symbolic: {e:?}"))?;
    let llt =
        Llt::try_new_with_symbolic(sym, m.as_ref(), Side::Lower).map_err(|e| format!("faer llt: {e:?}"))?;
    let mut x = s.clone();

    let steps = 6000;
    let (mut best_cn, mut best_faer) = (f64::INFINITY, f64::INFINITY);
    let mut t = op.initial_state();
    for _round in 0..ctx.reps.max(1) {
        t = op.initial_state();
        let c = Clock::start();
        for _ in 0..steps {
            cn.step(&mut t, dt, &s)?;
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
        "CN 80x80 dt 0.1 s x 6000 steps: {:.1} us/step (best of {}; factorization {:.1} ms, factor {:?}); \
         faer Llt solve alone: {:.1} us; mean T at 600 s {mean:.6}",
        best_cn * 1e6,
        ctx.reps.max(1),
        fact.as_secs_f64() * 1e3,
        cn.factor_structure(),
        best_faer * 1e6
    );
    Ok(())
}

/// The reduced model's time loop: 16 patch-centre outputs of the default
/// rig, 30 minutes at 8.7 Hz (15,660 steps), inputs changing at every
/// frame (the worst case: the forcing is recomputed every step) and held
/// for 20 frames.
fn reduced_30_minutes(ctx: &Ctx) -> Res<()> {
    for n in [40usize, 80] {
        let rig = RigParams::default();
        let op = Operator::new(&rig, &Grid::new(&rig.plate, n, n))?;
        let outs: Vec<_> =
            rig.patches.centres(&rig.plate).iter().map(|c| op.point_functional(c[0], c[1])).collect();
        let c = Clock::start();
        let (m, info) = ReducedModel::build(&op, &outs, &ReducedParams::default())?;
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
            for _ in 0..ctx.reps.max(1) {
                let mut z = m.init(&op.initial_state())?;
                let c = Clock::start();
                for k in 0..steps {
                    m.step(&mut z, dt, &ws[k / hold * hold])?;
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
        if !acc.is_finite() {
            return Err(format!("reduced {n}x{n}: the outputs are not finite").into());
        }
    }
    Ok(())
}
