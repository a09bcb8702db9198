//! A reduced model integrated exactly: rational Krylov projection, modal
//! decomposition, and an exponential integrator for piecewise-constant
//! inputs.
//!
//! Construction (Galerkin projection of C dT/dt = -K T + B w, y = L T):
//! 1. Candidate directions: the uniform field (so that a plate at rest at
//!    ambient is represented exactly), any initial states given, and for
//!    every shift sigma the shift-invert solves (K + sigma C)^-1 [B, L^T]
//!    (one multi-right-hand-side solve per shift). With the input block
//!    the reduced transfer function interpolates H(s) = L (sC + K)^-1 B at
//!    s = sigma; with the output block too, the projection being Galerkin
//!    and the pencil symmetric, it interpolates H' as well (Hermite).
//!    Optionally C^-1 [B, L^T] (the shift at infinity: the initial slope
//!    L C^-1 B of every step response is then exact).
//! 2. C-orthonormalisation (block Gram-Schmidt, twice) with deflation of
//!    directions already in the span: V^T C V = I.
//! 3. K_r = V^T K V is symmetric positive semi-definite; its dense
//!    eigendecomposition K_r = Q diag(lambda) Q^T decouples the reduced
//!    system into modes q = Q^T V^T C T:  dq_i/dt = -lambda_i q_i + b_i . w.
//! 4. For w constant over a step of length dt the modes are integrated
//!    exactly: q_i <- e^{-lambda_i dt} q_i + (1 - e^{-lambda_i dt})/lambda_i b_i . w.
//!
//! The time loop ([`ReducedModel::step`], [`ReducedModel::outputs`], or
//! both in one call, [`ReducedModel::step_outputs`]) is allocation-free and
//! touches only contiguous arrays: O(r (18 + m)) per step for dimension r
//! and m outputs when the inputs change, O(r_a m) while they are held, where
//! r_a <= r counts the modes still moving. A mode whose update leaves it
//! unchanged in floating point (q_i = e^{-lambda_i dt} q_i + f_i exactly)
//! stays unchanged for as long as dt and w do: its output contribution is
//! folded into a constant and it is skipped until dt or w change. This is
//! exact (the same numbers as stepping it, up to the order of summation)
//! and makes long runs with held inputs cheaper as the fast modes settle.

use std::sync::Arc;

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::evd::{ComputeEigenvectors, self_adjoint_evd, self_adjoint_evd_scratch};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};

use crate::error::{SolverError, check_dt, check_len, positive};
use crate::factor::ShiftedCholesky;
use crate::operator::{Functional, N_INPUTS, Operator};
use crate::responses::{UnitResponses, unit_responses_on_schedule};
use crate::stepper::{Method, Stepper, StepperParams};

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

/// What [`ReducedModel::build`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct ReducedInfo {
    /// Dimension of the reduced model (number of modes).
    pub dim: usize,
    /// Number of candidate directions before deflation.
    pub candidates: usize,
    /// Directions dropped as (numerically) in the span of the others.
    pub deflated: usize,
    /// Smallest and largest modal rate, 1/s.
    pub lambda_range_per_s: [f64; 2],
    /// Largest |V^T C V - I| entry: loss of orthogonality of the basis.
    pub orthogonality_error: f64,
}

/// The reduced model: r decoupled modes, m outputs.
#[derive(Debug, Clone)]
pub struct ReducedModel {
    n: usize,
    r: usize,
    m: usize,
    /// Modal rates, 1/s.
    lambda: Vec<f64>,
    /// Modal input matrix, column-major r x 18 (column k contiguous).
    b_modal: Vec<f64>,
    /// Modal output matrix, column-major with a leading dimension of
    /// `m_pad` (mode i's outputs contiguous at `i * m_pad`, zero-padded),
    /// so that the output product runs in fixed-size register blocks.
    l_modal: Vec<f64>,
    /// `m` rounded up to a multiple of [`OUT_BLOCK`].
    m_pad: usize,
    /// Modal basis V Q, column-major n x r.
    basis: Vec<f64>,
    capacity: Arc<Vec<f64>>,
    outputs: Vec<Functional>,
}

