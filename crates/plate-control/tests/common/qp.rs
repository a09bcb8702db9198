//! The QP tests' shared parts: a reproducible draw, Clarabel at 1e-9 as the
//! reference optimum, the objective and the largest row violation, and the
//! data of a random frame.

use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use plate_control::mpc_ipm::clarabel_matrices;
use plate_control::mpc_qp::MpcQp;
use plate_model::N_PATCHES;

/// A reproducible draw in [-0.5, 0.5).
pub fn lcg(seed: &mut u64) -> f64 {
    *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (*seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
}

/// Clarabel at 1e-9: the solution and the objective.
pub fn reference(qp: &MpcQp, q: &[f64], b: &[f64]) -> (Vec<f64>, f64) {
    let (p, a) = clarabel_matrices(qp);
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(1e-9)
        .tol_gap_rel(1e-9)
        .tol_feas(1e-9)
        .build()
        .expect("settings");
    let cones = [SupportedConeT::NonnegativeConeT(qp.n_rows())];
    let mut s = DefaultSolver::new(&p, q, &a, b, &cones, settings).expect("clarabel");
    s.solve();
    assert_eq!(s.solution.status, SolverStatus::Solved);
    (s.solution.x.clone(), s.solution.obj_val)
}

/// 1/2 z'Pz + q'z.
pub fn objective(qp: &MpcQp, q: &[f64], z: &[f64]) -> f64 {
    let n = qp.n_vars();
    let quad: f64 = (0..n).map(|i| (0..n).map(|j| z[i] * qp.p[(i, j)] * z[j]).sum::<f64>()).sum();
    0.5 * quad + q.iter().zip(z).map(|(a, b)| a * b).sum::<f64>()
}

/// The largest amount by which A z exceeds b.
pub fn max_violation(qp: &MpcQp, z: &[f64], b: &[f64]) -> f64 {
    let mut az = vec![0.0; qp.n_rows()];
    qp.a.mul(z, &mut az);
    az.iter().zip(b).map(|(a, b)| a - b).fold(0.0, f64::max)
}

/// q and b for a random state near a +6 K target.
pub fn data(qp: &MpcQp, r: usize, seed: &mut u64) -> (Vec<f64>, Vec<f64>) {
    let x0: Vec<f64> = (0..r).map(|_| 2.0 * lcg(seed)).collect();
    let x_ss: Vec<f64> = (0..r).map(|_| 3.0 * lcg(seed)).collect();
    let d: [f64; N_PATCHES] = std::array::from_fn(|_| 0.1 * lcg(seed));
    let u_ss: [f64; N_PATCHES] = std::array::from_fn(|_| 0.5 + 0.2 * lcg(seed));
    let u_prev: [f64; N_PATCHES] = std::array::from_fn(|_| 0.5 * lcg(seed));
    (qp.linear_cost(&x0, &d, &x_ss, &u_ss, &u_prev), qp.rhs(&x0, &d, &u_prev))
}
