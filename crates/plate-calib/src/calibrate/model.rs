//! The predictor: the plate's reduced modal model driven by the recorded
//! commands on the recording's own time line, evaluated at the camera
//! pixels.
//!
//! [`ReducedModel::build`] gives r decoupled modes `dq/dt = -lambda q + b w`
//! and outputs `y = l q` (its documented convention, with
//! `q = (VQ)^T C T`). Its modal input and output matrices are read back
//! through [`ReducedModel::init`]: the state `T = C^-1 v` projects to
//! `q = (VQ)^T v`, so `v = B e_k` gives column k of `b` and `v = L_o^T` row o
//! of `l`. The modes are then integrated exactly here, with the
//! exponentials of every interval of the time line computed once per
//! model, for one scalar input signal at a time (the per-gain columns of
//! the separable least squares) or for the whole input vector (a
//! prediction with all gains given).

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};
use plate_model::{Grid, N_PATCHES, PWM_FULL_COUNTS, RigParams, input_vector};
use plate_solver::{Functional, INPUT_SINK, N_INPUTS, Operator, ReducedModel, ReducedParams, SolverError};

/// Which part of a command drives a gain column.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Side {
    /// The whole command, u / 4000 (one gain for heating and cooling).
    Both,
    /// The heating part, max(u, 0) / 4000.
    Heating,
    /// The cooling part, min(u, 0) / 4000 (the power is negative, the gain positive).
    Cooling,
}

impl Side {
    /// The dimensionless drive of command `u` counts.
    pub(crate) fn drive(self, u: i16) -> f64 {
        let full = f64::from(PWM_FULL_COUNTS);
        let u = f64::from(u);
        match self {
            Side::Both => u / full,
            Side::Heating => u.max(0.0) / full,
            Side::Cooling => u.min(0.0) / full,
        }
    }
}

/// The events of a recording the model is stepped through: command
/// changes, ambient samples and output frames, sorted. Interval j is
/// `[t[j], t[j+1])`, with the inputs in force at `t[j]` (zero-order hold).
#[derive(Debug, Clone)]
pub(crate) struct Timeline {
    /// Event times, s, strictly increasing; the plate is at rest at `t[0]`.
    pub t: Vec<f64>,
    /// Commands in force from event j on (interval j), counts; one per event.
    pub u: Vec<[i16; N_PATCHES]>,
    /// Ambient temperature minus its value at `t[0]`, in force from event j
    /// on, deg C, one per event, when the recording has `/ambient`.
    pub ambient_dev: Option<Vec<f64>>,
}

impl Timeline {
    /// Number of events.
    pub(crate) fn len(&self) -> usize {
        self.t.len()
    }
}

/// The modal form of the reduced model for one set of parameters.
#[derive(Debug, Clone)]
pub(crate) struct Modal {
    /// Number of modes.
    pub r: usize,
    /// Modal rates, 1/s.
    pub lambda: Vec<f64>,
    /// Modal input matrix, column k (input k) contiguous: `b[k * r + i]`.
    pub b: Vec<f64>,
    /// Modal output matrix, n_out x r.
    pub l: Mat<f64>,
    /// Background fraction of each output (reads ambient).
    pub background: Vec<f64>,
    /// With a lumped sink: each module's Joule heat into it at full duty, W.
    pub joule_w: Option<[f64; N_PATCHES]>,
}

fn model_err(what: impl Into<String>) -> impl FnOnce(SolverError) -> super::CalibError {
    let what = what.into();
    move |source| super::CalibError::Model { what, source }
}

