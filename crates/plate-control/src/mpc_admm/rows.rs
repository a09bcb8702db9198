//! The constraint rows of the MPC's QP, row-compressed.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};

/// A row-compressed sparse matrix (the constraint rows).
#[derive(Debug, Clone, PartialEq)]
pub struct RowMatrix {
    /// Columns.
    pub n_cols: usize,
    /// Start of each row in `col`/`val`, rows + 1 entries.
    pub row_ptr: Vec<usize>,
    /// Column of each entry.
    pub col: Vec<usize>,
    /// Value of each entry.
    pub val: Vec<f64>,
}

impl RowMatrix {
    /// From (row, column, value) entries; repeated entries are summed.
    pub fn from_triplets(n_rows: usize, n_cols: usize, entries: &[(usize, usize, f64)]) -> Self {
        let mut sorted = entries.to_vec();
        sorted.sort_by_key(|&(i, j, _)| (i, j));
        let mut row_ptr = vec![0; n_rows + 1];
        let (mut col, mut val): (Vec<usize>, Vec<f64>) = (Vec::new(), Vec::new());
        let mut last: Option<(usize, usize)> = None;
        for (i, j, v) in sorted {
            if last == Some((i, j)) {
                if let Some(x) = val.last_mut() {
                    *x += v;
                }
                continue;
            }
            last = Some((i, j));
            row_ptr[i + 1] += 1;
            col.push(j);
            val.push(v);
        }
        for i in 0..n_rows {
            row_ptr[i + 1] += row_ptr[i];
        }
        Self { n_cols, row_ptr, col, val }
    }

    /// Rows.
    pub fn n_rows(&self) -> usize {
        self.row_ptr.len() - 1
    }

    /// y = A x.
    pub fn mul(&self, x: &[f64], y: &mut [f64]) {
        for (i, yi) in y.iter_mut().enumerate() {
            let (s, e) = (self.row_ptr[i], self.row_ptr[i + 1]);
            *yi = self.col[s..e].iter().zip(&self.val[s..e]).map(|(&j, v)| v * x[j]).sum();
        }
    }

    /// x = A' y.
    pub fn mul_t(&self, y: &[f64], x: &mut [f64]) {
        x.fill(0.0);
        for (i, yi) in y.iter().enumerate() {
            if *yi == 0.0 {
                continue;
            }
            for k in self.row_ptr[i]..self.row_ptr[i + 1] {
                x[self.col[k]] += self.val[k] * yi;
            }
        }
    }
}

/// Runs of this many consecutive rows on the same columns (a band step's
/// cell rows, dense in its moves) are kept as dense blocks.
const MIN_GROUP: usize = 8;

/// Two blocks share their dense part when one's rows are the other's
/// times a factor each, to this relative error (rounding of a row scaling).
const SHARE_TOL: f64 = 1e-13;

/// One run of rows in a [`SharedBlock`]: row r is `scale[r]` times the
/// block's row r on its dense columns, plus constant columns. (A column
/// counts as constant only when it is so unscaled: the interior point's A,
/// and the ADMM's where its row scaling is uniform over a run, as on every
/// design measured; otherwise the runs keep blocks of their own.)
#[derive(Debug, Clone)]
pub struct BlockRows {
    /// Its first row.
    pub first_row: usize,
    /// Per row, the factor on the shared dense part.
    pub scale: Vec<f64>,
    /// (column, value): a column equal to `value` on every row of the run.
    pub constants: Vec<(usize, f64)>,
}

/// Runs of consecutive rows on the same columns whose dense columns share
/// one matrix D up to a factor per row: a band step's "cells <= max" and
/// "cells >= min" runs are the same cell responses with opposite signs
/// (and the ADMM's row scaling), plus a column of -1 or +1 each. D is read
/// once for both in a product.
#[derive(Debug, Clone)]
pub struct SharedBlock {
    /// The dense columns.
    pub cols: Vec<usize>,
    /// rows x cols.
    pub d: Mat<f64>,
    /// The runs that are D's rows scaled.
    pub members: Vec<BlockRows>,
}

