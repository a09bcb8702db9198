//! A dense primal-dual interior point (Mehrotra's predictor-corrector) for
//! the MPC's condensed QP, min 1/2 z'Pz + q'z subject to A z + s = b,
//! s >= 0: the second stage after the warm ADMM ([`crate::mpc_admm`]), for
//! the frames where a soft band's large slack penalty (1e5 per K in the
//! study's designs) makes the ADMM crawl. Each iteration is one dense
//! Cholesky of the reduced system P + A'WA (n ~ 100-120 variables, W =
//! diag(y / s)) and two solves with it; A'WA over the dense row blocks (a
//! band step's cell rows, dense in its moves) is planned on their shared
//! structure in [`gram`], the rest (limits, rates: one or two entries)
//! entry by entry. It starts from the least-squares point, or from a
//! solution of a nearby QP (the last frame's, [`DenseIpm::solve_from`]).
//! With Clarabel (general, sparse) on these frames the banded designs' p99
//! was 22-88 ms a frame, with this 2.5-6.2 ms (validation/control/README.md),
//! and after [`gram`] and the warm start 4-5 ms on the robust design
//! (benches/results.md); Clarabel stays behind this one for a frame this
//! does not finish (and to name an infeasible hard band).
//!
//! Termination (unscaled): primal residual ||Az + s - b||_inf <= eps (1 +
//! ||b||_inf), dual residual ||Pz + q + A'y||_inf <= eps (1 + ||q||_inf),
//! complementarity s'y <= eps (1 + |objective|).

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::{Conj, Mat, Par};

mod gram;

use crate::mpc_admm::{GroupedRows, RowMatrix, dot};
use gram::Gram;

/// A warm start's slacks and duals are at least this: far enough from 0
/// for Newton's steps, near enough to keep the start's information. On the
/// robust design's rise (418 frames, benches/results.md) the mean
/// iterations were 20.1 from the least-squares point, 20.5 / 18.5 / 17.4 /
/// 17.2 from the last plan pushed to 1e-3 / 1e-2 / 0.1 / 1.
const WARM_PUSH: f64 = 0.1;

/// The solver, set up once on P and A.
#[derive(Debug)]
pub struct DenseIpm {
    n: usize,
    /// P.
    p_mat: Mat<f64>,
    a: GroupedRows,
    /// A'WA's plan over the dense row blocks.
    gram: Gram,
    /// Tolerance (see the module's doc).
    pub eps: f64,
    /// Iterations before giving up.
    pub max_iter: u32,
}

impl DenseIpm {
    /// Sets up on the (symmetric, positive semidefinite) `p` and the rows `a`.
    pub fn new(p: &Mat<f64>, a: &RowMatrix) -> Self {
        let n = p.nrows();
        let a = GroupedRows::new(a.clone());
        let gram = Gram::new(&a);
        Self { n, gram, p_mat: p.clone(), a, eps: 1e-8, max_iter: 60 }
    }

    /// k = P + A' diag(w) A + reg I (sequential: a frame's solve runs on
    /// the control thread, next to the rest of the loop).
    fn reduced(&mut self, w: &[f64], reg: f64, k: &mut Mat<f64>) {
        k.copy_from(&self.p_mat);
        for j in 0..self.n {
            k[(j, j)] += reg;
        }
        self.gram.add_to(&self.a, w, k);
        let a = &self.a.a;
        for &i in &self.a.singles {
            let (s, e) = (a.row_ptr[i], a.row_ptr[i + 1]);
            for k1 in s..e {
                let v = w[i] * a.val[k1];
                for k2 in s..e {
                    k[(a.col[k1], a.col[k2])] += v * a.val[k2];
                }
            }
        }
    }

    fn p_mul(&self, x: &[f64]) -> Vec<f64> {
        // P is symmetric: its columns are its rows.
        (0..self.n).map(|j| dot(self.p_mat.col_as_slice(j), x)).collect()
    }