/// The state of a reduced run: modal coordinates plus the per-dt and per-w
/// caches that keep [`ReducedModel::step`] cheap, and which modes have
/// settled under the current dt and w. Create with [`ReducedModel::init`].
#[derive(Debug, Clone)]
pub struct ReducedState {
    q: Vec<f64>,
    decay: Vec<f64>,
    /// (1 - e^{-lambda dt}) / lambda times the modal input matrix, r x 18.
    gain: Vec<f64>,
    /// gain * w for the last w.
    forced: Vec<f64>,
    last_dt: f64,
    last_w: [f64; N_INPUTS],
    /// Modes still moving under (last_dt, last_w), ascending.
    active: Vec<usize>,
    /// Sum of `l_modal` column times q over the settled modes (the others),
    /// `m_pad` entries.
    settled_out: Vec<f64>,
}

impl ReducedState {
    /// The modal coordinates.
    pub fn coords(&self) -> &[f64] {
        &self.q
    }
}

/// Output block of the modal output product: 8 f64 accumulators fill 4
/// SSE2 registers (or 2 AVX, 1 AVX-512) and stay there over all modes.
const OUT_BLOCK: usize = 8;

/// `out[o] = base[o] + sum_{i in modes} l[i * stride + o] q[i]` for
/// `o < out.len() <= stride`, `stride` a multiple of [`OUT_BLOCK`]: blocks
/// of 16 (then 8) outputs accumulate in registers over all modes, instead
/// of loading and storing the outputs once per mode.
fn modal_product(l: &[f64], stride: usize, modes: &[usize], q: &[f64], base: &[f64], out: &mut [f64]) {
    let mut o0 = 0;
    while o0 < out.len() {
        if stride - o0 >= 2 * OUT_BLOCK {
            o0 = modal_block::<{ 2 * OUT_BLOCK }>(l, stride, o0, modes, q, base, out);
        } else {
            o0 = modal_block::<OUT_BLOCK>(l, stride, o0, modes, q, base, out);
        }
    }
}

/// One block of [`modal_product`]: outputs `o0..o0 + B`; returns `o0 + B`.
#[inline(always)]
fn modal_block<const B: usize>(
    l: &[f64],
    stride: usize,
    o0: usize,
    modes: &[usize],
    q: &[f64],
    base: &[f64],
    out: &mut [f64],
) -> usize {
    let mut acc = [0.0f64; B];
    acc.copy_from_slice(&base[o0..o0 + B]);
    for &i in modes {
        let col = &l[i * stride + o0..i * stride + o0 + B];
        let qi = q[i];
        for (a, c) in acc.iter_mut().zip(col) {
            *a += c * qi;
        }
    }
    let end = out.len().min(o0 + B);
    out[o0..end].copy_from_slice(&acc[..end - o0]);
    o0 + B
}

/// `forced = gain w` for the column-major r x 18 `gain`: blocks of
/// [`OUT_BLOCK`] modes accumulate in registers over the inputs.
fn forcing(gain: &[f64], r: usize, w: &[f64; N_INPUTS], forced: &mut [f64]) {
    let full = r - r % OUT_BLOCK;
    for (b, blk) in forced[..full].chunks_exact_mut(OUT_BLOCK).enumerate() {
        let i0 = b * OUT_BLOCK;
        let mut acc = [0.0f64; OUT_BLOCK];
        for (k, &wk) in w.iter().enumerate() {
            let g = &gain[k * r + i0..k * r + i0 + OUT_BLOCK];
            acc.iter_mut().zip(g).for_each(|(a, g)| *a += wk * g);
        }
        blk.copy_from_slice(&acc);
    }
    for (i, f) in forced.iter_mut().enumerate().skip(full) {
        *f = w.iter().enumerate().map(|(k, wk)| wk * gain[k * r + i]).sum();
    }
}

/// phi(lambda, t) = (1 - e^{-lambda t}) / lambda, = t at lambda = 0.
fn phi(lambda: f64, t: f64) -> f64 {
    let x = lambda * t;
    if x.abs() < 1e-12 { t } else { -(-x).exp_m1() / lambda }
}

fn evd_err(e: impl std::fmt::Debug) -> SolverError {
    SolverError::LinearAlgebra(format!("eigendecomposition: {e:?}"))
}

fn c_dot(c: &[f64], a: &[f64], b: &[f64]) -> f64 {
    c.iter().zip(a).zip(b).map(|((c, a), b)| c * a * b).sum()
}

