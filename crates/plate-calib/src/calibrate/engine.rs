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
//! interval, the gains by the normal equations of the centred columns
//! scaled to unit norm (their Gram matrix in one product over all
//! residuals, then Cholesky). The outer Levenberg-Marquardt iteration works
//! on the projected residual with Kaufman's approximation of its Jacobian,
//! `J = -P (dA/dtheta) c`, whose derivative of the prediction at fixed
//! gains, D, is taken by forward differences (one cheap model build and one
//! simulation per parameter, in parallel on the caller's rayon pool). J is
//! never formed: J^T J and J^T r follow from D^T D, D^T A and D^T r (one
//! pass over D), and the same products give the covariance. Each fit starts
//! from the optimum of the problem thinned to every 8th frame ([`fit`]).

use faer::{Mat, MatRef, Par};
use plate_model::{Grid, PerPatch, RigParams, Sink};
use plate_solver::ReducedParams;
use rayon::prelude::*;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use super::CalibError;
use super::data::{Data, FrameSet};
use super::linalg::{Groups, LinearSolve, at_b, lstsq, solve_upper_t};
use super::model::{Gains, Modal, Propagator, Side, predict, predict_into, signal_response_into};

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
    let mut g = layout.fixed;
    for (&(p, side), &c) in layout.cols.iter().zip(coef) {
        match side {
            Side::Both => {
                g.heating_w[p] = c;
                g.cooling_w[p] = c;
            }
            Side::Heating => g.heating_w[p] = c,
            Side::Cooling => g.cooling_w[p] = c,
            // Not a gain: the Joule column's value enters the model's sink.
            Side::Joule => {}
        }
    }
    g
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
    /// [`super::CalibrateOptions::cancel`], looked at before every model build.
    pub cancel: Option<Arc<AtomicBool>>,
}

/// [`CalibError::Cancelled`] once `flag` is raised.
pub(crate) fn check_cancel(flag: Option<&AtomicBool>) -> Result<(), CalibError> {
    match flag {
        Some(f) if f.load(Ordering::Relaxed) => Err(CalibError::Cancelled),
        _ => Ok(()),
    }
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

/// The forward-difference derivatives of the prediction at fixed gains,
/// D (m x n_theta, centred per interval), reduced to what the outer
/// iteration and the covariance need.
pub(crate) struct Derivs {
    /// Per-interval means of each column of D before centring.
    pub means: Vec<Vec<f64>>,
    /// D^T D, n_theta x n_theta.
    pub dtd: Mat<f64>,
    /// D^T A with A the kept gain columns scaled to unit norm, n_theta x nk.
    pub dta: Mat<f64>,
    /// D^T r with r the residual.
    pub dtr: Vec<f64>,
    /// [D, A]^T [D, A] over the rows of each output class but the largest
    /// ([`minor_class_grams`]): empty with one class.
    pub class_grams: Vec<(usize, Mat<f64>)>,
}

/// Outputs that average as many pixels form a class (the single-pixel
/// points, the blocks of `pixels_all`): the classes' member counts in
/// increasing order, and each output's class.
pub(crate) fn output_classes(data: &Data) -> (Vec<usize>, Vec<usize>) {
    let members: Vec<usize> = data.outputs.iter().map(Vec::len).collect();
    let mut classes = members.clone();
    classes.sort_unstable();
    classes.dedup();
    let of = members.iter().map(|c| classes.partition_point(|x| x < c)).collect();
    (classes, of)
}

/// [D, A]^T [D, A] over the rows of each output class except the one with
/// the most outputs (its Gram is the whole one minus these): what the
/// covariance's sandwich needs, at the cost of a pass over the minor
/// classes' rows only (the 16 points against the blocks of `pixels_all`).
fn minor_class_grams(data: &Data, d: MatRef<'_, f64>, a: MatRef<'_, f64>) -> Vec<(usize, Mat<f64>)> {
    let (classes, of) = output_classes(data);
    if classes.len() < 2 {
        return Vec::new();
    }
    let n_out = data.n_out();
    let count = |c: usize| of.iter().filter(|&&k| k == c).count();
    let major = (0..classes.len()).max_by_key(|&c| count(c)).unwrap_or(0);
    let (nd, na) = (d.ncols(), a.ncols());
    let dim = nd + na;
    let frames = a.nrows().max(d.nrows()) / n_out.max(1);
    let mut out = Vec::new();
    let mut v = vec![0.0; dim];
    for c in (0..classes.len()).filter(|&c| c != major) {
        let mut g = Mat::<f64>::zeros(dim, dim);
        for f in 0..frames {
            for o in (0..n_out).filter(|&o| of[o] == c) {
                let i = f * n_out + o;
                for k in 0..nd {
                    v[k] = d[(i, k)];
                }
                for k in 0..na {
                    v[nd + k] = a[(i, k)];
                }
                for p in 0..dim {
                    for q in p..dim {
                        g[(p, q)] += v[p] * v[q];
                    }
                }
            }
        }
        for p in 0..dim {
            for q in 0..p {
                g[(p, q)] = g[(q, p)];
            }
        }
        out.push((c, g));
    }
    out
}

fn groups(fs: &FrameSet, n_out: usize) -> Groups<'_> {
    Groups { interval: &fs.interval, n_int: fs.n_int, n_out }
}

