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
//!    lines fitted over [`IdentifyOptions::ffc_window_s`] on either side, extrapolated to the
//!    gap; `d` steps by the median over the outputs. First on the raw data,
//!    then on the models' residuals ([`IdentifyOptions::ffc_rounds`]).
//! 4. Sweeps (alternating fits, Gauss-Seidel) on means over
//!    [`IdentifyOptions::sweep_bin_s`] bins, per output: for each excited input in the order
//!    of its first excitation, `G_oi` is refitted ([`crate::fit`], started
//!    from its previous value) on the input's segments against
//!    `y_o - c_o - d - sum_(j != i) G_oj u_j`; then `c_o` is the mean
//!    residual over the recording. Until no prediction moves by more than
//!    [`IdentifyOptions::sweep_tol`] of the output's spread, at most [`IdentifyOptions::max_sweeps`]. (In the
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

mod ffc;
mod joint;
mod table;

use std::path::Path;

use plate_io::recording::FLAG_FFC_IN_PROGRESS;
use plate_io::{CommandSchedule, RecordingReader};
use plate_model::{N_PATCHES, PWM_FULL_COUNTS};
use rayon::prelude::*;

use crate::error::CalibError;
use crate::fit::{FitSettings, ModelKind};
use crate::fractional::FoModel;
use joint::{Context, OutputModel};

pub use table::format_table;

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

impl std::str::FromStr for ChannelSelection {
    type Err = String;

    /// `diag` or `all` (`twin identify --channels`); the error says what is allowed.
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "diag" => Ok(ChannelSelection::Diag),
            "all" => Ok(ChannelSelection::All),
            _ => Err("allowed: diag, all".into()),
        }
    }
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
#[derive(Debug, Clone, PartialEq)]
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
    /// Width of the time bins of the alternating fits (the sweeps), s
    /// (default 2).
    pub sweep_bin_s: f64,
    /// Most sweeps of the alternating fits per round (default 8).
    pub max_sweeps: usize,
    /// The sweeps stop when no input's predicted response changes by more
    /// than this fraction of the output's spread (norm over the
    /// recording; default 3e-3).
    pub sweep_tol: f64,
    /// Levenberg-Marquardt iterations of a fit within a sweep at most (the
    /// sweeps repeat the fits, warm-started; default 20).
    pub sweep_fit_iterations: usize,
    /// Rounds of FFC offset estimation and sweeps at most: the first from
    /// the raw data, the next from the residuals of the models (default 3).
    pub ffc_rounds: usize,
    /// A round after the first runs only if some FFC step moves by more
    /// than this, K (default 2e-3).
    pub ffc_refine_k: f64,
    /// Length of the line fits on either side of an FFC, s (default 10).
    pub ffc_window_s: f64,
}

impl Default for IdentifyOptions {
    fn default() -> Self {
        IdentifyOptions {
            model: ModelKind::default(),
            channels: ChannelSelection::default(),
            input_unit: InputUnit::default(),
            fit: FitSettings::default(),
            sweep_bin_s: 2.0,
            max_sweeps: 8,
            sweep_tol: 3e-3,
            sweep_fit_iterations: 20,
            ffc_rounds: 3,
            ffc_refine_k: 2e-3,
            ffc_window_s: 10.0,
        }
    }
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

/// The frames of a recording at its 16 measurement points.
struct Frames {
    /// Frame times, s.
    times: Vec<f64>,
    /// Not flagged "FFC in progress".
    valid: Vec<bool>,
    /// Temperature of each point at each frame, deg C (`temps[point][frame]`).
    temps: Vec<Vec<f64>>,
}

impl Frames {
    /// Reads the points' series; at least 16 usable frames.
    fn read(path: &Path, rec: &RecordingReader) -> Result<Self, CalibError> {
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
        Ok(Frames { times, valid, temps })
    }

    /// One frame interval past the last frame, so that the last frame
    /// belongs to a segment, s.
    fn end_s(&self) -> f64 {
        let (t_first, t_last) = (self.times[0], self.times[self.times.len() - 1]);
        t_last + (t_last - t_first) / (self.times.len() - 1).max(1) as f64
    }
}

/// Step 2: what every output's joint model shares: the excited inputs in
/// the order of their first excitation, their command histories and
/// windows, and the sweeps' fit settings.
fn joint_context<'a>(
    path: &Path,
    options: &'a IdentifyOptions,
    schedule: &CommandSchedule,
    exs: &[Excitation],
    frames: &Frames,
) -> Result<Context<'a>, CalibError> {
    let mut inputs: Vec<usize> = Vec::new();
    for e in exs {
        if !inputs.contains(&e.input) {
            inputs.push(e.input);
        }
    }
    if inputs.is_empty() {
        return Err(CalibError::NoExcitation { path: path.to_owned() });
    }
    let jumps = input_jumps(schedule, &options.input_unit);
    let first_jump = jumps.iter().filter_map(|j| j.first().map(|x| x.0)).fold(frames.times[0], f64::min);
    let mut windows = vec![Vec::new(); N_PATCHES];
    for e in exs {
        windows[e.input].push((e.start_s, e.end_s));
    }
    Ok(Context {
        kind: options.model,
        opts: options,
        coarse: FitSettings {
            grid_step_s: Some(0.5 * options.sweep_bin_s),
            max_iterations: options.fit.max_iterations.min(options.sweep_fit_iterations),
            ..options.fit.clone()
        },
        inputs,
        jumps,
        windows,
        horizon_s: frames.end_s() - first_jump,
    })
}

