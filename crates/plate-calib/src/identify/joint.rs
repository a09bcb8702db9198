//! Steps 2, 4 and 5 of the identification: every output's joint model of
//! all excited inputs, its alternating fits (the sweeps) on binned data,
//! and the final fits at full resolution.

use plate_model::N_PATCHES;

use super::{ChannelModel, IdentifyOptions};
use crate::error::CalibError;
use crate::fit::{FitSettings, ModelKind, SegmentData, fit_segments_from};
use crate::fractional::{FoModel, StepTable};

/// Predictions: the step response is tabulated with the fit's grid step over
/// this span, s, and more coarsely beyond.
const PREDICT_FINE_SPAN_S: f64 = 1200.0;
/// Predictions: points of the coarse table over the whole recording.
const PREDICT_LONG_POINTS: usize = 2000;
/// Grid step of the other inputs' predicted responses in the final fits, s.
const PREDICT_FINAL_STEP_S: f64 = 0.25;

/// Samples of one output: times, s, and temperatures, deg C (FFC offsets
/// removed).
#[derive(Debug, Clone, Default)]
pub(super) struct Series {
    t: Vec<f64>,
    y: Vec<f64>,
}

/// What every output's fit shares.
pub(super) struct Context<'a> {
    pub kind: ModelKind,
    /// The caller's options: the final fits' settings and the sweeps' tuning.
    pub opts: &'a IdentifyOptions,
    /// Settings of the sweeps: grid step half a bin.
    pub coarse: FitSettings,
    /// Modelled inputs (every excited channel), in the order of their first
    /// excitation.
    pub inputs: Vec<usize>,
    /// [`input_jumps`].
    pub jumps: Vec<Vec<(f64, f64)>>,
    /// Fit windows `[start, end)` of each channel: its excitations.
    pub windows: Vec<Vec<(f64, f64)>>,
    /// Longest time from a jump to the end of the recording, s.
    pub horizon_s: f64,
}

/// The response of `model` to the command history `jumps` at `times`, by
/// superposition of its step response: the Grünwald-Letnikov one with step
/// `h` over the first [`PREDICT_FINE_SPAN_S`], and beyond on a coarser grid
/// over the whole horizon (the tails are smooth). A model that is not
/// finite predicts 0.
pub(super) fn predict(
    kind: ModelKind,
    model: &FoModel,
    jumps: &[(f64, f64)],
    times: &[f64],
    h: f64,
    horizon_s: f64,
) -> Vec<f64> {
    if !(model.k.is_finite() && model.validate().is_ok()) || jumps.is_empty() || model.k == 0.0 {
        return vec![0.0; times.len()];
    }
    let table = |step: f64, span: f64| {
        let n = ((span / step).ceil() as usize + 1).max(2);
        match kind {
            ModelKind::Fopdt => StepTable::first_order(model.t, step, n),
            _ => StepTable::fractional(model.t, model.alpha, step, n, false),
        }
    };
    let fine_span = horizon_s.min(PREDICT_FINE_SPAN_S);
    let fine = table(h, fine_span);
    let long =
        (horizon_s > fine_span).then(|| table(h.max(horizon_s / PREDICT_LONG_POINTS as f64), horizon_s));
    let step = |tau: f64| match &long {
        Some(l) if tau > fine.end_s() => l.eval(tau)[0],
        _ => fine.eval(tau)[0],
    };
    times
        .iter()
        .map(|&t| {
            let mut acc = 0.0;
            for &(tk, du) in jumps {
                let tau = t - tk - model.l;
                if tau <= 0.0 {
                    break;
                }
                acc += du * step(tau);
            }
            model.k * acc
        })
        .collect()
}

