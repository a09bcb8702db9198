//! Separable least squares (variable projection) for the plate model.
//!
//! The prediction at frame f and output o is
//!
//! ```text
//! y_of = offset_j(f) + y_fixed,of(theta) + sum_c gain_c R_c,of(theta)
//! ```
//!
//! with theta the nonlinear parameters (ln k, ln g_p, ln h), R_c the unit
//! response to one gain column (a channel's whole command, or its heating
//! or cooling part, at 1 W full-duty gain), y_fixed the response to
//! everything given (gains not fitted, the ambient's own variation) and one
//! free offset per FFC interval (which also holds the ambient level and any
//! camera bias). For fixed theta the gains and offsets follow from a linear
//! least-squares problem: the offsets by centring every column within each
//! interval, the gains by a Householder QR of the centred columns. The
//! outer Levenberg-Marquardt iteration works on the projected residual
//! with Kaufman's approximation of its Jacobian, `-P (dA/dtheta) c`, whose
//! derivative of the prediction at fixed gains is taken by forward
//! differences (one cheap model build and one simulation per parameter, in
//! parallel on the caller's rayon pool).

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};
use plate_model::{Grid, PerPatch, RigParams, Sink};
use plate_solver::ReducedParams;
use rayon::prelude::*;

use super::CalibrateError;
use super::data::{Data, FrameSet};
use super::linalg::{Groups, LinearSolve, lstsq, solve_spd, spd_inverse};
use super::model::{Gains, Modal, Propagator, Side, predict, signal_response};

/// A nonlinear parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Nl {
    /// Plate conductivity k.
    Conductivity,
    /// Sink conductance g_p of patch p.
    Sink(usize),
    /// Face loss h.
    Loss,
    /// Heat capacity of the lumped sink node.
    SinkCapacity,
    /// Conductance of the lumped sink node to ambient.
    SinkToAmbient,
}

impl Nl {
    /// The name of the parameter in the report.
    pub(crate) fn name(self) -> String {
        match self {
            Nl::Conductivity => "conductivity_w_per_m_k".into(),
            Nl::Sink(i) => format!("sink_conductance_w_per_m2_k[{i}]"),
            Nl::Loss => "loss_w_per_m2_k".into(),
            Nl::SinkCapacity => "sink_capacity_j_per_k".into(),
            Nl::SinkToAmbient => "sink_conductance_to_ambient_w_per_k".into(),
        }
    }

    /// Its value in `rig` (the sink's only when it is lumped).
    pub(crate) fn value(self, rig: &RigParams) -> f64 {
        match (self, rig.sink) {
            (Nl::Conductivity, _) => rig.material.conductivity_w_per_m_k,
            (Nl::Sink(i), _) => rig.patches.sink_conductance_w_per_m2_k.get(i),
            (Nl::Loss, _) => rig.losses.loss_w_per_m2_k,
            (Nl::SinkCapacity, Sink::Lumped { capacity_j_per_k, .. }) => capacity_j_per_k,
            (Nl::SinkToAmbient, Sink::Lumped { conductance_to_ambient_w_per_k, .. }) => {
                conductance_to_ambient_w_per_k
            }
            (Nl::SinkCapacity | Nl::SinkToAmbient, Sink::Constant { .. }) => f64::NAN,
        }
    }
}

/// Bounds of the nonlinear parameters, in their own units.
pub(crate) fn bounds(p: Nl) -> [f64; 2] {
    match p {
        Nl::Conductivity => [50.0, 400.0],
        // The lower ends stand for 0 in the log parametrization.
        Nl::Sink(_) => [1e-2, 2000.0],
        Nl::Loss => [1e-3, 100.0],
        // From a bare module base (tens of J/K) to a water-cooled block.
        Nl::SinkCapacity => [1.0, 1e6],
        Nl::SinkToAmbient => [1e-3, 1e3],
    }
}

