//! Identification of `G_ij(s) = K / (T s^alpha + 1) e^(-L s)` from a
//! recording of the one-channel-at-a-time step protocol (PHELP paper,
//! Table 2; `docs/design.md`).
//!
//! 1. [`excitations`] finds, from `/actuators`, the segments in which one
//!    input channel is stepped while every other command is 0: a segment
//!    starts at the channel's first step, holds its later steps and the rests
//!    between them, and ends where another channel starts (or the recording
//!    ends). Its trailing rest is cut at the length of the part before it, so
//!    that a long idle tail does not outweigh the steps.
//! 2. Every output point `o` is modelled over the whole recording as
//!    `y_o(t) = c_o + d(t) + sum_i (G_oi u_i)(t)`: one constant baseline
//!    `c_o`, the camera's FFC offset `d(t)` (common to all points), and the
//!    responses to the *full* command history of every excited input `i`
//!    (its zero-order hold from `/actuators`, converted to the chosen unit).
//!    So the tails of earlier segments, still relaxing when a later one
//!    starts (the plate's slow modes, the long fractional tails), are
//!    predicted instead of being taken for the later segment's response.
//!    Inputs never stepped alone are not modelled. Frames flagged "FFC in
//!    progress" (flags bit 1) are left out.
//! 3. FFC offsets: at each gap of flagged frames, each output's jump between
//!    lines fitted over [`FFC_WINDOW_S`] on either side, extrapolated to the
//!    gap; `d` steps by the median over the outputs. First on the raw data,
//!    then on the models' residuals ([`FFC_ROUNDS`]).
//! 4. Sweeps (alternating fits, Gauss-Seidel) on means over
//!    [`SWEEP_BIN_S`] bins, per output: for each excited input in the order
//!    of its first excitation, `G_oi` is refitted ([`crate::fit`], started
//!    from its previous value) on the input's segments against
//!    `y_o - c_o - d - sum_(j != i) G_oj u_j`; then `c_o` is the mean
//!    residual over the recording. Until no prediction moves by more than
//!    [`SWEEP_TOL`] of the output's spread, at most [`MAX_SWEEPS`]. (In the
//!    protocol's order the first sweep already sees every earlier tail; the
//!    later ones settle `c_o` and any overlap.)
//! 5. The pairs asked for (the diagonal, or all) are refitted in the same
//!    way on every valid frame of the input's segments, at the fit's full
//!    resolution, started from the sweeps' model, against the output minus
//!    `c_o`, `d` and the other inputs' predicted responses; FIT % and the
//!    sample count are those of this fit.
//!
//! The outputs run in parallel on the caller's rayon pool. Cost: the Diag
//! identification of the twin's 2 h 8 min recording at 8.7 frames/s (16 x
//! 16 models in the sweeps) takes about 12 s on two cores, reading the
//! file included.
//!
//! ```no_run
//! use plate_calib::identify::{identify_recording, format_table, IdentifyOptions};
//! # fn main() -> Result<(), plate_calib::CalibError> {
//! let report = identify_recording("ident.h5", &IdentifyOptions::default())?;
//! let json = serde_json::to_string_pretty(&report).unwrap_or_default();
//! let table = format_table(&report);
//! # let _ = (json, table);
//! # Ok(())
//! # }
//! ```

use std::fmt::Write as _;
use std::path::Path;

use plate_io::recording::FLAG_FFC_IN_PROGRESS;
use plate_io::{CommandSchedule, RecordingReader};
use plate_model::{N_PATCHES, PWM_FULL_COUNTS};
use rayon::prelude::*;

use crate::error::CalibError;
use crate::fit::{FitSettings, ModelKind, SegmentData, fit_segments_from};
use crate::fractional::{FoModel, StepTable};

