//! Small dense linear algebra: the per-interval centring that eliminates
//! the camera offsets, the least-squares solve by Householder QR (faer),
//! and the few tiny factorizations the outer iteration needs.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par, Side};
use rayon::prelude::*;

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

/// Rows per block of [`at_b`]: the blocks of both operands stay in cache
/// for the product.
const ROW_CHUNK: usize = 8192;

/// Blocks of rows per rayon task of [`at_b`].
const CHUNKS_PER_TASK: usize = 8;

/// `a^T b` for tall `a` (m x p) and each `b` (m x q_i), in blocks of rows
/// (each block product with faer's `par`), with `parallel` on the
/// caller's rayon pool, summed. (Not faer's own parallelism across the
/// rows: its workers spin while they wait, which on a shared machine burns
/// the cores the other tasks need.)
pub(crate) fn at_b<const K: usize>(
    a: MatRef<'_, f64>,
    bs: [MatRef<'_, f64>; K],
    par: Par,
    parallel: bool,
) -> [Mat<f64>; K] {
    let m = a.nrows();
    let zeros = || std::array::from_fn::<Mat<f64>, K, _>(|i| Mat::<f64>::zeros(a.ncols(), bs[i].ncols()));
    let task = |t0: usize| -> [Mat<f64>; K] {
        let mut out = zeros();
        let t1 = (t0 + ROW_CHUNK * CHUNKS_PER_TASK).min(m);
        for r0 in (t0..t1).step_by(ROW_CHUNK) {
            let rows = (r0 + ROW_CHUNK).min(t1) - r0;
            let ar = a.subrows(r0, rows).transpose();
            for (c, b) in out.iter_mut().zip(&bs) {
                if b.ncols() > 0 && a.ncols() > 0 {
                    matmul(c.as_mut(), Accum::Add, ar, b.subrows(r0, rows), 1.0, par);
                }
            }
        }
        settle();
        out
    };
    let starts: Vec<usize> = (0..m).step_by(ROW_CHUNK * CHUNKS_PER_TASK).collect();
    let parts: Vec<[Mat<f64>; K]> = if parallel {
        starts.par_iter().map(|&t0| task(t0)).collect()
    } else {
        starts.iter().map(|&t0| task(t0)).collect()
    };
    let mut out = zeros();
    for part in &parts {
        for (o, c) in out.iter_mut().zip(part) {
            for j in 0..o.ncols() {
                for i in 0..o.nrows() {
                    o[(i, j)] += c[(i, j)];
                }
            }
        }
    }
    out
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
    /// The kept columns, each scaled to unit norm, column-major m x n.
    a: Vec<f64>,
    m: usize,
    n: usize,
    /// The norm each column was divided by (0 for the dropped ones).
    pub scale: Vec<f64>,
    /// The Cholesky factor of `a^T a`, n x n (upper): the R of a QR
    /// factorization of the scaled columns.
    pub r: Mat<f64>,
    /// `a^T a`, n x n.
    pub gram: Mat<f64>,
    /// The solution, in the columns' own units (0 for the dropped ones).
    pub coef: Vec<f64>,
    /// Residual y - A c.
    pub resid: Vec<f64>,
    /// Its squared norm.
    pub rss: f64,
}

/// A kept column's squared distance from the span of the earlier ones
/// (relative to its norm) below which it is dropped as collinear. The
/// normal equations resolve it to about 1e-16.
const COLLINEAR_TOL2: f64 = 1e-14;

/// Solves `min ||A c - y||` for `A` given as the first `n_cols` columns of
/// the column-major m x (n_cols + 1) `ay` and `y` as its last column
/// (consumed: the columns are scaled in place). Columns that are zero or
/// whose distance from the span of the earlier ones is below `1e-7`
/// (relative) are reported in the second return value and left out (their
/// coefficient is 0).
///
/// By the normal equations of the unit-norm columns (one matrix product
/// gives `[A y]^T [A y]`; Cholesky): the gain columns are far from
/// collinear (condition numbers of tens), so this loses nothing against a
/// QR factorization at a fraction of its cost on a million rows.
pub(crate) fn lstsq(
    mut ay: Vec<f64>,
    m: usize,
    n_cols: usize,
    par: Par,
    parallel: bool,
) -> (LinearSolve, Vec<usize>) {
    debug_assert_eq!(ay.len(), m * (n_cols + 1));
    let mut scale_all = vec![0.0; n_cols];
    let mut keep: Vec<usize> = Vec::with_capacity(n_cols);
    let mut dropped: Vec<usize> = Vec::new();
    for j in 0..n_cols {
        let col = &mut ay[j * m..(j + 1) * m];
        let nrm = col.iter().map(|v| v * v).sum::<f64>().sqrt();
        if nrm > 0.0 && nrm.is_finite() {
            col.iter_mut().for_each(|v| *v /= nrm);
            scale_all[j] = nrm;
            keep.push(j);
        } else {
            dropped.push(j);
        }
    }
    let nc = n_cols + 1;
    let g = {
        let a = MatRef::from_column_major_slice(&ay, m, nc);
        let [g] = at_b(a, [a], par, parallel);
        g
    };
    // Cholesky of the kept columns' Gram matrix, dropping any column whose
    // pivot says it is (nearly) a combination of the earlier ones.
    let r = loop {
        let n = keep.len();
        let mut r = Mat::<f64>::zeros(n, n);
        let mut bad = None;
        'col: for j in 0..n {
            for i in 0..=j {
                let mut s = g[(keep[i], keep[j])];
                for k in 0..i {
                    s -= r[(k, i)] * r[(k, j)];
                }
                if i == j {
                    if s.is_nan() || s <= COLLINEAR_TOL2 {
                        bad = Some(j);
                        break 'col;
                    }
                    r[(j, j)] = s.sqrt();
                } else {
                    r[(i, j)] = s / r[(i, i)];
                }
            }
        }
        match bad {
            Some(j) => dropped.push(keep.remove(j)),
            None => break r,
        }
    };
    dropped.sort_unstable();
    let n = keep.len();
    let aty: Vec<f64> = keep.iter().map(|&j| g[(j, n_cols)]).collect();
    let cs = solve_upper(r.as_ref(), &solve_upper_t(r.as_ref(), &aty));
    let gram = Mat::<f64>::from_fn(n, n, |a, b| g[(keep[a], keep[b])]);
    // The kept columns to the front, y after them.
    for (c, &j) in keep.iter().enumerate() {
        if c != j {
            ay.copy_within(j * m..(j + 1) * m, c * m);
        }
    }
    if n != n_cols {
        ay.copy_within(n_cols * m..(n_cols + 1) * m, n * m);
    }
    ay.truncate((n + 1) * m);
    let mut resid = ay.split_off(n * m);
    if n > 0 {
        let a = MatRef::from_column_major_slice(&ay, m, n);
        let csm = MatRef::from_column_major_slice(&cs, n, 1);
        let dst = faer::MatMut::from_column_major_slice_mut(&mut resid, m, 1);
        matmul(dst, Accum::Add, a, csm, -1.0, par);
        settle();
    }
    let rss = resid.iter().map(|v| v * v).sum();
    let mut coef_all = vec![0.0; n_cols];
    for (c, &j) in keep.iter().enumerate() {
        coef_all[j] = cs[c] / scale_all[j];
    }
    for &j in &dropped {
        scale_all[j] = 0.0;
    }
    let ls = LinearSolve { a: ay, m, n, scale: scale_all, r, gram, coef: coef_all, resid, rss };
    (ls, dropped)
}

impl LinearSolve {
    /// The kept columns scaled to unit norm, m x n.
    pub(crate) fn a_scaled(&self) -> MatRef<'_, f64> {
        MatRef::from_column_major_slice(&self.a, self.m, self.n)
    }

    /// Number of kept columns.
    pub(crate) fn ncols(&self) -> usize {
        self.n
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