/// The rows of a [`RowMatrix`] as shared dense blocks (multiplied by
/// faer's SIMD kernels) and the rest (limits and rates: one or two
/// entries, entry by entry): the products with the band's rows were most
/// of an ADMM iteration's time, and on a host whose caches are shared
/// reading D is most of a product's (benches/results.md).
#[derive(Debug, Clone)]
pub struct GroupedRows {
    /// The matrix.
    pub a: RowMatrix,
    /// The dense blocks.
    pub blocks: Vec<SharedBlock>,
    /// Rows in no block.
    pub singles: Vec<usize>,
}

/// The factors that make `rows` (run x cols) D's rows, if they do.
fn row_factors(d: &Mat<f64>, rows: &Mat<f64>) -> Option<Vec<f64>> {
    if d.nrows() != rows.nrows() || d.ncols() != rows.ncols() {
        return None;
    }
    (0..d.nrows())
        .map(|r| {
            let (mut c_max, mut v_max) = (0, 0.0f64);
            for c in 0..d.ncols() {
                if d[(r, c)].abs() > v_max {
                    (c_max, v_max) = (c, d[(r, c)].abs());
                }
            }
            let f = if v_max > 0.0 { rows[(r, c_max)] / d[(r, c_max)] } else { 1.0 };
            let row_norm = (0..d.ncols()).fold(0.0f64, |a, c| a.max(rows[(r, c)].abs()));
            (0..d.ncols()).all(|c| (rows[(r, c)] - f * d[(r, c)]).abs() <= SHARE_TOL * row_norm).then_some(f)
        })
        .collect()
}

impl GroupedRows {
    /// Splits `a`.
    pub fn new(a: RowMatrix) -> Self {
        let m = a.n_rows();
        let cols_of = |i: usize| &a.col[a.row_ptr[i]..a.row_ptr[i + 1]];
        let (mut blocks, mut singles): (Vec<SharedBlock>, Vec<usize>) = (Vec::new(), Vec::new());
        let mut i = 0;
        while i < m {
            let mut j = i + 1;
            while j < m && cols_of(j) == cols_of(i) {
                j += 1;
            }
            let (nr, cols) = (j - i, cols_of(i));
            if nr < MIN_GROUP || cols.len() <= 2 {
                singles.extend(i..j);
                i = j;
                continue;
            }
            let at = |r: usize, c: usize| a.val[a.row_ptr[i + r] + c];
            let constant = |c: usize| (0..nr).all(|r| at(r, c) == at(0, c));
            let (dense, constants): (Vec<usize>, Vec<usize>) = (0..cols.len()).partition(|&c| !constant(c));
            let constants = constants.iter().map(|&c| (cols[c], at(0, c))).collect();
            let dense_cols: Vec<usize> = dense.iter().map(|&c| cols[c]).collect();
            let run = Mat::from_fn(nr, dense.len(), |r, c| at(r, dense[c]));
            let shared = blocks
                .iter()
                .enumerate()
                .filter(|(_, b)| b.cols == dense_cols)
                .find_map(|(k, b)| row_factors(&b.d, &run).map(|f| (k, f)));
            match shared {
                Some((k, scale)) => blocks[k].members.push(BlockRows { first_row: i, scale, constants }),
                None => blocks.push(SharedBlock {
                    cols: dense_cols,
                    d: run,
                    members: vec![BlockRows { first_row: i, scale: vec![1.0; nr], constants }],
                }),
            }
            i = j;
        }
        Self { a, blocks, singles }
    }