impl Context<'_> {
    /// The fit data of `input` from the samples `(t, target)`: one segment
    /// per window of the input, with the samples in it and the input's jumps
    /// before its end (earlier ones included), on the window's clock.
    pub(super) fn segments(&self, input: usize, t: &[f64], target: &[f64]) -> Vec<SegmentData> {
        let mut out = Vec::new();
        for &(a, b) in &self.windows[input] {
            let lo = t.partition_point(|&x| x < a);
            let hi = t.partition_point(|&x| x < b);
            let jumps: Vec<(f64, f64)> =
                self.jumps[input].iter().filter(|j| j.0 < b).map(|&(tk, du)| (tk - a, du)).collect();
            if hi - lo < 4 || jumps.is_empty() {
                continue;
            }
            out.push(SegmentData {
                times_s: t[lo..hi].iter().map(|x| x - a).collect(),
                y: target[lo..hi].to_vec(),
                jumps,
            });
        }
        out
    }

    pub(super) fn predict(&self, input: usize, model: &FoModel, times: &[f64], h: f64) -> Vec<f64> {
        predict(self.kind, model, &self.jumps[input], times, h, self.horizon_s)
    }
}

/// One output's joint model `y = c + sum_i G_oi u_i` (FFC offsets removed
/// from `y`).
#[derive(Debug, Clone)]
pub(super) struct OutputModel {
    /// The constant baseline, deg C.
    pub c: f64,
    /// `G_oi` for every channel `i` (None: not modelled, or no data).
    pub g: Vec<Option<FoModel>>,
}

/// Alternating (Gauss-Seidel) fits of one output on binned data: each
/// modelled input's `G_oi` in turn on its windows, against the output minus
/// the baseline and the other inputs' predicted responses; then the
/// baseline as the mean residual. Until no prediction changes by more than
/// [`IdentifyOptions::sweep_tol`] of the output's spread, at most
/// [`IdentifyOptions::max_sweeps`] sweeps.
pub(super) fn sweeps(ctx: &Context, data: &Series, m: &mut OutputModel) -> Result<(), CalibError> {
    let n = data.t.len();
    let h = 0.5 * ctx.opts.sweep_bin_s;
    let mut preds: Vec<Vec<f64>> = (0..N_PATCHES)
        .map(|i| match &m.g[i] {
            Some(g) => ctx.predict(i, g, &data.t, h),
            None => vec![0.0; n],
        })
        .collect();
    let mean = data.y.iter().sum::<f64>() / n.max(1) as f64;
    let spread = data.y.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>().sqrt().max(1e-12);
    let mut total = vec![0.0; n];
    for p in &preds {
        for (a, b) in total.iter_mut().zip(p) {
            *a += b;
        }
    }
    for _ in 0..ctx.opts.max_sweeps {
        let mut change: f64 = 0.0;
        for &i in &ctx.inputs {
            let target: Vec<f64> = (0..n).map(|k| data.y[k] - m.c - (total[k] - preds[i][k])).collect();
            let segs = ctx.segments(i, &data.t, &target);
            if segs.is_empty() {
                continue;
            }
            let r = fit_segments_from(&segs, ctx.kind, &ctx.coarse, m.g[i].as_ref())?;
            let new = r.model.k.is_finite().then_some(r.model);
            let p = match &new {
                Some(g) => ctx.predict(i, g, &data.t, h),
                None => vec![0.0; n],
            };
            let mut d2 = 0.0;
            for k in 0..n {
                let d = p[k] - preds[i][k];
                d2 += d * d;
                total[k] += d;
            }
            change = change.max(d2.sqrt() / spread);
            preds[i] = p;
            m.g[i] = new;
        }
        let dc = (0..n).map(|k| data.y[k] - m.c - total[k]).sum::<f64>() / n.max(1) as f64;
        m.c += dc;
        change = change.max(dc.abs() * (n as f64).sqrt() / spread);
        if change < ctx.opts.sweep_tol {
            break;
        }
    }
    Ok(())
}

