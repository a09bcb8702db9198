//! The QP solver behind the MPC: the dense ADMM of [`crate::mpc_admm`],
//! built once per controller (scaling, A'A, the Cholesky factor) and
//! re-solved every frame after updating only q and b. Warm: each frame
//! starts from the last frame's solution and duals as they stand (the
//! plan's applied move holds over a frame and a block, so one frame later
//! it is still the guess for the first move), and with the step size rho
//! the last solve ended on. It replaced Clarabel (interior point: no warm
//! start, a KKT factorization every iteration), which took 12-35 ms a
//! frame on the plain MPC and 50-400 ms with the band
//! (benches/results.md). Every solve's status is checked: only Solved
//! with finite values is a plan.
//!
//! A frame the ADMM does not finish within its budget (400 iterations,
//! polishing included when the QP has no band; 25 without polishing on
//! the frame after one it did not finish: in the closed loop these come
//! in runs, the frames where a soft band is active) goes to the dense
//! interior point ([`crate::mpc_dense_ipm`], ~15-25 Cholesky
//! factorizations of the reduced system), started from the last frame's
//! plan when that came from it too. After a plan with the soft band
//! active (a band row's dual over `BAND_ACTIVE_DUAL` of the slack's
//! penalty) the next frame goes there without the ADMM's try, which never
//! finished such a frame. A frame that does not finish either goes to
//! Clarabel ([`crate::mpc_ipm`]), its status checked the same way: Solved
//! / AlmostSolved is a plan, PrimalInfeasible with a hard band the band's
//! error, anything else no plan, and the controller's fallback runs.

use std::time::Instant;

use crate::mpc_admm::{Admm, AdmmOutcome, AdmmSettings, AdmmStatus};
use crate::mpc_dense_ipm::DenseIpm;
use crate::mpc_ipm::IpmSolver;
use crate::mpc_qp::MpcQp;
use plate_model::N_PATCHES;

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
    /// ADMM iterations (0: not tried, the last frame's interior-point
    /// plan had the soft band active).
    pub iterations: u32,
    /// Changes of the step size (each a refactorization) in this solve.
    pub rho_updates: u32,
    /// The solve's wall time, s.
    pub solve_time_s: f64,
    /// The ADMM's plan came from polishing (the KKT solution on its guessed
    /// active set, checked by the same residual test).
    pub polished: bool,
    /// The ADMM did not finish within its budget and the dense interior
    /// point ([`crate::mpc_dense_ipm`]) gave this frame's plan.
    pub dense_interior_point: bool,
    /// Neither finished and Clarabel gave this frame's plan.
    pub interior_point: bool,
}

/// The ADMM solver kept across frames.
#[derive(Debug)]
pub struct QpSolver {
    admm: Admm,
    dense: DenseIpm,
    ipm: IpmSolver,
    /// The last frame needed an interior point (the next one likely does
    /// too: the ADMM gets a short budget).
    last_hard: bool,
    band_k: Option<f64>,
    /// Whether the next solve may start from the last solution.
    warm: bool,
    /// The soft band's rows max - min - slack <= band, and the dual on
    /// one above which the band counts as active (`BAND_ACTIVE_DUAL` of
    /// the slack's penalty); none without a soft band.
    band_rows: Vec<usize>,
    band_active_dual: f64,
    /// The last frame was planned by an interior point with the soft band
    /// active: the next goes to it without the ADMM's try.
    skip_admm: bool,
    /// The last frame's plan and duals if the dense interior point gave
    /// them: the next one's start if it goes there too.
    last_ipm: Option<(Vec<f64>, Vec<f64>)>,
    /// Whether the ADMM polishes: not with a band, where polishing never
    /// ends a solve (none of ~8,500 tries, `mpc_admm/polish.rs`) and a try
    /// costs a KKT factorization of up to twice the variables: ~10 ms a
    /// frame on the robust design's frames that take 55-160 iterations
    /// (benches/results.md, "on the AMD EPYC host").
    polish: bool,
}

/// The tolerances: commands are needed to ~1e-4 of full power (W), the
/// band's cells to ~1e-4 K.
fn settings() -> AdmmSettings {
    AdmmSettings { eps_abs: 1e-5, eps_rel: 1e-5, max_iter: ADMM_BUDGET, ..AdmmSettings::default() }
}

/// ADMM iterations before a frame goes to the interior point (~3 ms in
/// release on the banded design).
const ADMM_BUDGET: u32 = 400;

/// The ADMM's budget on a frame after one it did not finish.
const ADMM_SHORT_BUDGET: u32 = 25;

/// A soft band counts as active in an interior point's plan when a band
/// row's dual exceeds this fraction of the slack's linear penalty. On the
/// robust design's rise the active band's duals are 0.1-0.25 of it and an
/// inactive one's under 1e-8; with the band active the ADMM never
/// finished the next frame in its short budget (417 of 417 frames, ~1 ms
/// each on the AMD EPYC host: benches/results.md).
const BAND_ACTIVE_DUAL: f64 = 1e-3;