/// A gain column: channel and the part of its command.
pub(crate) type Column = (usize, Side);

/// What is fitted and how.
#[derive(Debug, Clone)]
pub(crate) struct Layout {
    /// Nonlinear parameters.
    pub nl: Vec<Nl>,
    /// Fitted gain columns (channel, side) that the commands excite.
    pub cols: Vec<(usize, Side)>,
    /// Gains of everything not fitted (fitted sides hold 0), W.
    pub fixed: Gains,
}

/// The rig with the nonlinear parameters `theta` (logs) set.
pub(crate) fn rig_for(base: &RigParams, nl: &[Nl], theta: &[f64]) -> RigParams {
    let mut rig = base.clone();
    let mut g = rig.patches.sink_conductance_w_per_m2_k.values();
    for (p, &t) in nl.iter().zip(theta) {
        let v = t.exp();
        match *p {
            Nl::Conductivity => rig.material.conductivity_w_per_m_k = v,
            Nl::Sink(i) => g[i] = v,
            Nl::Loss => rig.losses.loss_w_per_m2_k = v,
            Nl::SinkCapacity => {
                if let Sink::Lumped { capacity_j_per_k, .. } = &mut rig.sink {
                    *capacity_j_per_k = v;
                }
            }
            Nl::SinkToAmbient => {
                if let Sink::Lumped { conductance_to_ambient_w_per_k, .. } = &mut rig.sink {
                    *conductance_to_ambient_w_per_k = v;
                }
            }
        }
    }
    rig.patches.sink_conductance_w_per_m2_k = PerPatch::Each(g.to_vec());
    rig
}

/// The fixed gains plus the fitted columns' values.
pub(crate) fn gains_with(layout: &Layout, coef: &[f64]) -> Gains {
    let (mut heat, mut cool) = layout.fixed;
    for (&(p, side), &c) in layout.cols.iter().zip(coef) {
        match side {
            Side::Both => {
                heat[p] = c;
                cool[p] = c;
            }
            Side::Heating => heat[p] = c,
            Side::Cooling => cool[p] = c,
        }
    }
    (heat, cool)
}

/// The problem: data, fixed parameters, grid and layout.
pub(crate) struct Problem<'a> {
    pub data: &'a Data,
    pub base: RigParams,
    pub grid: Grid,
    pub reduced: ReducedParams,
    pub layout: Layout,
    pub par: Par,
    pub parallel: bool,
    pub fd_step: f64,
}

/// One evaluation at theta: model, gains, projected residual.
pub(crate) struct Eval {
    pub theta: Vec<f64>,
    pub modal: Modal,
    pub prop: Propagator,
    pub ls: LinearSolve,
    /// Fitted columns the solve left out as collinear (indices into layout.cols).
    pub dropped: Vec<usize>,
    /// Per-interval means of each (unscaled) gain column.
    pub col_means: Vec<Vec<f64>>,
    pub cost: f64,
}

fn groups(fs: &FrameSet, n_out: usize) -> Groups<'_> {
    Groups { interval: &fs.interval, n_int: fs.n_int, n_out }
}

