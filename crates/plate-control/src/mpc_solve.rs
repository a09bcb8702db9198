//! The QP solver behind the MPC: Clarabel (interior point, pure Rust),
//! built once per controller and re-solved every frame after updating only
//! q and b in place. What is reused ("warm"): the equilibration, the KKT
//! matrix's pattern, its AMD ordering and symbolic factorization, and every
//! buffer; an interior-point method restarts its iterates from its own
//! central point each solve (Clarabel takes no starting point), so the
//! iteration count is not reduced. Every solve's status is checked: only
//! Solved / AlmostSolved with finite values is a plan.

use clarabel::solver::{DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus};

use crate::mpc_qp::MpcQp;

/// Why a frame's QP gave no plan.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MpcError {
    /// The hard band cannot be met from the present state within the limits.
    #[error(
        "MPC: the hard band max - min <= {band_k} K over the band cells cannot be met from the present state within the command limits (solver status {status}); widen mpc.band_k or set mpc.band_hard = false (a soft band)"
    )]
    Infeasible {
        /// The band, K.
        band_k: f64,
        /// The solver's status.
        status: String,
    },
    /// The solver stopped without a solution.
    #[error("MPC: the QP solver stopped with status {status} after {iterations} iterations")]
    NotSolved {
        /// The solver's status.
        status: String,
        /// Iterations taken.
        iterations: u32,
    },
    /// The solver could not be set up or updated.
    #[error("MPC: QP solver setup: {0}")]
    Setup(String),
    /// A solution with a non-finite entry.
    #[error("MPC: the QP solution has a non-finite entry at variable {0}")]
    NotFinite(usize),
}

/// One solve's outcome.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveInfo {
    /// Interior-point iterations.
    pub iterations: u32,
    /// Solver's own time, s.
    pub solve_time_s: f64,
}

/// A Clarabel solver kept across frames.
pub struct QpSolver {
    solver: DefaultSolver<f64>,
    band_k: Option<f64>,
}

impl std::fmt::Debug for QpSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QpSolver").field("band_k", &self.band_k).finish_non_exhaustive()
    }
}

fn settings() -> Result<DefaultSettings<f64>, MpcError> {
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
        .map_err(|e| MpcError::Setup(e.to_string()))
}

impl QpSolver {
    /// Sets the solver up on `qp` with a first q and b.
    pub fn new(qp: &MpcQp, q: &[f64], b: &[f64]) -> Result<Self, MpcError> {
        let solver = DefaultSolver::new(&qp.p, q, &qp.a, b, &qp.cones, settings()?)
            .map_err(|e| MpcError::Setup(e.to_string()))?;
        let band_k = qp.spec().band.as_ref().filter(|b| b.hard).map(|b| b.band_k);
        Ok(Self { solver, band_k })
    }

    /// Solves with new q and b; the primal solution, checked.
    pub fn solve(&mut self, q: &[f64], b: &[f64]) -> Result<(&[f64], SolveInfo), MpcError> {
        self.solver.update_q(&q.to_vec()).map_err(|e| MpcError::Setup(e.to_string()))?;
        self.solver.update_b(&b.to_vec()).map_err(|e| MpcError::Setup(e.to_string()))?;
        self.solver.solve();
        let sol = &self.solver.solution;
        let status = sol.status;
        match status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {}
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible
                if self.band_k.is_some() =>
            {
                return Err(MpcError::Infeasible {
                    band_k: self.band_k.unwrap_or_default(),
                    status: format!("{status:?}"),
                });
            }
            _ => {
                return Err(MpcError::NotSolved {
                    status: format!("{status:?}"),
                    iterations: sol.iterations,
                });
            }
        }
        if let Some(i) = sol.x.iter().position(|v| !v.is_finite()) {
            return Err(MpcError::NotFinite(i));
        }
        Ok((&sol.x, SolveInfo { iterations: sol.iterations, solve_time_s: sol.solve_time }))
    }
}
