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
//! 2. For each pair (input `i`, output `j`) the output point's temperature in
//!    every segment of `i`, minus its baseline (the mean over the 10 s
//!    before the segment, within the idle time before it), is fitted jointly
//!    over all of `i`'s segments with the input's zero-order hold from
//!    `/actuators` converted to the chosen unit ([`crate::fit`]; each segment
//!    is simulated from rest at its start). Frames flagged "FFC in progress"
//!    (flags bit 1) are left out.
//! 3. The pairs run in parallel on the caller's rayon pool.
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
use crate::fit::{FitSettings, ModelKind, SegmentData, fit_segments};

/// Length of the window before a segment whose mean is the baseline, s.
pub const BASELINE_WINDOW_S: f64 = 10.0;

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
    /// Gain `K`, deg C per input unit.
    #[serde(rename = "K")]
    pub k: f64,
    /// Coefficient `T` of `s^alpha`.
    #[serde(rename = "T")]
    pub t: f64,
    /// Fractional order (1 for FOPDT).
    pub alpha: f64,
    /// Delay, s (0 for `fo`).
    #[serde(rename = "L")]
    pub l: f64,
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
    pub fn plant(&self) -> crate::fractional::FoModel {
        crate::fractional::FoModel { k: self.k, t: self.t, alpha: self.alpha, l: self.l }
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
    /// Start of the idle time before the segment (where the baseline
    /// window may begin), s.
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

/// The constant pieces `[start, end)` of the schedule up to `end_s`, from
/// `begin_s`, each with its commands.
fn pieces(schedule: &CommandSchedule, begin_s: f64, end_s: f64) -> Vec<(f64, f64, [i16; N_PATCHES])> {
    let mut out = Vec::new();
    let (times, rows) = (schedule.times_s(), schedule.rows());
    let mut t = begin_s;
    let mut cur = [0i16; N_PATCHES];
    for (k, &tk) in times.iter().enumerate() {
        if tk > t {
            out.push((t, tk.min(end_s), cur));
            t = tk;
        }
        cur = rows[k];
        if t >= end_s {
            break;
        }
    }
    if t < end_s {
        out.push((t, end_s, cur));
    }
    out.retain(|p| p.1 > p.0);
    out
}

/// The segments in `[begin_s, end_s)` in which exactly one input channel is
/// stepped, with every other command 0 (module docs, step 1), in time order.
pub fn excitations(schedule: &CommandSchedule, begin_s: f64, end_s: f64) -> Vec<Excitation> {
    let ps = pieces(schedule, begin_s, end_s);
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

/// The data of one segment for one output: valid frames, baseline removed,
/// and the input's jumps in `unit`, all relative to the segment start.
fn segment_data(
    ex: &Excitation,
    output: usize,
    times: &[f64],
    valid: &[bool],
    temps: &[Vec<f64>],
    schedule: &CommandSchedule,
    unit: &InputUnit,
) -> Option<SegmentData> {
    let series = &temps[output];
    let base_from = ex.idle_from_s.max(ex.start_s - BASELINE_WINDOW_S);
    let (mut sum, mut n) = (0.0, 0usize);
    let mut first_after = None;
    for (k, &t) in times.iter().enumerate() {
        if !valid[k] {
            continue;
        }
        if t >= base_from && t < ex.start_s {
            sum += series[k];
            n += 1;
        } else if t >= ex.start_s && first_after.is_none() {
            first_after = Some(series[k]);
        }
    }
    let baseline = if n > 0 { sum / n as f64 } else { first_after? };
    let mut seg = SegmentData::default();
    for (k, &t) in times.iter().enumerate() {
        if valid[k] && t >= ex.start_s && t < ex.end_s {
            seg.times_s.push(t - ex.start_s);
            seg.y.push(series[k] - baseline);
        }
    }
    if seg.times_s.len() < 4 {
        return None;
    }
    let mut prev = 0.0;
    for (a, _, row) in pieces(schedule, ex.start_s, ex.end_s) {
        let u = unit.convert(ex.input, row[ex.input]);
        if u != prev {
            seg.jumps.push((a - ex.start_s, u - prev));
            prev = u;
        }
    }
    Some(seg)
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
/// pairs are fitted in parallel on the current rayon pool.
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
        return Err(CalibError::TooFewFrames { path: path.to_owned(), found: usable, needed: 16 });
    }
    let temps: Vec<Vec<f64>> =
        (0..N_PATCHES).map(|j| (0..times.len()).map(|k| series[[k, j]]).collect()).collect();
    let (t_first, t_last) = (times[0], times[times.len() - 1]);
    // One frame interval past the last frame, so that the last frame belongs to a segment.
    let end = t_last + (t_last - t_first) / (times.len() - 1).max(1) as f64;
    let exs = excitations(rec.command_schedule(), t_first.min(0.0), end);
    let excited: Vec<usize> = (0..N_PATCHES).filter(|i| exs.iter().any(|e| e.input == *i)).collect();
    if excited.is_empty() {
        return Err(CalibError::NoExcitation { path: path.to_owned() });
    }
    let pairs: Vec<(usize, usize)> = match options.channels {
        ChannelSelection::Diag => excited.iter().map(|&i| (i, i)).collect(),
        ChannelSelection::All => excited.iter().flat_map(|&i| (0..N_PATCHES).map(move |j| (i, j))).collect(),
    };
    let schedule = rec.command_schedule();
    let results: Vec<Result<Option<ChannelModel>, CalibError>> = pairs
        .par_iter()
        .map(|&(i, j)| {
            let segs: Vec<SegmentData> = exs
                .iter()
                .filter(|e| e.input == i)
                .filter_map(|e| segment_data(e, j, &times, &valid, &temps, schedule, &options.input_unit))
                .collect();
            if segs.is_empty() {
                return Ok(None);
            }
            let r = fit_segments(&segs, options.model, &options.fit)?;
            Ok(Some(ChannelModel {
                input: i,
                output: j,
                k: r.model.k,
                t: r.model.t,
                alpha: r.model.alpha,
                l: r.model.l,
                fit_percent: r.fit_percent,
                converged: r.converged,
                at_bound: r.at_bound,
                samples: r.samples,
                rms_residual_k: r.rms_residual,
            }))
        })
        .collect();
    let mut channels = Vec::with_capacity(results.len());
    for r in results {
        if let Some(c) = r? {
            channels.push(c);
        }
    }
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
        row("K", &|c| format!("{:.2}", c.k));
        row("T", &|c| format!("{:.2}", c.t));
        row("alpha", &|c| format!("{:.2}", c.alpha));
        if delay {
            row("L", &|c| format!("{:.2}", c.l));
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
                c.k,
                c.t,
                c.alpha
            );
            if delay {
                let _ = write!(s, " {:.2} |", c.l);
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
}