impl Problem<'_> {
    fn n_out(&self) -> usize {
        self.data.n_out()
    }

    pub(crate) fn modal(&self, theta: &[f64]) -> Result<(Modal, Propagator), CalibrateError> {
        let rig = rig_for(&self.base, &self.layout.nl, theta);
        let modal = Modal::build(&rig, &self.grid, &self.data.functionals, &self.reduced)?;
        let prop = modal.propagator(&self.data.timeline);
        Ok((modal, prop))
    }

    /// The full evaluation: unit responses of every fitted column, the
    /// linear solve and the projected residual.
    pub(crate) fn eval(&self, theta: &[f64]) -> Result<Eval, CalibrateError> {
        let (modal, prop) = self.modal(theta)?;
        let fs = &self.data.fit;
        let g = groups(fs, self.n_out());
        let tl = &self.data.timeline;
        let one = |&(p, side): &(usize, Side)| {
            let mut col = signal_response(&modal, &prop, tl, &fs.events, p, side);
            let means = g.center(&mut col);
            (col, means)
        };
        let cols: Vec<(Vec<f64>, Vec<f64>)> = if self.parallel {
            self.layout.cols.par_iter().map(one).collect()
        } else {
            self.layout.cols.iter().map(one).collect()
        };
        let (cols, col_means): (Vec<Vec<f64>>, Vec<Vec<f64>>) = cols.into_iter().unzip();
        let fixed = predict(&modal, &prop, tl, &fs.events, &self.layout.fixed);
        let mut yv: Vec<f64> = fs.y.iter().zip(&fixed).map(|(y, f)| y - f).collect();
        g.center(&mut yv);
        let (ls, dropped) = lstsq(&cols, &yv, self.par);
        let cost = ls.rss;
        Ok(Eval { theta: theta.to_vec(), modal, prop, ls, dropped, col_means, cost })
    }

    /// The prediction (without offsets) at the fit frames with all gains.
    pub(crate) fn predict_at(
        &self,
        modal: &Modal,
        prop: &Propagator,
        fs: &FrameSet,
        gains: &Gains,
    ) -> Vec<f64> {
        predict(modal, prop, &self.data.timeline, &fs.events, gains)
    }

    /// Forward-difference derivatives of the prediction at fixed gains
    /// with respect to every nonlinear parameter (log units): m x n_theta.
    pub(crate) fn derivatives(&self, ev: &Eval) -> Result<Mat<f64>, CalibrateError> {
        let fs = &self.data.fit;
        let gains = gains_with(&self.layout, &ev.ls.coef);
        let y0 = self.predict_at(&ev.modal, &ev.prop, fs, &gains);
        let n = self.layout.nl.len();
        let one = |k: usize| -> Result<Vec<f64>, CalibrateError> {
            let hi = bounds(self.layout.nl[k])[1];
            let mut th = ev.theta.clone();
            let h = if th[k] + self.fd_step > hi.ln() { -self.fd_step } else { self.fd_step };
            th[k] += h;
            let (m, p) = self.modal(&th)?;
            let y1 = self.predict_at(&m, &p, fs, &gains);
            Ok(y1.iter().zip(&y0).map(|(a, b)| (a - b) / h).collect())
        };
        let cols: Vec<Result<Vec<f64>, CalibrateError>> =
            if self.parallel { (0..n).into_par_iter().map(one).collect() } else { (0..n).map(one).collect() };
        let mut d = Mat::<f64>::zeros(y0.len(), n);
        for (k, c) in cols.into_iter().enumerate() {
            d.col_as_slice_mut(k).copy_from_slice(&c?);
        }
        Ok(d)
    }

    /// Kaufman's Jacobian of the projected residual: -P D (centred, with
    /// the gain columns projected out).
    pub(crate) fn projected(&self, ev: &Eval, d: &Mat<f64>) -> Mat<f64> {
        let g = groups(&self.data.fit, self.n_out());
        let mut j = d.clone();
        for k in 0..j.ncols() {
            g.center(j.col_as_slice_mut(k));
        }
        ev.ls.project_out(&mut j, self.par);
        for k in 0..j.ncols() {
            j.col_as_slice_mut(k).iter_mut().for_each(|v| *v = -*v);
        }
        j
    }
}

/// Why the outer iteration stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The gradient is orthogonal to the residual to within the tolerance.
    GradientTolerance,
    /// The Gauss-Newton step would lower the cost by less than the
    /// tolerance times the noise variance: the parameters are within a
    /// fraction of a standard error of the minimum.
    StepTolerance,
    /// Three accepted steps in a row lowered the cost by less than the
    /// tolerance times the noise variance: statistically, nothing is left
    /// to gain.
    CostTolerance,
    /// The iteration limit was reached.
    MaxIterations,
    /// No step along the damped direction reduced the cost.
    NoDecrease,
    /// Nothing nonlinear to fit: the linear solve is the answer.
    LinearOnly,
}