impl QpSolver {
    /// Sets the solver up on `qp`'s fixed P and A.
    pub fn new(qp: &MpcQp) -> Result<Self, MpcError> {
        // The linear cost at rest holds the soft band's slack penalty (the
        // largest entry, fixed): what the cost scaling must see.
        let r = qp.spec().terminal.nrows();
        let zero = [0.0; N_PATCHES];
        let q_rest = qp.linear_cost(&vec![0.0; r], &zero, &vec![0.0; r], &zero, &zero);
        let admm = Admm::new(&qp.p, qp.a.clone(), &q_rest, settings()).map_err(MpcError::Setup)?;
        let band_k = qp.spec().band.as_ref().filter(|b| b.hard).map(|b| b.band_k);
        let ipm = IpmSolver::new(qp).map_err(MpcError::Setup)?;
        let dense = DenseIpm::new(&qp.p, &qp.a);
        let polish = qp.spec().band.is_none();
        let soft = qp.spec().band.as_ref().filter(|b| !b.hard);
        let band_rows = if soft.is_some() { qp.band_rows().to_vec() } else { Vec::new() };
        let band_active_dual = soft.map_or(f64::INFINITY, |b| BAND_ACTIVE_DUAL * b.penalty_per_k);
        Ok(Self {
            admm,
            dense,
            ipm,
            last_hard: false,
            band_k,
            warm: false,
            polish,
            band_rows,
            band_active_dual,
            skip_admm: false,
            last_ipm: None,
        })
    }

    /// Whether the duals `y` of a plan put the soft band active.
    fn band_active(&self, y: &[f64]) -> bool {
        self.band_rows.iter().any(|&i| y.get(i).is_some_and(|v| *v > self.band_active_dual))
    }

    /// Solves with new q and b; the primal solution, checked.
    pub fn solve(&mut self, q: &[f64], b: &[f64]) -> Result<(Vec<f64>, SolveInfo), MpcError> {
        let t0 = Instant::now();
        let prev_ipm = self.last_ipm.take();
        // Warm, the last plan is the guess as it stands: one frame later
        // its first move still holds over the next frame and block.
        if !self.warm {
            self.admm.reset().map_err(MpcError::Setup)?;
        }
        // After a frame the ADMM did not finish, a short budget and no
        // polishing (its guesses fail there: the band's rows are degenerate);
        // after one planned with the soft band active, no ADMM at all.
        let out = if self.skip_admm {
            AdmmOutcome { status: AdmmStatus::MaxIterations, iterations: 0, rho_updates: 0, polished: false }
        } else {
            let budget = if self.last_hard { ADMM_SHORT_BUDGET } else { ADMM_BUDGET };
            self.admm.set_budget(budget, self.polish && !self.last_hard);
            self.admm.solve(q, b).map_err(MpcError::Setup)?
        };
        self.last_hard = out.status == AdmmStatus::MaxIterations;
        self.skip_admm = false;
        let mut info = SolveInfo {
            iterations: out.iterations,
            rho_updates: out.rho_updates,
            solve_time_s: t0.elapsed().as_secs_f64(),
            polished: out.polished,
            dense_interior_point: false,
            interior_point: false,
        };
        match out.status {
            AdmmStatus::Solved => {}
            AdmmStatus::PrimalInfeasible if self.band_k.is_some() => {
                self.warm = false;
                return Err(MpcError::Infeasible {
                    band_k: self.band_k.unwrap_or_default(),
                    status: "PrimalInfeasible (a certificate)".into(),
                });
            }
            AdmmStatus::MaxIterations => {
                // The dense interior point, then Clarabel, each checked the
                // same way; the solution and duals seed the next frame's ADMM.
                // From the last frame's interior-point plan when there is one.
                let r = match prev_ipm {
                    Some((x0, y0)) => {
                        self.dense.solve_from(q, b, Some((&x0, &y0))).or_else(|_| self.dense.solve(q, b))
                    }
                    None => self.dense.solve(q, b),
                };
                if let Ok((x, y, _)) = r
                    && x.iter().all(|v| v.is_finite())
                {
                    self.last_ipm = Some((x.clone(), y.clone()));
                    self.skip_admm = self.band_active(&y);
                    self.admm.warm_start(&x, &y);
                    self.warm = true;
                    info.dense_interior_point = true;
                    info.solve_time_s = t0.elapsed().as_secs_f64();
                    return Ok((x, info));
                }
                return match self.ipm.solve(q, b) {
                    Ok((x, y, _)) if x.iter().all(|v| v.is_finite()) => {
                        self.skip_admm = self.band_active(&y);
                        self.admm.warm_start(&x, &y);
                        self.warm = true;
                        info.interior_point = true;
                        info.solve_time_s = t0.elapsed().as_secs_f64();
                        Ok((x, info))
                    }
                    Ok((x, _, _)) => {
                        self.warm = false;
                        Err(MpcError::NotFinite(x.iter().position(|v| !v.is_finite()).unwrap_or(0)))
                    }
                    Err((status, iterations)) => {
                        self.warm = false;
                        match (&status[..], self.band_k) {
                            ("PrimalInfeasible" | "AlmostPrimalInfeasible", Some(band_k)) => {
                                Err(MpcError::Infeasible { band_k, status })
                            }
                            _ => Err(MpcError::NotSolved { status, iterations }),
                        }
                    }
                };
            }
            status => {
                self.warm = false;
                return Err(MpcError::NotSolved {
                    status: format!("{status:?}"),
                    iterations: out.iterations,
                });
            }
        }
        let x = self.admm.x();
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            self.warm = false;
            return Err(MpcError::NotFinite(i));
        }
        self.warm = true;
        Ok((x, info))
    }
}