impl ReducedModel {
    /// Builds the reduced model of `op` for the output functionals `outputs`.
    ///
    /// ```
    /// use plate_model::{Grid, RigParams};
    /// use plate_solver::{Operator, ReducedModel, ReducedParams};
    /// let rig = RigParams::default();
    /// let op = Operator::new(&rig, &Grid::new(&rig.plate, 20, 20)).unwrap();
    /// let centres = rig.patches.centres(&rig.plate);
    /// let outputs: Vec<_> = centres.iter().map(|c| op.point_functional(c[0], c[1])).collect();
    /// let (model, info) = ReducedModel::build(&op, &outputs, &ReducedParams::default()).unwrap();
    /// let mut z = model.init(&op.initial_state()).unwrap();
    /// let mut w = op.rest_inputs();
    /// w[0] = 1.0;
    /// let mut y = vec![0.0; 16];
    /// for _ in 0..87 {
    ///     model.step(&mut z, 1.0 / 8.7, &w).unwrap();
    ///     model.outputs(&z, &mut y);
    /// }
    /// assert!(y[0] > 25.0 && info.dim == model.dim());
    /// ```
    pub fn build(
        op: &Operator,
        outputs: &[Functional],
        params: &ReducedParams,
    ) -> Result<(ReducedModel, ReducedInfo), SolverError> {
        op.check_functionals(outputs)?;
        let n = op.n_states();
        let m = outputs.len();
        let par = params.par;
        let cap = op.capacity_arc();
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

        // Candidate blocks.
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
        let mut chol = ShiftedCholesky::new(op, 1, par)?;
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
        let candidates: usize = blocks.iter().map(|b| b.ncols()).sum();

        // C-orthonormal basis with deflation.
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
        let vr = v.as_ref().subcols(0, r);

        // Orthogonality check.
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

        // Galerkin K_r = V^T K V and its eigendecomposition.
        let mut kv = Mat::<f64>::zeros(n, r);
        let mut out = vec![0.0; n];
        for j in 0..r {
            op.apply_stiffness(v.col_as_slice(j), &mut out)?;
            kv.col_as_slice_mut(j).copy_from_slice(&out);
        }
        let mut kr = Mat::<f64>::zeros(r, r);
        matmul(kr.as_mut(), Accum::Replace, vr.transpose(), kv.as_ref(), 1.0, par);
        for j in 0..r {
            for i in 0..j {
                let a = 0.5 * (kr[(i, j)] + kr[(j, i)]);
                kr[(i, j)] = a;
                kr[(j, i)] = a;
            }
        }
        let mut s = faer::diag::Diag::<f64>::zeros(r);
        let mut u = Mat::<f64>::zeros(r, r);
        {
            let req = self_adjoint_evd_scratch::<f64>(r, ComputeEigenvectors::Yes, par, Default::default());
            let mut mem = MemBuffer::try_new(req).map_err(evd_err)?;
            self_adjoint_evd(
                kr.as_ref(),
                s.as_mut(),
                Some(u.as_mut()),
                par,
                MemStack::new(&mut mem),
                Default::default(),
            )
            .map_err(evd_err)?;
        }
        // PSD up to rounding: clamp the tiny negative rates rounding leaves.
        let lambda_all: Vec<f64> = (0..r).map(|i| s[i].max(0.0)).collect();
        let mut vm = Mat::<f64>::zeros(n, r);
        matmul(vm.as_mut(), Accum::Replace, vr, u.as_ref(), 1.0, par);

        // Modal input and output matrices.
        let mut bm = Mat::<f64>::zeros(r, N_INPUTS);
        matmul(bm.as_mut(), Accum::Replace, vm.as_ref().transpose(), b_dense.as_ref(), 1.0, par);
        let mut lm = Mat::<f64>::zeros(m, r);
        for (o, f) in outputs.iter().enumerate() {
            for &(st, wt) in f {
                for i in 0..r {
                    lm[(o, i)] += wt * vm[(st, i)];
                }
            }
        }

        let lambda = lambda_all;
        let mut b_modal = vec![0.0; r * N_INPUTS];
        for k in 0..N_INPUTS {
            for i in 0..r {
                b_modal[k * r + i] = bm[(i, k)];
            }
        }
        let m_pad = m.next_multiple_of(OUT_BLOCK);
        let mut l_modal = vec![0.0; m_pad * r];
        for i in 0..r {
            for o in 0..m {
                l_modal[i * m_pad + o] = lm[(o, i)];
            }
        }
        let mut basis = vec![0.0; n * r];
        for i in 0..r {
            basis[i * n..(i + 1) * n].copy_from_slice(vm.col_as_slice(i));
        }
        let lmin = lambda.iter().copied().fold(f64::INFINITY, f64::min);
        let lmax = lambda.iter().copied().fold(0.0, f64::max);
        let info = ReducedInfo {
            dim: r,
            candidates,
            deflated,
            lambda_range_per_s: [lmin, lmax],
            orthogonality_error: orth,
        };
        let model = ReducedModel {
            n,
            r,
            m,
            lambda,
            b_modal,
            l_modal,
            m_pad,
            basis,
            capacity: cap,
            outputs: outputs.to_vec(),
        };
        Ok((model, info))
    }