impl StopReason {
    /// True for the reasons that mean a minimum was found.
    pub fn converged(self) -> bool {
        matches!(
            self,
            StopReason::GradientTolerance
                | StopReason::StepTolerance
                | StopReason::CostTolerance
                | StopReason::LinearOnly
        )
    }
}

/// Settings of the outer iteration.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LmSettings {
    pub max_iterations: usize,
    pub gradient_tol: f64,
    pub step_tol_chi2: f64,
    pub cost_tol_chi2: f64,
}

/// The result of the outer iteration.
pub(crate) struct LmResult {
    pub eval: Eval,
    /// Derivatives at the optimum (m x n_theta), raw.
    pub d: Mat<f64>,
    pub stop: StopReason,
    pub iterations: usize,
    pub evaluations: usize,
}

fn gram(j: &Mat<f64>, r: &[f64], par: Par) -> (Vec<f64>, Vec<f64>) {
    let n = j.ncols();
    let mut h = Mat::<f64>::zeros(n, n);
    matmul(h.as_mut(), Accum::Replace, j.transpose(), j.as_ref(), 1.0, par);
    super::linalg::settle();
    let g: Vec<f64> =
        (0..n).map(|k| j.col_as_slice(k).iter().zip(r).map(|(a, b)| a * b).sum::<f64>()).collect();
    let hv: Vec<f64> = (0..n * n).map(|x| h[(x / n, x % n)]).collect();
    (hv, g)
}

/// Consecutive small accepted steps that stop the iteration.
const COST_TOL_STEPS: usize = 3;

