//! The reduced model's projection basis (steps 1 and 2 of
//! [`crate::ReducedModel`]'s construction): candidate directions from
//! shift-invert solves of the input (and output) directions, then a
//! C-orthonormal basis with deflation, and its orthogonality check.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};

use crate::error::{SolverError, check_len, positive};
use crate::factor::ShiftedCholesky;
use crate::operator::{Functional, N_INPUTS, Operator};

/// Options of [`ReducedModel::build`], with documented defaults.
///
/// The dimension is set by the candidate directions: 1 (uniform field) +
/// the initial states + 18 per shift (+ the number of outputs per shift
/// with `output_directions`, + one more block with
/// `instantaneous_directions`), less those deflated. The defaults give 97
/// modes on the PHELP rig and stay within 0.5 mK of the full model at the
/// 16 patch centres over 30 minutes of full-range PRBS inputs on 40x40 and
/// 80x80 grids (tests/reduced.rs); fewer shifts trade accuracy for speed
/// (4 shifts: 65 modes, ~2 mK).
#[derive(Debug, Clone, PartialEq)]
pub struct ReducedParams {
    /// Shifts sigma of the shift-invert solves, 1/s. Default: 6 shifts
    /// log-spaced from 0.003 to 40 1/s (0.003, 0.02, 0.14, 1.0, 6.4, 40),
    /// spanning the rig's time scales from the slowest loss mode (several
    /// hundred seconds) to a few camera frames (8.7 Hz).
    pub shifts_per_s: Vec<f64>,
    /// Also apply the shifts to the output functionals' directions L^T
    /// (Hermite interpolation of the transfer function: much more
    /// accurate at the outputs for about twice the dimension). Default
    /// false: the basis then depends on the inputs only, so every output
    /// and the reconstructed field are equally good.
    pub output_directions: bool,
    /// Also include C^-1 B (and C^-1 L^T with `output_directions`): the
    /// shift at infinity, which makes the initial slope of every step
    /// response exact. Default false (a high shift does nearly as well).
    pub instantaneous_directions: bool,
    /// Full states to represent exactly (e.g. a non-uniform initial field).
    /// The uniform field is always included. Default none.
    pub initial_states: Vec<Vec<f64>>,
    /// A direction whose C-norm falls below this fraction of its original
    /// norm after orthogonalisation is dropped. Default 1e-9.
    pub deflation_tol: f64,
    /// Parallelism of the build (solves, products, eigendecomposition).
    /// Default `Par::Seq`. The time loop is always sequential.
    pub par: Par,
}

impl Default for ReducedParams {
    fn default() -> Self {
        let (lo, hi, n) = (0.003f64, 40.0f64, 6);
        let shifts = (0..n).map(|i| lo * (hi / lo).powf(i as f64 / (n - 1) as f64)).collect();
        Self {
            shifts_per_s: shifts,
            output_directions: false,
            instantaneous_directions: false,
            initial_states: Vec::new(),
            deflation_tol: 1e-9,
            par: Par::Seq,
        }
    }
}

/// A C-orthonormal basis: the first `r` columns of `v` (n x candidates).
pub(crate) struct Basis {
    /// The basis in its first `r` columns.
    pub v: Mat<f64>,
    /// Its dimension.
    pub r: usize,
    /// Number of candidate directions before deflation.
    pub candidates: usize,
    /// Directions dropped as (numerically) in the span of the others.
    pub deflated: usize,
    /// Largest |V^T C V - I| entry: loss of orthogonality of the basis.
    pub orthogonality_error: f64,
}

/// The C inner product `sum_i c_i a_i b_i`.
pub(crate) fn c_dot(c: &[f64], a: &[f64], b: &[f64]) -> f64 {
    c.iter().zip(a).zip(b).map(|((c, a), b)| c * a * b).sum()
}

/// The basis of `op` for the outputs `outputs` under `params` (checked
/// here: the options are all basis options).
pub(crate) fn krylov_basis(
    op: &Operator,
    outputs: &[Functional],
    params: &ReducedParams,
) -> Result<Basis, SolverError> {
    let n = op.n_states();
    check_params(params, n)?;
    let blocks = candidate_blocks(op, outputs, params)?;
    let candidates: usize = blocks.iter().map(|b| b.ncols()).sum();
    let (v, r, deflated) = orthonormalise(op, blocks, n, candidates, params);
    let orthogonality_error = orthogonality_error(op, v.as_ref().subcols(0, r), params.par);
    Ok(Basis { v, r, candidates, deflated, orthogonality_error })
}

/// Checks the options against an operator of `n` states.
fn check_params(params: &ReducedParams, n: usize) -> Result<(), SolverError> {
    for (i, &s) in params.shifts_per_s.iter().enumerate() {
        positive(format!("shifts_per_s[{i}]"), s)?;
    }
    for s in &params.initial_states {
        check_len("initial state", n, s.len())?;
    }
    if !(params.deflation_tol > 0.0 && params.deflation_tol < 1.0) {
        return Err(SolverError::InvalidParameter {
            name: "deflation_tol".into(),
            value: params.deflation_tol,
            allowed: "0 < tol < 1",
        });
    }
    Ok(())
}

