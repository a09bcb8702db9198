//! Small dense linear algebra: the per-interval centring that eliminates
//! the camera offsets, the least-squares solve by Householder QR (faer),
//! and the few tiny factorizations the outer iteration needs.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::matmul::matmul;
use faer::linalg::qr::no_pivoting::factor::{qr_in_place, qr_in_place_scratch, recommended_block_size};
use faer::{Accum, Mat, MatRef, Par, Side};

/// Leaves the vector unit's upper state clean after faer's big kernels.
///
/// faer's assembly matrix kernels (private-gemm-x86, AVX-512) return
/// without `vzeroupper`; until some compiled AVX function clears the
/// upper state, every legacy-SSE instruction pays a transition penalty:
/// measured on this project's Xeon, glibc's `exp` becomes ~35 times
/// slower and plain arithmetic ~2 times. A 4 x 4 product runs faer's
/// compiled (not assembly) kernel, which ends with `vzeroupper`. Costs
/// well under a microsecond; called after every large faer operation.
pub(crate) fn settle() {
    let a = Mat::<f64>::zeros(4, 4);
    let mut c = Mat::<f64>::zeros(4, 4);
    matmul(c.as_mut(), Accum::Replace, a.as_ref(), a.as_ref(), 1.0, Par::Seq);
}

/// Rows of a frame-major vector belong to the FFC interval of their frame.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Groups<'a> {
    /// Local interval of each frame.
    pub interval: &'a [usize],
    /// Number of intervals.
    pub n_int: usize,
    /// Outputs per frame.
    pub n_out: usize,
}

impl Groups<'_> {
    /// Rows per interval.
    pub(crate) fn counts(&self) -> Vec<f64> {
        let mut c = vec![0.0; self.n_int];
        for &j in self.interval {
            c[j] += self.n_out as f64;
        }
        c
    }

    /// Per-interval means of `v`.
    pub(crate) fn means(&self, v: &[f64]) -> Vec<f64> {
        let mut s = vec![0.0; self.n_int];
        for (f, &j) in self.interval.iter().enumerate() {
            s[j] += v[f * self.n_out..(f + 1) * self.n_out].iter().sum::<f64>();
        }
        let c = self.counts();
        s.iter().zip(&c).map(|(s, c)| if *c > 0.0 { s / c } else { 0.0 }).collect()
    }

    /// Subtracts the per-interval means from `v` (the projection that
    /// removes one free offset per interval) and returns them.
    pub(crate) fn center(&self, v: &mut [f64]) -> Vec<f64> {
        let m = self.means(v);
        for (f, &j) in self.interval.iter().enumerate() {
            v[f * self.n_out..(f + 1) * self.n_out].iter_mut().for_each(|x| *x -= m[j]);
        }
        m
    }
}

/// The least-squares solution of `min ||A c - y||` for centred columns.
#[derive(Debug, Clone)]
pub(crate) struct LinearSolve {
    /// The columns, each scaled to unit norm, m x n.
    pub a_scaled: Mat<f64>,
    /// The norm each column was divided by.
    pub scale: Vec<f64>,
    /// The triangular factor of `a_scaled`, n x n (upper).
    pub r: Mat<f64>,
    /// The solution, in the columns' own units.
    pub coef: Vec<f64>,
    /// Residual y - A c.
    pub resid: Vec<f64>,
    /// Its squared norm.
    pub rss: f64,
}

/// Solves `min ||A c - y||` with `A` given as columns. Columns whose
/// distance from the span of the earlier ones is below `1e-10` (relative)
/// are reported in the second return value and left out (their coefficient
/// is 0).
pub(crate) fn lstsq(cols: &[Vec<f64>], y: &[f64], par: Par) -> (LinearSolve, Vec<usize>) {
    let m = y.len();
    let mut keep: Vec<usize> = (0..cols.len()).filter(|&j| cols[j].iter().any(|&v| v != 0.0)).collect();
    let mut dropped: Vec<usize> = (0..cols.len()).filter(|j| !keep.contains(j)).collect();
    loop {
        let n = keep.len();
        let mut a = Mat::<f64>::zeros(m, n + 1);
        let mut scale = vec![1.0; n];
        for (c, &j) in keep.iter().enumerate() {
            let nrm = cols[j].iter().map(|v| v * v).sum::<f64>().sqrt();
            scale[c] = nrm;
            a.col_as_slice_mut(c).iter_mut().zip(&cols[j]).for_each(|(d, s)| *d = s / nrm);
        }
        a.col_as_slice_mut(n).copy_from_slice(y);
        let a_scaled = a.as_ref().subcols(0, n).to_owned();
        let bs = recommended_block_size::<f64>(m, n + 1);
        let mut q_coeff = Mat::<f64>::zeros(bs, (n + 1).min(m));
        let mut mem = MemBuffer::new(qr_in_place_scratch::<f64>(m, n + 1, bs, par, Default::default()));
        qr_in_place(a.as_mut(), q_coeff.as_mut(), par, MemStack::new(&mut mem), Default::default());
        settle();
        let mut r = Mat::<f64>::zeros(n, n);
        for j in 0..n {
            for i in 0..=j {
                r[(i, j)] = a[(i, j)];
            }
        }
        let bad: Vec<usize> = (0..n).filter(|&i| r[(i, i)].abs() < 1e-10).collect();
        if !bad.is_empty() {
            for &i in bad.iter().rev() {
                dropped.push(keep.remove(i));
            }
            continue;
        }
        let z: Vec<f64> = (0..n).map(|i| a[(i, n)]).collect();
        let cs = solve_upper(r.as_ref(), &z);
        let mut coef_all = vec![0.0; cols.len()];
        for (c, &j) in keep.iter().enumerate() {
            coef_all[j] = cs[c] / scale[c];
        }
        let mut resid = y.to_vec();
        if n > 0 {
            let mut fit = Mat::<f64>::zeros(m, 1);
            let csm = MatRef::from_column_major_slice(&cs, n, 1);
            matmul(fit.as_mut(), Accum::Replace, a_scaled.as_ref(), csm, 1.0, par);
            settle();
            resid.iter_mut().zip(fit.col_as_slice(0)).for_each(|(r, f)| *r -= f);
        }
        let rss = resid.iter().map(|v| v * v).sum();
        // Keep the full column set's indexing for the caller: expand scale.
        let mut scale_all = vec![0.0; cols.len()];
        for (c, &j) in keep.iter().enumerate() {
            scale_all[j] = scale[c];
        }
        dropped.sort_unstable();
        let ls = LinearSolve { a_scaled, scale: scale_all, r, coef: coef_all, resid, rss };
        return (ls, dropped);
    }
}

