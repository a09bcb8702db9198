//! OSQP's solution polishing (Stellato et al. 2020, sec. 4) on the dense
//! ADMM: from the iterates, guess which rows are active at the optimum
//! (row i when b_i - z_i < y_i, scaled), solve the equality-constrained
//! QP on them, one regularized KKT system
//!
//! ```text
//! [P + delta I   A_act'  ] [x]   [-q   ]
//! [A_act        -delta I ] [y] = [b_act]
//! ```
//!
//! refined against the unregularized one, and accept the result only when
//! it passes the solver's own termination test (primal and dual residuals
//! within tolerance) with every active row's dual >= 0. A guess that is
//! off by a few rows is corrected by up to `ROUNDS - 1` active-set steps
//! (rows with a negative dual leave, violated rows join); a result that
//! still fails is rejected and the ADMM goes on from where it was.
//!
//! Where it helps: on the plain MPC it ends 466 of the quick bench's 2609
//! frames early (the ADMM's residuals slow, its active set already
//! right). On the frames where a soft band's slack is active it does not
//! (none of ~8,500 attempts in the bench's two banded designs): the
//! guesses had a median of 114 and 300 active rows against 102 and 114
//! variables, and tens of violated rows after the solve. A guess with more
//! active rows than variables is skipped without a factorization; those
//! frames go to the dense interior point ([`crate::mpc_dense_ipm`]).

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::lu::partial_pivoting::{factor, solve};
use faer::{Conj, Mat, Par};

use super::Admm;

/// Regularization of the polishing system (OSQP's default).
const DELTA: f64 = 1e-6;
/// Iterative-refinement steps against the unregularized system.
const REFINE: usize = 3;
/// Linear solves per polish (the first guess and its corrections).
const ROUNDS: usize = 3;

impl Admm {
    /// Tries to polish the present iterates; on success the iterates are
    /// the polished solution (the next solve's warm start) and true is
    /// returned, else they are left as they were.
    pub(super) fn polish(&mut self) -> bool {
        let m = self.z.len();
        let mut active: Vec<bool> = (0..m).map(|i| self.b_s[i] - self.z[i] < self.y[i]).collect();
        if active.iter().filter(|a| **a).count() > self.x.len() {
            // More active rows than variables: a degenerate guess, or the
            // iterates far from the optimum; not worth a factorization.
            return false;
        }
        let saved = (self.x.clone(), self.z.clone(), self.y.clone());
        for _ in 0..ROUNDS {
            let rows: Vec<usize> = (0..m).filter(|&i| active[i]).collect();
            let Some((x, y_act)) = self.kkt_solve(&rows) else { break };
            self.x.copy_from_slice(&x);
            self.y.fill(0.0);
            let y_scale = y_act.iter().fold(1.0f64, |a, v| a.max(v.abs()));
            let mut changed = false;
            for (&i, &v) in rows.iter().zip(&y_act) {
                if v < -1e-9 * y_scale {
                    active[i] = false;
                    changed = true;
                }
                self.y[i] = v.max(0.0);
            }
            self.a.mul(&self.x, &mut self.ax);
            let b_scale = self.b_s.iter().fold(1.0f64, |a, v| a.max(v.abs()));
            for i in 0..m {
                if !active[i] && self.ax[i] > self.b_s[i] + 1e-9 * b_scale {
                    active[i] = true;
                    changed = true;
                }
                self.z[i] = self.ax[i].min(self.b_s[i]);
            }
            if !changed && self.residuals().converged(&self.s) {
                return true;
            }
            if !changed {
                break;
            }
        }
        (self.x, self.z, self.y) = saved;
        self.a.mul(&self.x, &mut self.ax);
        false
    }

    /// The regularized, refined KKT solution on the rows `rows` (scaled):
    /// the variables and the rows' duals.
    fn kkt_solve(&self, rows: &[usize]) -> Option<(Vec<f64>, Vec<f64>)> {
        let n = self.x.len();
        let dim = n + rows.len();
        let mut kkt = Mat::<f64>::zeros(dim, dim);
        for i in 0..n {
            for j in 0..n {
                kkt[(i, j)] = self.p[i * n + j];
            }
            kkt[(i, i)] += DELTA;
        }
        for (r, &i) in rows.iter().enumerate() {
            let a = &self.a.a;
            for e in a.row_ptr[i]..a.row_ptr[i + 1] {
                let (j, v) = (a.col[e], a.val[e]);
                kkt[(n + r, j)] = v;
                kkt[(j, n + r)] = v;
            }
            kkt[(n + r, n + r)] = -DELTA;
        }
        // Sequential LU with partial pivoting (the system is indefinite).
        let mut lu = kkt.clone();
        let (mut perm, mut perm_inv) = (vec![0usize; dim], vec![0usize; dim]);
        let mut mem =
            MemBuffer::new(factor::lu_in_place_scratch::<usize, f64>(dim, dim, Par::Seq, Default::default()));
        let (_, row_perm) = factor::lu_in_place(
            lu.as_mut(),
            &mut perm,
            &mut perm_inv,
            Par::Seq,
            MemStack::new(&mut mem),
            Default::default(),
        );
        let mut mem = MemBuffer::new(solve::solve_in_place_scratch::<usize, f64>(dim, 1, Par::Seq));
        let mut lu_solve = |v: &mut Mat<f64>| {
            let (l, u) = (lu.as_ref(), lu.as_ref());
            solve::solve_in_place_with_conj(
                l,
                u,
                row_perm,
                Conj::No,
                v.as_mut(),
                Par::Seq,
                MemStack::new(&mut mem),
            );
        };
        let mut rhs = Mat::<f64>::zeros(dim, 1);
        for j in 0..n {
            rhs[(j, 0)] = -self.q_s[j];
        }
        for (r, &i) in rows.iter().enumerate() {
            rhs[(n + r, 0)] = self.b_s[i];
        }
        let mut sol = rhs.clone();
        lu_solve(&mut sol);
        let mut res = Mat::<f64>::zeros(dim, 1);
        for _ in 0..REFINE {
            // res = rhs - K0 sol, K0 the matrix without the +-delta.
            for i in 0..dim {
                let delta = if i < n { DELTA } else { -DELTA };
                let row: f64 = (0..dim).map(|j| kkt[(i, j)] * sol[(j, 0)]).sum();
                res[(i, 0)] = rhs[(i, 0)] - (row - delta * sol[(i, 0)]);
            }
            lu_solve(&mut res);
            for i in 0..dim {
                sol[(i, 0)] += res[(i, 0)];
            }
        }
        let v: Vec<f64> = (0..dim).map(|i| sol[(i, 0)]).collect();
        if v.iter().any(|x| !x.is_finite()) {
            return None;
        }
        Some((v[..n].to_vec(), v[n..].to_vec()))
    }
}