/// Step 1: the candidate blocks, the uniform field and the initial states
/// first, then (K + sigma C)^-1 [B, L^T] per shift, then C^-1 [B, L^T].
fn candidate_blocks(
    op: &Operator,
    outputs: &[Functional],
    params: &ReducedParams,
) -> Result<Vec<Mat<f64>>, SolverError> {
    let n = op.n_states();
    let m = outputs.len();
    let cap = op.capacity_arc();

    // Right-hand sides [B, L^T].
    let b_dense = op.input_dense();
    let n_rhs = N_INPUTS + if params.output_directions { m } else { 0 };
    let mut rhs = Mat::<f64>::zeros(n, n_rhs);
    for k in 0..N_INPUTS {
        for i in 0..n {
            rhs[(i, k)] = b_dense[(i, k)];
        }
    }
    if params.output_directions {
        for (o, f) in outputs.iter().enumerate() {
            for &(s, wt) in f {
                rhs[(s, N_INPUTS + o)] += wt;
            }
        }
    }

    let mut blocks: Vec<Mat<f64>> = Vec::new();
    let mut first = Mat::<f64>::zeros(n, 1 + params.initial_states.len());
    for i in 0..n {
        first[(i, 0)] = 1.0;
    }
    for (j, s) in params.initial_states.iter().enumerate() {
        for i in 0..n {
            first[(i, j + 1)] = s[i];
        }
    }
    blocks.push(first);
    let mut chol = ShiftedCholesky::new(op, 1, params.par)?;
    for &sigma in &params.shifts_per_s {
        let mut y = rhs.clone();
        chol.solve_in_place(sigma, y.as_mut())?;
        blocks.push(y);
    }
    if params.instantaneous_directions {
        let mut y = rhs.clone();
        for j in 0..n_rhs {
            for i in 0..n {
                y[(i, j)] /= cap[i];
            }
        }
        blocks.push(y);
    }
    Ok(blocks)
}

/// Step 2: block Gram-Schmidt of the candidates in the C inner product
/// (twice), with deflation. Returns the n x `candidates` matrix whose
/// first r columns are the basis, r, and the number deflated.
fn orthonormalise(
    op: &Operator,
    blocks: Vec<Mat<f64>>,
    n: usize,
    candidates: usize,
    params: &ReducedParams,
) -> (Mat<f64>, usize, usize) {
    let cap = op.capacity_arc();
    let par = params.par;
    let mut v = Mat::<f64>::zeros(n, candidates);
    let mut r = 0usize;
    let mut deflated = 0usize;
    let mut col = vec![0.0; n];
    for mut y in blocks {
        let nb = y.ncols();
        let r0 = r;
        // Unit C-norm columns, so that the deflation test is scale-free.
        let mut live = vec![false; nb];
        for j in 0..nb {
            let c = y.col_as_slice_mut(j);
            let nrm = c_dot(&cap, c, c).sqrt();
            if nrm > 0.0 && nrm.is_finite() {
                c.iter_mut().for_each(|x| *x /= nrm);
                live[j] = true;
            }
        }
        // Block Gram-Schmidt against the basis so far, twice.
        if r > 0 {
            for _ in 0..2 {
                let mut cy = y.clone();
                for j in 0..nb {
                    for (x, c) in cy.col_as_slice_mut(j).iter_mut().zip(cap.iter()) {
                        *x *= c;
                    }
                }
                let mut h = Mat::<f64>::zeros(r, nb);
                matmul(
                    h.as_mut(),
                    Accum::Replace,
                    v.as_ref().subcols(0, r).transpose(),
                    cy.as_ref(),
                    1.0,
                    par,
                );
                matmul(y.as_mut(), Accum::Add, v.as_ref().subcols(0, r), h.as_ref(), -1.0, par);
            }
        }
        // Within the block: modified Gram-Schmidt against the columns
        // accepted from this block (the block is already orthogonal to
        // the earlier ones), twice, with deflation.
        for j in 0..nb {
            if !live[j] {
                deflated += 1;
                continue;
            }
            col.copy_from_slice(y.col_as_slice(j));
            for _ in 0..2 {
                for q in r0..r {
                    let vq = v.col_as_slice(q);
                    let h = c_dot(&cap, vq, &col);
                    col.iter_mut().zip(vq).for_each(|(x, vq)| *x -= h * vq);
                }
            }
            let after = c_dot(&cap, &col, &col).sqrt();
            if after.is_nan() || after <= params.deflation_tol {
                deflated += 1;
                continue;
            }
            let dst = v.col_as_slice_mut(r);
            dst.iter_mut().zip(&col).for_each(|(d, x)| *d = x / after);
            r += 1;
        }
    }
    (v, r, deflated)
}

/// The largest |V^T C V - I| entry of the basis `vr`.
fn orthogonality_error(op: &Operator, vr: faer::MatRef<'_, f64>, par: Par) -> f64 {
    let cap = op.capacity_arc();
    let r = vr.ncols();
    let mut cv = vr.to_owned();
    for j in 0..r {
        for (x, c) in cv.col_as_slice_mut(j).iter_mut().zip(cap.iter()) {
            *x *= c;
        }
    }
    let mut gram = Mat::<f64>::zeros(r, r);
    matmul(gram.as_mut(), Accum::Replace, vr.transpose(), cv.as_ref(), 1.0, par);
    let mut orth = 0.0f64;
    for j in 0..r {
        for i in 0..r {
            let target = if i == j { 1.0 } else { 0.0 };
            orth = orth.max((gram[(i, j)] - target).abs());
        }
    }
    orth
}