impl LinearSolve {
    /// Projects `v` (already centred) onto the orthogonal complement of the
    /// columns, in place: `v - A (A^T A)^-1 A^T v` (semi-normal equations
    /// with the QR factor). `vs` is n_vectors columns of length m.
    pub(crate) fn project_out(&self, vs: &mut Mat<f64>, par: Par) {
        let n = self.a_scaled.ncols();
        if n == 0 {
            return;
        }
        let k = vs.ncols();
        let mut atv = Mat::<f64>::zeros(n, k);
        matmul(atv.as_mut(), Accum::Replace, self.a_scaled.transpose(), vs.as_ref(), 1.0, par);
        settle();
        for c in 0..k {
            let col: Vec<f64> = (0..n).map(|i| atv[(i, c)]).collect();
            let w = solve_upper(self.r.as_ref(), &solve_upper_t(self.r.as_ref(), &col));
            for i in 0..n {
                atv[(i, c)] = w[i];
            }
        }
        matmul(vs.as_mut(), Accum::Add, self.a_scaled.as_ref(), atv.as_ref(), -1.0, par);
        settle();
    }
}

/// Solves R x = b for upper triangular R.
pub(crate) fn solve_upper(r: MatRef<'_, f64>, b: &[f64]) -> Vec<f64> {
    let n = b.len();
    let mut x = b.to_vec();
    for i in (0..n).rev() {
        let mut s = x[i];
        for j in i + 1..n {
            s -= r[(i, j)] * x[j];
        }
        x[i] = s / r[(i, i)];
    }
    x
}

/// Solves R^T x = b for upper triangular R.
pub(crate) fn solve_upper_t(r: MatRef<'_, f64>, b: &[f64]) -> Vec<f64> {
    let n = b.len();
    let mut x = b.to_vec();
    for i in 0..n {
        let mut s = x[i];
        for j in 0..i {
            s -= r[(j, i)] * x[j];
        }
        x[i] = s / r[(i, i)];
    }
    x
}

/// Solves the symmetric positive definite system `a x = b` (row-major
/// n x n) by Cholesky; None if it is not numerically positive definite.
pub(crate) fn solve_spd(a: &[f64], b: &[f64]) -> Option<Vec<f64>> {
    let n = b.len();
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            if i == j {
                if s.is_nan() || s <= 0.0 {
                    return None;
                }
                l[i * n + i] = s.sqrt();
            } else {
                l[i * n + j] = s / l[j * n + j];
            }
        }
    }
    let mut y = b.to_vec();
    for i in 0..n {
        for k in 0..i {
            y[i] -= l[i * n + k] * y[k];
        }
        y[i] /= l[i * n + i];
    }
    for i in (0..n).rev() {
        for k in i + 1..n {
            y[i] -= l[k * n + i] * y[k];
        }
        y[i] /= l[i * n + i];
    }
    Some(y)
}

/// The (pseudo-)inverse of a symmetric positive semi-definite matrix,
/// through its eigendecomposition after scaling to unit diagonal;
/// directions with eigenvalues below `1e-12` of the largest are left out
/// (their variance is reported as infinite through the diagonal).
pub(crate) fn spd_inverse(a: &Mat<f64>) -> Mat<f64> {
    let n = a.nrows();
    let d: Vec<f64> = (0..n).map(|i| if a[(i, i)] > 0.0 { 1.0 / a[(i, i)].sqrt() } else { 0.0 }).collect();
    let mut s = Mat::<f64>::zeros(n, n);
    for j in 0..n {
        for i in 0..n {
            s[(i, j)] = a[(i, j)] * d[i] * d[j];
        }
    }
    let mut out = Mat::<f64>::zeros(n, n);
    let evd = s.self_adjoint_eigen(Side::Lower);
    settle();
    let Ok(evd) = evd else {
        for i in 0..n {
            out[(i, i)] = f64::INFINITY;
        }
        return out;
    };
    let (u, ev) = (evd.U(), evd.S());
    let emax = (0..n).map(|i| ev[i]).fold(0.0, f64::max);
    let mut singular = vec![false; n];
    for k in 0..n {
        let e = ev[k];
        if e <= 1e-12 * emax {
            for i in 0..n {
                if u[(i, k)].abs() > 1e-3 {
                    singular[i] = true;
                }
            }
            continue;
        }
        for j in 0..n {
            for i in 0..n {
                out[(i, j)] += u[(i, k)] * u[(j, k)] / e;
            }
        }
    }
    for j in 0..n {
        for i in 0..n {
            out[(i, j)] *= d[i] * d[j];
        }
        if singular[j] || d[j] == 0.0 {
            out[(j, j)] = f64::INFINITY;
        }
    }
    out
}