/// Width of the time bins of the alternating fits (the sweeps), s.
pub const SWEEP_BIN_S: f64 = 2.0;
/// Most sweeps of the alternating fits per round.
pub const MAX_SWEEPS: usize = 8;
/// The sweeps stop when no input's predicted response changes by more than
/// this fraction of the output's spread (norm over the recording).
pub const SWEEP_TOL: f64 = 3e-3;
/// Levenberg-Marquardt iterations of a fit within a sweep at most (the
/// sweeps repeat the fits, warm-started).
pub const SWEEP_FIT_ITERATIONS: usize = 20;
/// Rounds of FFC offset estimation and sweeps at most: the first from the
/// raw data, the next from the residuals of the models.
pub const FFC_ROUNDS: usize = 3;
/// A round after the first runs only if some FFC step moves by more than
/// this, K.
pub const FFC_REFINE_K: f64 = 2e-3;
/// Length of the line fits on either side of an FFC, s.
pub const FFC_WINDOW_S: f64 = 10.0;
/// Predictions: the step response is tabulated with the fit's grid step over
/// this span, s, and more coarsely beyond.
const PREDICT_FINE_SPAN_S: f64 = 1200.0;
/// Predictions: points of the coarse table over the whole recording.
const PREDICT_LONG_POINTS: usize = 2000;
/// Grid step of the other inputs' predicted responses in the final fits, s.
const PREDICT_FINAL_STEP_S: f64 = 0.25;

/// Which input-output pairs to identify.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ChannelSelection {
    /// The 16 diagonal pairs `G_ii` (input `i`, output point `i`).
    #[default]
    Diag,
    /// All 256 pairs `G_ji` (every output point for every excited input).
    All,
}

/// Heating and cooling gains of the modules, W at full duty (as in the
/// parameter file: `patches.gain_w`, `patches.gain_cooling_w`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WattGains {
    /// W pumped into the plate at +4000 counts, per module.
    pub heating_w: [f64; N_PATCHES],
    /// W pumped out of the plate at -4000 counts, per module.
    pub cooling_w: [f64; N_PATCHES],
}

/// The unit of the model input `u` (and so of `K`: output deg C per unit).
// 256 bytes for the gains: a value passed once per run, not worth a Box.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InputUnit {
    /// Duty in % (PWM counts / 40), the project's reading of the paper.
    #[default]
    Percent,
    /// PWM counts, -4000..=4000.
    Counts,
    /// Heat pumped, W: `counts / 4000` times the heating or cooling gain.
    Watts(WattGains),
}

impl InputUnit {
    /// Converts a command of `channel`, counts, to this unit.
    pub fn convert(&self, channel: usize, counts: i16) -> f64 {
        let c = f64::from(counts);
        match self {
            InputUnit::Percent => c * 100.0 / f64::from(PWM_FULL_COUNTS),
            InputUnit::Counts => c,
            InputUnit::Watts(g) => {
                let gain = if c >= 0.0 { g.heating_w[channel] } else { g.cooling_w[channel] };
                gain * c / f64::from(PWM_FULL_COUNTS)
            }
        }
    }

    /// The unit's name as the report and table show it.
    pub fn name(&self) -> &'static str {
        match self {
            InputUnit::Percent => "%",
            InputUnit::Counts => "counts",
            InputUnit::Watts(_) => "W",
        }
    }
}

/// What to identify and how; every default is stated on its field.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct IdentifyOptions {
    /// Model family (default [`ModelKind::Fo`], no delay).
    pub model: ModelKind,
    /// Pairs to identify (default [`ChannelSelection::Diag`]).
    pub channels: ChannelSelection,
    /// Input unit (default [`InputUnit::Percent`]).
    pub input_unit: InputUnit,
    /// Bounds and numerics of the fit (default [`FitSettings::default`]:
    /// `alpha` in [0.3, 1.2]).
    pub fit: FitSettings,
}

/// One identified transfer function, input channel to output point.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ChannelModel {
    /// Input (Peltier) channel, 0-based.
    pub input: usize,
    /// Output (measurement point) channel, 0-based.
    pub output: usize,
    /// The transfer function `K e^(-L s) / (T s^alpha + 1)`: `K` in deg C
    /// per input unit, `alpha` 1 for FOPDT, `L` 0 for `fo` (JSON keys `K`,
    /// `T`, `alpha`, `L` beside the others).
    #[serde(flatten)]
    pub model: FoModel,
    /// `100 (1 - ||y - y_model|| / ||y - mean(y)||)`, %.
    pub fit_percent: f64,
    /// Whether the fit met its convergence test.
    pub converged: bool,
    /// Whether the optimum lies on a bound of `T` or `alpha`
    /// ([`crate::FitResult::at_bound`]): such a model is not determined by
    /// the data.
    pub at_bound: bool,
    /// Frames fitted (all segments of the input, FFC frames excluded).
    pub samples: usize,
    /// Root-mean-square residual, K.
    pub rms_residual_k: f64,
}