    /// Dimension (number of modes).
    pub fn dim(&self) -> usize {
        self.r
    }

    /// Number of outputs.
    pub fn n_outputs(&self) -> usize {
        self.m
    }

    /// Number of full states it reconstructs.
    pub fn n_states(&self) -> usize {
        self.n
    }

    /// Modal rates lambda_i, 1/s.
    pub fn rates_per_s(&self) -> &[f64] {
        &self.lambda
    }

    /// The output functionals it was built for.
    pub fn output_functionals(&self) -> &[Functional] {
        &self.outputs
    }

    /// Column `k` of the modal input matrix (`(VQ)^T B e_k`, one entry per
    /// mode): how input `k` drives each mode, per unit of input.
    pub fn modal_input(&self, k: usize) -> &[f64] {
        &self.b_modal[k * self.r..(k + 1) * self.r]
    }

    /// The modal input of a heat source given per state, W: its Galerkin
    /// projection `(VQ)^T s`. Exact for the 18 inputs' own columns; for
    /// other sources as good as the basis represents their response.
    pub fn project_source(&self, source_w: &[f64]) -> Result<Vec<f64>, SolverError> {
        check_len("project_source source", self.n, source_w.len())?;
        Ok((0..self.r)
            .map(|i| self.basis[i * self.n..(i + 1) * self.n].iter().zip(source_w).map(|(v, s)| v * s).sum())
            .collect())
    }

    /// The outputs of mode `i` per unit modal coordinate (column `i` of the
    /// modal output matrix, one entry per output).
    pub fn mode_outputs(&self, i: usize) -> &[f64] {
        &self.l_modal[i * self.m_pad..i * self.m_pad + self.m]
    }

    /// Projects a full state onto the reduced basis: q = (VQ)^T C T, exact
    /// for states in the basis' span (the uniform field always is).
    pub fn init(&self, state_full: &[f64]) -> Result<ReducedState, SolverError> {
        check_len("reduced init state", self.n, state_full.len())?;
        let q = (0..self.r)
            .map(|i| c_dot(&self.capacity, &self.basis[i * self.n..(i + 1) * self.n], state_full))
            .collect();
        Ok(ReducedState {
            q,
            decay: vec![0.0; self.r],
            gain: vec![0.0; self.r * N_INPUTS],
            forced: vec![0.0; self.r],
            last_dt: f64::NAN,
            last_w: [f64::NAN; N_INPUTS],
            active: (0..self.r).collect(),
            settled_out: vec![0.0; self.m_pad],
        })
    }

