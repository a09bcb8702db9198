//! The interior point's A' diag(w) A over A's dense row blocks
//! ([`GroupedRows`]' shared blocks: a band step's "cells <= max" and
//! "cells >= min" runs are one matrix D with opposite signs, plus a
//! constant column each): per shared block one product D' diag(sum of the
//! runs' weights) D on its dense columns (its lower triangle), and
//! matrix-vector products for the constant columns. A quarter of the
//! flops of forming each run's B'WB whole, and nothing allocated per
//! iteration (benches/results.md).

use faer::linalg::matmul::triangular::{BlockStructure, matmul as tri_matmul};
use faer::{Accum, Mat, Par};

use crate::mpc_admm::{GroupedRows, dot};

/// The work space of [`Gram::add_to`], sized once for `rows`.
#[derive(Debug, Clone)]
pub(crate) struct Gram {
    /// A block's D with its rows scaled, and D'WD (one of each, reused:
    /// the iteration's data stays in a core's cache).
    scaled: Mat<f64>,
    dtd: Mat<f64>,
    w_sum: Vec<f64>,
    w_member: Vec<f64>,
    dtw: Vec<f64>,
}

impl Gram {
    /// The work space for `rows`' shared blocks.
    pub(crate) fn new(rows: &GroupedRows) -> Self {
        let b = &rows.blocks;
        let max_rows = b.iter().map(|b| b.d.nrows()).max().unwrap_or(0);
        let max_cols = b.iter().map(|b| b.d.ncols()).max().unwrap_or(0);
        Self {
            scaled: Mat::zeros(max_rows, max_cols),
            dtd: Mat::zeros(max_cols, max_cols),
            w_sum: vec![0.0; max_rows],
            w_member: vec![0.0; max_rows],
            dtw: vec![0.0; max_cols],
        }
    }

    /// k += A' diag(w) A over `rows`' shared blocks (both triangles).
    pub(crate) fn add_to(&mut self, rows: &GroupedRows, w: &[f64], k: &mut Mat<f64>) {
        for b in &rows.blocks {
            let (nr, nd) = (b.d.nrows(), b.d.ncols());
            // sqrt of the runs' weights, each times its rows' factor squared.
            let w_sum = &mut self.w_sum[..nr];
            w_sum.fill(0.0);
            for m in &b.members {
                let wm = &w[m.first_row..m.first_row + nr];
                w_sum.iter_mut().zip(wm).zip(&m.scale).for_each(|((s, v), f)| *s += f * f * v);
            }
            w_sum.iter_mut().for_each(|s| *s = s.sqrt());
            if nd > 0 {
                for c in 0..nd {
                    let (dst, src) = (&mut self.scaled.col_as_slice_mut(c)[..nr], b.d.col_as_slice(c));
                    dst.iter_mut().zip(src).zip(w_sum.iter()).for_each(|((d, x), sw)| *d = x * sw);
                }
                let s = self.scaled.as_ref().submatrix(0, 0, nr, nd);
                tri_matmul(
                    self.dtd.as_mut().submatrix_mut(0, 0, nd, nd),
                    BlockStructure::TriangularLower,
                    Accum::Replace,
                    s.transpose(),
                    BlockStructure::Rectangular,
                    s,
                    BlockStructure::Rectangular,
                    1.0,
                    Par::Seq,
                );
                for c2 in 0..nd {
                    let j2 = b.cols[c2];
                    for c1 in c2..nd {
                        let (v, j1) = (self.dtd[(c1, c2)], b.cols[c1]);
                        k[(j1, j2)] += v;
                        if c1 != c2 {
                            k[(j2, j1)] += v;
                        }
                    }
                }
            }
            for m in b.members.iter().filter(|m| !m.constants.is_empty()) {
                let wm = &w[m.first_row..m.first_row + nr];
                let fw = &mut self.w_member[..nr];
                fw.iter_mut().zip(wm).zip(&m.scale).for_each(|((t, v), f)| *t = f * v);
                let dtw = &mut self.dtw[..nd];
                for (c, t) in dtw.iter_mut().enumerate() {
                    *t = dot(b.d.col_as_slice(c), fw);
                }
                let total: f64 = wm.iter().sum();
                for (i, &(j, v)) in m.constants.iter().enumerate() {
                    for (&jd, t) in b.cols.iter().zip(dtw.iter()) {
                        k[(jd, j)] += v * t;
                        k[(j, jd)] += v * t;
                    }
                    for &(j2, v2) in &m.constants[..=i] {
                        k[(j, j2)] += v * v2 * total;
                        if j2 != j {
                            k[(j2, j)] += v * v2 * total;
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mpc_admm::RowMatrix;

    /// A band-like A: limit rows, then two steps of mirrored cell blocks
    /// with a max and a min column each and a band row; the second step's
    /// cells respond to fewer moves.
    fn band_like() -> RowMatrix {
        let (n_moves, cells) = (6, 9);
        let mut e = Vec::new();
        let mut row = 0;
        for j in 0..n_moves {
            e.push((row, j, 1.0));
            e.push((row + 1, j, -1.0));
            row += 2;
        }
        for step in 0..2 {
            let (vmax, vmin) = (n_moves + 2 * step, n_moves + 2 * step + 1);
            for c in 0..cells {
                for j in 0..n_moves - 2 * step {
                    let x = ((c * 7 + j * 3 + step) % 11) as f64 / 5.0 - 1.1;
                    e.push((row + c, j, x));
                    e.push((row + cells + c, j, -x));
                }
                e.push((row + c, vmax, -1.0));
                e.push((row + cells + c, vmin, 1.0));
            }
            row += 2 * cells;
            e.push((row, vmax, 1.0));
            e.push((row, vmin, -1.0));
            row += 1;
        }
        RowMatrix::from_triplets(row, n_moves + 4, &e)
    }

    #[test]
    fn the_planned_products_give_a_transposed_w_a_over_the_blocks() {
        let a = band_like();
        let rows = GroupedRows::new(a.clone());
        assert_eq!(rows.blocks.len(), 2, "one shared block per step");
        assert!(rows.blocks.iter().all(|b| b.members.len() == 2), "the mirrored runs share theirs");
        let mut gram = Gram::new(&rows);
        let (m, n) = (a.n_rows(), a.n_cols);
        let w: Vec<f64> = (0..m).map(|i| 0.1 + ((i * 37) % 17) as f64).collect();
        let mut k = Mat::<f64>::zeros(n, n);
        gram.add_to(&rows, &w, &mut k);
        // The same sum over the blocks' rows, entry by entry.
        let in_block = |i: usize| {
            rows.blocks
                .iter()
                .any(|b| b.members.iter().any(|m| (m.first_row..m.first_row + b.d.nrows()).contains(&i)))
        };
        let mut want = Mat::<f64>::zeros(n, n);
        for i in (0..m).filter(|&i| in_block(i)) {
            for k1 in a.row_ptr[i]..a.row_ptr[i + 1] {
                for k2 in a.row_ptr[i]..a.row_ptr[i + 1] {
                    want[(a.col[k1], a.col[k2])] += w[i] * a.val[k1] * a.val[k2];
                }
            }
        }
        let scale = (0..n).map(|j| want[(j, j)]).fold(0.0, f64::max);
        for i in 0..n {
            for j in 0..n {
                assert!(
                    (k[(i, j)] - want[(i, j)]).abs() <= 1e-12 * scale,
                    "({i}, {j}): {} vs {}",
                    k[(i, j)],
                    want[(i, j)]
                );
            }
        }
    }
}
