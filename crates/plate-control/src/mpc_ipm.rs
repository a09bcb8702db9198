//! The last fallback of the MPC's QP (Clarabel): for the frames that
//! neither the warm ADMM within its iteration budget nor the dense interior
//! point ([`crate::mpc_dense_ipm`]) finishes, and to name an infeasible
//! hard band (its PrimalInfeasible status). Built once per controller,
//! re-solved with new q and b; Clarabel takes no warm start, and its
//! solution seeds the ADMM's next frame.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

use crate::mpc_qp::MpcQp;

/// A Clarabel solver kept across frames.
pub struct IpmSolver {
    solver: DefaultSolver<f64>,
}

impl std::fmt::Debug for IpmSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IpmSolver").finish_non_exhaustive()
    }
}

/// How an interior-point solve ended: the solution and duals, or the status.
pub type IpmResult = Result<(Vec<f64>, Vec<f64>, u32), (String, u32)>;

fn settings() -> Result<DefaultSettings<f64>, String> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        // In-place data updates need the problem as given.
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .max_iter(100)
        // Commands are needed to ~1e-4 of full power, not to 1e-8.
        .tol_gap_abs(1e-6)
        .tol_gap_rel(1e-6)
        .tol_feas(1e-6)
        .build()
        .map_err(|e| e.to_string())
}

impl IpmSolver {
    /// Sets Clarabel up on `qp`'s P (upper triangle) and A.
    pub fn new(qp: &MpcQp) -> Result<Self, String> {
        let n = qp.n_vars();
        let (p, a) = clarabel_matrices(qp);
        let cones = [SupportedConeT::NonnegativeConeT(qp.n_rows())];
        let (q, b) = (vec![0.0; n], vec![0.0; qp.n_rows()]);
        let solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings()?).map_err(|e| e.to_string())?;
        Ok(Self { solver })
    }

    /// Solves with new q and b: (x, duals, iterations) or (status, iterations).
    pub fn solve(&mut self, q: &[f64], b: &[f64]) -> IpmResult {
        self.solver.update_q(&q.to_vec()).map_err(|e| (e.to_string(), 0))?;
        self.solver.update_b(&b.to_vec()).map_err(|e| (e.to_string(), 0))?;
        self.solver.solve();
        let sol = &self.solver.solution;
        match sol.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                Ok((sol.x.clone(), sol.z.clone(), sol.iterations))
            }
            status => Err((format!("{status:?}"), sol.iterations)),
        }
    }
}

/// `qp`'s P (upper triangle) and A in Clarabel's compressed-column form.
pub fn clarabel_matrices(qp: &MpcQp) -> (CscMatrix<f64>, CscMatrix<f64>) {
    let n = qp.n_vars();
    let (mut pi, mut pj, mut pv) = (Vec::new(), Vec::new(), Vec::new());
    for j in 0..n {
        for i in 0..=j {
            if qp.p[(i, j)] != 0.0 {
                pi.push(i);
                pj.push(j);
                pv.push(qp.p[(i, j)]);
            }
        }
    }
    let p = CscMatrix::new_from_triplets(n, n, pi, pj, pv);
    let (mut ai, mut aj, mut av) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..qp.n_rows() {
        for k in qp.a.row_ptr[i]..qp.a.row_ptr[i + 1] {
            ai.push(i);
            aj.push(qp.a.col[k]);
            av.push(qp.a.val[k]);
        }
    }
    (p, CscMatrix::new_from_triplets(qp.n_rows(), n, ai, aj, av))
}
