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
use plate_model::{Grid, N_PATCHES, PWM_FULL_COUNTS, RigParams};
use plate_solver::{
    Functional, INPUT_AMBIENT, INPUT_SINK, N_INPUTS, Operator, ReducedModel, ReducedParams, SolverError,
};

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

fn model_err(what: impl Into<String>) -> impl FnOnce(SolverError) -> super::CalibrateError {
    let what = what.into();
    move |source| super::CalibrateError::Model { what, source }
}

impl Modal {
    /// Builds the reduced model of `rig` on `grid` for the pixel
    /// functionals `outputs` (cell weights and background fraction).
    pub(crate) fn build(
        rig: &RigParams,
        grid: &Grid,
        outputs: &[(Functional, f64)],
        reduced: &ReducedParams,
    ) -> Result<Self, super::CalibrateError> {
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
        let n = op.n_states();
        let cap = op.capacity_j_per_k();
        let project = |v: &[f64]| -> Result<Vec<f64>, super::CalibrateError> {
            let t: Vec<f64> = v.iter().zip(cap).map(|(v, c)| v / c).collect();
            Ok(model.init(&t).map_err(model_err(what()))?.coords().to_vec())
        };
        let mut b = vec![0.0; r * N_INPUTS];
        let mut v = vec![0.0; n];
        for k in 0..N_INPUTS {
            v.fill(0.0);
            if let Some((rows, vals)) = op.input_column(k) {
                for (&s, &x) in rows.iter().zip(vals) {
                    v[s] += x;
                }
            }
            b[k * r..(k + 1) * r].copy_from_slice(&project(&v)?);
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
        for (o, (f, _)) in outputs.iter().enumerate() {
            v.fill(0.0);
            for &(s, w) in f {
                v[s] += w;
            }
            let q = project(&v)?;
            for i in 0..r {
                l[(o, i)] = q[i];
            }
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

    /// The exact one-interval propagators of `timeline`.
    pub(crate) fn propagator(&self, timeline: &Timeline) -> Propagator {
        let r = self.r;
        let n = timeline.len().saturating_sub(1);
        let mut decay = vec![0.0; n * r];
        let mut phi = vec![0.0; n * r];
        for j in 0..n {
            let dt = timeline.t[j + 1] - timeline.t[j];
            for (i, &lam) in self.lambda.iter().enumerate() {
                let (d, p) = decay_phi(lam, dt);
                decay[j * r + i] = d;
                phi[j * r + i] = p;
            }
        }
        Propagator { r, decay, phi }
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

/// e^{-x} for x >= 0 (0 beyond 700, NaN for NaN), to about 2 ulp, with
/// basic arithmetic only.
///
/// Not `f64::exp`: on this project's AVX-512 machines, faer's assembly
/// matrix kernels (private-gemm-x86) return with the upper vector state
/// dirty, after which glibc's `exp` and `expm1` run ~35 times slower (the
/// transition penalty of their SSE code), and the propagator calls them a
/// million times per model (see also [`super::linalg::settle`]).
pub(crate) fn exp_neg(x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    if x >= 700.0 {
        return 0.0;
    }
    if x <= 0.0 {
        return if x == 0.0 { 1.0 } else { f64::NAN };
    }
    // x = k ln 2 - r with |r| <= ln 2 / 2: e^{-x} = 2^{-k} e^{r}.
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    let k = (x * std::f64::consts::LOG2_E + 0.5) as i64;
    let kf = k as f64;
    let r = (kf * LN2_HI - x) + kf * LN2_LO;
    // Taylor to degree 13: |r|^14 / 14! < 4e-18 for |r| <= 0.35.
    let p = EXP_SERIES.iter().rev().fold(0.0, |p, &c| p * r + c);
    let er = p;
    er * f64::from_bits(((1023 - k) as u64) << 52)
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
/// accurate to a few ulp for every lambda dt >= 0.
pub(crate) fn decay_phi(lambda: f64, dt: f64) -> (f64, f64) {
    let x = lambda * dt;
    let d = exp_neg(x);
    if x < 0.5 {
        // (1 - e^{-x}) / x = sum_n (-x)^n / (n + 1)!, to n = 16.
        let s = PHI_SERIES.iter().rev().fold(0.0, |s, &c| s * x + c);
        (d, dt * s)
    } else {
        (d, (1.0 - d) / lambda)
    }
}

/// e^{-lambda dt} and (1 - e^{-lambda dt}) / lambda of every interval.
#[derive(Debug, Clone)]
pub(crate) struct Propagator {
    r: usize,
    decay: Vec<f64>,
    phi: Vec<f64>,
}

impl Propagator {
    /// Integrates the modes from rest, with the modal forcing of interval
    /// j written by `forcing(j, f)` (which returns false when it is zero),
    /// and stores the modal state at each of the `events` (non-decreasing
    /// event indices) as the columns of `x` (r x events.len(), zeroed).
    pub(crate) fn run(
        &self,
        n_events: usize,
        events: &[usize],
        mut forcing: impl FnMut(usize, &mut [f64]) -> bool,
        x_out: &mut Mat<f64>,
    ) {
        let r = self.r;
        let mut q = vec![0.0; r];
        let mut f = vec![0.0; r];
        let mut active = false;
        let mut col = 0;
        for j in 0..n_events {
            while col < events.len() && events[col] == j {
                if active {
                    x_out.col_as_slice_mut(col).copy_from_slice(&q);
                }
                col += 1;
            }
            if col >= events.len() || j + 1 >= n_events {
                break;
            }
            let d = &self.decay[j * r..(j + 1) * r];
            if forcing(j, &mut f) {
                active = true;
                let p = &self.phi[j * r..(j + 1) * r];
                for i in 0..r {
                    q[i] = d[i] * q[i] + p[i] * f[i];
                }
            } else if active {
                q.iter_mut().zip(d).for_each(|(q, d)| *q *= d);
            }
        }
    }
}

/// `out` (n_out x n_frames, column-major = frame-major flat) = L X.
pub(crate) fn outputs_into(l: MatRef<'_, f64>, x: MatRef<'_, f64>, out: &mut [f64]) {
    let (m, nf) = (l.nrows(), x.ncols());
    let dst = MatMut::from_column_major_slice_mut(out, m, nf);
    matmul(dst, Accum::Replace, l, x, 1.0, Par::Seq);
    super::linalg::settle();
}

/// The response of every output at the `events` to the scalar signal
/// `drive(u_j)` on input `channel`, with unit gain: frame-major
/// (`[f * n_out + o]`).
pub(crate) fn signal_response(
    modal: &Modal,
    prop: &Propagator,
    timeline: &Timeline,
    events: &[usize],
    channel: usize,
    side: Side,
) -> Vec<f64> {
    let bk = modal.b_col(channel).to_vec();
    let mut x = Mat::<f64>::zeros(modal.r, events.len());
    prop.run(
        timeline.len(),
        events,
        |j, f| {
            let s = side.drive(timeline.u[j][channel]);
            if s == 0.0 {
                return false;
            }
            f.iter_mut().zip(&bk).for_each(|(f, b)| *f = s * b);
            true
        },
        &mut x,
    );
    let mut out = vec![0.0; modal.l.nrows() * events.len()];
    outputs_into(modal.l.as_ref(), x.as_ref(), &mut out);
    out
}

/// Heating and cooling gain of every channel, W at full duty.
pub(crate) type Gains = ([f64; N_PATCHES], [f64; N_PATCHES]);

/// The deviation of every output from the rest temperature at the
/// `events` with all gains given, plus the ambient's own deviation where
/// the recording has it: frame-major.
pub(crate) fn predict(
    modal: &Modal,
    prop: &Propagator,
    timeline: &Timeline,
    events: &[usize],
    gains: &Gains,
) -> Vec<f64> {
    let r = modal.r;
    let mut x = Mat::<f64>::zeros(r, events.len());
    let mut w = [0.0; N_INPUTS];
    prop.run(
        timeline.len(),
        events,
        |j, f| {
            let u = &timeline.u[j];
            for p in 0..N_PATCHES {
                w[p] = gains.0[p] * Side::Heating.drive(u[p]) + gains.1[p] * Side::Cooling.drive(u[p]);
            }
            w[INPUT_AMBIENT] = timeline.ambient_dev.as_ref().map_or(0.0, |a| a[j]);
            if let Some(joule) = &modal.joule_w {
                let full = f64::from(PWM_FULL_COUNTS);
                w[INPUT_SINK] = (0..N_PATCHES).map(|p| joule[p] * (f64::from(u[p]) / full).powi(2)).sum();
            }
            if w.iter().all(|&v| v == 0.0) {
                return false;
            }
            f.fill(0.0);
            for (k, &wk) in w.iter().enumerate() {
                if wk != 0.0 {
                    f.iter_mut().zip(modal.b_col(k)).for_each(|(f, b)| *f += wk * b);
                }
            }
            true
        },
        &mut x,
    );
    let m = modal.l.nrows();
    let mut out = vec![0.0; m * events.len()];
    outputs_into(modal.l.as_ref(), x.as_ref(), &mut out);
    if let Some(a) = &timeline.ambient_dev {
        for (f, &e) in events.iter().enumerate() {
            for o in 0..m {
                out[f * m + o] += modal.background[o] * a[e];
            }
        }
    }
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