/// Every output's model before the sweeps: no transfer functions, the
/// baseline the mean over the idle time before the first excitation (else
/// the first valid frame).
fn initial_models(exs: &[Excitation], frames: &Frames) -> Vec<OutputModel> {
    let Frames { times, valid, temps } = frames;
    let first_start = exs.iter().map(|e| e.start_s).fold(f64::INFINITY, f64::min);
    (0..N_PATCHES)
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
        .collect()
}

/// Steps 3 and 4: FFC offsets from the raw data, sweeps; then the offsets
/// again from the residuals, and the sweeps again if they moved (at most
/// [`IdentifyOptions::ffc_rounds`] rounds). Returns the offset of every frame, K.
fn offsets_and_sweeps(
    ctx: &Context,
    frames: &Frames,
    models: &mut [OutputModel],
) -> Result<Vec<f64>, CalibError> {
    let Frames { times, valid, temps } = frames;
    let gaps = ffc::ffc_gaps(valid);
    let mut offset = vec![0.0; times.len()];
    for round in 0..ctx.opts.ffc_rounds {
        if !gaps.is_empty() {
            let steps = ffc::ffc_steps(ctx, &gaps, times, valid, temps, &offset, models);
            if round > 0 && steps.iter().all(|s| s.abs() < ctx.opts.ffc_refine_k) {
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
            let data = joint::binned(times, valid, &temps[o], &offset, ctx.opts.sweep_bin_s);
            joint::sweeps(ctx, &data, m)
        })?;
    }
    Ok(offset)
}

/// Step 5: the final fits of the pairs asked for, sorted by input then output.
fn final_fits(
    ctx: &Context,
    channels: ChannelSelection,
    models: &[OutputModel],
    frames: &Frames,
    offset: &[f64],
) -> Result<Vec<ChannelModel>, CalibError> {
    let requested: Vec<(usize, Vec<usize>)> = match channels {
        ChannelSelection::Diag => ctx.inputs.iter().map(|&i| (i, vec![i])).collect(),
        ChannelSelection::All => (0..N_PATCHES).map(|o| (o, ctx.inputs.clone())).collect(),
    };
    let Frames { times, valid, temps } = frames;
    let results: Vec<Result<Vec<ChannelModel>, CalibError>> = requested
        .par_iter()
        .map(|(o, ins)| joint::final_fits(ctx, *o, ins, &models[*o], times, valid, temps, offset))
        .collect();
    let mut out = Vec::with_capacity(N_PATCHES);
    for r in results {
        out.extend(r?);
    }
    out.sort_by_key(|c| (c.input, c.output));
    Ok(out)
}

fn check_options(o: &IdentifyOptions) -> Result<(), CalibError> {
    check_unit(&o.input_unit)?;
    let bad = |name, value, allowed| Err(CalibError::InvalidParameter { name, value, allowed });
    if !(o.sweep_bin_s.is_finite() && o.sweep_bin_s > 0.0) {
        return bad("sweep_bin_s", o.sweep_bin_s, "a finite width > 0 s");
    }
    if o.max_sweeps == 0 {
        return bad("max_sweeps", 0.0, "at least 1");
    }
    if !(o.sweep_tol.is_finite() && o.sweep_tol >= 0.0) {
        return bad("sweep_tol", o.sweep_tol, "a finite fraction >= 0");
    }
    if o.sweep_fit_iterations == 0 {
        return bad("sweep_fit_iterations", 0.0, "at least 1");
    }
    if o.ffc_rounds == 0 {
        return bad("ffc_rounds", 0.0, "at least 1");
    }
    if !(o.ffc_refine_k.is_finite() && o.ffc_refine_k >= 0.0) {
        return bad("ffc_refine_k", o.ffc_refine_k, "a finite step >= 0 K");
    }
    if !(o.ffc_window_s.is_finite() && o.ffc_window_s > 0.0) {
        return bad("ffc_window_s", o.ffc_window_s, "a finite length > 0 s");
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
    check_options(options)?;
    let rec = RecordingReader::open(path)?;
    let frames = Frames::read(path, &rec)?;
    let schedule = rec.command_schedule();
    let exs = excitations(schedule, frames.times[0].min(0.0), frames.end_s());
    let ctx = joint_context(path, options, schedule, &exs, &frames)?;
    let mut models = initial_models(&exs, &frames);
    let offset = offsets_and_sweeps(&ctx, &frames, &mut models)?;
    let channels = final_fits(&ctx, options.channels, &models, &frames, &offset)?;
    let fitted: Vec<usize> = channels.iter().map(|c| c.input).collect();
    Ok(IdentifyReport {
        model: options.model,
        input_unit: options.input_unit.name().to_owned(),
        not_excited: (0..N_PATCHES).filter(|i| !fitted.contains(i)).collect(),
        channels,
        excitations: exs,
    })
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
}