    /// Solves with the linear cost `q` and right-hand side `b`: the
    /// variables, the rows' duals (>= 0) and the iterations; or why not.
    pub fn solve(&mut self, q: &[f64], b: &[f64]) -> Result<(Vec<f64>, Vec<f64>, u32), String> {
        self.solve_from(q, b, None)
    }

    /// [`DenseIpm::solve`] from a start near the solution (a solution's
    /// variables and duals), or from the least-squares point.
    pub fn solve_from(
        &mut self,
        q: &[f64],
        b: &[f64],
        start: Option<(&[f64], &[f64])>,
    ) -> Result<(Vec<f64>, Vec<f64>, u32), String> {
        let (n, m) = (self.n, self.a.a.n_rows());
        if q.len() != n || b.len() != m {
            return Err(format!("q has {} entries (want {n}), b {} (want {m})", q.len(), b.len()));
        }
        let inf = |v: &[f64]| v.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        let (q_n, b_n) = (inf(q), inf(b));
        let mut k = Mat::<f64>::zeros(n, n);
        let mut ax = vec![0.0; m];
        let (mut x, mut s, mut y): (Vec<f64>, Vec<f64>, Vec<f64>);
        if let Some((x0, y0)) = start.filter(|(x0, y0)| x0.len() == n && y0.len() == m) {
            // The slacks and duals pushed into the interior.
            x = x0.to_vec();
            self.a.mul(&x, &mut ax);
            s = (0..m).map(|i| (b[i] - ax[i]).max(WARM_PUSH)).collect();
            y = y0.iter().map(|v| v.max(WARM_PUSH)).collect();
        } else {
            // The least-squares point of [P A'; A -I][x; y] = [-q; b],
            // s = b - Ax and y = -s shifted into the interior (as CVXOPT does).
            let mut atb = vec![0.0; n];
            self.a.mul_t(b, &mut atb);
            let rhs0: Vec<f64> = (0..n).map(|j| atb[j] - q[j]).collect();
            self.reduced(&vec![1.0; m], 1e-8, &mut k);
            cholesky(&mut k).map_err(|e| format!("reduced system not positive definite: {e}"))?;
            x = chol_solve(&k, &rhs0);
            self.a.mul(&x, &mut ax);
            s = (0..m).map(|i| b[i] - ax[i]).collect();
            y = s.iter().map(|v| -v).collect();
            for v in [&mut s, &mut y] {
                let lo = v.iter().fold(f64::INFINITY, |a, x| a.min(*x));
                let shift = if lo <= 0.0 { 1.0 - lo } else { 0.0 };
                v.iter_mut().for_each(|x| *x += shift);
            }
        }
        let (mut aty, mut adx) = (vec![0.0; n], vec![0.0; m]);
        for it in 1..=self.max_iter {
            self.a.mul(&x, &mut ax);
            self.a.mul_t(&y, &mut aty);
            let px = self.p_mul(&x);
            let r_d: Vec<f64> = (0..n).map(|j| px[j] + q[j] + aty[j]).collect();
            let r_p: Vec<f64> = (0..m).map(|i| ax[i] + s[i] - b[i]).collect();
            let gap: f64 = s.iter().zip(&y).map(|(a, b)| a * b).sum();
            let obj = 0.5 * x.iter().zip(&px).map(|(a, b)| a * b).sum::<f64>()
                + x.iter().zip(q).map(|(a, b)| a * b).sum::<f64>();
            if inf(&r_p) <= self.eps * (1.0 + b_n)
                && inf(&r_d) <= self.eps * (1.0 + q_n)
                && gap <= self.eps * (1.0 + obj.abs())
            {
                return Ok((x, y, it - 1));
            }
            if !(gap.is_finite() && obj.is_finite()) {
                return Err(format!("non-finite iterates at iteration {it}"));
            }
            let mu = gap / m as f64;
            let w: Vec<f64> = (0..m).map(|i| y[i] / s[i]).collect();
            // Late iterations put ratios y/s of 1e10 and more on W: on a
            // rounding-size failed pivot the regularization grows.
            self.reduced(&w, 0.0, &mut k);
            let diag = (0..n).fold(0.0f64, |a, j| a.max(k[(j, j)]));
            let mut reg = 1e-14 * diag;
            while let Err(e) = cholesky(&mut k) {
                if reg > 1e-8 * diag {
                    return Err(format!("reduced system not positive definite: {e}"));
                }
                self.reduced(&w, reg, &mut k);
                reg *= 100.0;
            }
            let llt = &k;
            // One Newton direction for the complementarity target r_c:
            // K dx = -r_d + A'((r_c - y r_p) / s), ds = -r_p - A dx,
            // dy = -(r_c + y ds) / s.
            let mut direction = |r_c: &[f64]| -> (Vec<f64>, Vec<f64>, Vec<f64>) {
                let t: Vec<f64> = (0..m).map(|i| (r_c[i] - y[i] * r_p[i]) / s[i]).collect();
                self.a.mul_t(&t, &mut aty);
                let rhs: Vec<f64> = (0..n).map(|j| aty[j] - r_d[j]).collect();
                let dx = chol_solve(llt, &rhs);
                self.a.mul(&dx, &mut adx);
                let ds: Vec<f64> = (0..m).map(|i| -r_p[i] - adx[i]).collect();
                let dy: Vec<f64> = (0..m).map(|i| -(r_c[i] + y[i] * ds[i]) / s[i]).collect();
                (dx, ds, dy)
            };
            let step = |ds: &[f64], dy: &[f64]| -> f64 {
                let mut a = 1.0f64;
                for i in 0..m {
                    if ds[i] < 0.0 {
                        a = a.min(-s[i] / ds[i]);
                    }
                    if dy[i] < 0.0 {
                        a = a.min(-y[i] / dy[i]);
                    }
                }
                a
            };
            // Predictor (affine), then Mehrotra's centring and corrector.
            let r_aff: Vec<f64> = (0..m).map(|i| s[i] * y[i]).collect();
            let (_, ds_a, dy_a) = direction(&r_aff);
            let a_aff = step(&ds_a, &dy_a);
            let mu_aff =
                (0..m).map(|i| (s[i] + a_aff * ds_a[i]) * (y[i] + a_aff * dy_a[i])).sum::<f64>() / m as f64;
            let sigma = (mu_aff / mu).powi(3).min(1.0);
            let r_c: Vec<f64> = (0..m).map(|i| s[i] * y[i] + ds_a[i] * dy_a[i] - sigma * mu).collect();
            let (dx, ds, dy) = direction(&r_c);
            let alpha = (0.99 * step(&ds, &dy)).min(1.0);
            for j in 0..n {
                x[j] += alpha * dx[j];
            }
            for i in 0..m {
                s[i] += alpha * ds[i];
                y[i] += alpha * dy[i];
            }
        }
        Err(format!("MaxIterations ({})", self.max_iter))
    }
}

/// Cholesky factor of `k` in place (lower triangle; the upper is left as
/// it was), sequential.
pub(crate) fn cholesky(k: &mut Mat<f64>) -> Result<(), String> {
    let n = k.nrows();
    let mut mem =
        MemBuffer::new(llt::factor::cholesky_in_place_scratch::<f64>(n, Par::Seq, Default::default()));
    llt::factor::cholesky_in_place(
        k.as_mut(),
        Default::default(),
        Par::Seq,
        MemStack::new(&mut mem),
        Default::default(),
    )
    .map(|_| ())
    .map_err(|e| format!("{e:?}"))
}

/// (L L')^-1 rhs with L the lower triangle of `l`.
fn chol_solve(l: &Mat<f64>, rhs: &[f64]) -> Vec<f64> {
    let n = l.nrows();
    let mut r = Mat::from_fn(n, 1, |i, _| rhs[i]);
    let mut mem = MemBuffer::new(llt::solve::solve_in_place_scratch::<f64>(n, 1, Par::Seq));
    llt::solve::solve_in_place_with_conj(l.as_ref(), Conj::No, r.as_mut(), Par::Seq, MemStack::new(&mut mem));
    (0..n).map(|i| r[(i, 0)]).collect()
}
