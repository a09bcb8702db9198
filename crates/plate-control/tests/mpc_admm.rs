//! The ADMM on the MPC's condensed QP against the interior-point solver it
//! replaced (Clarabel, solved to 1e-9): the same optimum on the plain
//! problem and on a soft band, for states drawn at random; a warm start
//! from the last frame's solution takes far fewer iterations than a cold
//! one; a hard band that cannot be met is reported infeasible.

mod common;

use common::qp::{data, max_violation, objective, reference};
use common::scenario;
use faer::Mat;
use plate_control::mpc_admm::{Admm, AdmmSettings, AdmmStatus};
use plate_control::mpc_qp::{BandSpec, MpcQp, QpSpec};
use plate_control::{DiscretePlant, PlantOptions};
use plate_model::N_PATCHES;

/// A 20 x 20 plate16-like plant, 20 modes, horizon 10 x 5 frames, 4 moves,
/// limits +-1 W, a rate limit, and optionally a band on 4 cells.
fn problem(band: Option<(f64, bool)>) -> (DiscretePlant, MpcQp) {
    let s = scenario();
    let cells: Vec<usize> = vec![0, 105, 210, 399];
    let (plant, cr) =
        DiscretePlant::from_scenario_with_cells(&s, &PlantOptions { n_modes: 20 }, &cells).expect("plant");
    let r = plant.n_states();
    let spec = QpSpec {
        horizon: 10,
        block_frames: 5,
        move_blocks: 4,
        q_points_per_k2: 1.0,
        q_uniformity_per_k2: 20.0,
        r_per_w2: 0.02,
        r_rate_per_w2: 0.0,
        terminal: Mat::<f64>::identity(r, r),
        limits_w: [(-1.0, 1.0); N_PATCHES],
        rate_w_per_frame: Some([0.2; N_PATCHES]),
        band: band.map(|(band_k, hard)| BandSpec {
            band_k,
            hard,
            penalty_per_k: 1e3,
            penalty_per_k2: 1e4,
            every_blocks: 1,
            until_step: Some(3),
            rows: cr.rows.clone(),
            rest_c: cr.rest_c.clone(),
        }),
    };
    let qp = MpcQp::new(&plant, spec);
    (plant, qp)
}

/// The linear cost at rest (the band's slack penalty, when soft).
fn setup_q(qp: &MpcQp) -> Vec<f64> {
    let r = qp.spec().terminal.nrows();
    let zero = [0.0; N_PATCHES];
    qp.linear_cost(&vec![0.0; r], &zero, &vec![0.0; r], &zero, &zero)
}

fn settings() -> AdmmSettings {
    AdmmSettings { eps_abs: 1e-6, eps_rel: 1e-6, max_iter: 20_000, ..AdmmSettings::default() }
}

#[test]
fn the_admm_reaches_the_interior_point_optimum_on_the_plain_and_the_soft_band_qp() {
    for band in [None, Some((0.05, false))] {
        let (plant, qp) = problem(band);
        let mut admm = Admm::new(&qp.p, qp.a.clone(), &setup_q(&qp), settings()).expect("setup");
        let mut seed = 11;
        for case in 0..5 {
            let (q, b) = data(&qp, plant.n_states(), &mut seed);
            let out = admm.solve(&q, &b).expect("solves");
            assert_eq!(out.status, AdmmStatus::Solved, "band {band:?} case {case}: {out:?}");
            let (z_ref, obj_ref) = reference(&qp, &q, &b);
            let z = admm.x();
            let obj = objective(&qp, &q, &z);
            let scale = obj_ref.abs().max(1.0);
            assert!((obj - obj_ref).abs() <= 1e-4 * scale, "band {band:?} case {case}: {obj} vs {obj_ref}");
            assert!(max_violation(&qp, &z, &b) <= 1e-4, "band {band:?} case {case}: violates the rows");
            let du = (0..N_PATCHES).map(|p| (z[p] - z_ref[p]).abs()).fold(0.0, f64::max);
            assert!(du <= 2e-3, "band {band:?} case {case}: first move off by {du} W");
        }
    }
}

#[test]
fn a_warm_start_from_the_last_frame_needs_fewer_iterations_than_a_cold_one() {
    let (plant, qp) = problem(Some((0.05, false)));
    let r = plant.n_states();
    let mut seed = 5;
    let (q, b) = data(&qp, r, &mut seed);
    // The next frame: the same problem, slightly moved.
    let q2: Vec<f64> = q.iter().map(|v| v * 1.01).collect();
    let mut warm = Admm::new(&qp.p, qp.a.clone(), &setup_q(&qp), settings()).expect("setup");
    assert_eq!(warm.solve(&q, &b).expect("solves").status, AdmmStatus::Solved);
    let w = warm.solve(&q2, &b).expect("solves");
    let mut cold = Admm::new(&qp.p, qp.a.clone(), &setup_q(&qp), settings()).expect("setup");
    let c = cold.solve(&q2, &b).expect("solves");
    assert_eq!((w.status, c.status), (AdmmStatus::Solved, AdmmStatus::Solved));
    assert!(2 * w.iterations <= c.iterations, "warm {} vs cold {} iterations", w.iterations, c.iterations);
}

#[test]
fn a_hard_band_below_what_the_free_response_allows_is_primal_infeasible() {
    let (plant, qp) = problem(Some((0.0, true)));
    let r = plant.n_states();
    // A plate far from uniform now: its first band step cannot be within 0 K.
    let x0: Vec<f64> = (0..r).map(|i| if i == 1 { 30.0 } else { 0.0 }).collect();
    let zero = [0.0; N_PATCHES];
    let q = qp.linear_cost(&x0, &zero, &vec![0.0; r], &zero, &zero);
    let b = qp.rhs(&x0, &zero, &zero);
    let mut admm = Admm::new(&qp.p, qp.a.clone(), &setup_q(&qp), settings()).expect("setup");
    let out = admm.solve(&q, &b).expect("runs");
    assert_eq!(out.status, AdmmStatus::PrimalInfeasible, "{out:?}");
}