    /// Advances `z` by `dt_s` with the inputs `w` held constant: exact for
    /// the reduced system. Allocation-free; the exponentials are recomputed
    /// only when dt changes and the forcing only when w changes, and modes
    /// the update no longer changes are skipped until one of them does
    /// (see the module docs).
    pub fn step(&self, z: &mut ReducedState, dt_s: f64, w: &[f64; N_INPUTS]) -> Result<(), SolverError> {
        let r = self.r;
        if z.q.len() != r {
            return Err(SolverError::DimensionMismatch {
                what: "reduced state",
                expected: r,
                found: z.q.len(),
            });
        }
        let mut refresh = false;
        if dt_s.to_bits() != z.last_dt.to_bits() {
            check_dt(dt_s)?;
            for (i, &l) in self.lambda.iter().enumerate() {
                z.decay[i] = (-l * dt_s).exp();
                let ph = phi(l, dt_s);
                for k in 0..N_INPUTS {
                    z.gain[k * r + i] = ph * self.b_modal[k * r + i];
                }
            }
            z.last_dt = dt_s;
            refresh = true;
        }
        if refresh || *w != z.last_w {
            forcing(&z.gain, r, w, &mut z.forced);
            z.last_w = *w;
            refresh = true;
        }
        if refresh {
            // New fixed points: every mode moves again. Settling waits for
            // the next step (one step later costs nothing but that step),
            // so that inputs changing every step take the plain update.
            z.active.clear();
            z.active.extend(0..r);
            z.settled_out.fill(0.0);
            z.q.iter_mut().zip(&z.decay).zip(&z.forced).for_each(|((q, e), f)| *q = e * *q + f);
            return Ok(());
        }
        // Update the moving modes; settle those the update leaves unchanged
        // (then every later update does too), keeping `active` ascending.
        let stride = self.m_pad;
        let mut kept = 0;
        for j in 0..z.active.len() {
            let i = z.active[j];
            let next = z.decay[i] * z.q[i] + z.forced[i];
            if next == z.q[i] {
                let col = &self.l_modal[i * stride..(i + 1) * stride];
                z.settled_out.iter_mut().zip(col).for_each(|(y, c)| *y += c * next);
            } else {
                z.q[i] = next;
                z.active[kept] = i;
                kept += 1;
            }
        }
        z.active.truncate(kept);
        Ok(())
    }

    /// [`Self::step`] followed by [`Self::outputs`] of the new state: the
    /// camera-rate loop in one call.
    pub fn step_outputs(
        &self,
        z: &mut ReducedState,
        dt_s: f64,
        w: &[f64; N_INPUTS],
        out: &mut [f64],
    ) -> Result<(), SolverError> {
        self.step(z, dt_s, w)?;
        self.outputs(z, out);
        Ok(())
    }

    /// Number of modes of `z` still moving under its last dt and inputs
    /// (all of them after [`Self::init`] or a change of dt or w): the cost
    /// of the next [`Self::outputs`] is proportional to it.
    pub fn moving_modes(&self, z: &ReducedState) -> usize {
        z.active.len()
    }

    /// The outputs of `z`: `out` gets `min(out.len(), n_outputs())` values.
    pub fn outputs(&self, z: &ReducedState, out: &mut [f64]) {
        let len = self.m.min(out.len());
        modal_product(&self.l_modal, self.m_pad, &z.active, &z.q, &z.settled_out, &mut out[..len]);
    }

    /// The full field of `z` (all states), for camera synthesis and
    /// inspection. `out_full` must have `n_states()` entries.
    pub fn reconstruct(&self, z: &ReducedState, out_full: &mut [f64]) -> Result<(), SolverError> {
        check_len("reconstruct out_full", self.n, out_full.len())?;
        out_full.fill(0.0);
        for (i, &qi) in z.q.iter().enumerate() {
            let col = &self.basis[i * self.n..(i + 1) * self.n];
            out_full.iter_mut().zip(col).for_each(|(y, c)| *y += c * qi);
        }
        Ok(())
    }

    /// Exact step responses of the reduced model at `times_s`: output `o`'s
    /// response to a unit step of input `k` from a zero state, as
    /// `[k][o][t]` flattened.
    fn step_responses(&self, times_s: &[f64]) -> Vec<f64> {
        let (r, m, nt) = (self.r, self.m, times_s.len());
        let mut out = vec![0.0; N_INPUTS * m * nt];
        let mut ph = vec![0.0; r];
        for (ti, &t) in times_s.iter().enumerate() {
            for (p, &l) in ph.iter_mut().zip(&self.lambda) {
                *p = phi(l, t);
            }
            for k in 0..N_INPUTS {
                for i in 0..r {
                    let c = ph[i] * self.b_modal[k * r + i];
                    if c != 0.0 {
                        for o in 0..m {
                            out[(k * m + o) * nt + ti] += self.l_modal[i * self.m_pad + o] * c;
                        }
                    }
                }
            }
        }
        out
    }

    /// Exact unit step responses of the reduced model, in the layout of
    /// [`crate::unit_responses`].
    pub fn unit_responses(&self, times_s: &[f64]) -> UnitResponses {
        UnitResponses::from_parts(
            times_s.to_vec(),
            self.m,
            self.step_responses(times_s),
            Method::Reduced,
            0.0,
        )
    }

