//! The condensed QP is the MPC's cost and band exactly: for arbitrary
//! moves, 1/2 z'Pz + q'z differs between two move sequences by what a
//! direct step-by-step simulation of the blocked prediction says (the
//! constant drops out), and the band rows give the simulated cells.

mod common;

use common::scenario;
use faer::Mat;
use plate_control::mpc_qp::{BandSpec, MpcQp, QpSpec};
use plate_control::{DiscretePlant, PlantOptions};
use plate_model::N_PATCHES;

const N_STEPS: usize = 7;
const BLOCK: usize = 5;
const MOVES: usize = 3;

fn lcg(seed: &mut u64) -> f64 {
    *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (*seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
}

/// The cost by simulation: steps of 1, BLOCK, BLOCK, ... frames; step k
/// uses move m(k); x weighted per step by its length in blocks, the last
/// by the terminal matrix.
#[allow(clippy::too_many_arguments)]
fn simulated_cost(
    plant: &DiscretePlant,
    spec: &QpSpec,
    u: &[[f64; N_PATCHES]],
    x0: &[f64],
    d: &[f64; N_PATCHES],
    x_ss: &[f64],
    u_ss: &[f64; N_PATCHES],
    u_prev: &[f64; N_PATCHES],
) -> (f64, Vec<Vec<f64>>) {
    let r = plant.n_states();
    let ctc = plant.c_points.transpose() * &plant.c_points;
    let mut x = x0.to_vec();
    let (mut j, mut states) = (0.0, Vec::new());
    for k in 0..N_STEPS {
        let len = if k == 0 { 1 } else { BLOCK };
        // The applied move holds over the first frame and the first block.
        let mv = if k <= 1 { 0 } else { 1 + (k - 2) * (MOVES - 1) / (N_STEPS - 2) };
        for _ in 0..len {
            for i in 0..r {
                x[i] = plant.decay[i] * x[i]
                    + (0..N_PATCHES).map(|p| plant.b_u[(i, p)] * (u[mv][p] + d[p])).sum::<f64>();
            }
        }
        states.push(x.clone());
        let e: Vec<f64> = (0..r).map(|i| x[i] - x_ss[i]).collect();
        let quad = |m: &dyn Fn(usize, usize) -> f64| {
            (0..r).map(|a| (0..r).map(|b| e[a] * m(a, b) * e[b]).sum::<f64>()).sum::<f64>()
        };
        let w_next = 1.0; // steps after the first are one block long
        j += if k + 1 == N_STEPS {
            quad(&|a, b| spec.terminal[(a, b)])
        } else {
            w_next
                * quad(&|a, b| {
                    spec.q_points_per_k2 * ctc[(a, b)] + spec.q_uniformity_per_k2 * plant.q_uniformity[(a, b)]
                })
        };
        let w_u = len as f64 / BLOCK as f64;
        j += spec.r_per_w2 * w_u * (0..N_PATCHES).map(|p| (u[mv][p] - u_ss[p]).powi(2)).sum::<f64>();
    }
    for mv in 0..MOVES {
        let before = if mv == 0 { u_prev } else { &u[mv - 1] };
        j += spec.r_rate_per_w2 * (0..N_PATCHES).map(|p| (u[mv][p] - before[p]).powi(2)).sum::<f64>();
    }
    (j, states)
}

fn qp_cost(qp: &MpcQp, q: &[f64], z: &[f64]) -> f64 {
    let mut j: f64 = q.iter().zip(z).map(|(a, b)| a * b).sum();
    let p = &qp.p;
    for row in 0..p.nrows() {
        for col in 0..p.ncols() {
            j += 0.5 * p[(row, col)] * z[row] * z[col];
        }
    }
    j
}

#[test]
fn the_condensed_cost_and_band_rows_equal_a_direct_simulation_of_the_blocked_prediction() {
    let s = scenario();
    let cells: Vec<usize> = vec![0, 37, 210, 399];
    let (plant, cr) =
        DiscretePlant::from_scenario_with_cells(&s, &PlantOptions { n_modes: 20 }, &cells).expect("plant");
    let r = plant.n_states();
    let mut seed = 3;
    let terminal = {
        let m = Mat::from_fn(r, r, |_, _| lcg(&mut seed));
        &m * m.transpose() + Mat::<f64>::identity(r, r)
    };
    let spec = QpSpec {
        horizon: N_STEPS,
        block_frames: BLOCK,
        move_blocks: MOVES,
        q_points_per_k2: 1.3,
        q_uniformity_per_k2: 17.0,
        r_per_w2: 0.02,
        r_rate_per_w2: 0.5,
        terminal,
        limits_w: [(-1.0, 1.0); N_PATCHES],
        rate_w_per_frame: None,
        band: Some(BandSpec {
            band_k: 0.1,
            hard: true,
            penalty_per_k: 0.0,
            penalty_per_k2: 0.0,
            every_blocks: 1,
            until_step: None,
            rows: cr.rows.clone(),
            rest_c: cr.rest_c.clone(),
        }),
    };
    let qp = MpcQp::new(&plant, spec.clone());
    assert_eq!(qp.n_moves(), MOVES);
    let rand16 = |seed: &mut u64| -> [f64; N_PATCHES] { std::array::from_fn(|_| lcg(seed)) };
    let x0: Vec<f64> = (0..r).map(|_| 3.0 * lcg(&mut seed)).collect();
    let x_ss: Vec<f64> = (0..r).map(|_| 3.0 * lcg(&mut seed)).collect();
    let (d, u_ss, u_prev) = (rand16(&mut seed), rand16(&mut seed), rand16(&mut seed));
    let q = qp.linear_cost(&x0, &d, &x_ss, &u_ss, &u_prev);
    let b = qp.rhs(&x0, &d, &u_prev);
    let moves: Vec<Vec<[f64; N_PATCHES]>> =
        (0..2).map(|_| (0..MOVES).map(|_| rand16(&mut seed)).collect()).collect();
    let z_of = |u: &[[f64; N_PATCHES]]| -> Vec<f64> {
        let mut z: Vec<f64> = u.iter().flatten().copied().collect();
        z.resize(qp.n_vars(), 0.0);
        z
    };
    let (j0, states0) = simulated_cost(&plant, &spec, &moves[0], &x0, &d, &x_ss, &u_ss, &u_prev);
    let (j1, _) = simulated_cost(&plant, &spec, &moves[1], &x0, &d, &x_ss, &u_ss, &u_prev);
    let (z0, z1) = (z_of(&moves[0]), z_of(&moves[1]));
    let dq = qp_cost(&qp, &q, &z0) - qp_cost(&qp, &q, &z1);
    assert!(((j0 - j1) - dq).abs() <= 1e-9 * j0.abs().max(1.0), "simulated {} vs QP {dq}", j0 - j1);

    // Band rows (hard band, max and min at 0): row c of step k reads
    // rows S_k U <= -(rest + rows free_k - rest mean), so A z - b is the
    // simulated cell above the cells' mean rest temperature.
    let rest_mean = cr.rest_c.iter().sum::<f64>() / cr.rest_c.len() as f64;
    let nc = cells.len();
    let limit_rows = 2 * N_PATCHES * MOVES;
    let mut az = vec![0.0; qp.n_rows()];
    qp.a.mul(&z0, &mut az);
    for (k, x) in states0.iter().enumerate() {
        let base = limit_rows + k * (2 * nc + 1);
        for c in 0..nc {
            let cell = cr.rest_c[c] - rest_mean + (0..r).map(|l| cr.rows[(c, l)] * x[l]).sum::<f64>();
            let from_qp = az[base + c] - b[base + c];
            assert!((cell - from_qp).abs() < 1e-9, "step {k} cell {c}: simulated {cell}, QP rows {from_qp}");
        }
    }
}