impl ChannelModel {
    /// The identified transfer function, e.g. for [`crate::tune::tune_pi`].
    pub fn plant(&self) -> FoModel {
        self.model
    }
}

/// The result of [`identify_recording`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IdentifyReport {
    /// Model family fitted.
    pub model: ModelKind,
    /// Unit of the input (`%`, `counts` or `W`); `K` is deg C per this unit.
    pub input_unit: String,
    /// The identified pairs, by input then output.
    pub channels: Vec<ChannelModel>,
    /// Input channels (0-based) never stepped alone, hence not identified.
    pub not_excited: Vec<usize>,
    /// The segments used.
    pub excitations: Vec<Excitation>,
}

/// A stretch of the recording in which one input channel is stepped alone.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Excitation {
    /// The input channel, 0-based.
    pub input: usize,
    /// Start: the channel's first step, s.
    pub start_s: f64,
    /// End (exclusive), s.
    pub end_s: f64,
    /// Start of the idle time before the segment, s.
    pub idle_from_s: f64,
}

/// Kind of one constant piece of the command schedule.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PieceKind {
    Idle,
    Single(usize),
    Multi,
}

fn kind_of(row: &[i16; N_PATCHES]) -> PieceKind {
    let mut on = row.iter().enumerate().filter(|(_, c)| **c != 0);
    match (on.next(), on.next()) {
        (None, _) => PieceKind::Idle,
        (Some((i, _)), None) => PieceKind::Single(i),
        _ => PieceKind::Multi,
    }
}

/// The segments in `[begin_s, end_s)` in which exactly one input channel is
/// stepped, with every other command 0 (module docs, step 1), in time order.
pub fn excitations(schedule: &CommandSchedule, begin_s: f64, end_s: f64) -> Vec<Excitation> {
    let ps = schedule.pieces(begin_s, end_s);
    let mut out = Vec::new();
    let mut idle_from = begin_s;
    let mut k = 0;
    while k < ps.len() {
        let channel = match kind_of(&ps[k].2) {
            PieceKind::Idle => {
                k += 1;
                continue;
            }
            PieceKind::Multi => {
                k += 1;
                idle_from = ps.get(k).map_or(end_s, |p| p.0);
                continue;
            }
            PieceKind::Single(i) => i,
        };
        let start = ps[k].0;
        let mut last_active_end = ps[k].1;
        let mut m = k + 1;
        while m < ps.len() {
            match kind_of(&ps[m].2) {
                PieceKind::Idle => {}
                PieceKind::Single(i) if i == channel => last_active_end = ps[m].1,
                _ => break,
            }
            m += 1;
        }
        let run_end = ps.get(m).map_or(end_s, |p| p.0);
        let end = run_end.min(last_active_end + (last_active_end - start));
        out.push(Excitation { input: channel, start_s: start, end_s: end, idle_from_s: idle_from });
        // The idle time after this run (if any) precedes the next one.
        idle_from = last_active_end;
        k = m;
    }
    out
}

/// The jumps `(time_s, change)` of every input channel's command over the
/// whole recording, in `unit`, on the recording's clock (the commands are 0
/// before the first row of the schedule).
fn input_jumps(schedule: &CommandSchedule, unit: &InputUnit) -> Vec<Vec<(f64, f64)>> {
    let mut out = vec![Vec::new(); N_PATCHES];
    let mut prev = [0.0; N_PATCHES];
    for (&t, row) in schedule.times_s().iter().zip(schedule.rows()) {
        for ch in 0..N_PATCHES {
            let u = unit.convert(ch, row[ch]);
            if u != prev[ch] {
                out[ch].push((t, u - prev[ch]));
                prev[ch] = u;
            }
        }
    }
    out
}

