//! Sparse Cholesky factorizations of a C + K, cached per coefficient.
//!
//! Every implicit method solves (a C + K) x = r with a = coef/dt: the
//! symbolic analysis (AMD ordering, elimination tree) depends only on the
//! sparsity pattern and is done once per [`crate::Operator`]; the numeric
//! factor is computed by faer once per distinct `a` and kept in a small
//! least-recently-used cache, so variable steps at events cost one
//! factorization each and the regular step reuses its factor.
//!
//! Solves: when faer chose its simplicial factorization (it does for the
//! plate's 5-point matrices), the factor is copied once into a compact
//! layout (u32 row indices shared by all factors, inverse diagonal apart)
//! and the two triangular solves run on right-hand sides stored in the
//! factor's (permuted) order, interleaved by column. The steppers write
//! their right-hand side straight into that order and read the solution
//! back from it, which saves the two permutation passes and a copy per
//! solve and streams the factor once for all columns. Otherwise faer's
//! own solve is used.

use std::sync::Arc;

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::sparse::linalg::cholesky::{LltRef, SymbolicCholesky, SymbolicCholeskyRaw};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};

use crate::error::SolverError;
use crate::operator::{Operator, Stiffness};

/// Default number of numeric factors kept.
pub const DEFAULT_CACHE_ENTRIES: usize = 8;

/// The strictly lower pattern of a simplicial factor, compact.
#[derive(Debug)]
struct CompactPattern {
    /// Start of each column's off-diagonal entries.
    col_ptr: Vec<u32>,
    /// Their row indices.
    rows: Vec<u32>,
    /// Position of each column's diagonal in faer's value array.
    diag_src: Vec<usize>,
    /// Position of each off-diagonal entry in faer's value array.
    off_src: Vec<usize>,
}

#[derive(Debug)]
struct Entry {
    key: u64,
    /// faer's factor values (only kept on the fallback path).
    l_values: Vec<f64>,
    /// Compact path: 1 / L_jj and the off-diagonal values.
    inv_diag: Vec<f64>,
    off: Vec<f64>,
    last_used: u64,
}

/// The Cholesky factors of a C + K for a few values of a.
pub(crate) struct ShiftedCholesky {
    symbolic: Arc<SymbolicCholesky<usize>>,
    stiffness: Arc<Stiffness>,
    capacity: Arc<Vec<f64>>,
    compact: Option<Arc<CompactPattern>>,
    /// perm[i] = original index of factor row i (identity on the fallback path).
    perm: Arc<Vec<usize>>,
    /// Values of a C + K on the pattern of K (scratch).
    a_values: Vec<f64>,
    /// faer's factor values (scratch of the compact path).
    l_scratch: Vec<f64>,
    entries: Vec<Entry>,
    max_entries: usize,
    clock: u64,
    factor_mem: MemBuffer,
    solve_mem: MemBuffer,
    solve_cols: usize,
    par: Par,
    factorizations: u64,
    /// Right-hand sides in factor order, interleaved: buf[i * ncols + c].
    buf: Vec<f64>,
    ncols: usize,
    /// One row of the interleaved buffer (scratch of the multi-column solve).
    row: Vec<f64>,
}

impl std::fmt::Debug for ShiftedCholesky {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShiftedCholesky")
            .field("n", &self.stiffness.n)
            .field("compact", &self.compact.is_some())
            .field("cached", &self.entries.len())
            .field("factorizations", &self.factorizations)
            .finish_non_exhaustive()
    }
}

fn alloc(req: StackReq) -> Result<MemBuffer, SolverError> {
    MemBuffer::try_new(req).map_err(|_| SolverError::LinearAlgebra("out of memory for workspace".into()))
}

