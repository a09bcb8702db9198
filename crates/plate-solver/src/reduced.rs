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
use plate_model::Method;

use crate::basis::{ReducedParams, c_dot, krylov_basis};
use crate::error::{SolverError, check_dt, check_len};
use crate::operator::{Functional, N_INPUTS, Operator};
use crate::responses::UnitResponses;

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
    pub(crate) n: usize,
    pub(crate) r: usize,
    pub(crate) m: usize,
    /// Modal rates, 1/s.
    pub(crate) lambda: Vec<f64>,
    /// Modal input matrix, column-major r x 18 (column k contiguous).
    b_modal: Vec<f64>,
    /// Modal output matrix, column-major with a leading dimension of
    /// `m_pad` (mode i's outputs contiguous at `i * m_pad`, zero-padded),
    /// so that the output product runs in fixed-size register blocks.
    l_modal: Vec<f64>,
    /// `m` rounded up to a multiple of [`OUT_BLOCK`].
    m_pad: usize,
    /// Modal basis V Q, column-major n x r.
    pub(crate) basis: Vec<f64>,
    /// The same values for [`Self::reconstruct`]: for each full block of
    /// [`RECON_BLOCK`] cells, the block's rows of mode 0, 1, ... in turn,
    /// so that the reconstruction reads memory in order (one column per
    /// mode a page apart starved the prefetcher).
    basis_blocked: Vec<f64>,
    pub(crate) capacity: Arc<Vec<f64>>,
    pub(crate) outputs: Vec<Functional>,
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

/// Cells per register block in [`ReducedModel::reconstruct`] (16 f64: 8
/// SSE2 registers of accumulators).
const RECON_BLOCK: usize = 16;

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
pub(crate) fn phi(lambda: f64, t: f64) -> f64 {
    let x = lambda * t;
    if x.abs() < 1e-12 { t } else { -(-x).exp_m1() / lambda }
}

fn evd_err(e: impl std::fmt::Debug) -> SolverError {
    SolverError::LinearAlgebra(format!("eigendecomposition: {e:?}"))
}