/// Samples of one output: times, s, and temperatures, deg C (FFC offsets
/// removed).
#[derive(Debug, Clone, Default)]
struct Series {
    t: Vec<f64>,
    y: Vec<f64>,
}

/// What every output's fit shares.
struct Context<'a> {
    kind: ModelKind,
    /// Settings of the final fits (the caller's).
    fine: &'a FitSettings,
    /// Settings of the sweeps: grid step half a bin.
    coarse: FitSettings,
    /// Modelled inputs (every excited channel), in the order of their first
    /// excitation.
    inputs: Vec<usize>,
    /// [`input_jumps`].
    jumps: Vec<Vec<(f64, f64)>>,
    /// Fit windows `[start, end)` of each channel: its excitations.
    windows: Vec<Vec<(f64, f64)>>,
    /// Longest time from a jump to the end of the recording, s.
    horizon_s: f64,
}

/// The response of `model` to the command history `jumps` at `times`, by
/// superposition of its step response: the Grünwald-Letnikov one with step
/// `h` over the first [`PREDICT_FINE_SPAN_S`], and beyond on a coarser grid
/// over the whole horizon (the tails are smooth). A model that is not
/// finite predicts 0.
fn predict(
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
    fn segments(&self, input: usize, t: &[f64], target: &[f64]) -> Vec<SegmentData> {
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

    fn predict(&self, input: usize, model: &FoModel, times: &[f64], h: f64) -> Vec<f64> {
        predict(self.kind, model, &self.jumps[input], times, h, self.horizon_s)
    }
}

/// One output's joint model `y = c + sum_i G_oi u_i` (FFC offsets removed
/// from `y`).
#[derive(Debug, Clone)]
struct OutputModel {
    /// The constant baseline, deg C.
    c: f64,
    /// `G_oi` for every channel `i` (None: not modelled, or no data).
    g: Vec<Option<FoModel>>,
}

/// Alternating (Gauss-Seidel) fits of one output on binned data: each
/// modelled input's `G_oi` in turn on its windows, against the output minus
/// the baseline and the other inputs' predicted responses; then the
/// baseline as the mean residual. Until no prediction changes by more than
/// [`SWEEP_TOL`] of the output's spread, at most [`MAX_SWEEPS`] sweeps.
fn sweeps(ctx: &Context, data: &Series, m: &mut OutputModel) -> Result<(), CalibError> {
    let n = data.t.len();
    let h = 0.5 * SWEEP_BIN_S;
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
    for _ in 0..MAX_SWEEPS {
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
        if change < SWEEP_TOL {
            break;
        }
    }
    Ok(())
}

/// Means of the valid frames of one output over bins of [`SWEEP_BIN_S`].
fn binned(times: &[f64], valid: &[bool], y: &[f64], offset: &[f64]) -> Series {
    let mut out = Series::default();
    let (mut st, mut sy, mut cnt, mut bin) = (0.0, 0.0, 0usize, i64::MIN);
    for k in 0..times.len() {
        if !valid[k] {
            continue;
        }
        let b = (times[k] / SWEEP_BIN_S).floor() as i64;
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

/// The FFC gaps: for each run of frames flagged "FFC in progress", the
/// last valid frame before it and the first valid frame after it.
fn ffc_gaps(valid: &[bool]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut last_valid = None;
    let mut in_gap = false;
    for (k, &v) in valid.iter().enumerate() {
        if !v {
            in_gap = true;
        } else {
            if in_gap && let Some(a) = last_valid {
                out.push((a, k));
            }
            in_gap = false;
            last_valid = Some(k);
        }
    }
    out
}

/// Value at `t_at` of the least-squares line through `(t, r)`, or None with
/// fewer than 3 points.
fn line_at(t: &[f64], r: &[f64], t_at: f64) -> Option<f64> {
    let n = t.len();
    if n < 3 {
        return None;
    }
    let tm = t.iter().sum::<f64>() / n as f64;
    let rm = r.iter().sum::<f64>() / n as f64;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (x, y) in t.iter().zip(r) {
        sxy += (x - tm) * (y - rm);
        sxx += (x - tm) * (x - tm);
    }
    let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    Some(rm + slope * (t_at - tm))
}

fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) })
}