/// The compact pattern of a simplicial factor, if the layout is the usual
/// one (diagonal present in every column) and indices fit in u32.
fn compact_pattern(symbolic: &SymbolicCholesky<usize>) -> Option<CompactPattern> {
    let SymbolicCholeskyRaw::Simplicial(s) = symbolic.raw() else {
        return None;
    };
    let n = s.nrows();
    if s.len_val() >= u32::MAX as usize {
        return None;
    }
    let (cp, ri) = (s.col_ptr(), s.row_idx());
    let mut col_ptr = Vec::with_capacity(n + 1);
    let mut rows = Vec::with_capacity(ri.len().saturating_sub(n));
    let mut diag_src = Vec::with_capacity(n);
    let mut off_src = Vec::with_capacity(ri.len().saturating_sub(n));
    col_ptr.push(0u32);
    for j in 0..n {
        let mut diag = None;
        for p in cp[j]..cp[j + 1] {
            let i = ri[p];
            if i == j {
                diag = Some(p);
            } else if i > j {
                rows.push(i as u32);
                off_src.push(p);
            } else {
                return None; // not lower triangular: unexpected layout
            }
        }
        diag_src.push(diag?);
        col_ptr.push(rows.len() as u32);
    }
    Some(CompactPattern { col_ptr, rows, diag_src, off_src })
}