impl Modal {
    /// Builds the reduced model of `rig` on `grid` for the pixel
    /// functionals `outputs` (cell weights and background fraction).
    pub(crate) fn build(
        rig: &RigParams,
        grid: &Grid,
        outputs: &[(Functional, f64)],
        reduced: &ReducedParams,
    ) -> Result<Self, super::CalibError> {
        let what = || {
            format!(
                "k = {} W/(m K), h = {} W/(m^2 K) on a {} x {} grid",
                rig.material.conductivity_w_per_m_k, rig.losses.loss_w_per_m2_k, grid.nx, grid.ny
            )
        };
        let op = Operator::new(rig, grid).map_err(model_err(what()))?;
        let functionals: Vec<Functional> = outputs.iter().map(|o| o.0.clone()).collect();
        let built = ReducedModel::build(&op, &functionals, reduced);
        super::linalg::settle();
        let (model, _) = built.map_err(model_err(what()))?;
        let r = model.dim();
        // The model's own modal input and output matrices: (VQ)^T B and
        // L (VQ), the Galerkin projections of the inputs and the outputs.
        let mut b = vec![0.0; r * N_INPUTS];
        for k in 0..N_INPUTS {
            b[k * r..(k + 1) * r].copy_from_slice(model.modal_input(k));
        }
        // With a lumped sink, the heat a module pumps into the plate comes
        // out of the sink node (the linear actuator model): the gain's
        // input column is the patch's minus the sink node's.
        let joule_w = op.sink_index().map(|_| {
            let (pumped, sink) = b.split_at_mut(INPUT_SINK * r);
            for k in 0..N_PATCHES {
                pumped[k * r..(k + 1) * r].iter_mut().zip(&sink[..r]).for_each(|(b, s)| *b -= s);
            }
            rig.patches.joule_w_at_full_duty.values()
        });
        let m = outputs.len();
        let mut l = Mat::<f64>::zeros(m, r);
        for i in 0..r {
            l.col_as_slice_mut(i).copy_from_slice(model.mode_outputs(i));
        }
        Ok(Modal {
            r,
            lambda: model.rates_per_s().to_vec(),
            b,
            l,
            background: outputs.iter().map(|o| o.1).collect(),
            joule_w,
        })
    }

    /// Column k of the modal input matrix.
    pub(crate) fn b_col(&self, k: usize) -> &[f64] {
        &self.b[k * self.r..(k + 1) * self.r]
    }

    /// The exact one-interval propagators of the first `n` intervals of
    /// `timeline` (those the fit frames need: computed once, read by every
    /// gain column's run); later intervals are computed as a run reaches
    /// them.
    pub(crate) fn propagator(&self, timeline: &Timeline, n: usize) -> Propagator {
        let r = self.r;
        let n = n.min(timeline.len().saturating_sub(1));
        let mut decay = vec![0.0; n * r];
        let mut phi = vec![0.0; n * r];
        for j in 0..n {
            let dt = timeline.t[j + 1] - timeline.t[j];
            decay_phi_into(&self.lambda, dt, &mut decay[j * r..(j + 1) * r], &mut phi[j * r..(j + 1) * r]);
        }
        Propagator { r, n, lambda: self.lambda.clone(), decay, phi }
    }
}

/// 1 / n!, n = 0..13.
const EXP_SERIES: [f64; 14] = {
    let mut c = [0.0; 14];
    let mut fact = 1.0;
    let mut n = 0;
    while n < 14 {
        if n > 0 {
            fact *= n as f64;
        }
        c[n] = 1.0 / fact;
        n += 1;
    }
    c
};

/// e^{-x} for x >= 0 (0 beyond 700, NaN for NaN or x < 0), to about 2 ulp,
/// with basic arithmetic only.
///
/// Not `f64::exp`: on this project's AVX-512 machines, faer's assembly
/// matrix kernels (private-gemm-x86) return with the upper vector state
/// dirty, after which glibc's `exp` and `expm1` run ~35 times slower (the
/// transition penalty of their SSE code), and the propagator calls them a
/// million times per model (see also [`super::linalg::settle`]).
#[cfg(test)]
pub(crate) fn exp_neg(x: f64) -> f64 {
    if x.is_nan() || x < 0.0 {
        return f64::NAN;
    }
    exp_neg_finite(x)
}

/// [`exp_neg`] for finite x >= 0, without branches, so that a loop over it
/// vectorizes.
#[inline(always)]
fn exp_neg_finite(x: f64) -> f64 {
    // x = k ln 2 - r with |r| <= ln 2 / 2: e^{-x} = 2^{-k} e^{r}. Adding
    // 1.5 * 2^52 rounds x / ln 2 to the nearest integer k and leaves k in
    // the low bits of the sum (0 <= k <= 1010 here).
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    const ROUND: f64 = 6_755_399_441_055_744.0;
    let xc = x.min(700.0);
    let t = xc * std::f64::consts::LOG2_E + ROUND;
    let kf = t - ROUND;
    let k = t.to_bits().wrapping_sub(ROUND.to_bits());
    let r = (kf * LN2_HI - xc) + kf * LN2_LO;
    // Taylor to degree 13: |r|^14 / 14! < 4e-18 for |r| <= 0.35.
    let p = EXP_SERIES.iter().rev().fold(0.0, |p, &c| p * r + c);
    let v = p * f64::from_bits(1023u64.wrapping_sub(k) << 52);
    if x >= 700.0 { 0.0 } else { v }
}

/// (-1)^n / (n + 1)!, n = 0..16.
const PHI_SERIES: [f64; 17] = {
    let mut c = [0.0; 17];
    let mut fact = 1.0;
    let mut n = 0;
    while n < 17 {
        fact *= (n + 1) as f64;
        c[n] = if n % 2 == 0 { 1.0 / fact } else { -1.0 / fact };
        n += 1;
    }
    c
};