    /// A-posteriori error bound against the full finite-volume model.
    ///
    /// Start both models from an equilibrium T_eq of inputs w_eq that the
    /// reduced model represents exactly (the plate at rest at ambient with
    /// the patches off always is: the uniform field is in every basis),
    /// and let the inputs change only at multiples of `params.dt_s` with
    /// |w_k(t) - w_eq,k| <= W_k. Then at every sample time up to the horizon
    ///
    ///   |y_o(t) - y_o,r(t)| <= sum_k W_k ||h_err,o,k||_L1,
    ///
    /// because the error is the discrete convolution of the input
    /// deviations with the sampled impulse-response error, whose l1 norm
    /// is the total variation of the step-response error
    /// S_err = S_full - S_reduced on the sample grid. [`ErrorBound::bound`]
    /// evaluates the right-hand side.
    ///
    /// S_full comes from the full model's unit responses: Crank-Nicolson
    /// on a step ladder (dt / `initial_substeps` at first, doubling while
    /// the step stays below `max_step_over_time` times the elapsed time,
    /// once the fast modes have died out), run twice with all steps halved
    /// the second time and Richardson-extrapolated (the estimated error of
    /// the reference is reported). The total variation is summed at every
    /// sample while the steps are shorter than dt, then at every step,
    /// where S_err is smooth. Expensive: about 7000 multi-right-hand-side
    /// steps of the full model for a 30-minute horizon.
    pub fn error_bound(&self, op: &Operator, params: &ErrorBoundParams) -> Result<ErrorBound, SolverError> {
        check_len("error_bound operator states", self.n, op.n_states())?;
        let dt = check_dt(params.dt_s)?;
        let horizon = positive("horizon_s", params.horizon_s)?;
        let sub = params.initial_substeps.max(1);
        let growth = params.max_step_over_time;
        if !(growth > 0.0 && growth < 1.0) {
            return Err(SolverError::InvalidParameter {
                name: "max_step_over_time".into(),
                value: growth,
                allowed: "0 < ratio < 1",
            });
        }
        // Step ladder in units of h0 = dt / (2 sub): every step an integer
        // number of h0, so the halved run lands on the same times.
        let unit = dt / (2 * sub) as f64;
        let total_units = (horizon / unit).ceil() as u64;
        let mut steps: Vec<u64> = Vec::new(); // coarse steps, in units
        let mut t_units = 0u64;
        let mut h_units = 2u64; // coarse h = dt / sub
        while t_units < total_units {
            // Grow while h/t stays below the ratio and t is a multiple of 2h.
            while (2 * h_units) as f64 <= growth * t_units as f64 && t_units.is_multiple_of(2 * h_units) {
                h_units *= 2;
            }
            steps.push(h_units);
            t_units += h_units;
        }
        let sample_units = 2 * sub as u64; // dt
        let mut sample_flags = Vec::with_capacity(steps.len());
        let mut t = 0u64;
        for &h in &steps {
            t += h;
            sample_flags.push(h >= sample_units || t.is_multiple_of(sample_units));
        }
        let coarse: Vec<f64> = steps.iter().map(|&h| h as f64 * unit).collect();
        let fine: Vec<f64> = steps.iter().flat_map(|&h| [h as f64 * unit * 0.5; 2]).collect();
        let fine_flags: Vec<bool> = sample_flags.iter().flat_map(|&f| [false, f]).collect();
        let sp = &params.stepper;
        let s_coarse =
            unit_responses_on_schedule(op, Method::CrankNicolson, &coarse, &sample_flags, &self.outputs, sp)?;
        let s_fine =
            unit_responses_on_schedule(op, Method::CrankNicolson, &fine, &fine_flags, &self.outputs, sp)?;
        let times = s_fine.times_s().to_vec();
        let s_red = self.step_responses(&times);
        let nt = times.len();
        let m = self.m;
        let mut l1 = vec![[0.0; N_INPUTS]; m];
        let mut max_err = vec![[0.0; N_INPUTS]; m];
        let mut richardson = vec![[0.0; N_INPUTS]; m];
        for k in 0..N_INPUTS {
            for o in 0..m {
                let a = s_coarse.response(k, o);
                let b = s_fine.response(k, o);
                let red = &s_red[(k * m + o) * nt..(k * m + o + 1) * nt];
                let mut prev = 0.0;
                let (mut tv, mut mx, mut rc) = (0.0f64, 0.0f64, 0.0f64);
                for ti in 0..nt {
                    let full = (4.0 * b[ti] - a[ti]) / 3.0;
                    rc = rc.max((full - b[ti]).abs());
                    let e = full - red[ti];
                    tv += (e - prev).abs();
                    mx = mx.max(e.abs());
                    prev = e;
                }
                l1[o][k] = tv;
                max_err[o][k] = mx;
                richardson[o][k] = rc;
            }
        }
        Ok(ErrorBound {
            dt_s: dt,
            horizon_s: times.last().copied().unwrap_or(0.0),
            times_s: times,
            l1,
            max_err,
            richardson,
        })
    }
}