impl ShiftedCholesky {
    pub fn new(op: &Operator, max_entries: usize, par: Par) -> Result<Self, SolverError> {
        let symbolic = op.symbolic_arc();
        let stiffness = op.stiffness_arc();
        let n = stiffness.n;
        let factor_mem = alloc(symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()))?;
        let compact = compact_pattern(&symbolic).map(Arc::new);
        let (perm, solve_mem) = match (&compact, symbolic.perm()) {
            (Some(_), Some(p)) => (p.arrays().0.to_vec(), alloc(StackReq::EMPTY)?),
            (Some(_), None) => ((0..n).collect(), alloc(StackReq::EMPTY)?),
            (None, _) => ((0..n).collect(), alloc(symbolic.solve_in_place_scratch::<f64>(1, par))?),
        };
        let l_scratch = if compact.is_some() { vec![0.0; symbolic.len_val()] } else { Vec::new() };
        Ok(Self {
            a_values: stiffness.values.clone(),
            symbolic,
            stiffness,
            capacity: op.capacity_arc(),
            compact,
            perm: Arc::new(perm),
            l_scratch,
            entries: Vec::new(),
            max_entries: max_entries.max(1),
            clock: 0,
            factor_mem,
            solve_mem,
            solve_cols: 1,
            par,
            factorizations: 0,
            buf: Vec::new(),
            ncols: 0,
            row: Vec::new(),
        })
    }

    /// Number of numeric factorizations done so far.
    pub fn factorizations(&self) -> u64 {
        self.factorizations
    }

    /// (entries of L, whether the compact simplicial path is used).
    pub fn structure(&self) -> (usize, bool) {
        (self.symbolic.len_val(), self.compact.is_some())
    }

    /// The index of the factor of a C + K, computing it if it is not cached.
    fn factor(&mut self, a: f64) -> Result<usize, SolverError> {
        self.clock += 1;
        let key = a.to_bits();
        if let Some(i) = self.entries.iter().position(|e| e.key == key) {
            self.entries[i].last_used = self.clock;
            return Ok(i);
        }
        if !(a.is_finite() && a >= 0.0) {
            return Err(SolverError::InvalidParameter {
                name: "coefficient of C in a C + K".into(),
                value: a,
                allowed: "a finite number >= 0",
            });
        }
        let st = &self.stiffness;
        self.a_values.copy_from_slice(&st.values);
        for (j, &p) in st.diag_pos.iter().enumerate() {
            self.a_values[p] += a * self.capacity[j];
        }
        // Reuse the least recently used slot's storage when the cache is full.
        let slot = if self.entries.len() < self.max_entries {
            self.entries.push(Entry {
                key: u64::MAX,
                l_values: Vec::new(),
                inv_diag: Vec::new(),
                off: Vec::new(),
                last_used: 0,
            });
            self.entries.len() - 1
        } else {
            let mut best = 0;
            for (i, e) in self.entries.iter().enumerate() {
                if e.last_used < self.entries[best].last_used {
                    best = i;
                }
            }
            best
        };
        let sym = SymbolicSparseColMatRef::new_checked(st.n, st.n, &st.col_ptr, None, &st.row_idx);
        let mat = SparseColMatRef::new(sym, &self.a_values);
        let entry = &mut self.entries[slot];
        entry.key = u64::MAX; // invalid until the factorization succeeds
        let values: &mut Vec<f64> =
            if self.compact.is_some() { &mut self.l_scratch } else { &mut entry.l_values };
        values.resize(self.symbolic.len_val(), 0.0);
        let res = self.symbolic.factorize_numeric_llt::<f64>(
            values,
            mat,
            Side::Lower,
            Default::default(),
            self.par,
            MemStack::new(&mut self.factor_mem),
            Default::default(),
        );
        if res.is_err() {
            // The only numeric failure is a non-positive pivot.
            return Err(SolverError::NotPositiveDefinite { coef: a });
        }
        if let Some(cp) = &self.compact {
            entry.inv_diag.clear();
            entry.inv_diag.extend(cp.diag_src.iter().map(|&p| 1.0 / self.l_scratch[p]));
            entry.off.clear();
            entry.off.extend(cp.off_src.iter().map(|&p| self.l_scratch[p]));
        }
        entry.key = key;
        entry.last_used = self.clock;
        self.factorizations += 1;
        Ok(slot)
    }

    /// Makes sure the factor of a C + K is cached (e.g. before timing).
    pub fn prepare(&mut self, a: f64) -> Result<(), SolverError> {
        self.factor(a).map(|_| ())
    }

    /// Fills the right-hand side of `ncols` columns: entry (row, column) of
    /// the original ordering gets `rhs(row, column)`.
    #[inline]
    pub fn load(&mut self, ncols: usize, rhs: impl Fn(usize, usize) -> f64) {
        let n = self.stiffness.n;
        self.ncols = ncols;
        self.buf.resize(n * ncols, 0.0);
        for (chunk, &orig) in self.buf.chunks_exact_mut(ncols).zip(self.perm.iter()) {
            for (c, x) in chunk.iter_mut().enumerate() {
                *x = rhs(orig, c);
            }
        }
    }

    /// Hands each solution entry (original row, column, value) to `sol`.
    #[inline]
    pub fn unload(&self, mut sol: impl FnMut(usize, usize, f64)) {
        let ncols = self.ncols;
        for (chunk, &orig) in self.buf.chunks_exact(ncols).zip(self.perm.iter()) {
            for (c, &x) in chunk.iter().enumerate() {
                sol(orig, c, x);
            }
        }
    }

    /// Solves (a C + K) X = R for the loaded right-hand sides.
    pub fn solve_loaded(&mut self, a: f64) -> Result<(), SolverError> {
        let slot = self.factor(a)?;
        let n = self.stiffness.n;
        let k = self.ncols;
        if k == 0 {
            return Ok(());
        }
        match &self.compact {
            Some(cp) => {
                let e = &self.entries[slot];
                if k == 1 {
                    solve_one(cp, &e.inv_diag, &e.off, &mut self.buf);
                } else {
                    self.row.resize(k, 0.0);
                    solve_many(cp, &e.inv_diag, &e.off, &mut self.buf, &mut self.row);
                }
            }
            None => {
                // faer's solve wants column-major columns in the original
                // order; the fallback's perm is the identity, so transpose.
                if k > self.solve_cols {
                    self.solve_mem = alloc(self.symbolic.solve_in_place_scratch::<f64>(k, self.par))?;
                    self.solve_cols = k;
                }
                let mut colmajor = vec![0.0; n * k];
                for i in 0..n {
                    for c in 0..k {
                        colmajor[c * n + i] = self.buf[i * k + c];
                    }
                }
                let llt = LltRef::<'_, usize, f64>::new(&self.symbolic, &self.entries[slot].l_values);
                llt.solve_in_place_with_conj(
                    Conj::No,
                    MatMut::from_column_major_slice_mut(&mut colmajor, n, k),
                    self.par,
                    MemStack::new(&mut self.solve_mem),
                );
                for i in 0..n {
                    for c in 0..k {
                        self.buf[i * k + c] = colmajor[c * n + i];
                    }
                }
            }
        }
        Ok(())
    }

    /// Solves (a C + K) X = R in place for column-major R (n x ncols).
    pub fn solve_in_place(&mut self, a: f64, rhs: MatMut<'_, f64>) -> Result<(), SolverError> {
        let k = rhs.ncols();
        let mut rhs = rhs;
        self.load(k, |i, c| rhs[(i, c)]);
        self.solve_loaded(a)?;
        self.unload(|i, c, x| rhs[(i, c)] = x);
        Ok(())
    }
}