    /// y = A x.
    pub fn mul(&self, x: &[f64], y: &mut [f64]) {
        let a = &self.a;
        for &i in &self.singles {
            let (s, e) = (a.row_ptr[i], a.row_ptr[i + 1]);
            y[i] = a.col[s..e].iter().zip(&a.val[s..e]).map(|(&j, v)| v * x[j]).sum();
        }
        for b in &self.blocks {
            let xs = Mat::from_fn(b.cols.len(), 1, |c, _| x[b.cols[c]]);
            let mut t = Mat::<f64>::zeros(b.d.nrows(), 1);
            matmul(t.as_mut(), Accum::Replace, b.d.as_ref(), xs.as_ref(), 1.0, Par::Seq);
            let t = t.col_as_slice(0);
            for m in &b.members {
                let extra: f64 = m.constants.iter().map(|&(j, v)| v * x[j]).sum();
                let ys = &mut y[m.first_row..m.first_row + t.len()];
                for ((yi, ti), f) in ys.iter_mut().zip(t).zip(&m.scale) {
                    *yi = f * ti + extra;
                }
            }
        }
    }

    /// x = A' y.
    pub fn mul_t(&self, y: &[f64], x: &mut [f64]) {
        let a = &self.a;
        x.fill(0.0);
        for &i in &self.singles {
            if y[i] != 0.0 {
                for k in a.row_ptr[i]..a.row_ptr[i + 1] {
                    x[a.col[k]] += a.val[k] * y[i];
                }
            }
        }
        for b in &self.blocks {
            let nr = b.d.nrows();
            let mut u = Mat::<f64>::zeros(nr, 1);
            for m in &b.members {
                let ys = &y[m.first_row..m.first_row + nr];
                for ((ui, yi), f) in u.col_as_slice_mut(0).iter_mut().zip(ys).zip(&m.scale) {
                    *ui += f * yi;
                }
                let total: f64 = ys.iter().sum();
                m.constants.iter().for_each(|&(j, v)| x[j] += v * total);
            }
            let mut xs = Mat::<f64>::zeros(b.cols.len(), 1);
            matmul(xs.as_mut(), Accum::Replace, b.d.transpose(), u.as_ref(), 1.0, Par::Seq);
            for (c, &j) in b.cols.iter().enumerate() {
                x[j] += xs[(c, 0)];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two singles, then a run of 9 rows on 5 columns (a constant -1 in
    /// the last), its mirror with each row's dense part scaled and a
    /// constant 1.5 column instead, and a run that shares nothing.
    fn matrix() -> RowMatrix {
        let mut e = vec![(0, 0, 1.0), (1, 1, -2.0), (1, 2, 0.5)];
        let dense = |r: usize, c: usize| ((r * 5 + c * 3) % 7) as f64 / 3.0 - 1.0;
        for r in 0..9 {
            let f = 0.5 + r as f64 / 8.0;
            for c in 0..4 {
                e.push((2 + r, c, dense(r, c)));
                e.push((11 + r, c, -f * dense(r, c)));
                e.push((20 + r, c, dense(r, c + 1) + r as f64));
            }
            e.push((2 + r, 5, -1.0));
            e.push((11 + r, 6, 1.5));
            e.push((20 + r, 5, 2.0));
        }
        RowMatrix::from_triplets(29, 7, &e)
    }

    #[test]
    fn shared_blocks_multiply_as_the_rows_do() {
        let a = matrix();
        let g = GroupedRows::new(a.clone());
        assert_eq!(g.singles, vec![0, 1]);
        assert_eq!(g.blocks.len(), 2, "the mirror shares the first run's block, the third has its own");
        assert_eq!(g.blocks[0].members.len(), 2);
        let x: Vec<f64> = (0..7).map(|j| 0.3 * j as f64 - 0.7).collect();
        let (mut want, mut got) = (vec![0.0; 29], vec![0.0; 29]);
        a.mul(&x, &mut want);
        g.mul(&x, &mut got);
        for i in 0..29 {
            assert!((want[i] - got[i]).abs() <= 1e-12, "row {i}: {} vs {}", got[i], want[i]);
        }
        let y: Vec<f64> = (0..29).map(|i| ((i * 11) % 5) as f64 - 1.5).collect();
        let (mut want, mut got) = (vec![0.0; 7], vec![0.0; 7]);
        a.mul_t(&y, &mut want);
        g.mul_t(&y, &mut got);
        for j in 0..7 {
            assert!((want[j] - got[j]).abs() <= 1e-12, "column {j}: {} vs {}", got[j], want[j]);
        }
    }
}