/// e^{-lambda dt} and (1 - e^{-lambda dt}) / lambda (= dt at lambda = 0),
/// accurate to a few ulp for every finite lambda dt >= 0; branch-free.
#[inline(always)]
pub(crate) fn decay_phi(lambda: f64, dt: f64) -> (f64, f64) {
    let x = lambda * dt;
    let d = exp_neg_finite(x);
    // (1 - e^{-x}) / x = sum_n (-x)^n / (n + 1)!, to n = 16, for small x.
    let s = PHI_SERIES.iter().rev().fold(0.0, |s, &c| s * x + c);
    let direct = (1.0 - d) / lambda;
    (d, if x < 0.5 { dt * s } else { direct })
}

/// [`decay_phi`] of every rate at one dt.
fn decay_phi_into(lambda: &[f64], dt: f64, decay: &mut [f64], phi: &mut [f64]) {
    for ((&lam, d), p) in lambda.iter().zip(decay.iter_mut()).zip(phi.iter_mut()) {
        (*d, *p) = decay_phi(lam, dt);
    }
}

/// e^{-lambda dt} and (1 - e^{-lambda dt}) / lambda of the first `n`
/// intervals of a time line.
#[derive(Debug, Clone)]
pub(crate) struct Propagator {
    r: usize,
    n: usize,
    lambda: Vec<f64>,
    decay: Vec<f64>,
    phi: Vec<f64>,
}

/// Frames whose modal states are collected before one output product.
const FRAME_BLOCK: usize = 1024;

impl Propagator {
    /// Integrates the modes from rest, with the modal forcing of interval
    /// j written by `forcing(j, f)` (which returns false when it is zero;
    /// `f` holds what it last wrote),
    /// and writes the outputs `l q` at each of the `events` (non-decreasing
    /// event indices) into `out`, frame-major (`out[f * n_out + o]`), in
    /// blocks of [`FRAME_BLOCK`] frames.
    pub(crate) fn run_outputs(
        &self,
        timeline: &Timeline,
        l: MatRef<'_, f64>,
        events: &[usize],
        mut forcing: impl FnMut(usize, &mut [f64]) -> bool,
        out: &mut [f64],
    ) {
        let r = self.r;
        let m = l.nrows();
        let n_events = timeline.len();
        let mut q = vec![0.0; r];
        let mut f = vec![0.0; r];
        let (mut d_tmp, mut p_tmp) = (vec![0.0; r], vec![0.0; r]);
        let mut xb = Mat::<f64>::zeros(r, FRAME_BLOCK.min(events.len()).max(1));
        let (mut f0, mut nb) = (0, 0);
        let mut flush = |xb: &Mat<f64>, f0: usize, nb: usize| {
            let dst = MatMut::from_column_major_slice_mut(&mut out[f0 * m..(f0 + nb) * m], m, nb);
            matmul(dst, Accum::Replace, l, xb.as_ref().subcols(0, nb), 1.0, Par::Seq);
            super::linalg::settle();
        };
        let mut active = false;
        let mut col = 0;
        for j in 0..n_events {
            while col < events.len() && events[col] == j {
                let dst = xb.col_as_slice_mut(nb);
                if active {
                    dst.copy_from_slice(&q);
                } else {
                    dst.fill(0.0);
                }
                nb += 1;
                col += 1;
                if nb == xb.ncols() {
                    flush(&xb, f0, nb);
                    f0 += nb;
                    nb = 0;
                }
            }
            if col >= events.len() || j + 1 >= n_events {
                break;
            }
            let forced = forcing(j, &mut f);
            if !forced && !active {
                continue;
            }
            let (d, p) = if j < self.n {
                (&self.decay[j * r..(j + 1) * r], &self.phi[j * r..(j + 1) * r])
            } else {
                let dt = timeline.t[j + 1] - timeline.t[j];
                decay_phi_into(&self.lambda, dt, &mut d_tmp, &mut p_tmp);
                (&d_tmp[..], &p_tmp[..])
            };
            if forced {
                active = true;
                for i in 0..r {
                    q[i] = d[i] * q[i] + p[i] * f[i];
                }
            } else {
                q.iter_mut().zip(d).for_each(|(q, d)| *q *= d);
            }
        }
        if nb > 0 {
            flush(&xb, f0, nb);
        }
    }
}