/// Options of [`ReducedModel::error_bound`].
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorBoundParams {
    /// Sample period, s: inputs change and outputs are read on this grid.
    /// Default 1/8.7 s (the camera's frame period).
    pub dt_s: f64,
    /// Horizon of the bound, s (it holds for runs up to this long).
    /// Default 1800 s.
    pub horizon_s: f64,
    /// Reference steps per sample period at the start. Default 16.
    pub initial_substeps: usize,
    /// The reference step doubles while it stays below this fraction of
    /// the elapsed time. Default 0.005.
    pub max_step_over_time: f64,
    /// Options of the reference stepper (parallelism).
    pub stepper: StepperParams,
}

impl Default for ErrorBoundParams {
    fn default() -> Self {
        Self {
            dt_s: 1.0 / 8.7,
            horizon_s: 1800.0,
            initial_substeps: 16,
            max_step_over_time: 0.005,
            stepper: StepperParams::default(),
        }
    }
}

/// The result of [`ReducedModel::error_bound`].
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorBound {
    /// Sample period, s.
    pub dt_s: f64,
    /// Last time covered, s.
    pub horizon_s: f64,
    /// The times at which the step responses were compared, s.
    pub times_s: Vec<f64>,
    /// ||h_err,o,k||_L1 = total variation of the step-response error, K/W
    /// (K/K for the temperature inputs), per output o and input k.
    pub l1: Vec<[f64; N_INPUTS]>,
    /// max_t |S_err,o,k(t)|, per output and input.
    pub max_err: Vec<[f64; N_INPUTS]>,
    /// Estimated error of the reference itself (difference between the
    /// extrapolated and the finer run), per output and input.
    pub richardson: Vec<[f64; N_INPUTS]>,
}

impl ErrorBound {
    /// The bound on output `o`'s error for input deviations |w_k - w_k(0)|
    /// <= `w_range[k]`.
    pub fn bound(&self, o: usize, w_range: &[f64; N_INPUTS]) -> f64 {
        self.l1.get(o).map(|l| l.iter().zip(w_range).map(|(a, b)| a * b.abs()).sum()).unwrap_or(f64::NAN)
    }
}

/// [`Method::Reduced`] behind the full-state [`Stepper`] interface.
///
/// Each step projects the state and the source onto the reduced basis
/// (Galerkin: a source outside the span the basis was built for is only
/// approximated), integrates exactly, and writes the reconstructed state
/// back. The projection is skipped while the state is the one this
/// stepper returned last. O(n r) per step: use [`ReducedModel`] directly
/// for speed.
#[derive(Debug)]
pub struct ReducedStepper {
    model: ReducedModel,
    q: Vec<f64>,
    qs: Vec<f64>,
    last: Vec<f64>,
}

impl ReducedStepper {
    /// Builds the reduced model of `op` (without outputs) for stepping full states.
    pub fn new(op: &Operator, params: &ReducedParams) -> Result<Self, SolverError> {
        let (model, _) = ReducedModel::build(op, &[], params)?;
        let r = model.r;
        Ok(Self { model, q: vec![0.0; r], qs: vec![0.0; r], last: Vec::new() })
    }

    /// The reduced model behind the stepper.
    pub fn model(&self) -> &ReducedModel {
        &self.model
    }
}

