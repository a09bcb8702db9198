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

/// A run of consecutive rows on the same columns, as a dense block.
#[derive(Debug, Clone)]
pub struct RowGroup {
    /// Its first row.
    pub first_row: usize,
    /// Its columns.
    pub cols: Vec<usize>,
    /// rows x cols.
    pub block: Mat<f64>,
}

/// The rows of a [`RowMatrix`] split into dense blocks (runs of rows on
/// the same columns, multiplied by faer's SIMD kernels) and the rest
/// (limits and rates: one or two entries, entry by entry): the products
/// with the band's rows were most of an ADMM iteration's time.
#[derive(Debug, Clone)]
pub struct GroupedRows {
    /// The matrix.
    pub a: RowMatrix,
    /// The dense blocks.
    pub groups: Vec<RowGroup>,
    /// Rows in no block.
    pub singles: Vec<usize>,
}

impl GroupedRows {
    /// Splits `a`.
    pub fn new(a: RowMatrix) -> Self {
        let m = a.n_rows();
        let cols_of = |i: usize| &a.col[a.row_ptr[i]..a.row_ptr[i + 1]];
        let (mut groups, mut singles) = (Vec::new(), Vec::new());
        let mut i = 0;
        while i < m {
            let mut j = i + 1;
            while j < m && cols_of(j) == cols_of(i) {
                j += 1;
            }
            let nc = cols_of(i).len();
            if j - i >= MIN_GROUP && nc > 2 {
                let block = Mat::from_fn(j - i, nc, |r, c| a.val[a.row_ptr[i + r] + c]);
                groups.push(RowGroup { first_row: i, cols: cols_of(i).to_vec(), block });
            } else {
                singles.extend(i..j);
            }
            i = j;
        }
        Self { a, groups, singles }
    }

    /// y = A x.
    pub fn mul(&self, x: &[f64], y: &mut [f64]) {
        let a = &self.a;
        for &i in &self.singles {
            let (s, e) = (a.row_ptr[i], a.row_ptr[i + 1]);
            y[i] = a.col[s..e].iter().zip(&a.val[s..e]).map(|(&j, v)| v * x[j]).sum();
        }
        for g in &self.groups {
            let xs = Mat::from_fn(g.cols.len(), 1, |c, _| x[g.cols[c]]);
            let mut ys = Mat::<f64>::zeros(g.block.nrows(), 1);
            matmul(ys.as_mut(), Accum::Replace, g.block.as_ref(), xs.as_ref(), 1.0, Par::Seq);
            for r in 0..g.block.nrows() {
                y[g.first_row + r] = ys[(r, 0)];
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
        for g in &self.groups {
            let ys = Mat::from_fn(g.block.nrows(), 1, |r, _| y[g.first_row + r]);
            let mut xs = Mat::<f64>::zeros(g.cols.len(), 1);
            matmul(xs.as_mut(), Accum::Replace, g.block.transpose(), ys.as_ref(), 1.0, Par::Seq);
            for (c, &j) in g.cols.iter().enumerate() {
                x[j] += xs[(c, 0)];
            }
        }
    }
}