/// The response of every output at the `events` to the scalar signal
/// `drive(u_j)` on input `channel`, with unit gain, into `out`: frame-major
/// (`[f * n_out + o]`).
pub(crate) fn signal_response_into(
    modal: &Modal,
    prop: &Propagator,
    timeline: &Timeline,
    events: &[usize],
    channel: usize,
    side: Side,
    out: &mut [f64],
) {
    let bk = modal.b_col(channel);
    // `f` keeps the last forcing written: rewrite it only when the drive changes.
    let mut last = f64::NAN;
    prop.run_outputs(
        timeline,
        modal.l.as_ref(),
        events,
        |j, f| {
            let s = side.drive(timeline.u[j][channel]);
            if s == 0.0 {
                return false;
            }
            if s != last {
                f.iter_mut().zip(bk).for_each(|(f, b)| *f = s * b);
                last = s;
            }
            true
        },
        out,
    );
}

/// Heating and cooling gain of every channel, W at full duty.
pub(crate) type Gains = ([f64; N_PATCHES], [f64; N_PATCHES]);

/// The deviation of every output from the rest temperature at the
/// `events` with all gains given, plus the ambient's own deviation where
/// the recording has it, into `out`: frame-major.
pub(crate) fn predict_into(
    modal: &Modal,
    prop: &Propagator,
    timeline: &Timeline,
    events: &[usize],
    gains: &Gains,
    out: &mut [f64],
) {
    let mut w = [0.0; N_INPUTS];
    // `f` keeps the last forcing written: rebuild it only when w changes.
    let mut last = [f64::NAN; N_INPUTS];
    prop.run_outputs(
        timeline,
        modal.l.as_ref(),
        events,
        |j, f| {
            let u = &timeline.u[j];
            let patch_w: [f64; N_PATCHES] = std::array::from_fn(|p| {
                gains.0[p] * Side::Heating.drive(u[p]) + gains.1[p] * Side::Cooling.drive(u[p])
            });
            // Deviations from rest: the ambient's own where recorded; a
            // constant sink stays at rest, a lumped one takes the Joule heat
            // (the pumped heat is in the gain's input column).
            let ambient_dev = timeline.ambient_dev.as_ref().map_or(0.0, |a| a[j]);
            let sink = modal.joule_w.as_ref().map_or(0.0, |joule| {
                let full = f64::from(PWM_FULL_COUNTS);
                (0..N_PATCHES).map(|p| joule[p] * (f64::from(u[p]) / full).powi(2)).sum()
            });
            w = input_vector(&patch_w, ambient_dev, sink);
            if w.iter().all(|&v| v == 0.0) {
                return false;
            }
            if w == last {
                return true;
            }
            last = w;
            f.fill(0.0);
            for (k, &wk) in w.iter().enumerate() {
                if wk != 0.0 {
                    f.iter_mut().zip(modal.b_col(k)).for_each(|(f, b)| *f += wk * b);
                }
            }
            true
        },
        out,
    );
    let m = modal.l.nrows();
    if let Some(a) = &timeline.ambient_dev {
        for (f, &e) in events.iter().enumerate() {
            for o in 0..m {
                out[f * m + o] += modal.background[o] * a[e];
            }
        }
    }
}

/// [`predict_into`] into a new vector.
pub(crate) fn predict(
    modal: &Modal,
    prop: &Propagator,
    timeline: &Timeline,
    events: &[usize],
    gains: &Gains,
) -> Vec<f64> {
    let mut out = vec![0.0; modal.l.nrows() * events.len()];
    predict_into(modal, prop, timeline, events, gains, &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_neg_and_phi_match_libm() {
        let mut worst: f64 = 0.0;
        let mut worst_phi: f64 = 0.0;
        for i in 0..20000 {
            let x = 1e-9 * (1e12f64).powf(i as f64 / 19999.0); // 1e-9 .. 1e3
            let e = (-x).exp();
            if x < 700.0 {
                worst = worst.max((exp_neg(x) - e).abs() / e);
            } else {
                assert!(exp_neg(x) == 0.0 && e < 1e-303);
            }
            let (d, p) = decay_phi(x, 1.0);
            assert_eq!(d, exp_neg(x));
            let want = -(-x).exp_m1() / x;
            worst_phi = worst_phi.max((p - want).abs() / want);
        }
        assert!(worst < 1e-14, "exp_neg relative error {worst}");
        assert!(worst_phi < 1e-14, "phi relative error {worst_phi}");
        assert_eq!(exp_neg(0.0), 1.0);
        assert_eq!(exp_neg(800.0), 0.0);
        assert!(exp_neg(f64::NAN).is_nan());
        assert_eq!(decay_phi(0.0, 2.0), (1.0, 2.0));
    }
}