/// Step 3: the Galerkin stiffness K_r = V^T K V of the basis `vr` and its
/// eigendecomposition Q diag(lambda) Q^T. Returns the rates (clamped at 0)
/// and the modal basis V Q (n x r).
fn modal_decomposition(
    op: &Operator,
    v: &Mat<f64>,
    r: usize,
    par: Par,
) -> Result<(Vec<f64>, Mat<f64>), SolverError> {
    let n = v.nrows();
    let vr = v.as_ref().subcols(0, r);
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
    let lambda: Vec<f64> = (0..r).map(|i| s[i].max(0.0)).collect();
    let mut vm = Mat::<f64>::zeros(n, r);
    matmul(vm.as_mut(), Accum::Replace, vr, u.as_ref(), 1.0, par);
    Ok((lambda, vm))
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
        let basis = krylov_basis(op, outputs, params)?;
        let (lambda, vm) = modal_decomposition(op, &basis.v, basis.r, params.par)?;
        let lmin = lambda.iter().copied().fold(f64::INFINITY, f64::min);
        let lmax = lambda.iter().copied().fold(0.0, f64::max);
        let info = ReducedInfo {
            dim: basis.r,
            candidates: basis.candidates,
            deflated: basis.deflated,
            lambda_range_per_s: [lmin, lmax],
            orthogonality_error: basis.orthogonality_error,
        };
        Ok((ReducedModel::from_modes(op, outputs, lambda, &vm, params.par), info))
    }

    /// Step 4's arrays from the modes: modal input and output matrices in
    /// the time loop's layouts, and the modal basis.
    fn from_modes(op: &Operator, outputs: &[Functional], lambda: Vec<f64>, vm: &Mat<f64>, par: Par) -> Self {
        let (n, r, m) = (vm.nrows(), vm.ncols(), outputs.len());
        let b_dense = op.input_dense();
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
        // The full blocks of cells, each with its modes one after another.
        let mut basis_blocked = Vec::with_capacity(n / RECON_BLOCK * RECON_BLOCK * r);
        for b in 0..n / RECON_BLOCK {
            for i in 0..r {
                basis_blocked
                    .extend_from_slice(&basis[i * n + b * RECON_BLOCK..i * n + (b + 1) * RECON_BLOCK]);
            }
        }
        ReducedModel {
            n,
            r,
            m,
            lambda,
            b_modal,
            l_modal,
            m_pad,
            basis,
            basis_blocked,
            capacity: op.capacity_arc(),
            outputs: outputs.to_vec(),
        }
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

    /// The full field of mode `i` per unit modal coordinate (column `i` of
    /// the modal basis, `n_states()` entries): what [`Self::reconstruct`]
    /// sums, for callers that map states to other outputs (the twin's whole
    /// camera frame) without a full reconstruction per frame.
    pub fn mode_field(&self, i: usize) -> &[f64] {
        &self.basis[i * self.n..(i + 1) * self.n]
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
        self.reconstruct_coords(&z.q, out_full)
    }

    /// [`Self::reconstruct`] from modal coordinates kept aside (a copy of
    /// [`ReducedState::coords`]): the same bits.
    pub fn reconstruct_coords(&self, q: &[f64], out_full: &mut [f64]) -> Result<(), SolverError> {
        check_len("reconstruct out_full", self.n, out_full.len())?;
        check_len("reconstruct coordinates", self.r, q.len())?;
        // Cells in blocks held in registers across all modes: each cell's
        // sum runs over the modes in the same order as one pass per mode
        // would (so the same bits), without loading and storing the whole
        // field once per mode, which bounded the camera-rate loop.
        let n = self.n;
        let mut blocks = out_full.chunks_exact_mut(RECON_BLOCK);
        let rows = self.basis_blocked.chunks_exact(RECON_BLOCK * self.r);
        for (out, block) in (&mut blocks).zip(rows) {
            let mut acc = [0.0f64; RECON_BLOCK];
            for (row, &qi) in block.chunks_exact(RECON_BLOCK).zip(q) {
                for (a, &c) in acc.iter_mut().zip(row) {
                    *a += c * qi;
                }
            }
            out.copy_from_slice(&acc);
        }
        let tail = blocks.into_remainder();
        let j0 = n - tail.len();
        tail.fill(0.0);
        for (i, &qi) in q.iter().enumerate() {
            let col = &self.basis[i * n + j0..(i + 1) * n];
            tail.iter_mut().zip(col).for_each(|(y, c)| *y += c * qi);
        }
        Ok(())
    }

    /// Exact step responses of the reduced model at `times_s`: output `o`'s
    /// response to a unit step of input `k` from a zero state, as
    /// `[k][o][t]` flattened.
    pub(crate) fn step_responses(&self, times_s: &[f64]) -> Vec<f64> {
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

    /// The blocked reconstruction gives the bits of the plain sum (one
    /// pass per mode, in mode order) on every cell, the tail block (a grid
    /// whose cell count is no multiple of the block) included.
    #[test]
    fn reconstruct_equals_the_plain_sum_bit_for_bit() {
        for (nx, ny) in [(13, 7), (9, 9)] {
            let rig = RigParams::default();
            let op = Operator::new(&rig, &Grid::new(&rig.plate, nx, ny)).unwrap();
            let centres = rig.patches.centres(&rig.plate);
            let outputs: Vec<_> = centres.iter().map(|c| op.point_functional(c[0], c[1])).collect();
            let (m, _) = ReducedModel::build(&op, &outputs, &ReducedParams::default()).unwrap();
            assert_ne!(m.n_states() % RECON_BLOCK, 0, "{nx}x{ny}: no tail to check");
            let mut z = m.init(&op.initial_state()).unwrap();
            let mut w = op.rest_inputs();
            w[3] = 0.7;
            w[11] = -0.3;
            m.step(&mut z, 7.3, &w).unwrap();
            let mut plain = vec![0.0; m.n_states()];
            for (i, &qi) in z.coords().iter().enumerate() {
                plain.iter_mut().zip(m.mode_field(i)).for_each(|(y, c)| *y += c * qi);
            }
            let mut got = vec![f64::NAN; m.n_states()];
            m.reconstruct(&z, &mut got).unwrap();
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&got), bits(&plain), "{nx}x{ny}");
            assert!(got.iter().any(|&t| (t - got[0]).abs() > 1e-3), "a field that varies");
        }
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