impl Stepper for ReducedStepper {
    fn step(&mut self, state: &mut [f64], dt_s: f64, source_w: &[f64]) -> Result<(), SolverError> {
        let md = &self.model;
        let n = md.n;
        check_len("state", n, state.len())?;
        check_len("source_w", n, source_w.len())?;
        check_dt(dt_s)?;
        if self.last.as_slice() != &*state {
            for i in 0..md.r {
                self.q[i] = c_dot(&md.capacity, &md.basis[i * n..(i + 1) * n], state);
            }
        }
        for i in 0..md.r {
            let col = &md.basis[i * n..(i + 1) * n];
            self.qs[i] = col.iter().zip(source_w).map(|(a, b)| a * b).sum();
        }
        for i in 0..md.r {
            let l = md.lambda[i];
            self.q[i] = (-l * dt_s).exp() * self.q[i] + phi(l, dt_s) * self.qs[i];
        }
        state.fill(0.0);
        for (i, &qi) in self.q.iter().enumerate() {
            let col = &md.basis[i * n..(i + 1) * n];
            state.iter_mut().zip(col).for_each(|(y, c)| *y += c * qi);
        }
        self.last.resize(n, 0.0);
        self.last.copy_from_slice(state);
        Ok(())
    }

    fn reset(&mut self) {
        self.last.clear();
    }

    fn method(&self) -> Method {
        Method::Reduced
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use plate_model::{Grid, RigParams};

    /// The model on a coarse grid with the patch centres as outputs.
    fn model() -> (Operator, ReducedModel) {
        let rig = RigParams::default();
        let op = Operator::new(&rig, &Grid::new(&rig.plate, 12, 12)).unwrap();
        let centres = rig.patches.centres(&rig.plate);
        let outputs: Vec<_> = centres.iter().map(|c| op.point_functional(c[0], c[1])).collect();
        let (m, _) = ReducedModel::build(&op, &outputs, &ReducedParams::default()).unwrap();
        (op, m)
    }

    /// Settling modes is exact: with inputs held long enough for most
    /// modes to settle, and then changed, the coordinates follow the
    /// closed-form modal recursion and the outputs equal the plain sum
    /// over all modes; a change of w (or dt) sets every mode moving again.
    #[test]
    fn settled_modes_change_nothing_but_the_cost() {
        let (op, m) = model();
        let r = m.dim();
        let dt = 1.0 / 8.7;
        let mut z = m.init(&op.initial_state()).unwrap();
        let mut q_ref = z.coords().to_vec();
        let mut y = vec![0.0; m.n_outputs()];
        let mut fewest = r;
        let mut w = op.rest_inputs();
        w[2] = 0.8;
        w[9] = -0.4;
        for k in 0..4000 {
            if k == 3000 {
                w[2] = -0.2;
            }
            m.step_outputs(&mut z, dt, &w, &mut y).unwrap();
            // Reference: every mode integrated in closed form.
            for (i, q) in q_ref.iter_mut().enumerate() {
                let l = m.rates_per_s()[i];
                let bw: f64 = (0..N_INPUTS).map(|j| m.modal_input(j)[i] * w[j]).sum();
                *q = (-l * dt).exp() * *q + phi(l, dt) * bw;
            }
            let scale = q_ref.iter().fold(1.0f64, |a, q| a.max(q.abs()));
            let dq = z.coords().iter().zip(&q_ref).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(dq <= 1e-11 * scale, "frame {k}: coordinates off by {dq}");
            for (o, &yo) in y.iter().enumerate() {
                let plain: f64 = (0..r).map(|i| m.mode_outputs(i)[o] * z.coords()[i]).sum();
                assert!((yo - plain).abs() <= 1e-11 * plain.abs().max(1.0), "frame {k}, output {o}");
            }
            if k == 2999 {
                fewest = m.moving_modes(&z);
            }
            if k == 3000 {
                assert!(m.moving_modes(&z) > fewest, "a change of w must set modes moving again");
            }
        }
        assert!(fewest < r / 2, "only {r} - {fewest} modes settled in 3000 held frames");
    }

    /// The fused call is the two calls, and fewer outputs than the model
    /// has (an odd number, below one register block) are a prefix.
    #[test]
    fn step_outputs_is_step_then_outputs() {
        let (op, m) = model();
        let mut w = op.rest_inputs();
        w[5] = 1.0;
        let mut a = m.init(&op.initial_state()).unwrap();
        let mut b = a.clone();
        let (mut ya, mut yb, mut y3) = (vec![0.0; 16], vec![0.0; 16], vec![0.0; 3]);
        for _ in 0..50 {
            m.step_outputs(&mut a, 0.1, &w, &mut ya).unwrap();
            m.step(&mut b, 0.1, &w).unwrap();
            m.outputs(&b, &mut yb);
            m.outputs(&b, &mut y3);
            assert_eq!(ya, yb);
            assert_eq!(y3, yb[..3]);
        }
        assert!(ya[5] > ya[0] + 0.01);
    }
}