impl Problem<'_> {
    /// The same problem (model, layout, options) on other data, e.g. the
    /// fit window thinned to fewer frames.
    pub(crate) fn clone_on<'b>(&self, data: &'b Data) -> Problem<'b> {
        Problem {
            data,
            base: self.base.clone(),
            grid: self.grid,
            reduced: self.reduced.clone(),
            layout: self.layout.clone(),
            par: self.par,
            parallel: self.parallel,
            fd_step: self.fd_step,
            cancel: self.cancel.clone(),
        }
    }

    /// The fitted Joule heat per module at full duty, W: the Joule
    /// column's coefficient, when it is fitted.
    pub(crate) fn fitted_joule_w(&self, coef: &[f64]) -> Option<f64> {
        self.layout.cols.iter().position(|c| c.1 == Side::Joule).and_then(|c| coef.get(c).copied())
    }

    fn n_out(&self) -> usize {
        self.data.n_out()
    }

    /// The model at theta, with the propagators of the fit frames' intervals.
    pub(crate) fn modal(&self, theta: &[f64]) -> Result<(Modal, Propagator), CalibError> {
        let last = self.data.fit.events.last().copied().unwrap_or(0);
        self.modal_upto(theta, last)
    }

    /// The model at theta, with the propagators of the first `n` intervals
    /// stored (the rest are computed as a run reaches them).
    fn modal_upto(&self, theta: &[f64], n: usize) -> Result<(Modal, Propagator), CalibError> {
        // Every evaluation and derivative column passes here: the place to stop.
        check_cancel(self.cancel.as_deref())?;
        let rig = rig_for(&self.base, &self.layout.nl, theta);
        let modal = Modal::build(&rig, &self.grid, &self.data.functionals, &self.reduced)?;
        let prop = modal.propagator(&self.data.timeline, n);
        Ok((modal, prop))
    }

    /// The full evaluation: unit responses of every fitted column, the
    /// linear solve and the projected residual.
    pub(crate) fn eval(&self, theta: &[f64]) -> Result<Eval, CalibError> {
        let (modal, prop) = self.modal(theta)?;
        let fs = &self.data.fit;
        let g = groups(fs, self.n_out());
        let tl = &self.data.timeline;
        let m = fs.y.len();
        let nc = self.layout.cols.len();
        // The gain columns' responses, then y minus the fixed prediction,
        // each centred per interval.
        let mut ay = vec![0.0; m * (nc + 1)];
        let one = |(c, col): (usize, &mut [f64])| {
            if let Some(&(p, side)) = self.layout.cols.get(c) {
                signal_response_into(&modal, &prop, tl, &fs.events, p, side, col);
            } else {
                predict_into(&modal, &prop, tl, &fs.events, &self.layout.fixed, col);
                col.iter_mut().zip(&fs.y).for_each(|(v, y)| *v = y - *v);
            }
            g.center(col)
        };
        let mut col_means: Vec<Vec<f64>> = if self.parallel {
            ay.par_chunks_mut(m.max(1)).enumerate().map(one).collect()
        } else {
            ay.chunks_mut(m.max(1)).enumerate().map(one).collect()
        };
        col_means.truncate(nc);
        let (ls, dropped) = lstsq(ay, m, nc, self.par, self.parallel);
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
    /// with respect to every nonlinear parameter (log units), centred per
    /// interval, and their products with themselves, the gain columns and
    /// the residual.
    pub(crate) fn derivatives(&self, ev: &Eval) -> Result<Derivs, CalibError> {
        let n = self.layout.nl.len();
        if n == 0 {
            let (dtd, dta) = (Mat::zeros(0, 0), Mat::zeros(0, ev.ls.ncols()));
            let a = ev.ls.a_scaled();
            let class_grams =
                minor_class_grams(self.data, MatRef::from_column_major_slice(&[], a.nrows(), 0), a);
            return Ok(Derivs { means: Vec::new(), dtd, dta, dtr: Vec::new(), class_grams });
        }
        let fs = &self.data.fit;
        let g = groups(fs, self.n_out());
        let tl = &self.data.timeline;
        let gains = gains_with(&self.layout, &ev.ls.coef);
        // The prediction at fixed linear coefficients includes the fitted
        // Joule heat: its response moves with the plate's and the sink's
        // parameters too. Left out, the derivatives missed its part, the
        // gradient was not the cost's, and no step lowered the cost
        // (`no_decrease` after 1-2 iterations in
        // results-fine-dynamic-20-23).
        let joule = self.fitted_joule_w(&ev.ls.coef);
        let mut modal0 = ev.modal.clone();
        with_joule(&mut modal0, joule);
        let y0 = self.predict_at(&modal0, &ev.prop, fs, &gains);
        let m = y0.len();
        let mut d = vec![0.0; m * n];
        let one = |(k, col): (usize, &mut [f64])| -> Result<Vec<f64>, CalibError> {
            let hi = bounds(self.layout.nl[k])[1];
            let mut th = ev.theta.clone();
            let h = if th[k] + self.fd_step > hi.ln() { -self.fd_step } else { self.fd_step };
            th[k] += h;
            // Used once: the propagators are computed during the run.
            let (mut md, p) = self.modal_upto(&th, 0)?;
            with_joule(&mut md, joule);
            predict_into(&md, &p, tl, &fs.events, &gains, col);
            col.iter_mut().zip(&y0).for_each(|(a, b)| *a = (*a - b) / h);
            Ok(g.center(col))
        };
        let means: Vec<Result<Vec<f64>, CalibError>> = if self.parallel {
            d.par_chunks_mut(m.max(1)).enumerate().map(one).collect()
        } else {
            d.chunks_mut(m.max(1)).enumerate().map(one).collect()
        };
        let means = means.into_iter().collect::<Result<Vec<_>, _>>()?;
        let dm = MatRef::from_column_major_slice(&d, m, n);
        let a = ev.ls.a_scaled();
        let r = MatRef::from_column_major_slice(&ev.ls.resid, m, 1);
        let [dtd, dta, dtr] = at_b(dm, [dm, a, r], self.par, self.parallel);
        let dtr = (0..n).map(|k| dtr[(k, 0)]).collect();
        let class_grams = minor_class_grams(self.data, dm, a);
        Ok(Derivs { means, dtd, dta, dtr, class_grams })
    }
}

