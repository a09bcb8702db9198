//! A dense ADMM for the MPC's condensed QP, min 1/2 z'Pz + q'z subject to
//! A z <= b: OSQP's operator splitting (Stellato et al. 2020) on a problem
//! small enough (~100 variables) that the x-update's reduced system
//! P + sigma I + rho A'A is factored densely (faer's Cholesky) once, and
//! again only when rho is adapted (A'A is kept, so a refactor costs one
//! n^3/3 Cholesky, ~0.2 ms). P and A never change between frames, q and b
//! do, and the iterates (z, the slacks and the duals y) stay from the last
//! frame's solve: the warm start that an interior-point method cannot take,
//! and why a frame needs tens of iterations rather than hundreds.
//!
//! As in OSQP: the KKT matrix is equilibrated (Ruiz, then a cost scale),
//! steps are over-relaxed (alpha 1.6), termination is on the unscaled
//! primal and dual residuals (absolute + relative), primal infeasibility
//! is detected from the duals' change (a Farkas certificate), and rho
//! follows the ratio of the residuals. A solve that is not done after
//! `polish_after` iterations is polished (OSQP's polishing, in
//! [`polish`]): a KKT solve on the guessed active set (and up to two
//! corrections of the guess), kept only when it passes the same
//! termination test.

mod polish;
mod rows;

use faer::linalg::triangular_solve::{solve_lower_triangular_in_place, solve_upper_triangular_in_place};
use faer::{Mat, Par};

pub use rows::{BlockRows, GroupedRows, RowMatrix, SharedBlock};

/// The solver's parameters (OSQP's names and defaults where they apply).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdmmSettings {
    /// Regularization of the x-update.
    pub sigma: f64,
    /// Over-relaxation, in (0, 2).
    pub alpha: f64,
    /// Starting step size (scaled problem).
    pub rho: f64,
    /// Absolute tolerance on the residuals.
    pub eps_abs: f64,
    /// Relative tolerance on the residuals.
    pub eps_rel: f64,
    /// Tolerance of the primal-infeasibility certificate.
    pub eps_prim_inf: f64,
    /// Iterations before giving up.
    pub max_iter: u32,
    /// Residuals are checked every this many iterations.
    pub check_every: u32,
    /// rho is re-estimated every this many iterations and changed when off
    /// by more than `adapt_rho_factor`.
    pub adapt_every: u32,
    /// See `adapt_every`.
    pub adapt_rho_factor: f64,
    /// A solve not done after this many iterations is polished (0: never),
    /// and again every `polish_every` iterations and at `max_iter`.
    pub polish_after: u32,
    /// See `polish_after`.
    pub polish_every: u32,
}

impl Default for AdmmSettings {
    fn default() -> Self {
        Self {
            sigma: 1e-6,
            alpha: 1.6,
            rho: 0.1,
            eps_abs: 1e-5,
            eps_rel: 1e-5,
            eps_prim_inf: 1e-4,
            max_iter: 4000,
            check_every: 5,
            adapt_every: 25,
            adapt_rho_factor: 5.0,
            polish_after: 50,
            polish_every: 100,
        }
    }
}

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AdmmStatus {
    /// Both residuals within tolerance.
    Solved,
    /// The duals' change is a certificate that no z satisfies A z <= b.
    PrimalInfeasible,
    /// `max_iter` reached without either.
    MaxIterations,
}

/// One solve's outcome.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdmmOutcome {
    /// How it ended.
    pub status: AdmmStatus,
    /// Iterations taken.
    pub iterations: u32,
    /// Times rho was changed (each a refactorization).
    pub rho_updates: u32,
    /// Solved by polishing (the active set's KKT solution) rather than by
    /// the iterates alone.
    pub polished: bool,
}