/// Levenberg-Marquardt (Nielsen's damping update, Marquardt's diagonal
/// scaling) on the projected residual, within the log bounds.
pub(crate) fn levenberg_marquardt(
    pb: &Problem<'_>,
    theta0: Vec<f64>,
    s: &LmSettings,
) -> Result<LmResult, CalibrateError> {
    let n = theta0.len();
    let (lo, hi): (Vec<f64>, Vec<f64>) = pb
        .layout
        .nl
        .iter()
        .map(|&p| {
            let [a, b] = bounds(p);
            (a.ln(), b.ln())
        })
        .unzip();
    let mut ev = pb.eval(&theta0)?;
    let mut evaluations = 1;
    if n == 0 {
        let d = Mat::<f64>::zeros(ev.ls.resid.len(), 0);
        return Ok(LmResult { eval: ev, d, stop: StopReason::LinearOnly, iterations: 0, evaluations });
    }
    let m = ev.ls.resid.len();
    let p_total = n + ev.ls.a_scaled.ncols() + pb.data.fit.n_int;
    let dof = (m.saturating_sub(p_total)).max(1) as f64;
    let mut d = pb.derivatives(&ev)?;
    evaluations += n;
    let mut j = pb.projected(&ev, &d);
    let mut mu = 1e-3;
    let mut nu = 2.0;
    let mut iterations = 0;
    let mut small_steps = 0;
    let stop;
    loop {
        let (h, g) = gram(&j, &ev.ls.resid, pb.par);
        // Gradient test: the cosine between the residual and each column.
        let rn = ev.cost.sqrt();
        let cos = (0..n)
            .map(|k| {
                let jn = h[k * n + k].sqrt();
                if jn > 0.0 && rn > 0.0 { g[k].abs() / (jn * rn) } else { 0.0 }
            })
            .fold(0.0, f64::max);
        if cos <= s.gradient_tol {
            stop = StopReason::GradientTolerance;
            break;
        }
        // Step test: the undamped Gauss-Newton step would lower the cost by
        // less than `step_tol_chi2` s^2 (it is then a fraction of a
        // standard error in every direction).
        let s2 = ev.cost / dof;
        let neg_g: Vec<f64> = g.iter().map(|v| -v).collect();
        if let Some(gn) = solve_spd(&h, &neg_g) {
            let red: f64 = gn.iter().zip(&g).map(|(a, b)| -a * b).sum::<f64>() / s2;
            if red <= s.step_tol_chi2 {
                stop = StopReason::StepTolerance;
                break;
            }
        }
        if iterations >= s.max_iterations {
            stop = StopReason::MaxIterations;
            break;
        }
        iterations += 1;
        let mut accepted = None;
        for _ in 0..30 {
            let mut a = h.clone();
            for k in 0..n {
                let dk = h[k * n + k].max(1e-12 * (0..n).map(|i| h[i * n + i]).fold(0.0, f64::max));
                a[k * n + k] += mu * dk;
            }
            let Some(delta) = solve_spd(&a, &neg_g) else {
                mu *= nu;
                nu *= 2.0;
                continue;
            };
            let th_new: Vec<f64> = (0..n).map(|k| (ev.theta[k] + delta[k]).clamp(lo[k], hi[k])).collect();
            let step: Vec<f64> = (0..n).map(|k| th_new[k] - ev.theta[k]).collect();
            if step.iter().all(|&x| x.abs() < 1e-12) {
                break;
            }
            let ev_new = pb.eval(&th_new)?;
            evaluations += 1;
            let mut hs = 0.0;
            for a in 0..n {
                for b in 0..n {
                    hs += step[a] * h[a * n + b] * step[b];
                }
            }
            let gs: f64 = step.iter().zip(&g).map(|(a, b)| a * b).sum();
            let predicted = -(2.0 * gs + hs);
            let actual = ev.cost - ev_new.cost;
            if actual > 0.0 {
                let rho = if predicted > 0.0 { actual / predicted } else { 1.0 };
                mu *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
                nu = 2.0;
                accepted = Some((ev_new, actual));
                break;
            }
            mu *= nu;
            nu *= 2.0;
        }
        let Some((ev_new, actual)) = accepted else {
            stop = StopReason::NoDecrease;
            break;
        };
        let s2_now = ev.cost / dof;
        small_steps = if actual < s.cost_tol_chi2 * s2_now { small_steps + 1 } else { 0 };
        ev = ev_new;
        d = pb.derivatives(&ev)?;
        evaluations += n;
        j = pb.projected(&ev, &d);
        if small_steps >= COST_TOL_STEPS {
            stop = StopReason::CostTolerance;
            break;
        }
    }
    Ok(LmResult { eval: ev, d, stop, iterations, evaluations })
}

/// Covariance of (theta, fitted gains) and what the offsets need.
pub(crate) struct Covariance {
    /// Residual variance s^2 = RSS / (n - p), K^2.
    pub s2: f64,
    /// Number of parameters p (nonlinear, gains, offsets).
    pub n_params: usize,
    /// Covariance of [theta (log units), gains (W, kept columns in
    /// layout order; dropped ones have infinite variance)], square.
    pub cov: Mat<f64>,
    /// Per-interval means of every column of [D, A] (unscaled), for the
    /// offsets' variances.
    pub means: Vec<Vec<f64>>,
    /// Rows per interval.
    pub counts: Vec<f64>,
}