/// Sets a model's Joule heat (every module's, W at full duty) to `joule`,
/// when given and the model has a lumped sink.
pub(crate) fn with_joule(modal: &mut Modal, joule: Option<f64>) {
    if let (Some(j), Some(_)) = (joule, &modal.joule_w) {
        modal.joule_w = Some([j; plate_model::N_PATCHES]);
    }
}

/// J^T J and J^T r of Kaufman's Jacobian of the projected residual,
/// J = -P D (P removes the gain columns), from the products of [`Derivs`]:
/// J^T J = D^T D - (A^T D)^T (A^T A)^-1 (A^T D) and, r being orthogonal to
/// the gain columns, J^T r = -D^T r. Row-major n x n and n.
pub(crate) fn normal_equations(ls: &LinearSolve, dv: &Derivs) -> (Vec<f64>, Vec<f64>) {
    let n = dv.dtd.nrows();
    let nk = ls.ncols();
    // W = R^-T (A^T D), nk x n: J^T J = D^T D - W^T W.
    let w: Vec<Vec<f64>> = (0..n)
        .map(|k| {
            let col: Vec<f64> = (0..nk).map(|c| dv.dta[(k, c)]).collect();
            solve_upper_t(ls.r.as_ref(), &col)
        })
        .collect();
    let mut h = vec![0.0; n * n];
    for a in 0..n {
        for b in 0..n {
            let wtw: f64 = w[a].iter().zip(&w[b]).map(|(x, y)| x * y).sum();
            h[a * n + b] = dv.dtd[(a, b)] - wtw;
        }
    }
    // Symmetric up to rounding.
    for a in 0..n {
        for b in 0..a {
            let v = 0.5 * (h[a * n + b] + h[b * n + a]);
            h[a * n + b] = v;
            h[b * n + a] = v;
        }
    }
    let g = dv.dtr.iter().map(|v| -v).collect();
    (h, g)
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
    wanted.iter().partition(|&&(p, side)| (0..last.min(tl.len())).any(|j| side.signal(p, &tl.u[j]) != 0.0))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {

    use plate_model::{InputSpec, Method, Scenario};

    use super::*;
    use crate::calibrate::solve::WARM_STRIDE;
    use crate::calibrate::{CalibrateOptions, base_rig, load};

    /// The warm start's thinned problem drops only time-line events where
    /// nothing changes (exact under the zero-order hold), so at the frames
    /// it keeps it predicts what the full problem does, and keeps their
    /// measurements and FFC intervals.
    #[test]
    fn the_thinned_problem_predicts_the_full_one_at_its_frames() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("thin.h5");
        let mut s = Scenario::default();
        s.grid.nx = 16;
        s.grid.ny = 16;
        s.solver.method = Method::Reduced;
        s.camera.noise_std_k = 0.05;
        s.camera.ffc_interval_s = 20.0;
        s.camera.frame_jitter_s = 0.004;
        s.run.duration_s = 90.0;
        s.inputs = vec![InputSpec::Prbs {
            channels: None,
            amplitude_counts: 4000.0,
            offset_counts: 0.0,
            bit_period_s: 2.0,
            t_start_s: 1.0,
            t_end_s: f64::INFINITY,
            seed: 5,
        }];
        plate_test_kit::record_frames(&s, &path, "thin test", "2026-01-01T00:00:00Z");

        let o = CalibrateOptions { grid: [16, 16], ..CalibrateOptions::default() };
        let data = load(&path, &o).unwrap();
        let thin = data.thinned(WARM_STRIDE);
        let n = data.fit.n_frames();
        let picked: Vec<usize> = (0..n).step_by(WARM_STRIDE).chain([n - 1]).collect();
        assert_eq!(thin.fit.n_frames(), picked.len());
        assert!(thin.timeline.len() < data.timeline.len() / 2, "{} events kept", thin.timeline.len());

        let base = base_rig(&o, &data);
        let gains = Gains::of(&base);
        let problem = |d| Problem {
            data: d,
            base: base.clone(),
            grid: data.grid,
            reduced: o.reduced.clone(),
            layout: Layout { nl: Vec::new(), cols: Vec::new(), fixed: gains },
            par: Par::Seq,
            parallel: false,
            fd_step: o.fd_step,
            cancel: None,
        };
        let predict = |pb: &Problem<'_>| {
            let (modal, prop) = pb.modal(&[]).unwrap();
            pb.predict_at(&modal, &prop, &pb.data.fit, &gains)
        };
        let (full, thinned) = (predict(&problem(&data)), predict(&problem(&thin)));
        let n_out = data.n_out();
        let swing = full.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(swing > 0.1, "the commands move the plate ({swing} K)");
        for (i, &f) in picked.iter().enumerate() {
            for out in 0..n_out {
                let (a, b) = (thinned[i * n_out + out], full[f * n_out + out]);
                assert!((a - b).abs() < 1e-9 * swing, "frame {f}, output {out}: {a} vs {b}");
                assert_eq!(thin.fit.y[i * n_out + out], data.fit.y[f * n_out + out]);
            }
            let global = |d: &Data, k: usize| d.fit.global_interval[d.fit.interval[k]];
            assert_eq!(global(&thin, i), global(&data, f), "frame {f}'s FFC interval");
        }
        assert!(data.fit.n_int >= 4 && thin.fit.n_int == data.fit.n_int);
    }
}