/// The solver, kept across frames with its scaling, factor and iterates.
#[derive(Debug)]
pub struct Admm {
    s: AdmmSettings,
    /// Scaled P (c D P D), dense row-major n x n.
    p: Vec<f64>,
    /// Scaled A (E A D), its dense runs of rows as blocks.
    a: GroupedRows,
    /// A'A of the scaled A, row-major n x n.
    ata: Vec<f64>,
    /// Column scaling D, row scaling E, cost scaling c.
    d: Vec<f64>,
    e: Vec<f64>,
    c: f64,
    rho: f64,
    /// Polishing allowed (see [`Admm::set_budget`]).
    polish_on: bool,
    /// Cholesky factor of P + sigma I + rho A'A in the lower triangle (the
    /// upper holds the matrix).
    l: Mat<f64>,
    /// Scaled iterates.
    x: Vec<f64>,
    z: Vec<f64>,
    y: Vec<f64>,
    /// Work buffers.
    ax: Vec<f64>,
    w_n: Vec<f64>,
    w_n2: Vec<f64>,
    w_m: Vec<f64>,
    q_s: Vec<f64>,
    b_s: Vec<f64>,
    dy: Vec<f64>,
}

/// a . b, in eight running sums (a single one is a chain of dependent adds
/// that neither vectorizes nor pipelines).
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f64 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    acc.iter().sum::<f64>() + tail
}

fn col_norm_clamp(v: f64) -> f64 {
    // OSQP: tiny norms (an empty column) are left unscaled, large ones capped.
    if v < 1e-4 { 1.0 } else { v.min(1e4) }
}