/// The covariance at the optimum from the full Jacobian [D, A, offsets]
/// (the offsets eliminated by centring: a Schur complement).
///
/// Outputs that average different numbers of pixels (the single-pixel
/// points and the blocks of `pixels_all`) have different noise variances
/// but equal weights in the fit, so one pooled s^2 misstates the spread of
/// the estimates (on a recording of the fit's own model, the gains'
/// standard errors come out about 20 % larger with the sandwich: the
/// points carry part of their information, with bin^2 times the blocks'
/// noise variance). The covariance is then the sandwich
/// N^-1 (J^T S J) N^-1, N = J^T J, with S the residual variance of each
/// output's class (outputs of as many pixels), each estimated from its own
/// residuals with the same degrees-of-freedom factor n / (n - p). With one
/// class this is s^2 N^-1.
pub(crate) fn covariance(pb: &Problem<'_>, ev: &Eval, d: &Mat<f64>) -> Covariance {
    let fs = &pb.data.fit;
    let g = Groups { interval: &fs.interval, n_int: fs.n_int, n_out: pb.data.n_out() };
    let m = ev.ls.resid.len();
    let n_th = d.ncols();
    let nk = ev.ls.a_scaled.ncols();
    let n_cols = pb.layout.cols.len();
    let kept: Vec<usize> = (0..n_cols).filter(|c| !ev.dropped.contains(c)).collect();
    let mut jc = Mat::<f64>::zeros(m, n_th + nk);
    let mut means = Vec::with_capacity(n_th + n_cols);
    for k in 0..n_th {
        let col = jc.col_as_slice_mut(k);
        col.copy_from_slice(d.col_as_slice(k));
        means.push(g.center(col));
    }
    for c in 0..nk {
        jc.col_as_slice_mut(n_th + c).copy_from_slice(ev.ls.a_scaled.col_as_slice(c));
    }
    let mut nmat = Mat::<f64>::zeros(n_th + nk, n_th + nk);
    let inv = if n_th + nk > 0 {
        matmul(nmat.as_mut(), Accum::Replace, jc.transpose(), jc.as_ref(), 1.0, pb.par);
        super::linalg::settle();
        spd_inverse(&nmat)
    } else {
        nmat
    };
    let n_params = n_th + nk + fs.n_int;
    let dof = (m.saturating_sub(n_params)).max(1) as f64;
    let s2 = ev.ls.rss / dof;
    // Residual variance per output class (outputs of as many pixels).
    let n_out = pb.data.n_out();
    let class_of: Vec<usize> = pb.data.outputs.iter().map(Vec::len).collect();
    let mut classes: Vec<usize> = class_of.clone();
    classes.sort_unstable();
    classes.dedup();
    let (inv, scaled) = if classes.len() > 1 && n_th + nk > 0 {
        let mut rss = vec![0.0f64; classes.len()];
        let mut rows = vec![0.0f64; classes.len()];
        let cls: Vec<usize> = class_of.iter().map(|c| classes.partition_point(|x| x < c)).collect();
        for (i, r) in ev.ls.resid.iter().enumerate() {
            rss[cls[i % n_out]] += r * r;
            rows[cls[i % n_out]] += 1.0;
        }
        let sd: Vec<f64> =
            rss.iter().zip(&rows).map(|(s, n)| (s / n.max(1.0) * m as f64 / dof).sqrt()).collect();
        // J^T S J from the rows scaled by their class's standard deviation
        // (in place: J is not needed after N).
        for k in 0..jc.ncols() {
            for (i, v) in jc.col_as_slice_mut(k).iter_mut().enumerate() {
                *v *= sd[cls[i % n_out]];
            }
        }
        let mut meat = Mat::<f64>::zeros(n_th + nk, n_th + nk);
        matmul(meat.as_mut(), Accum::Replace, jc.transpose(), jc.as_ref(), 1.0, pb.par);
        super::linalg::settle();
        let mut tmp = Mat::<f64>::zeros(n_th + nk, n_th + nk);
        matmul(tmp.as_mut(), Accum::Replace, inv.as_ref(), meat.as_ref(), 1.0, pb.par);
        let mut sandwich = Mat::<f64>::zeros(n_th + nk, n_th + nk);
        matmul(sandwich.as_mut(), Accum::Replace, tmp.as_ref(), inv.as_ref(), 1.0, pb.par);
        super::linalg::settle();
        (sandwich, true)
    } else {
        (inv, false)
    };
    // The sandwich carries the noise variances; s^2 N^-1 otherwise.
    let noise = if scaled { 1.0 } else { s2 };
    // Back to the gains' own units, on the full column list.
    let dim = n_th + n_cols;
    let mut cov = Mat::<f64>::zeros(dim, dim);
    let idx = |i: usize| -> Option<(usize, f64)> {
        if i < n_th {
            Some((i, 1.0))
        } else {
            let c = i - n_th;
            kept.iter().position(|&k| k == c).map(|pos| (n_th + pos, 1.0 / ev.ls.scale[c]))
        }
    };
    for a in 0..dim {
        for b in 0..dim {
            cov[(a, b)] = match (idx(a), idx(b)) {
                (Some((ia, sa)), Some((ib, sb))) => noise * inv[(ia, ib)] * sa * sb,
                _ if a == b => f64::INFINITY,
                _ => 0.0,
            };
        }
    }
    for c in 0..n_cols {
        means.push(ev.col_means[c].clone());
    }
    Covariance { s2, n_params, cov, means, counts: g.counts() }
}