/// The offset step of every FFC gap, from the residuals of the outputs'
/// models (data minus current offsets, baseline and predicted responses):
/// for each output, the jump between lines fitted over [`FFC_WINDOW_S`] of
/// valid frames on either side, extrapolated to the middle of the gap; the
/// step is the median over the outputs (the camera's offset step is common
/// to all pixels, the outputs' model errors are not).
fn ffc_steps(
    ctx: &Context,
    gaps: &[(usize, usize)],
    times: &[f64],
    valid: &[bool],
    temps: &[Vec<f64>],
    offset: &[f64],
    models: &[OutputModel],
) -> Vec<f64> {
    // Frames on either side of every gap.
    let sides: Vec<(Vec<usize>, Vec<usize>)> = gaps
        .iter()
        .map(|&(a, b)| {
            let mut before: Vec<usize> =
                (0..=a).rev().take_while(|&k| valid[k] && times[k] >= times[a] - FFC_WINDOW_S).collect();
            before.reverse();
            let after: Vec<usize> =
                (b..times.len()).take_while(|&k| valid[k] && times[k] <= times[b] + FFC_WINDOW_S).collect();
            (before, after)
        })
        .collect();
    let frames: Vec<usize> = sides.iter().flat_map(|(x, y)| x.iter().chain(y).copied()).collect();
    let ft: Vec<f64> = frames.iter().map(|&k| times[k]).collect();
    // Residual at those frames, per output.
    let residuals: Vec<Vec<f64>> = models
        .par_iter()
        .enumerate()
        .map(|(o, m)| {
            let mut r: Vec<f64> = frames.iter().map(|&k| temps[o][k] - offset[k] - m.c).collect();
            for &i in &ctx.inputs {
                if let Some(g) = &m.g[i] {
                    for (rk, p) in r.iter_mut().zip(ctx.predict(i, g, &ft, 0.5 * SWEEP_BIN_S)) {
                        *rk -= p;
                    }
                }
            }
            r
        })
        .collect();
    let mut pos = 0;
    let mut steps = Vec::with_capacity(gaps.len());
    for (&(a, b), (before, after)) in gaps.iter().zip(&sides) {
        let t_mid = 0.5 * (times[a] + times[b]);
        let (nb, na) = (before.len(), after.len());
        let tb = &ft[pos..pos + nb];
        let ta = &ft[pos + nb..pos + nb + na];
        let mut jumps: Vec<f64> = residuals
            .iter()
            .filter_map(|r| {
                let yb = line_at(tb, &r[pos..pos + nb], t_mid)?;
                let ya = line_at(ta, &r[pos + nb..pos + nb + na], t_mid)?;
                Some(ya - yb)
            })
            .collect();
        steps.push(median(&mut jumps).unwrap_or(0.0));
        pos += nb + na;
    }
    steps
}