fn inf_norm(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

impl Admm {
    /// Sets up on the (symmetric, positive semidefinite) `p` and the rows
    /// `a`, with `q_setup` a linear cost typical of the solves to come (its
    /// size enters the cost scaling, as in OSQP); iterates start at zero.
    pub fn new(p: &Mat<f64>, a: RowMatrix, q_setup: &[f64], s: AdmmSettings) -> Result<Self, String> {
        let n = p.nrows();
        if p.ncols() != n || a.n_cols != n || q_setup.len() != n {
            return Err(format!("P is {} x {}, A has {} columns", p.nrows(), p.ncols(), a.n_cols));
        }
        let m = a.n_rows();
        let mut ps: Vec<f64> = (0..n * n).map(|k| p[(k / n, k % n)]).collect();
        let mut asc = a;
        let (mut d, mut e, mut c) = (vec![1.0; n], vec![1.0; m], 1.0);
        // Ruiz equilibration of [P A'; A 0]: every column's inf-norm to ~1.
        for _ in 0..25 {
            let mut dn: Vec<f64> = (0..n).map(|j| inf_norm(&ps[j * n..(j + 1) * n])).collect();
            let mut en = vec![0.0f64; m];
            for i in 0..m {
                for k in asc.row_ptr[i]..asc.row_ptr[i + 1] {
                    let v = asc.val[k].abs();
                    en[i] = en[i].max(v);
                    dn[asc.col[k]] = dn[asc.col[k]].max(v);
                }
            }
            let dd: Vec<f64> = dn.iter().map(|v| 1.0 / col_norm_clamp(*v).sqrt()).collect();
            let ed: Vec<f64> = en.iter().map(|v| 1.0 / col_norm_clamp(*v).sqrt()).collect();
            for i in 0..n {
                for j in 0..n {
                    ps[i * n + j] *= dd[i] * dd[j];
                }
            }
            for i in 0..m {
                for k in asc.row_ptr[i]..asc.row_ptr[i + 1] {
                    asc.val[k] *= ed[i] * dd[asc.col[k]];
                }
            }
            d.iter_mut().zip(&dd).for_each(|(a, b)| *a *= b);
            e.iter_mut().zip(&ed).for_each(|(a, b)| *a *= b);
            // Cost scaling: P's mean column norm or q's largest entry to ~1.
            let mean = (0..n).map(|j| inf_norm(&ps[j * n..(j + 1) * n])).sum::<f64>() / n.max(1) as f64;
            let q_norm = (0..n).fold(0.0f64, |m, j| m.max((c * d[j] * q_setup[j]).abs()));
            let gamma = 1.0 / col_norm_clamp(mean.max(q_norm));
            ps.iter_mut().for_each(|v| *v *= gamma);
            c *= gamma;
        }
        let mut ata = vec![0.0; n * n];
        for i in 0..m {
            let r = asc.row_ptr[i]..asc.row_ptr[i + 1];
            for k1 in r.clone() {
                for k2 in r.clone() {
                    ata[asc.col[k1] * n + asc.col[k2]] += asc.val[k1] * asc.val[k2];
                }
            }
        }
        let mut solver = Self {
            s,
            p: ps,
            a: GroupedRows::new(asc),
            ata,
            d,
            e,
            c,
            rho: s.rho,
            polish_on: true,
            l: Mat::zeros(n, n),
            x: vec![0.0; n],
            z: vec![0.0; m],
            y: vec![0.0; m],
            ax: vec![0.0; m],
            w_n: vec![0.0; n],
            w_n2: vec![0.0; n],
            w_m: vec![0.0; m],
            q_s: vec![0.0; n],
            b_s: vec![0.0; m],
            dy: vec![0.0; m],
        };
        solver.factor()?;
        Ok(solver)
    }

    /// Factors P + sigma I + rho A'A (scaled).
    fn factor(&mut self) -> Result<(), String> {
        let n = self.x.len();
        let mut l = Mat::from_fn(n, n, |i, j| {
            self.p[i * n + j] + self.rho * self.ata[i * n + j] + if i == j { self.s.sigma } else { 0.0 }
        });
        // Sequential: faer's default (rayon) woke threads for a 100 x 100
        // factor on the control loop's thread.
        crate::mpc_dense_ipm::cholesky(&mut l)
            .map_err(|e| format!("the ADMM system is not positive definite: {e}"))?;
        self.l = l;
        Ok(())
    }

    /// v <- (L L')^-1 v (faer's triangular solves, on L's lower triangle).
    fn solve_factored(&self, v: &mut [f64]) {
        let n = v.len();
        let mut r = faer::MatMut::from_column_major_slice_mut(v, n, 1);
        solve_lower_triangular_in_place(self.l.as_ref(), r.as_mut(), Par::Seq);
        solve_upper_triangular_in_place(self.l.transpose(), r, Par::Seq);
    }

    /// The solution's variables, unscaled.
    pub fn x(&self) -> Vec<f64> {
        self.x.iter().zip(&self.d).map(|(x, d)| x * d).collect()
    }

    /// The solution's duals (one per row, >= 0), unscaled.
    pub fn y(&self) -> Vec<f64> {
        self.y.iter().zip(&self.e).map(|(y, e)| y * e / self.c).collect()
    }

    /// Starts the next solve from `x` (unscaled variables), keeping the duals.
    pub fn warm_start_x(&mut self, x: &[f64]) {
        for (j, v) in x.iter().enumerate().take(self.x.len()) {
            self.x[j] = v / self.d[j];
        }
    }

    /// Starts the next solve from `x` and the duals `y` (unscaled).
    pub fn warm_start(&mut self, x: &[f64], y: &[f64]) {
        self.warm_start_x(x);
        for (i, v) in y.iter().enumerate().take(self.y.len()) {
            self.y[i] = v * self.c / self.e[i];
        }
    }

    /// Forgets the iterates (after a failed solve) and the adapted rho.
    pub fn reset(&mut self) -> Result<(), String> {
        self.x.fill(0.0);
        self.z.fill(0.0);
        self.y.fill(0.0);
        if self.rho != self.s.rho {
            self.rho = self.s.rho;
            self.factor()?;
        }
        Ok(())
    }

    /// Changes the iteration budget of the next solves, and whether they
    /// polish.
    pub fn set_budget(&mut self, max_iter: u32, polish: bool) {
        self.s.max_iter = max_iter.max(1);
        self.polish_on = polish;
    }

    /// The scaled step size now in use.
    pub fn rho(&self) -> f64 {
        self.rho
    }

    /// Solves with the linear cost `q` and the right-hand side `b`, from
    /// the iterates the last solve left.
    pub fn solve(&mut self, q: &[f64], b: &[f64]) -> Result<AdmmOutcome, String> {
        let (n, m) = (self.x.len(), self.z.len());
        if q.len() != n || b.len() != m {
            return Err(format!("q has {} entries (want {n}), b {} (want {m})", q.len(), b.len()));
        }
        for j in 0..n {
            self.q_s[j] = self.c * self.d[j] * q[j];
        }
        for i in 0..m {
            self.b_s[i] = self.e[i] * b[i];
        }
        // The slacks at the warm x, within the new bounds.
        self.a.mul(&self.x, &mut self.ax);
        for i in 0..m {
            self.z[i] = self.ax[i].min(self.b_s[i]);
        }
        let (alpha, sigma) = (self.s.alpha, self.s.sigma);
        let mut rho_updates = 0;
        for it in 1..=self.s.max_iter {
            let rho = self.rho;
            // x-update: (P + sigma I + rho A'A) xt = sigma x - q + A'(rho z - y).
            for i in 0..m {
                self.w_m[i] = rho * self.z[i] - self.y[i];
            }
            self.a.mul_t(&self.w_m, &mut self.w_n);
            for j in 0..n {
                self.w_n[j] += sigma * self.x[j] - self.q_s[j];
            }
            let mut xt = std::mem::take(&mut self.w_n);
            self.solve_factored(&mut xt);
            // zt = A xt into w_m.
            self.a.mul(&xt, &mut self.w_m);
            for j in 0..n {
                self.x[j] = alpha * xt[j] + (1.0 - alpha) * self.x[j];
            }
            self.w_n = xt;
            for i in 0..m {
                let zrel = alpha * self.w_m[i] + (1.0 - alpha) * self.z[i];
                self.ax[i] = alpha * self.w_m[i] + (1.0 - alpha) * self.ax[i];
                let z_new = (zrel + self.y[i] / rho).min(self.b_s[i]);
                let y_new = self.y[i] + rho * (zrel - z_new);
                self.dy[i] = y_new - self.y[i];
                self.y[i] = y_new;
                self.z[i] = z_new;
            }
            let check = it % self.s.check_every == 0 || it == self.s.max_iter;
            if !check {
                continue;
            }
            let res = self.residuals();
            let outcome = |status, polished| AdmmOutcome { status, iterations: it, rho_updates, polished };
            if res.converged(&self.s) {
                return Ok(outcome(AdmmStatus::Solved, false));
            }
            if self.primal_infeasible() {
                return Ok(outcome(AdmmStatus::PrimalInfeasible, false));
            }
            if self.polish_due(it) && self.polish() {
                return Ok(outcome(AdmmStatus::Solved, true));
            }
            if it % self.s.adapt_every == 0 {
                let est = res.rho_estimate(rho);
                if est > rho * self.s.adapt_rho_factor || est < rho / self.s.adapt_rho_factor {
                    self.rho = est.clamp(1e-6, 1e6);
                    self.factor()?;
                    rho_updates += 1;
                }
            }
        }
        Ok(AdmmOutcome {
            status: AdmmStatus::MaxIterations,
            iterations: self.s.max_iter,
            rho_updates,
            polished: false,
        })
    }

    /// Whether iteration `it` (a check) is one to polish at.
    fn polish_due(&self, it: u32) -> bool {
        let (first, every) = (self.s.polish_after, self.s.polish_every.max(1));
        self.polish_on
            && first > 0
            && it >= first
            && ((it - first).is_multiple_of(every) || it == self.s.max_iter)
    }

    /// The residuals of the present iterates (unscaled), and their scales.
    fn residuals(&mut self) -> Residuals {
        let (n, m) = (self.x.len(), self.z.len());
        // A x, recomputed (the running update drifts by rounding only).
        self.a.mul(&self.x, &mut self.ax);
        let (mut prim, mut ax_n, mut z_n) = (0.0f64, 0.0f64, 0.0f64);
        let (mut prim_s, mut ax_s, mut z_s) = (0.0f64, 0.0f64, 0.0f64);
        for i in 0..m {
            let ie = 1.0 / self.e[i];
            prim = prim.max(((self.ax[i] - self.z[i]) * ie).abs());
            ax_n = ax_n.max((self.ax[i] * ie).abs());
            z_n = z_n.max((self.z[i] * ie).abs());
            prim_s = prim_s.max((self.ax[i] - self.z[i]).abs());
            ax_s = ax_s.max(self.ax[i].abs());
            z_s = z_s.max(self.z[i].abs());
        }
        self.a.mul_t(&self.y, &mut self.w_n2);
        let ic = 1.0 / self.c;
        let (mut dual, mut px_n, mut aty_n, mut q_n) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let (mut dual_s, mut px_s, mut aty_s, mut q_s) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for j in 0..n {
            let px = dot(&self.p[j * n..(j + 1) * n], &self.x);
            let id = ic / self.d[j];
            let r = px + self.q_s[j] + self.w_n2[j];
            dual = dual.max((r * id).abs());
            px_n = px_n.max((px * id).abs());
            aty_n = aty_n.max((self.w_n2[j] * id).abs());
            q_n = q_n.max((self.q_s[j] * id).abs());
            dual_s = dual_s.max(r.abs());
            px_s = px_s.max(px.abs());
            aty_s = aty_s.max(self.w_n2[j].abs());
            q_s = q_s.max(self.q_s[j].abs());
        }
        Residuals {
            prim,
            prim_scale: ax_n.max(z_n),
            dual,
            dual_scale: px_n.max(aty_n).max(q_n),
            prim_scaled_rel: prim_s / ax_s.max(z_s).max(1e-30),
            dual_scaled_rel: dual_s / px_s.max(aty_s).max(q_s).max(1e-30),
        }
    }

    /// Whether the last dual change certifies A z <= b infeasible: dy >= 0
    /// (the bounds are upper only) with A'dy ~ 0 and b'dy < 0.
    fn primal_infeasible(&mut self) -> bool {
        let m = self.z.len();
        for v in self.dy.iter_mut() {
            *v = v.max(0.0);
        }
        let norm = (0..m).fold(0.0f64, |a, i| a.max((self.e[i] * self.dy[i]).abs()));
        if norm < 1e-30 {
            return false;
        }
        let eps = self.s.eps_prim_inf * norm;
        let bdy: f64 = self.b_s.iter().zip(&self.dy).map(|(b, d)| b * d).sum();
        if bdy >= -eps {
            return false;
        }
        self.a.mul_t(&self.dy, &mut self.w_n2);
        self.w_n2.iter().zip(&self.d).all(|(v, d)| (v / d).abs() <= eps)
    }
}

/// Residuals at a check.
struct Residuals {
    prim: f64,
    prim_scale: f64,
    dual: f64,
    dual_scale: f64,
    prim_scaled_rel: f64,
    dual_scaled_rel: f64,
}

impl Residuals {
    fn primal_ok(&self, s: &AdmmSettings) -> bool {
        self.prim <= s.eps_abs + s.eps_rel * self.prim_scale
    }

    fn dual_ok(&self, s: &AdmmSettings) -> bool {
        self.dual <= s.eps_abs + s.eps_rel * self.dual_scale
    }

    fn converged(&self, s: &AdmmSettings) -> bool {
        self.primal_ok(s) && self.dual_ok(s)
    }

    /// OSQP's rho: the one that would balance the relative residuals.
    fn rho_estimate(&self, rho: f64) -> f64 {
        rho * (self.prim_scaled_rel / self.dual_scaled_rel.max(1e-30)).sqrt()
    }
}