/// L L^T x = b for one right-hand side in factor order.
fn solve_one(cp: &CompactPattern, inv_diag: &[f64], off: &[f64], x: &mut [f64]) {
    let n = inv_diag.len();
    // Forward, column-oriented: independent scatter updates.
    for j in 0..n {
        let xj = x[j] * inv_diag[j];
        x[j] = xj;
        let (a, b) = (cp.col_ptr[j] as usize, cp.col_ptr[j + 1] as usize);
        for (&i, &l) in cp.rows[a..b].iter().zip(&off[a..b]) {
            x[i as usize] -= l * xj;
        }
    }
    // Backward with L^T, column-oriented gathers, four partial sums to
    // break the dependency chain.
    for j in (0..n).rev() {
        let (a, b) = (cp.col_ptr[j] as usize, cp.col_ptr[j + 1] as usize);
        let rows = &cp.rows[a..b];
        let vals = &off[a..b];
        let mut acc = [0.0f64; 4];
        let mut rc = rows.chunks_exact(4);
        let mut vc = vals.chunks_exact(4);
        for (r4, v4) in (&mut rc).zip(&mut vc) {
            for q in 0..4 {
                acc[q] += v4[q] * x[r4[q] as usize];
            }
        }
        let mut tail = 0.0;
        for (&i, &l) in rc.remainder().iter().zip(vc.remainder()) {
            tail += l * x[i as usize];
        }
        let s = (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail;
        x[j] = (x[j] - s) * inv_diag[j];
    }
}

/// L L^T X = B for k interleaved right-hand sides (x[i * k + c]).
fn solve_many(cp: &CompactPattern, inv_diag: &[f64], off: &[f64], x: &mut [f64], xj: &mut [f64]) {
    let n = inv_diag.len();
    let k = xj.len();
    for j in 0..n {
        let d = inv_diag[j];
        for (c, v) in xj.iter_mut().enumerate() {
            *v = x[j * k + c] * d;
        }
        x[j * k..(j + 1) * k].copy_from_slice(xj);
        let (a, b) = (cp.col_ptr[j] as usize, cp.col_ptr[j + 1] as usize);
        for (&i, &l) in cp.rows[a..b].iter().zip(&off[a..b]) {
            let row = &mut x[i as usize * k..(i as usize + 1) * k];
            row.iter_mut().zip(xj.iter()).for_each(|(r, v)| *r -= l * v);
        }
    }
    for j in (0..n).rev() {
        let (a, b) = (cp.col_ptr[j] as usize, cp.col_ptr[j + 1] as usize);
        xj.copy_from_slice(&x[j * k..(j + 1) * k]);
        for (&i, &l) in cp.rows[a..b].iter().zip(&off[a..b]) {
            let row = &x[i as usize * k..(i as usize + 1) * k];
            xj.iter_mut().zip(row).for_each(|(v, r)| *v -= l * r);
        }
        let d = inv_diag[j];
        for (c, v) in xj.iter().enumerate() {
            x[j * k + c] = v * d;
        }
    }
}