/// The final fits of `G_oi` for the `requested` inputs of `output`, each on
/// every valid frame of the input's windows, against the output minus the
/// baseline and the other inputs' predicted responses, started from the
/// sweeps' model.
fn final_fits(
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
        let r = fit_segments_from(&segs, ctx.kind, ctx.fine, m.g[i].as_ref())?;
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

fn check_unit(unit: &InputUnit) -> Result<(), CalibError> {
    if let InputUnit::Watts(g) = unit {
        for &v in g.heating_w.iter().chain(&g.cooling_w) {
            if !(v.is_finite() && v > 0.0) {
                return Err(CalibError::InvalidParameter {
                    name: "gain_w",
                    value: v,
                    allowed: "finite module gains > 0 W",
                });
            }
        }
    }
    Ok(())
}

/// Identifies the transfer functions of a recording (module docs). The
/// outputs are fitted in parallel on the current rayon pool.
///
/// Errors: the recording cannot be read; fewer than 16 usable frames; no
/// channel is ever stepped alone; invalid options. A pair whose fit does not
/// converge is reported with `converged: false`, not as an error.
pub fn identify_recording(
    path: impl AsRef<Path>,
    options: &IdentifyOptions,
) -> Result<IdentifyReport, CalibError> {
    let path = path.as_ref();
    check_unit(&options.input_unit)?;
    let rec = RecordingReader::open(path)?;
    let points = rec.meta().camera.point_pixels();
    let series = rec.read_pixel_series(&points)?;
    let times = rec.frame_times().to_vec();
    let valid: Vec<bool> = rec.frame_flags().iter().map(|f| f & FLAG_FFC_IN_PROGRESS == 0).collect();
    let usable = valid.iter().filter(|v| **v).count();
    if usable < 16 {
        return Err(CalibError::TooFewFrames {
            path: path.to_owned(),
            what: "the recording (frames flagged FFC in progress left out)".into(),
            found: usable,
            needed: 16,
        });
    }
    let temps: Vec<Vec<f64>> =
        (0..N_PATCHES).map(|j| (0..times.len()).map(|k| series[[k, j]]).collect()).collect();
    let (t_first, t_last) = (times[0], times[times.len() - 1]);
    // One frame interval past the last frame, so that the last frame belongs to a segment.
    let end = t_last + (t_last - t_first) / (times.len() - 1).max(1) as f64;
    let schedule = rec.command_schedule();
    let exs = excitations(schedule, t_first.min(0.0), end);
    let mut inputs: Vec<usize> = Vec::new();
    for e in &exs {
        if !inputs.contains(&e.input) {
            inputs.push(e.input);
        }
    }
    if inputs.is_empty() {
        return Err(CalibError::NoExcitation { path: path.to_owned() });
    }
    let jumps = input_jumps(schedule, &options.input_unit);
    let first_jump = jumps.iter().filter_map(|j| j.first().map(|x| x.0)).fold(t_first, f64::min);
    let mut windows = vec![Vec::new(); N_PATCHES];
    for e in &exs {
        windows[e.input].push((e.start_s, e.end_s));
    }
    let ctx = Context {
        kind: options.model,
        fine: &options.fit,
        coarse: FitSettings {
            grid_step_s: Some(0.5 * SWEEP_BIN_S),
            max_iterations: options.fit.max_iterations.min(SWEEP_FIT_ITERATIONS),
            ..options.fit.clone()
        },
        inputs,
        jumps,
        windows,
        horizon_s: end - first_jump,
    };

    // The baseline's start: the mean over the idle time before the first
    // excitation (else the first frame).
    let first_start = exs.iter().map(|e| e.start_s).fold(f64::INFINITY, f64::min);
    let mut models: Vec<OutputModel> = (0..N_PATCHES)
        .map(|o| {
            let before: Vec<f64> = (0..times.len())
                .filter(|&k| valid[k] && times[k] < first_start)
                .map(|k| temps[o][k])
                .collect();
            let c = if before.is_empty() {
                (0..times.len()).find(|&k| valid[k]).map_or(0.0, |k| temps[o][k])
            } else {
                before.iter().sum::<f64>() / before.len() as f64
            };
            OutputModel { c, g: vec![None; N_PATCHES] }
        })
        .collect();

    let gaps = ffc_gaps(&valid);
    let mut offset = vec![0.0; times.len()];
    // FFC offsets from the raw data, sweeps; then the offsets again from the
    // residuals, and the sweeps again if they moved.
    for round in 0..FFC_ROUNDS {
        if !gaps.is_empty() {
            let steps = ffc_steps(&ctx, &gaps, &times, &valid, &temps, &offset, &models);
            if round > 0 && steps.iter().all(|s| s.abs() < FFC_REFINE_K) {
                break;
            }
            let (mut acc, mut g) = (0.0, 0);
            for (k, o) in offset.iter_mut().enumerate() {
                while g < gaps.len() && gaps[g].1 <= k {
                    acc += steps[g];
                    g += 1;
                }
                *o += acc;
            }
        } else if round > 0 {
            break;
        }
        models.par_iter_mut().enumerate().try_for_each(|(o, m)| {
            let data = binned(&times, &valid, &temps[o], &offset);
            sweeps(&ctx, &data, m)
        })?;
    }

    let requested: Vec<(usize, Vec<usize>)> = match options.channels {
        ChannelSelection::Diag => ctx.inputs.iter().map(|&i| (i, vec![i])).collect(),
        ChannelSelection::All => (0..N_PATCHES).map(|o| (o, ctx.inputs.clone())).collect(),
    };
    let results: Vec<Result<Vec<ChannelModel>, CalibError>> = requested
        .par_iter()
        .map(|(o, ins)| final_fits(&ctx, *o, ins, &models[*o], &times, &valid, &temps, &offset))
        .collect();
    let mut channels = Vec::with_capacity(N_PATCHES);
    for r in results {
        channels.extend(r?);
    }
    channels.sort_by_key(|c| (c.input, c.output));
    let fitted: Vec<usize> = channels.iter().map(|c| c.input).collect();
    Ok(IdentifyReport {
        model: options.model,
        input_unit: options.input_unit.name().to_owned(),
        not_excited: (0..N_PATCHES).filter(|i| !fitted.contains(i)).collect(),
        channels,
        excitations: exs,
    })
}

/// Formats a report as Markdown tables in the layout of the PHELP paper's
/// Table 2: the diagonal pairs as one column per channel (numbered from 1)
/// with rows K, T, alpha, (L,) FIT %; off-diagonal pairs, if any, as one row
/// per pair `G_ji` (output j, input i). A fit that did not converge is
/// marked `*`, one on a bound of `T` or `alpha` `!`.
pub fn format_table(report: &IdentifyReport) -> String {
    let mut s = String::new();
    let delay = report.model != ModelKind::Fo;
    let diag: Vec<&ChannelModel> = report.channels.iter().filter(|c| c.input == c.output).collect();
    let star = |c: &ChannelModel| match (c.converged, c.at_bound) {
        (true, false) => "",
        (false, false) => "*",
        (true, true) => "!",
        (false, true) => "*!",
    };
    if !diag.is_empty() {
        let _ = write!(s, "| i |");
        for c in &diag {
            let _ = write!(s, " {}{} |", c.input + 1, star(c));
        }
        let _ = write!(s, "\n|---|");
        for _ in &diag {
            let _ = write!(s, "---|");
        }
        s.push('\n');
        let mut row = |name: &str, f: &dyn Fn(&ChannelModel) -> String| {
            let _ = write!(s, "| {name} |");
            for c in &diag {
                let _ = write!(s, " {} |", f(c));
            }
            s.push('\n');
        };
        row("K", &|c| format!("{:.2}", c.model.k));
        row("T", &|c| format!("{:.2}", c.model.t));
        row("alpha", &|c| format!("{:.2}", c.model.alpha));
        if delay {
            row("L", &|c| format!("{:.2}", c.model.l));
        }
        row("FIT %", &|c| format!("{:.2}", c.fit_percent));
    }
    let off: Vec<&ChannelModel> = report.channels.iter().filter(|c| c.input != c.output).collect();
    if !off.is_empty() {
        if !s.is_empty() {
            s.push('\n');
        }
        s.push_str(if delay {
            "| G (out, in) | K | T | alpha | L | FIT % |\n|---|---|---|---|---|---|\n"
        } else {
            "| G (out, in) | K | T | alpha | FIT % |\n|---|---|---|---|---|\n"
        });
        for c in off {
            let _ = write!(
                s,
                "| G_{},{}{} | {:.3} | {:.2} | {:.2} |",
                c.output + 1,
                c.input + 1,
                star(c),
                c.model.k,
                c.model.t,
                c.model.alpha
            );
            if delay {
                let _ = write!(s, " {:.2} |", c.model.l);
            }
            let _ = writeln!(s, " {:.2} |", c.fit_percent);
        }
    }
    let _ = write!(s, "\nK in deg C per {}", report.input_unit);
    if report.channels.iter().any(|c| !c.converged) {
        s.push_str("; * the fit did not converge");
    }
    if report.channels.iter().any(|c| c.at_bound) {
        s.push_str("; ! T or alpha at a bound: not determined by the data");
    }
    s.push('\n');
    s
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn row(ch: usize, v: i16) -> [i16; N_PATCHES] {
        let mut r = [0; N_PATCHES];
        r[ch] = v;
        r
    }

    #[test]
    fn excitations_split_the_protocol_by_channel_and_cut_long_rests() {
        // Channel 0: +50 % 0..10, rest, -50 % 20..30, rest until 40;
        // channel 1: 40..50 then idle until 200.
        let s = CommandSchedule::new(
            vec![0.0, 10.0, 20.0, 30.0, 40.0, 50.0],
            vec![row(0, 2000), [0; 16], row(0, -2000), [0; 16], row(1, 4000), [0; 16]],
        )
        .unwrap();
        let ex = excitations(&s, -5.0, 200.0);
        assert_eq!(ex.len(), 2);
        assert_eq!((ex[0].input, ex[0].start_s, ex[0].end_s, ex[0].idle_from_s), (0, 0.0, 40.0, -5.0));
        // Trailing rest cut at the length of the active part (10 s).
        assert_eq!((ex[1].input, ex[1].start_s, ex[1].end_s, ex[1].idle_from_s), (1, 40.0, 60.0, 30.0));
    }

    #[test]
    fn two_channels_at_once_is_not_an_excitation() {
        let mut both = row(0, 100);
        both[1] = 100;
        let s = CommandSchedule::new(vec![0.0, 10.0, 20.0], vec![both, [0; 16], row(2, 100)]).unwrap();
        let ex = excitations(&s, 0.0, 40.0);
        assert_eq!(ex.len(), 1);
        assert_eq!((ex[0].input, ex[0].idle_from_s), (2, 10.0));
    }

    #[test]
    fn units_convert_counts() {
        assert_eq!(InputUnit::Percent.convert(3, -2000), -50.0);
        assert_eq!(InputUnit::Counts.convert(3, -2000), -2000.0);
        let g = WattGains { heating_w: [2.0; 16], cooling_w: [1.0; 16] };
        assert_eq!(InputUnit::Watts(g).convert(0, 4000), 2.0);
        assert_eq!(InputUnit::Watts(g).convert(0, -2000), -0.5);
    }

    #[test]
    fn input_jumps_follow_every_channel_in_the_unit() {
        let mut both = row(0, 2000);
        both[3] = -4000;
        let s = CommandSchedule::new(vec![1.0, 5.0, 9.0], vec![row(0, 2000), both, [0; 16]]).unwrap();
        let j = input_jumps(&s, &InputUnit::Percent);
        assert_eq!(j[0], vec![(1.0, 50.0), (9.0, -50.0)]);
        assert_eq!(j[3], vec![(5.0, -100.0), (9.0, 100.0)]);
        assert!(j[1].is_empty());
    }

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

    #[test]
    fn ffc_steps_are_the_median_jump_over_the_outputs() {
        // 16 outputs on different ramps, a common offset step of 0.3 K after
        // the flagged frames at 30..30.5 s; output 5 also jumps by itself.
        let times: Vec<f64> = (0..600).map(|k| k as f64 * 0.1).collect();
        let valid: Vec<bool> = times.iter().map(|&t| !(30.0..30.5).contains(&t)).collect();
        let temps: Vec<Vec<f64>> = (0..N_PATCHES)
            .map(|o| {
                times
                    .iter()
                    .map(|&t| {
                        let own = if o == 5 && t > 30.0 { 2.0 } else { 0.0 };
                        25.0 + 0.01 * o as f64 * t + if t > 30.0 { 0.3 } else { 0.0 } + own
                    })
                    .collect()
            })
            .collect();
        let gaps = ffc_gaps(&valid);
        assert_eq!(gaps, vec![(299, 305)]);
        let ctx = Context {
            kind: ModelKind::Fo,
            fine: &FitSettings::default(),
            coarse: FitSettings::default(),
            inputs: Vec::new(),
            jumps: vec![Vec::new(); N_PATCHES],
            windows: vec![Vec::new(); N_PATCHES],
            horizon_s: 60.0,
        };
        let models = vec![OutputModel { c: 25.0, g: vec![None; N_PATCHES] }; N_PATCHES];
        let steps = ffc_steps(&ctx, &gaps, &times, &valid, &temps, &vec![0.0; times.len()], &models);
        assert_eq!(steps.len(), 1);
        assert!((steps[0] - 0.3).abs() < 1e-9, "{steps:?}");
    }
}