/// Means of the valid frames of one output over bins of `bin_s`.
pub(super) fn binned(times: &[f64], valid: &[bool], y: &[f64], offset: &[f64], bin_s: f64) -> Series {
    let mut out = Series::default();
    let (mut st, mut sy, mut cnt, mut bin) = (0.0, 0.0, 0usize, i64::MIN);
    for k in 0..times.len() {
        if !valid[k] {
            continue;
        }
        let b = (times[k] / bin_s).floor() as i64;
        if b != bin && cnt > 0 {
            out.t.push(st / cnt as f64);
            out.y.push(sy / cnt as f64);
            (st, sy, cnt) = (0.0, 0.0, 0);
        }
        bin = b;
        st += times[k];
        sy += y[k] - offset[k];
        cnt += 1;
    }
    if cnt > 0 {
        out.t.push(st / cnt as f64);
        out.y.push(sy / cnt as f64);
    }
    out
}

/// The final fits of `G_oi` for the `requested` inputs of `output`, each on
/// every valid frame of the input's windows, against the output minus the
/// baseline and the other inputs' predicted responses, started from the
/// sweeps' model.
#[allow(clippy::too_many_arguments)]
pub(super) fn final_fits(
    ctx: &Context,
    output: usize,
    requested: &[usize],
    m: &OutputModel,
    times: &[f64],
    valid: &[bool],
    temps: &[Vec<f64>],
    offset: &[f64],
) -> Result<Vec<ChannelModel>, CalibError> {
    let in_window = |i: usize, t: f64| ctx.windows[i].iter().any(|&(a, b)| t >= a && t < b);
    let idx: Vec<usize> =
        (0..times.len()).filter(|&k| valid[k] && requested.iter().any(|&i| in_window(i, times[k]))).collect();
    let t: Vec<f64> = idx.iter().map(|&k| times[k]).collect();
    let preds: Vec<Option<Vec<f64>>> = (0..N_PATCHES)
        .map(|j| m.g[j].as_ref().map(|g| ctx.predict(j, g, &t, PREDICT_FINAL_STEP_S)))
        .collect();
    let mut total: Vec<f64> = idx.iter().map(|&k| m.c + offset[k]).collect();
    for p in preds.iter().flatten() {
        for (a, b) in total.iter_mut().zip(p) {
            *a += b;
        }
    }
    let mut out = Vec::with_capacity(requested.len());
    for &i in requested {
        let target: Vec<f64> = idx
            .iter()
            .enumerate()
            .map(|(n, &k)| temps[output][k] - total[n] + preds[i].as_ref().map_or(0.0, |p| p[n]))
            .collect();
        let segs = ctx.segments(i, &t, &target);
        if segs.is_empty() {
            continue;
        }
        let r = fit_segments_from(&segs, ctx.kind, &ctx.opts.fit, m.g[i].as_ref())?;
        out.push(ChannelModel {
            input: i,
            output,
            model: r.model,
            fit_percent: r.fit_percent,
            converged: r.converged,
            at_bound: r.at_bound,
            samples: r.samples,
            rms_residual_k: r.rms_residual,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn predictions_match_the_exact_response_near_and_far_from_the_jumps() {
        // A 40 s pulse; the horizon needs the coarse table beyond 1200 s.
        let m = FoModel { k: 0.8, t: 10.0, alpha: 0.6, l: 0.0 };
        let jumps = [(10.0, 2.0), (50.0, -2.0)];
        let times = [5.0, 20.0, 49.0, 80.0, 400.0, 1190.0, 1300.0, 2500.0, 4000.0];
        let p = predict(ModelKind::Fo, &m, &jumps, &times, 0.05, 4000.0);
        let ml = crate::special::MittagLeffler::new(m.alpha);
        for (&t, &pt) in times.iter().zip(&p) {
            let exact: f64 = jumps.iter().map(|&(tk, du)| m.k * du * ml.step_response(m.t, t - tk)).sum();
            // GL bias: about 1e-3 of the step (0.8 * 2) near the jumps, less in the tail.
            assert!((pt - exact).abs() < 2e-3, "t = {t}: {pt} vs {exact}");
        }
        assert_eq!(p[0], 0.0);
        // Non-finite or empty models predict nothing.
        assert!(
            predict(ModelKind::Fo, &FoModel { k: f64::NAN, ..m }, &jumps, &times, 0.05, 4000.0)
                .iter()
                .all(|v| *v == 0.0)
        );
    }
}
