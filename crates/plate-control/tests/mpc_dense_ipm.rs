//! The MPC's QP stages behind the warm ADMM, against Clarabel solved to
//! 1e-9: the dense interior point (the stage for a soft band's frames) on
//! the study's band penalty (1e5 per K on the slack, 1e4 per K^2) and on a
//! milder one, for random states where the band is active; and the ADMM's
//! polishing, which when it is kept is the optimum itself.

mod common;

use common::qp::{data, lcg, max_violation, objective, reference};
use common::scenario;
use faer::Mat;
use plate_control::mpc_admm::{Admm, AdmmSettings, AdmmStatus};
use plate_control::mpc_dense_ipm::DenseIpm;
use plate_control::mpc_qp::{BandSpec, MpcQp, QpSpec};
use plate_control::mpc_solve::QpSolver;
use plate_control::{DiscretePlant, PlantOptions};
use plate_model::N_PATCHES;

/// A 20 x 20 plate16-like plant, 20 modes, horizon 10 x 5 frames, 4 moves,
/// limits +-1 W, a rate limit, and optionally a soft 0.05 K band on 4
/// cells over steps 1..3 with the slack penalties given.
fn problem(band_penalty: Option<(f64, f64)>) -> (usize, MpcQp) {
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
        band: band_penalty.map(|(per_k, per_k2)| BandSpec {
            band_k: 0.05,
            hard: false,
            penalty_per_k: per_k,
            penalty_per_k2: per_k2,
            every_blocks: 1,
            until_step: Some(3),
            rows: cr.rows.clone(),
            rest_c: cr.rest_c.clone(),
        }),
    };
    (r, MpcQp::new(&plant, spec))
}

#[test]
fn the_dense_interior_point_reaches_clarabels_optimum_where_the_soft_band_is_active() {
    for penalty in [(1e5, 1e4), (1e3, 1e4)] {
        let (r, qp) = problem(Some(penalty));
        let mut ipm = DenseIpm::new(&qp.p, &qp.a);
        let nv = 16 * 4;
        let mut seed = 11;
        for case in 0..6 {
            let (q, b) = data(&qp, r, &mut seed);
            let (z_ref, obj_ref) = reference(&qp, &q, &b);
            // The band is active here: the first band step's slack is positive.
            assert!(
                z_ref[nv + 2] > 1e-3,
                "{penalty:?} case {case}: slack {} (band not active)",
                z_ref[nv + 2]
            );
            let (z, y, it) = ipm.solve(&q, &b).unwrap_or_else(|e| panic!("{penalty:?} case {case}: {e}"));
            assert!(it <= 40, "{penalty:?} case {case}: {it} iterations");
            assert!(y.iter().all(|v| *v >= 0.0), "{penalty:?} case {case}: a negative dual");
            let obj = objective(&qp, &q, &z);
            assert!(
                (obj - obj_ref).abs() <= 1e-7 * obj_ref.abs().max(1.0),
                "{penalty:?} case {case}: objective {obj} vs {obj_ref}"
            );
            assert!(max_violation(&qp, &z, &b) <= 1e-7, "{penalty:?} case {case}: violates the rows");
            let du = (0..N_PATCHES).map(|p| (z[p] - z_ref[p]).abs()).fold(0.0, f64::max);
            assert!(du <= 1e-6, "{penalty:?} case {case}: first move off by {du} W");
        }
    }
}

#[test]
fn a_polished_admm_solution_is_the_interior_point_optimum() {
    // The plain QP with the MPC's budget: solves that polishing finished
    // must be the optimum to 2e-5 W in every move (the ADMM's own stop is
    // at ~1e-3 W, tests/mpc_admm.rs).
    let (r, qp) = problem(None);
    let zero = [0.0; N_PATCHES];
    let q_setup = qp.linear_cost(&vec![0.0; r], &zero, &vec![0.0; r], &zero, &zero);
    let settings = AdmmSettings { max_iter: 400, ..AdmmSettings::default() };
    let mut seed = 3;
    let mut polished = 0;
    for case in 0..12 {
        let mut admm = Admm::new(&qp.p, qp.a.clone(), &q_setup, settings).expect("setup");
        let (q, b) = data(&qp, r, &mut seed);
        let out = admm.solve(&q, &b).expect("runs");
        if !out.polished {
            continue;
        }
        polished += 1;
        assert_eq!(out.status, AdmmStatus::Solved, "case {case}: {out:?}");
        let (z_ref, _) = reference(&qp, &q, &b);
        let z = admm.x();
        assert!(max_violation(&qp, &z, &b) <= 1e-7, "case {case}: violates the rows");
        let dz = z.iter().zip(&z_ref).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(dz <= 2e-5, "case {case}: polished solution off by {dz} W");
    }
    assert!(polished >= 3, "only {polished} of 12 cold solves were polished");
}

#[test]
fn frames_with_the_soft_band_active_go_to_the_interior_point_and_keep_its_optimum() {
    // Consecutive frames of a state drifting slowly, the study's band
    // penalty: after a frame the interior point planned with the band
    // active, the next skips the ADMM (0 iterations) and starts the
    // interior point from that plan; every plan is Clarabel's optimum.
    let (r, qp) = problem(Some((1e5, 1e4)));
    let mut solver = QpSolver::new(&qp).expect("setup");
    let mut seed = 11;
    let x0: Vec<f64> = (0..r).map(|_| 2.0 * lcg(&mut seed)).collect();
    let x_ss: Vec<f64> = (0..r).map(|_| 3.0 * lcg(&mut seed)).collect();
    let d: [f64; N_PATCHES] = std::array::from_fn(|_| 0.1 * lcg(&mut seed));
    let u_ss: [f64; N_PATCHES] = std::array::from_fn(|_| 0.5 + 0.2 * lcg(&mut seed));
    let drift: Vec<f64> = (0..r).map(|_| 0.01 * lcg(&mut seed)).collect();
    let (mut skipped, mut u_prev) = (0, [0.0; N_PATCHES]);
    for frame in 0..8 {
        let x: Vec<f64> = x0.iter().zip(&drift).map(|(a, v)| a + frame as f64 * v).collect();
        let (q, b) = (qp.linear_cost(&x, &d, &x_ss, &u_ss, &u_prev), qp.rhs(&x, &d, &u_prev));
        let (z, info) = solver.solve(&q, &b).unwrap_or_else(|e| panic!("frame {frame}: {e}"));
        let (z_ref, _) = reference(&qp, &q, &b);
        assert!(z_ref[16 * 4 + 2] > 1e-3, "frame {frame}: the band is not active");
        let du = (0..N_PATCHES).map(|p| (z[p] - z_ref[p]).abs()).fold(0.0, f64::max);
        assert!(du <= 1e-6, "frame {frame}: first move off by {du} W ({info:?})");
        if info.iterations == 0 {
            assert!(
                info.dense_interior_point,
                "frame {frame}: skipped the ADMM but not by the interior point"
            );
            skipped += 1;
        }
        u_prev = std::array::from_fn(|p| z[p]);
    }
    assert!(skipped >= 6, "the ADMM was skipped on {skipped} of 7 frames after the first");
}