/// Per-output FIT % and RMSE of the prediction `yhat` (offsets included).
pub(crate) struct Scores {
    pub fit_percent: Vec<f64>,
    pub rmse_k: Vec<f64>,
    pub rmse_total_k: f64,
}

/// FIT % = 100 (1 - ||y - yhat|| / ||y - mean y||) and RMSE for the first
/// `n_report` outputs; the total RMSE over them.
pub(crate) fn scores(y: &[f64], yhat: &[f64], n_out: usize, n_report: usize) -> Scores {
    let nf = y.len() / n_out.max(1);
    let mut fit = Vec::with_capacity(n_report);
    let mut rmse = Vec::with_capacity(n_report);
    let mut tot = 0.0;
    for o in 0..n_report {
        let mean = (0..nf).map(|f| y[f * n_out + o]).sum::<f64>() / nf as f64;
        let (mut e2, mut v2) = (0.0, 0.0);
        for f in 0..nf {
            let i = f * n_out + o;
            e2 += (y[i] - yhat[i]).powi(2);
            v2 += (y[i] - mean).powi(2);
        }
        tot += e2;
        fit.push(if v2 > 0.0 { 100.0 * (1.0 - (e2 / v2).sqrt()) } else { f64::NAN });
        rmse.push((e2 / nf as f64).sqrt());
    }
    Scores { fit_percent: fit, rmse_k: rmse, rmse_total_k: (tot / (nf * n_report).max(1) as f64).sqrt() }
}

/// The prediction of `fs` with all parameters given, the offsets fitted
/// per FFC interval: returns (yhat, offsets).
pub(crate) fn predict_with_offsets(
    pb: &Problem<'_>,
    modal: &Modal,
    prop: &Propagator,
    fs: &FrameSet,
    gains: &Gains,
) -> (Vec<f64>, Vec<f64>) {
    let n_out = pb.data.n_out();
    let mut yhat = pb.predict_at(modal, prop, fs, gains);
    let resid: Vec<f64> = fs.y.iter().zip(&yhat).map(|(y, p)| y - p).collect();
    let g = Groups { interval: &fs.interval, n_int: fs.n_int, n_out };
    let off = g.means(&resid);
    for (f, &j) in fs.interval.iter().enumerate() {
        yhat[f * n_out..(f + 1) * n_out].iter_mut().for_each(|v| *v += off[j]);
    }
    (yhat, off)
}

/// The gain columns a fit set's commands excite, and those they never do.
pub(crate) fn excited(data: &Data, wanted: &[Column]) -> (Vec<Column>, Vec<Column>) {
    let last = data.fit.events.last().copied().unwrap_or(0);
    let tl = &data.timeline;
    wanted.iter().partition(|&&(p, side)| (0..last.min(tl.len())).any(|j| side.drive(tl.u[j][p]) != 0.0))
}
