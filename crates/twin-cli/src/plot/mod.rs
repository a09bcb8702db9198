//! `twin plot`: PNG figures of a recording (spec/recording.md).
//!
//! - `points.png`: the 16 measurement-point temperatures over time, one
//!   panel per patch laid out as on the plate, with the commands (steps, right
//!   axis), the twin's setpoints (dashed, from `/controller` if present) and
//!   shaded FFC and label intervals.
//! - `field_<t>s.png`: the twin's field (`/field`) nearest each time, in mm
//!   with the plate origin at the bottom left, with the patch outlines.
//! - `camera_<t>s.png`: the camera frame nearest each time as an image
//!   (row 0 at the top), with the measurement points marked.
//!
//! Long series are decimated (minimum and maximum per bucket) so that a
//! 10-hour recording plots in seconds without hiding spikes.
//!
//! ```no_run
//! # fn main() -> anyhow::Result<()> {
//! let mut opts = PlotOptions::new("/tmp/session-plots");
//! opts.times_s = vec![30.0, 60.0];
//! for png in plot_recording(std::path::Path::new("session.h5"), &opts)? {
//!     println!("{}", png.display());
//! }
//! # Ok(())
//! # }
//! ```

pub mod calibration;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ab_glyph::{Font, FontRef, PxScale, ScaleFont};
use anyhow::{Context, Result, anyhow, bail};
use plate_io::recording::{CameraMeta, FLAG_FFC_IN_PROGRESS, RecordingReader, counts_to_celsius};
use plate_model::{FaultKind, N_PATCHES};
use plotters::coord::Shift;
use plotters::coord::ranged1d::{BoldPoints, Ranged};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};
use plotters::style::{FontStyle, register_font};

/// The one font family, registered from the embedded file for plotters'
/// own label layout (the bitmap backend has no system font lookup); the
/// text itself is drawn by [`put`].
const FONT: &str = "sans-serif";
/// DejaVu Sans (license in `assets/DejaVuSans-LICENSE.txt`).
static FONT_BYTES: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
/// Points drawn per line at most; more add nothing at figure resolution.
const MAX_POINTS_PER_LINE: usize = 4000;
/// Where the default heat-map times fall in the frames' time span.
const DEFAULT_TIME_FRACTIONS: [f64; 4] = [0.25, 0.5, 0.75, 1.0];
/// Smallest figure that still has room for the panels' labels.
const MIN_SIZE_PX: (u32, u32) = (480, 360);
/// Half-height of the command axis, counts: a little above the 4000 limit.
const COMMAND_AXIS_COUNTS: f64 = 4400.0;

const TEMPERATURE_COLOR: RGBColor = RGBColor(178, 24, 43);
const COMMAND_COLOR: RGBColor = RGBColor(33, 102, 172);
const SETPOINT_COLOR: RGBColor = RGBColor(0, 0, 0);
const FFC_COLOR: RGBColor = RGBColor(110, 110, 110);
const GRID_COLOR: RGBColor = RGBColor(225, 225, 225);
/// Background of heat-map cells without a value.
const NO_VALUE_COLOR: RGBColor = RGBColor(200, 200, 200);
/// Opacity of the label shading.
const SHADE_ALPHA: f64 = 0.28;
/// Opacity of the FFC shading: FFCs are short, so a little darker.
const FFC_ALPHA: f64 = 0.45;

/// What to draw and where; [`PlotOptions::new`] gives the defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct PlotOptions {
    /// Directory the PNGs go to; created if absent.
    pub out_dir: PathBuf,
    /// Times of the heat maps, s; each figure shows the stored frame or field
    /// snapshot nearest the time. Empty: four times spread over the frames'
    /// span, the last one at the last frame.
    pub times_s: Vec<f64>,
    /// Width of every figure, pixels (at least 480).
    pub width_px: u32,
    /// Height of every figure, pixels (at least 360).
    pub height_px: u32,
}

impl PlotOptions {
    /// Default options writing to `out_dir`: default heat-map times,
    /// 1600 x 1000 pixels.
    pub fn new(out_dir: impl Into<PathBuf>) -> Self {
        PlotOptions { out_dir: out_dir.into(), times_s: Vec::new(), width_px: 1600, height_px: 1000 }
    }
}

/// Draws the figures of the recording at `path` into `opts.out_dir` and
/// returns the PNGs written: `points.png`, then `field_<t>s.png` for each
/// heat-map time if the file has `/field` (none otherwise), then
/// `camera_<t>s.png` for each time.
///
/// Errors, each naming the file: the recording does not open (see
/// [`RecordingReader::open`]), it has no camera frames, a time is not
/// finite, the figure size is too small, or a PNG cannot be written.
pub fn plot_recording(path: &Path, opts: &PlotOptions) -> Result<Vec<PathBuf>> {
    check_options(opts)?;
    let rec = RecordingReader::open(path)?;
    if rec.n_frames() == 0 {
        bail!(
            "`{}`: /camera/frames holds no frames (N = 0); there is nothing to plot (a recording needs at least one camera frame)",
            path.display()
        );
    }
    let times = heatmap_times(rec.frame_times(), &opts.times_s)?;
    create_out_dir(opts)?;

    let mut written = Vec::new();
    let file = opts.out_dir.join("points.png");
    plot_points(&rec, &file, opts).with_context(|| figure_context(&file, path))?;
    written.push(file);
    if let Some(field_times) = rec.field_times()
        && !field_times.is_empty()
    {
        for t in &times {
            let file = opts.out_dir.join(format!("field_{}s.png", time_label(*t)));
            plot_field(&rec, *t, &file, opts).with_context(|| figure_context(&file, path))?;
            written.push(file);
        }
    }
    for t in &times {
        let file = opts.out_dir.join(format!("camera_{}s.png", time_label(*t)));
        plot_camera(&rec, *t, &file, opts).with_context(|| figure_context(&file, path))?;
        written.push(file);
    }
    Ok(written)
}

/// Refuses figures smaller than [`MIN_SIZE_PX`]; makes the font ready.
fn check_options(opts: &PlotOptions) -> Result<()> {
    if opts.width_px < MIN_SIZE_PX.0 || opts.height_px < MIN_SIZE_PX.1 {
        bail!(
            "figure size {} x {} pixels is too small; allowed: at least {} x {}",
            opts.width_px,
            opts.height_px,
            MIN_SIZE_PX.0,
            MIN_SIZE_PX.1
        );
    }
    register_embedded_font()?;
    Ok(())
}

fn create_out_dir(opts: &PlotOptions) -> Result<()> {
    std::fs::create_dir_all(&opts.out_dir)
        .with_context(|| format!("cannot create the output directory `{}`", opts.out_dir.display()))?;
    Ok(())
}

fn figure_context(file: &Path, recording: &Path) -> String {
    format!("cannot draw `{}` from `{}`", file.display(), recording.display())
}

fn register_embedded_font() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok());
    if ok {
        typeface().map(|_| ())
    } else {
        Err(anyhow!("the embedded font assets/DejaVuSans.ttf is not a valid font"))
    }
}

/// The heat-map times: the requested ones (each finite, duplicates of one
/// file name dropped), or by default [`DEFAULT_TIME_FRACTIONS`] of the
/// frames' span, rounded to 0.1 s (1 s for spans over 100 s), the last one
/// exactly at the last frame.
fn heatmap_times(frame_times: &[f64], requested: &[f64]) -> Result<Vec<f64>> {
    let mut out: Vec<f64> = Vec::new();
    if requested.is_empty() {
        let (lo, hi) = finite_range(frame_times.iter().copied()).unwrap_or((0.0, 0.0));
        let step = if hi - lo > 100.0 { 1.0 } else { 0.1 };
        for f in DEFAULT_TIME_FRACTIONS {
            let t = if f >= 1.0 { hi } else { ((lo + f * (hi - lo)) / step).round() * step };
            out.push(t);
        }
    } else {
        if let Some(t) = requested.iter().find(|t| !t.is_finite()) {
            bail!("heat-map time {t} s is not finite; allowed: finite times in seconds");
        }
        out.extend_from_slice(requested);
    }
    let mut seen = std::collections::HashSet::new();
    out.retain(|t| seen.insert(time_label(*t)));
    Ok(out)
}

/// A time as it appears in file names: up to 3 decimals, no trailing zeros.
fn time_label(t_s: f64) -> String {
    let s = format!("{t_s:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".to_string() } else { s.to_string() }
}

/// Index of the time nearest `t`; the first of equally near ones.
fn nearest_index(times: &[f64], t: f64) -> Option<usize> {
    times
        .iter()
        .enumerate()
        .filter(|(_, x)| x.is_finite())
        .min_by(|a, b| (a.1 - t).abs().total_cmp(&(b.1 - t).abs()))
        .map(|(i, _)| i)
}

fn finite_range(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values.into_iter().filter(|v| v.is_finite()).fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

/// A range with room: never empty, `pad` of its width added on both sides.
fn padded(range: Option<(f64, f64)>, pad: f64, min_width: f64) -> (f64, f64) {
    let (lo, hi) = range.unwrap_or((0.0, 1.0));
    let (lo, hi) = if hi - lo < min_width {
        let mid = 0.5 * (lo + hi);
        (mid - 0.5 * min_width, mid + 0.5 * min_width)
    } else {
        (lo, hi)
    };
    let d = (hi - lo) * pad;
    (lo - d, hi + d)
}

/// Keeps at most about `max_points` points of a series for drawing: the
/// first and the last, and in each of `max_points / 2` buckets of
/// consecutive points its minimum and maximum in their order, so that
/// spikes (an FFC step, a fault) survive while a 10-hour recording draws in
/// milliseconds.
fn decimate(points: &[(f64, f64)], max_points: usize) -> Vec<(f64, f64)> {
    let n = points.len();
    if n <= max_points.max(4) {
        return points.to_vec();
    }
    let buckets = (max_points / 2).max(1);
    let mut out = Vec::with_capacity(2 * buckets + 2);
    out.push(points[0]);
    for b in 0..buckets {
        let bucket = &points[b * n / buckets..(b + 1) * n / buckets];
        let (mut lo, mut hi) = (0, 0);
        for (i, p) in bucket.iter().enumerate() {
            if p.1 < bucket[lo].1 {
                lo = i;
            }
            if p.1 > bucket[hi].1 {
                hi = i;
            }
        }
        let (first, second) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        out.push(bucket[first]);
        if second != first {
            out.push(bucket[second]);
        }
    }
    out.push(points[n - 1]);
    out.dedup();
    out
}

/// Runs of frames with `bit` set, as `[time of the first, time of the frame
/// after the run)`; a run at the end closes at the last frame.
fn flag_intervals(times: &[f64], flags: &[u16], bit: u16) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut start = None;
    for (&t, &f) in times.iter().zip(flags) {
        if f & bit != 0 {
            start.get_or_insert(t);
        } else if let Some(s) = start.take() {
            out.push((s, t));
        }
    }
    if let (Some(s), Some(&last)) = (start, times.last()) {
        out.push((s, last));
    }
    out
}

/// One channel of a zero-order-hold schedule as a step line from `t_lo` to
/// `t_hi`: `initial` before the first row; of rows with one time the last
/// holds. Non-finite values break the line (the setpoint of an uncontrolled
/// channel), so the result is a list of segments.
fn step_segments(times: &[f64], values: &[f64], initial: f64, t_lo: f64, t_hi: f64) -> Vec<Vec<(f64, f64)>> {
    let mut segments = Vec::new();
    let mut cur: Vec<(f64, f64)> = Vec::new();
    let mut value = initial;
    let clamp = |t: f64| t.clamp(t_lo, t_hi);
    if value.is_finite() {
        cur.push((t_lo, value));
    }
    for (&t, &v) in times.iter().zip(values) {
        if v == value || (v.is_nan() && value.is_nan()) {
            continue;
        }
        let t = clamp(t);
        if value.is_finite() {
            cur.push((t, value));
        }
        if v.is_finite() {
            cur.push((t, v));
        } else if !cur.is_empty() {
            segments.push(std::mem::take(&mut cur));
        }
        value = v;
    }
    if value.is_finite() {
        cur.push((t_hi, value));
    }
    if !cur.is_empty() {
        segments.push(cur);
    }
    segments
}

/// Colour map for temperatures, approximating matplotlib's "inferno"
/// (perceptually uniform, dark is cold): linear between 9 samples.
fn inferno(f: f64) -> RGBColor {
    const SAMPLES: [(u8, u8, u8); 9] = [
        (0, 0, 4),
        (31, 12, 72),
        (85, 15, 109),
        (136, 34, 106),
        (186, 54, 85),
        (227, 89, 51),
        (249, 140, 10),
        (249, 201, 50),
        (252, 255, 164),
    ];
    sampled(&SAMPLES, f)
}

/// Diverging colour map for signed values (0.5 is zero): blue, white, red,
/// approximating ColorBrewer's RdBu reversed.
fn diverging(f: f64) -> RGBColor {
    const SAMPLES: [(u8, u8, u8); 7] = [
        (33, 102, 172),
        (103, 169, 207),
        (209, 229, 240),
        (247, 247, 247),
        (253, 219, 199),
        (239, 138, 98),
        (178, 24, 43),
    ];
    sampled(&SAMPLES, f)
}

/// Linear interpolation between equally spaced colour samples; grey for NaN.
fn sampled(samples: &[(u8, u8, u8)], f: f64) -> RGBColor {
    if !f.is_finite() {
        return RGBColor(128, 128, 128);
    }
    let x = f.clamp(0.0, 1.0) * (samples.len() - 1) as f64;
    let i = (x.floor() as usize).min(samples.len() - 2);
    let w = x - i as f64;
    let (a, b) = (samples[i], samples[i + 1]);
    let mix = |p: u8, q: u8| (f64::from(p) + w * (f64::from(q) - f64::from(p))).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

fn label_color(kind: FaultKind) -> RGBColor {
    match kind {
        FaultKind::PeltierDegraded => RGBColor(253, 141, 60),
        FaultKind::PeltierOpen => RGBColor(227, 26, 28),
        FaultKind::PeltierStuck => RGBColor(152, 78, 163),
        FaultKind::PeltierReversed => RGBColor(231, 41, 138),
        FaultKind::SupplyInterruption => RGBColor(166, 86, 40),
        FaultKind::CameraFfc => RGBColor(66, 146, 198),
        FaultKind::CameraDropout => RGBColor(37, 37, 37),
        FaultKind::CameraBias => RGBColor(230, 171, 2),
        FaultKind::Disturbance => RGBColor(77, 175, 74),
    }
}

/// Display unit of the time axis, chosen by the span.
fn time_unit(span_s: f64) -> (f64, &'static str) {
    if span_s > 3.0 * 3600.0 {
        (3600.0, "h")
    } else if span_s > 20.0 * 60.0 {
        (60.0, "min")
    } else {
        (1.0, "s")
    }
}

/// Font sizes and padding scaled with the figure.
#[derive(Debug, Clone, Copy)]
struct Sizes {
    title: f64,
    text: f64,
    tick: f64,
    pad: i32,
}

impl Sizes {
    fn new(opts: &PlotOptions) -> Self {
        let s = (f64::from(opts.width_px) / 1600.0).min(f64::from(opts.height_px) / 1000.0);
        Sizes {
            title: (24.0 * s).clamp(12.0, 60.0),
            text: (17.0 * s).clamp(10.0, 44.0),
            tick: (15.0 * s).clamp(9.0, 40.0),
            pad: (12.0 * s).clamp(4.0, 30.0) as i32,
        }
    }
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type Chart<'a, 'b> = ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Direction of a text line.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Rot {
    /// Left to right.
    None,
    /// Bottom to top (a y-axis title on the left).
    Up,
    /// Top to bottom (an axis title on the right).
    Down,
}

/// How a text is drawn: `h` and `v` place the anchor point on the text's
/// box (in the text's own direction), like plotters' `Pos`.
#[derive(Clone, Copy)]
struct Label {
    size: f64,
    color: RGBColor,
    h: HPos,
    v: VPos,
    rot: Rot,
}

impl Label {
    fn new(size: f64) -> Self {
        Label { size, color: BLACK, h: HPos::Left, v: VPos::Top, rot: Rot::None }
    }
    fn at(self, h: HPos, v: VPos) -> Self {
        Label { h, v, ..self }
    }
    fn color(self, color: RGBColor) -> Self {
        Label { color, ..self }
    }
    fn rot(self, rot: Rot) -> Self {
        Label { rot, ..self }
    }
}

fn typeface() -> Result<&'static FontRef<'static>> {
    static FACE: OnceLock<Option<FontRef<'static>>> = OnceLock::new();
    FACE.get_or_init(|| FontRef::try_from_slice(FONT_BYTES).ok())
        .as_ref()
        .ok_or_else(|| anyhow!("the embedded font assets/DejaVuSans.ttf is not a valid font"))
}

/// Width and height of a line of text, pixels.
fn text_size(text: &str, size: f64) -> Result<(f64, f64)> {
    let font = typeface()?.as_scaled(PxScale::from(size as f32));
    let mut width = 0.0;
    let mut prev = None;
    for c in text.chars() {
        let id = font.glyph_id(c);
        if let Some(p) = prev {
            width += font.kern(p, id);
        }
        width += font.h_advance(id);
        prev = Some(id);
    }
    Ok((f64::from(width), f64::from(font.ascent() - font.descent())))
}

/// Draws one line of text on `area` (pixel coordinates of the area).
///
/// Text is rasterised here with ab_glyph rather than by plotters: the
/// ab_glyph text backend of plotters 0.3.7 drops each glyph's left side
/// bearing, which splits words apart ("tim e").
fn put(area: &Area, text: &str, pos: (i32, i32), label: Label) -> Result<()> {
    let face = typeface()?;
    let font = face.as_scaled(PxScale::from(label.size as f32));
    let (w, h) = text_size(text, label.size)?;
    // Whole pixels: glyph bounds are whole pixels, so every glyph row and
    // column lands on one pixel (a half-pixel anchor would skip one).
    let ax = match label.h {
        HPos::Left => 0.0,
        HPos::Center => (w / 2.0).round(),
        HPos::Right => w.round(),
    };
    let ay = match label.v {
        VPos::Top => 0.0,
        VPos::Center => (h / 2.0).round(),
        VPos::Bottom => h.round(),
    };
    let mut pen = 0.0f32;
    let mut prev = None;
    for c in text.chars() {
        let id = font.glyph_id(c);
        if let Some(p) = prev {
            pen += font.kern(p, id);
        }
        prev = Some(id);
        let glyph =
            id.with_scale_and_position(PxScale::from(label.size as f32), ab_glyph::point(pen, font.ascent()));
        pen += font.h_advance(id);
        let Some(outline) = face.outline_glyph(glyph) else { continue };
        let bounds = outline.px_bounds();
        let mut result = Ok(());
        outline.draw(|gx, gy, coverage| {
            if coverage <= 0.0 || result.is_err() {
                return;
            }
            // Position in the text's frame, relative to the anchor.
            let lx = f64::from(bounds.min.x) + f64::from(gx) - ax;
            let ly = f64::from(bounds.min.y) + f64::from(gy) - ay;
            let (dx, dy) = match label.rot {
                Rot::None => (lx, ly),
                Rot::Up => (ly, -lx),
                Rot::Down => (-ly, lx),
            };
            let p = (pos.0 + dx.round() as i32, pos.1 + dy.round() as i32);
            result = area.draw_pixel(p, &label.color.mix(f64::from(coverage.min(1.0))));
        });
        result?;
    }
    Ok(())
}

/// White text with a dark outline, readable on every colour of a map.
fn put_outlined(area: &Area, text: &str, pos: (i32, i32), label: Label) -> Result<()> {
    for (dx, dy) in [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (1, 1), (-1, 1), (1, -1)] {
        put(area, text, (pos.0 + dx, pos.1 + dy), label.color(BLACK))?;
    }
    put(area, text, pos, label.color(WHITE))
}

/// Draws `text` from `pos` (top left), breaking lines at spaces before
/// `max_w` pixels; returns the y below the last line.
fn put_wrapped(area: &Area, text: &str, pos: (i32, i32), size: f64, max_w: f64) -> Result<i32> {
    let line_h = (1.35 * size) as i32;
    let mut y = pos.1;
    let mut line = String::new();
    for word in text.split(' ') {
        let candidate = if line.is_empty() { word.to_string() } else { format!("{line} {word}") };
        if !line.is_empty() && text_size(&candidate, size)?.0 > max_w {
            put(area, &line, (pos.0, y), Label::new(size))?;
            y += line_h;
            line = word.to_string();
        } else {
            line = candidate;
        }
    }
    put(area, &line, (pos.0, y), Label::new(size))?;
    Ok(y + line_h)
}

/// How many ticks fit along `length_px` with labels like `sample`.
fn tick_count(length_px: i32, sample: &str, size: f64, vertical: bool) -> Result<usize> {
    let (w, h) = text_size(sample, size)?;
    let per = if vertical { 2.2 * h } else { w + 1.5 * size };
    Ok(((f64::from(length_px) / per) as usize).clamp(2, 10))
}

/// Tick values of an axis, where plotters' mesh draws its bold lines.
fn ticks(range: (f64, f64), n: usize) -> Vec<f64> {
    RangedCoordf64::from(range.0..range.1).key_points(BoldPoints(n))
}

/// A tick value with as few decimals as show every tick exactly.
fn tick_text(v: f64, ticks: &[f64]) -> String {
    let exact = |d: i32| {
        let k = 10f64.powi(d);
        ticks.iter().all(|t| ((t * k).round() - t * k).abs() < 1e-6 * k.max(1.0))
    };
    let decimals = (0..=6).find(|&d| exact(d)).unwrap_or(6) as usize;
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') {
        s.trim_start_matches('-').to_string()
    } else {
        s
    }
}

/// Pixel of `v` on an axis mapping `range` linearly onto `a..=b`.
fn to_px(v: f64, range: (f64, f64), a: i32, b: i32) -> i32 {
    a + ((v - range.0) / (range.1 - range.0) * f64::from(b - a)).round() as i32
}

/// Which sides of a chart get tick labels.
#[derive(Debug, Clone, Copy, Default)]
struct TickSides {
    bottom: bool,
    left: bool,
    /// The secondary axis (counts), on the right.
    right: Option<(f64, f64)>,
}

/// Draws the mesh (grid lines, axis lines and ticks, by plotters, without
/// its text) and the tick labels (by [`put`]).
fn draw_axes(
    root: &Area,
    chart: &mut Chart,
    x: (f64, f64),
    y: (f64, f64),
    n: (usize, usize),
    sides: TickSides,
    grid: bool,
    y_text: &dyn Fn(f64, &[f64]) -> String,
    sz: &Sizes,
) -> Result<()> {
    let none = |_: &f64| String::new();
    let mut mesh = chart.configure_mesh();
    mesh.x_labels(n.0)
        .y_labels(n.1)
        .light_line_style(TRANSPARENT)
        .bold_line_style(GRID_COLOR)
        .label_style((FONT, sz.tick))
        .x_label_formatter(&none)
        .y_label_formatter(&none);
    if !grid {
        mesh.disable_mesh();
    }
    mesh.draw()?;
    let (px, py) = chart.plotting_area().get_pixel_range();
    let gap = (0.5 * sz.tick) as i32 + 5;
    let label = Label::new(sz.tick);
    if sides.bottom {
        let t = ticks(x, n.0);
        for &v in &t {
            let at = (to_px(v, x, px.start, px.end - 1), py.end + gap);
            put(root, &tick_text(v, &t), at, label.at(HPos::Center, VPos::Top))?;
        }
    }
    if sides.left {
        let t = ticks(y, n.1);
        for &v in &t {
            let at = (px.start - gap, to_px(v, y, py.end - 1, py.start));
            put(root, &y_text(v, &t), at, label.at(HPos::Right, VPos::Center))?;
        }
    }
    if let Some(r) = sides.right {
        let t = ticks(r, n.1);
        for &v in &t {
            let at = (px.end + gap, to_px(v, r, py.end - 1, py.start));
            put(root, &tick_text(v, &t), at, label.at(HPos::Left, VPos::Center))?;
        }
    }
    Ok(())
}

/// A legend swatch.
enum Swatch {
    Line(RGBColor),
    Dashed(RGBColor),
    Fill(RGBAColor),
}

/// Draws legend items left to right from `(x, y)` (vertical centre),
/// wrapping before `x_max`; returns the y of the last line.
fn draw_legend(
    area: &Area,
    x: i32,
    y: i32,
    x_max: i32,
    items: &[(Swatch, String)],
    size: f64,
) -> Result<i32> {
    let h = size as i32;
    let sw = 2 * h;
    let (mut cx, mut cy) = (x, y);
    for (swatch, text) in items {
        let (tw, _) = text_size(text, size)?;
        let need = sw + h / 2 + tw as i32 + 2 * h;
        if cx > x && cx + need > x_max {
            cx = x;
            cy += (1.6 * size) as i32;
        }
        match swatch {
            Swatch::Line(c) => {
                area.draw(&PathElement::new(vec![(cx, cy), (cx + sw, cy)], c.stroke_width(2)))?
            }
            Swatch::Dashed(c) => {
                for k in 0..3 {
                    let x0 = cx + k * sw * 2 / 5;
                    area.draw(&PathElement::new(vec![(x0, cy), (x0 + sw / 5, cy)], c.stroke_width(2)))?;
                }
            }
            Swatch::Fill(c) => {
                area.draw(&Rectangle::new([(cx, cy - h / 2), (cx + sw, cy + h / 2)], c.filled()))?
            }
        }
        put(area, text, (cx + sw + h / 2, cy), Label::new(size).at(HPos::Left, VPos::Center))?;
        cx += need;
    }
    Ok(cy)
}

/// Merges intervals after widening each to at least `min_w` (so that a
/// half-second FFC shows on a 10-hour axis), sorted by start.
fn merge_intervals(intervals: &[(f64, f64)], min_w: f64) -> Vec<(f64, f64)> {
    let mut v: Vec<(f64, f64)> = intervals
        .iter()
        .filter(|(a, b)| a.is_finite() && !b.is_nan())
        .map(|&(a, b)| (a, b.max(a + min_w)))
        .collect();
    v.sort_by(|p, q| p.0.total_cmp(&q.0));
    let mut out: Vec<(f64, f64)> = Vec::with_capacity(v.len());
    for (a, b) in v {
        match out.last_mut() {
            Some(last) if a <= last.1 => last.1 = last.1.max(b),
            _ => out.push((a, b)),
        }
    }
    out
}

/// Shades intervals (display time units) over the height of a panel, each
/// at least 2 pixels wide. When many would cover more than a fifth of the
/// panel (FFCs every few minutes over hours) they shade a strip at the
/// bottom only, so that the data stay readable.
fn shade(
    chart: &mut Chart,
    intervals: &[(f64, f64)],
    x: (f64, f64),
    y: (f64, f64),
    color: RGBAColor,
) -> Result<()> {
    let (px, _) = chart.plotting_area().get_pixel_range();
    let min_w = 2.0 * (x.1 - x.0) / f64::from((px.end - px.start).max(1));
    let clipped: Vec<(f64, f64)> = merge_intervals(intervals, min_w)
        .into_iter()
        .map(|(a, b)| (a.clamp(x.0, x.1), b.clamp(x.0, x.1)))
        .filter(|(a, b)| b > a)
        .collect();
    let covered: f64 = clipped.iter().map(|(a, b)| b - a).sum();
    let dense = clipped.len() > 10 && covered > 0.2 * (x.1 - x.0);
    let top = if dense { y.0 + 0.06 * (y.1 - y.0) } else { y.1 };
    chart.draw_series(
        clipped.into_iter().map(|(a, b)| Rectangle::new([(a, y.0), (b, top)], color.filled())),
    )?;
    Ok(())
}

/// The twin's setpoints: row times, s, and `[M, 16]` values, deg C, row-major
/// (NaN: the channel is not controlled).
struct Setpoints {
    time_s: Vec<f64>,
    values_c: Vec<f64>,
}

/// The `/controller` group the twin writes (`time` [M], `setpoint_c`
/// [M, 16], zero-order hold). It is not part of the recording format, so a
/// group of another shape is not an error: the figure says why it was left
/// out.
fn read_setpoints(rec: &RecordingReader) -> std::result::Result<Option<Setpoints>, String> {
    let read = |name: &str| rec.read_extra_f64("/controller", name).map_err(|e| e.to_string());
    let (Some((time, time_shape)), Some((values, shape))) = (read("time")?, read("setpoint_c")?) else {
        return Ok(None);
    };
    if time_shape.len() != 1 || shape != [time.len(), N_PATCHES] {
        return Err(format!(
            "/controller/setpoint_c has shape {shape:?} for /controller/time of shape {time_shape:?}; \
             expected [M, {N_PATCHES}] and [M]"
        ));
    }
    Ok(Some(Setpoints { time_s: time, values_c: values }))
}

fn display_name(path: &Path) -> String {
    path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned())
}

fn plot_points(rec: &RecordingReader, file: &Path, opts: &PlotOptions) -> Result<()> {
    let meta = rec.meta();
    let times = rec.frame_times();
    let series = rec.read_pixel_series(&meta.camera.point_pixels())?;
    let (t_lo, t_hi) = finite_range(times.iter().copied()).unwrap_or((0.0, 0.0));
    let (t_lo, t_hi) = if t_hi > t_lo { (t_lo, t_hi) } else { (t_lo - 0.5, t_hi + 0.5) };
    let (div, unit) = time_unit(t_hi - t_lo);
    let x = (t_lo / div, t_hi / div);

    let setpoints = read_setpoints(rec);
    let (cmd_times, cmd_rows) = rec.commands();
    let ffc: Vec<(f64, f64)> = flag_intervals(times, rec.frame_flags(), FLAG_FFC_IN_PROGRESS)
        .into_iter()
        .map(|(a, b)| (a / div, b / div))
        .collect();
    let labels = rec.labels().unwrap_or(&[]);

    // Per channel, in display time units and decimated: the temperature,
    // the command steps and the setpoint segments.
    let scale = |pts: Vec<(f64, f64)>| -> Vec<(f64, f64)> {
        decimate(&pts.into_iter().map(|(t, v)| (t / div, v)).collect::<Vec<_>>(), MAX_POINTS_PER_LINE)
    };
    let mut temps = Vec::with_capacity(N_PATCHES);
    let mut commands = Vec::with_capacity(N_PATCHES);
    let mut sp_lines = Vec::with_capacity(N_PATCHES);
    for p in 0..N_PATCHES {
        temps.push(scale(times.iter().enumerate().map(|(k, &t)| (t, series[[k, p]])).collect()));
        let u: Vec<f64> = cmd_rows.iter().map(|r| f64::from(r[p])).collect();
        let steps = step_segments(cmd_times, &u, 0.0, t_lo, t_hi);
        commands.push(steps.into_iter().map(scale).collect::<Vec<_>>());
        let sp = match &setpoints {
            Ok(Some(sp)) => {
                let v: Vec<f64> = (0..sp.time_s.len()).map(|i| sp.values_c[i * N_PATCHES + p]).collect();
                step_segments(&sp.time_s, &v, f64::NAN, t_lo, t_hi).into_iter().map(scale).collect()
            }
            _ => Vec::new(),
        };
        sp_lines.push(sp);
    }
    let all_values = temps.iter().chain(sp_lines.iter().flatten()).flatten().map(|p| p.1);
    let y = padded(finite_range(all_values), 0.06, 1.0);

    let sz = Sizes::new(opts);
    let root = BitMapBackend::new(file, (opts.width_px, opts.height_px)).into_drawing_area();
    root.fill(&WHITE)?;

    // Header: title, description, legend.
    let title = format!("{}: measurement points and commands", display_name(rec.path()));
    let mut about = format!(
        "source {}, {} frames over {:.1} {unit}, camera {} x {}; one panel per patch as on the plate \
         (p0 at the origin corner, bottom left; y up)",
        meta.source,
        rec.n_frames(),
        (t_hi - t_lo) / div,
        meta.camera.width,
        meta.camera.height
    );
    if let Err(why) = &setpoints {
        about.push_str(&format!("; setpoints not drawn: {why}"));
    }
    let mut items = vec![
        (Swatch::Line(TEMPERATURE_COLOR), "point temperature (°C, left axis)".to_string()),
        (Swatch::Line(COMMAND_COLOR), "command (counts, right axis)".to_string()),
    ];
    if matches!(setpoints, Ok(Some(_))) {
        items.push((Swatch::Dashed(SETPOINT_COLOR), "setpoint (°C)".to_string()));
    }
    if !ffc.is_empty() {
        items.push((Swatch::Fill(FFC_COLOR.mix(FFC_ALPHA)), "FFC in progress (flags bit 1)".to_string()));
    }
    let mut kinds: Vec<FaultKind> = Vec::new();
    for l in labels {
        if !kinds.contains(&l.kind) {
            kinds.push(l.kind);
        }
    }
    for k in &kinds {
        items.push((Swatch::Fill(label_color(*k).mix(SHADE_ALPHA)), format!("label {k}")));
    }
    let header_h = draw_header(&root, &title, &about, &items, &sz)?;

    let grid = PanelGrid::new(opts, header_h, true)?;
    let n_ticks = grid.tick_counts(x, &sz)?;
    for gr in 0..4 {
        for gc in 0..4 {
            let p = PanelGrid::patch(gr, gc);
            let cell = grid.cell(&root, gr, gc);
            let counts = (-COMMAND_AXIS_COUNTS, COMMAND_AXIS_COUNTS);
            let mut chart = grid
                .builder(&cell, gr, gc)
                .build_cartesian_2d(x.0..x.1, y.0..y.1)?
                .set_secondary_coord(x.0..x.1, counts.0..counts.1);
            let sides = TickSides { bottom: gr == 3, left: gc == 0, right: (gc == 3).then_some(counts) };
            draw_axes(&root, &mut chart, x, y, n_ticks, sides, true, &tick_text, &sz)?;
            let none = |_: &f64| String::new();
            let mut axes = chart.configure_secondary_axes();
            axes.y_labels(n_ticks.1).label_style((FONT, sz.tick)).y_label_formatter(&none).draw()?;

            shade(&mut chart, &ffc, x, y, FFC_COLOR.mix(FFC_ALPHA))?;
            let mine: Vec<_> = labels.iter().filter(|l| l.channel == -1 || l.channel == p as i32).collect();
            for kind in &kinds {
                let spans: Vec<(f64, f64)> = mine
                    .iter()
                    .filter(|l| l.kind == *kind)
                    .map(|l| (l.t_start_s / div, l.t_end_s.min(t_hi) / div))
                    .collect();
                shade(&mut chart, &spans, x, y, label_color(*kind).mix(SHADE_ALPHA))?;
            }
            for seg in &commands[p] {
                chart.draw_secondary_series(LineSeries::new(
                    seg.iter().copied(),
                    COMMAND_COLOR.stroke_width(1),
                ))?;
            }
            for seg in &sp_lines[p] {
                let style = SETPOINT_COLOR.stroke_width(1);
                chart.draw_series(DashedLineSeries::new(seg.iter().copied(), 6, 4, style))?;
            }
            chart
                .draw_series(LineSeries::new(temps[p].iter().copied(), TEMPERATURE_COLOR.stroke_width(1)))?;

            // Panel title inside the plot, top left, on a light box: the
            // patch and the kinds of the labels on its own channel.
            let mut own: Vec<String> = Vec::new();
            for l in mine.iter().filter(|l| l.channel >= 0) {
                let s = l.kind.to_string();
                if !own.contains(&s) {
                    own.push(s);
                }
            }
            let title = if own.is_empty() { format!("p{p}") } else { format!("p{p}: {}", own.join(", ")) };
            panel_title(&root, chart.plotting_area().get_pixel_range(), &title, &sz)?;
        }
    }
    let right = ["command (PWM counts, ±4000 = ±100 % duty)", "command (counts)"];
    grid.axis_titles(&root, "temperature (°C)", Some(right), &format!("time ({unit})"), &sz)?;
    root.present()?;
    Ok(())
}

/// A figure's title, description (wrapped) and legend; returns the height
/// they take.
fn draw_header(root: &Area, title: &str, about: &str, items: &[(Swatch, String)], sz: &Sizes) -> Result<i32> {
    let (w, _) = root.dim_in_pixel();
    let (w, pad) = (w as i32, sz.pad);
    put(root, title, (pad, pad), Label::new(sz.title))?;
    let y_about = pad + (1.5 * sz.title) as i32;
    let y_below = put_wrapped(root, about, (pad, y_about), sz.text, f64::from(w - 2 * pad))?;
    let y_legend = y_below + (0.8 * sz.text) as i32;
    let y_last = draw_legend(root, pad, y_legend, w - pad, items, sz.text)?;
    Ok(y_last + (1.2 * sz.text) as i32)
}

/// A panel's title inside its plot, top left, on a light box.
fn panel_title(
    root: &Area,
    (px, py): (std::ops::Range<i32>, std::ops::Range<i32>),
    title: &str,
    sz: &Sizes,
) -> Result<()> {
    let (tw, th) = text_size(title, sz.text)?;
    let (bx, by) = (px.start + 2, py.start + 2);
    let bg = [(bx, by), (bx + tw as i32 + 6, by + th as i32 + 2)];
    root.draw(&Rectangle::new(bg, WHITE.mix(0.85).filled()))?;
    put(root, title, (bx + 3, by + 1), Label::new(sz.text))
}

/// The 4 x 4 panels of the per-patch figures, one per patch as on the
/// plate (p0 bottom left), below a header: axis titles in strips at the
/// sides and the bottom, tick labels only on the outer panels, so that the
/// inner ones are all plot.
struct PanelGrid {
    pad: i32,
    size: (i32, i32),
    x0: i32,
    x1: i32,
    y0: i32,
    y1: i32,
    pw: i32,
    ph: i32,
    left_ticks: i32,
    right_ticks: i32,
    bottom_ticks: i32,
    gap: i32,
}

impl PanelGrid {
    /// The layout under a header of `header_h` pixels, with room for a
    /// secondary axis on the right when `right_axis`.
    fn new(opts: &PlotOptions, header_h: i32, right_axis: bool) -> Result<Self> {
        let sz = Sizes::new(opts);
        let (w, h) = (opts.width_px as i32, opts.height_px as i32);
        let strip = (1.8 * sz.text) as i32;
        let left_ticks = (3.6 * sz.tick) as i32;
        let right_ticks = if right_axis { (3.8 * sz.tick) as i32 } else { 0 };
        let bottom_ticks = (1.9 * sz.tick) as i32;
        let x0 = sz.pad + strip;
        let x1 = w - sz.pad - if right_axis { strip } else { sz.pad };
        let (y0, y1) = (header_h, h - sz.pad - strip);
        let pw = (x1 - x0 - left_ticks - right_ticks) / 4;
        let ph = (y1 - y0 - bottom_ticks) / 4;
        if pw < 40 || ph < 30 {
            bail!("the figure is too small for 16 panels (header and legend take {header_h} pixels)");
        }
        let gap = (0.6 * sz.tick) as i32;
        Ok(PanelGrid {
            pad: sz.pad,
            size: (w, h),
            x0,
            x1,
            y0,
            y1,
            pw,
            ph,
            left_ticks,
            right_ticks,
            bottom_ticks,
            gap,
        })
    }

    /// The patch in grid row `gr` (0 at the top) and column `gc`.
    fn patch(gr: usize, gc: usize) -> usize {
        4 * (3 - gr) + gc
    }

    /// How many ticks fit along a panel's x (time range `x`) and y.
    fn tick_counts(&self, x: (f64, f64), sz: &Sizes) -> Result<(usize, usize)> {
        let sample = tick_text(x.1, &ticks(x, 6));
        Ok((tick_count(self.pw, &sample, sz.tick, false)?, tick_count(self.ph, "0", sz.tick, true)?))
    }

    /// The drawing area of panel (gr, gc), its tick-label strips included.
    fn cell<'a>(&self, root: &Area<'a>, gr: usize, gc: usize) -> Area<'a> {
        let (gr, gc) = (gr as i32, gc as i32);
        let x = self.x0 + if gc == 0 { 0 } else { self.left_ticks + gc * self.pw };
        let w =
            self.pw + if gc == 0 { self.left_ticks } else { 0 } + if gc == 3 { self.right_ticks } else { 0 };
        let y = self.y0 + gr * self.ph;
        let h = self.ph + if gr == 3 { self.bottom_ticks } else { 0 };
        root.clone().shrink((x, y), (w, h))
    }

    /// A chart builder on `cell` with the panel's margins and label areas.
    fn builder<'c, 'b>(
        &self,
        cell: &'c DrawingArea<BitMapBackend<'b>, Shift>,
        gr: usize,
        gc: usize,
    ) -> ChartBuilder<'c, 'b, BitMapBackend<'b>> {
        let half = self.gap / 2;
        let mut b = ChartBuilder::on(cell);
        b.margin_top(half).margin_bottom(half);
        if gc != 0 {
            b.margin_left(half);
        }
        if gc != 3 {
            b.margin_right(half);
        }
        if gc == 0 {
            b.y_label_area_size(self.left_ticks);
        }
        if gc == 3 && self.right_ticks > 0 {
            b.right_y_label_area_size(self.right_ticks);
        }
        if gr == 3 {
            b.x_label_area_size(self.bottom_ticks);
        }
        b
    }

    /// The axis titles: left, right (a long form and a short one used when
    /// the long one does not fit), bottom.
    fn axis_titles(
        &self,
        root: &Area,
        left: &str,
        right: Option<[&str; 2]>,
        bottom: &str,
        sz: &Sizes,
    ) -> Result<()> {
        let (w, h) = self.size;
        let mid_y = (self.y0 + self.y1 - self.bottom_ticks) / 2;
        let side = Label::new(sz.text).at(HPos::Center, VPos::Top);
        put(root, left, (self.pad, mid_y), side.rot(Rot::Up))?;
        if let Some([long, short]) = right {
            let fits = text_size(long, sz.text)?.0 < f64::from(self.y1 - self.y0);
            put(root, if fits { long } else { short }, (w - self.pad, mid_y), side.rot(Rot::Down))?;
        }
        let mid_x = (self.x0 + self.left_ticks + self.x1 - self.right_ticks) / 2;
        put(root, bottom, (mid_x, h - self.pad), Label::new(sz.text).at(HPos::Center, VPos::Bottom))
    }
}

/// A heat map on an equal-aspect chart with a colour bar: `values` row-major
/// `[ny][nx]`, cell `(i, j)` drawn as `cell(i, j)` in chart coordinates.
struct HeatMap<'a> {
    title: String,
    subtitle: String,
    x: (f64, f64),
    y: (f64, f64),
    nx: usize,
    ny: usize,
    values: &'a [f64],
    cell: &'a dyn Fn(usize, usize) -> [(f64, f64); 2],
    x_desc: &'a str,
    y_desc: &'a str,
    y_text: &'a dyn Fn(f64, &[f64]) -> String,
    /// Unit of the values, over the colour bar.
    unit: &'a str,
    /// Colour of a value scaled to 0..1.
    palette: fn(f64) -> RGBColor,
    /// Colour-bar range; default: the values' finite range.
    range: Option<(f64, f64)>,
}

/// Draws `map`, then `overlay` on its chart (which also gets the root area
/// for text, in pixels).
fn draw_heatmap(
    file: &Path,
    opts: &PlotOptions,
    map: &HeatMap,
    overlay: &dyn Fn(&Area, &mut Chart, &Sizes) -> Result<()>,
) -> Result<()> {
    let sz = Sizes::new(opts);
    let root = BitMapBackend::new(file, (opts.width_px, opts.height_px)).into_drawing_area();
    root.fill(&WHITE)?;
    let (w, h) = (opts.width_px as i32, opts.height_px as i32);
    let pad = sz.pad;
    put(&root, &map.title, (pad, pad), Label::new(sz.title))?;
    let y_sub = pad + (1.5 * sz.title) as i32;
    let top = put_wrapped(&root, &map.subtitle, (pad, y_sub), sz.text, f64::from(w - 2 * pad))?
        + (1.4 * sz.text) as i32;

    let (lo, hi) = map.range.unwrap_or_else(|| padded(finite_range(map.values.iter().copied()), 0.0, 0.1));
    let left = (3.2 * sz.tick + 2.0 * sz.text) as i32;
    let bottom = (2.0 * sz.tick + 2.0 * sz.text) as i32;
    let cb_gap = (2.0 * sz.tick) as i32;
    let cb_bar = (0.025 * f64::from(w)).max(14.0) as i32;
    let cb_labels = (4.0 * sz.tick) as i32;
    let avail_w = (w - 2 * pad - left - cb_gap - cb_bar - cb_labels).max(10);
    let avail_h = (h - top - pad - bottom).max(10);
    let aspect = (map.x.1 - map.x.0) / (map.y.1 - map.y.0);
    let (pw, ph) = if f64::from(avail_w) / f64::from(avail_h) > aspect {
        ((f64::from(avail_h) * aspect) as i32, avail_h)
    } else {
        (avail_w, (f64::from(avail_w) / aspect) as i32)
    };
    let x_start = (w - (left + pw + cb_gap + cb_bar + cb_labels)) / 2;

    let area = root.clone().shrink((x_start, top), (left + pw, ph + bottom));
    let mut chart = ChartBuilder::on(&area)
        .y_label_area_size(left)
        .x_label_area_size(bottom)
        .build_cartesian_2d(map.x.0..map.x.1, map.y.0..map.y.1)?;
    let sides = TickSides { bottom: true, left: true, right: None };
    let sample = tick_text(map.x.1, &ticks(map.x, 10));
    let n = (tick_count(pw, &sample, sz.tick, false)?, tick_count(ph, "0", sz.tick, true)?);
    draw_axes(&root, &mut chart, map.x, map.y, n, sides, false, map.y_text, &sz)?;
    // Cells without a value (NaN) show a light grey background.
    if map.values.iter().any(|v| !v.is_finite()) {
        let bg = Rectangle::new([(map.x.0, map.y.0), (map.x.1, map.y.1)], NO_VALUE_COLOR.filled());
        chart.draw_series(std::iter::once(bg))?;
    }
    let cells = (0..map.ny).flat_map(|j| (0..map.nx).map(move |i| (i, j)));
    chart.draw_series(cells.filter(|&(i, j)| map.values[j * map.nx + i].is_finite()).map(|(i, j)| {
        let v = map.values[j * map.nx + i];
        Rectangle::new((map.cell)(i, j), (map.palette)((v - lo) / (hi - lo)).filled())
    }))?;
    overlay(&root, &mut chart, &sz)?;
    let (px, py) = chart.plotting_area().get_pixel_range();
    let desc = Label::new(sz.text).at(HPos::Center, VPos::Bottom);
    put(&root, map.x_desc, ((px.start + px.end) / 2, py.end + bottom), desc)?;
    let desc = Label::new(sz.text).at(HPos::Center, VPos::Top).rot(Rot::Up);
    put(&root, map.y_desc, (x_start, (py.start + py.end) / 2), desc)?;

    // Colour bar, as tall as the plot.
    let cb_area = root.clone().shrink((x_start + left + pw + cb_gap, top), (cb_bar + cb_labels, ph + bottom));
    let mut cb = ChartBuilder::on(&cb_area)
        .right_y_label_area_size(cb_labels)
        .x_label_area_size(bottom)
        .build_cartesian_2d(0.0..1.0, lo..hi)?;
    cb.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .x_labels(0)
        .y_labels(8)
        .label_style((FONT, sz.tick))
        .y_label_formatter(&|_| String::new())
        .draw()?;
    const STEPS: usize = 256;
    cb.draw_series((0..STEPS).map(|k| {
        let (a, b) = (k as f64 / STEPS as f64, (k + 1) as f64 / STEPS as f64);
        Rectangle::new(
            [(0.0, lo + a * (hi - lo)), (1.0, lo + b * (hi - lo))],
            (map.palette)(0.5 * (a + b)).filled(),
        )
    }))?;
    let (bx, by) = cb.plotting_area().get_pixel_range();
    let t = ticks((lo, hi), 8);
    let gap = (0.5 * sz.tick) as i32 + 5;
    for &v in &t {
        let at = (bx.end + gap, to_px(v, (lo, hi), by.end - 1, by.start));
        put(&root, &tick_text(v, &t), at, Label::new(sz.tick).at(HPos::Left, VPos::Center))?;
    }
    let unit = Label::new(sz.text).at(HPos::Left, VPos::Bottom);
    put(&root, map.unit, (bx.start, by.start - (0.6 * sz.text) as i32), unit)?;
    root.present()?;
    Ok(())
}

fn plot_field(rec: &RecordingReader, t: f64, file: &Path, opts: &PlotOptions) -> Result<()> {
    let (Some((nx, ny, _)), Some(times)) = (rec.field_dims(), rec.field_times()) else {
        bail!("the file has no /field");
    };
    let k = nearest_index(times, t).ok_or_else(|| anyhow!("/field/time has no finite time"))?;
    let field = rec.read_field(k..k + 1)?;
    let values: Vec<f64> = field.iter().map(|&v| f64::from(v)).collect();
    let meta = rec.meta();
    let (lx, ly) = (meta.plate_size_m[0] * 1e3, meta.plate_size_m[1] * 1e3);
    let (dx, dy) = (lx / nx as f64, ly / ny as f64);
    // Row j, column i is the cell centred at ((i + 0.5) dx, (j + 0.5) dy):
    // y grows upward from the plate origin.
    let cell = move |i: usize, j: usize| {
        [(i as f64 * dx, j as f64 * dy), ((i + 1) as f64 * dx, (j + 1) as f64 * dy)]
    };
    let (lo, hi) = finite_range(values.iter().copied()).unwrap_or((f64::NAN, f64::NAN));
    let map = HeatMap {
        title: format!("twin field at t = {:.2} s", times[k]),
        subtitle: format!(
            "{}: /field snapshot {} of {} (nearest to {} s), {nx} x {ny} cells, {lo:.2} to {hi:.2} °C; \
             patches outlined, measurement points circled",
            display_name(rec.path()),
            k + 1,
            times.len(),
            time_label(t)
        ),
        x: (0.0, lx),
        y: (0.0, ly),
        nx,
        ny,
        values: &values,
        cell: &cell,
        x_desc: "x (mm)",
        y_desc: "y (mm)",
        y_text: &tick_text,
        unit: "°C",
        palette: inferno,
        range: None,
    };
    // Measurement points in plate coordinates: `plate_corners_px` maps
    // affinely per axis (possibly mirrored).
    let [c0, c1] = meta.camera.plate_corners_px;
    let to_plate =
        |pt: [f64; 2]| ((pt[0] - c0[0]) / (c1[0] - c0[0]) * lx, (pt[1] - c0[1]) / (c1[1] - c0[1]) * ly);
    let overlay = |root: &Area, chart: &mut Chart, sz: &Sizes| -> Result<()> {
        let [sx, sy] = meta.patch_size_m.map(|s| s * 1e3);
        for (p, c) in meta.patch_centres_m.iter().enumerate() {
            let (cx, cy) = (c[0] * 1e3, c[1] * 1e3);
            let r = [(cx - sx / 2.0, cy - sy / 2.0), (cx + sx / 2.0, cy + sy / 2.0)];
            chart.draw_series(std::iter::once(Rectangle::new(r, BLACK.stroke_width(3))))?;
            chart.draw_series(std::iter::once(Rectangle::new(r, WHITE.stroke_width(1))))?;
            let (x, y) = chart.backend_coord(&(cx - sx / 2.0, cy + sy / 2.0));
            put_outlined(root, &format!("p{p}"), (x + 4, y + 3), Label::new(sz.tick))?;
        }
        for pt in &meta.camera.points_px {
            marker(chart, to_plate(*pt), sz)?;
        }
        Ok(())
    };
    draw_heatmap(file, opts, &map, &overlay)
}

fn plot_camera(rec: &RecordingReader, t: f64, file: &Path, opts: &PlotOptions) -> Result<()> {
    let times = rec.frame_times();
    let k = nearest_index(times, t).ok_or_else(|| anyhow!("/camera/time has no finite time"))?;
    let frame = rec.read_frames(k..k + 1)?;
    let values: Vec<f64> = frame.iter().map(|&v| counts_to_celsius(f64::from(v))).collect();
    let cam = &rec.meta().camera;
    let (w, h) = (cam.width as usize, cam.height as usize);
    // The chart's y is -row, so that row 0 is at the top as in an image.
    let cell = |c: usize, r: usize| [(c as f64, -(r as f64)), ((c + 1) as f64, -((r + 1) as f64))];
    let flags = rec.frame_flags()[k];
    let ffc = if flags & FLAG_FFC_IN_PROGRESS != 0 { ", FFC in progress (frozen image)" } else { "" };
    let (lo, hi) = finite_range(values.iter().copied()).unwrap_or((f64::NAN, f64::NAN));
    let map = HeatMap {
        title: format!("camera frame at t = {:.2} s{ffc}", times[k]),
        subtitle: format!(
            "{}: frame {} of {} (nearest to {} s, id {}), {w} x {h} pixels, {lo:.2} to {hi:.2} °C; \
             measurement points and their pixels marked, plate outline dashed",
            display_name(rec.path()),
            k + 1,
            times.len(),
            time_label(t),
            rec.frame_ids()[k]
        ),
        x: (0.0, w as f64),
        y: (-(h as f64), 0.0),
        nx: w,
        ny: h,
        values: &values,
        cell: &cell,
        x_desc: "column (pixels)",
        y_desc: "row (pixels)",
        y_text: &|v, t| tick_text(-v, t),
        unit: "°C",
        palette: inferno,
        range: None,
    };
    let overlay = |root: &Area, chart: &mut Chart, sz: &Sizes| camera_marks(root, chart, cam, sz);
    draw_heatmap(file, opts, &map, &overlay)
}

/// On a camera image (chart y = -row): the plate outline dashed, and each
/// measurement point with its pixel and name.
fn camera_marks(root: &Area, chart: &mut Chart, cam: &CameraMeta, sz: &Sizes) -> Result<()> {
    let [c0, c1] = cam.plate_corners_px;
    let outline = [(c0[0], -c0[1]), (c1[0], -c0[1]), (c1[0], -c1[1]), (c0[0], -c1[1]), (c0[0], -c0[1])];
    chart.draw_series(DashedLineSeries::new(outline, 8, 5, WHITE.mix(0.8).stroke_width(1)))?;
    for (p, (pt, (pc, pr))) in cam.points_px.iter().zip(cam.point_pixels()).enumerate() {
        let (pc, pr) = (pc as f64, pr as f64);
        let px = [(pc, -pr), (pc + 1.0, -(pr + 1.0))];
        chart.draw_series(std::iter::once(Rectangle::new(px, BLACK.stroke_width(3))))?;
        chart.draw_series(std::iter::once(Rectangle::new(px, WHITE.stroke_width(1))))?;
        marker(chart, (pt[0], -pt[1]), sz)?;
        let (x, y) = chart.backend_coord(&(pc + 1.0, -pr));
        put_outlined(
            root,
            &format!("p{p}"),
            (x + 4, y - 2),
            Label::new(sz.tick).at(HPos::Left, VPos::Bottom),
        )?;
    }
    Ok(())
}

/// A measurement point: a white ring with a dark edge.
fn marker(chart: &mut Chart, pos: (f64, f64), sz: &Sizes) -> Result<()> {
    let r = (0.35 * sz.tick).max(3.0) as i32;
    chart.draw_series(std::iter::once(Circle::new(pos, r + 1, BLACK.stroke_width(3))))?;
    chart.draw_series(std::iter::once(Circle::new(pos, r, WHITE.stroke_width(1))))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use plate_io::recording::{CameraMeta, RecordingMeta, RecordingWriter, celsius_to_counts};
    use plate_model::Fault;

    /// A 2 s recording of a 20 x 15 camera at 10 Hz with a warm spot, one
    /// FFC, two labels and, if asked, a 10 x 8 field and `/controller`.
    fn small_recording(path: &Path, frames: usize, field: bool, controller: Option<&[usize]>) -> Result<()> {
        let mut centres = [[0.0; 2]; N_PATCHES];
        for (p, c) in centres.iter_mut().enumerate() {
            *c = [((p % 4) as f64 + 0.5) * 0.05, ((p / 4) as f64 + 0.5) * 0.04];
        }
        let corners = [[2.0, 13.0], [18.0, 1.0]];
        let points = centres.map(|c| [2.0 + c[0] / 0.2 * 16.0, 13.0 - c[1] / 0.16 * 12.0]);
        let meta = RecordingMeta {
            source: "test".into(),
            created: "2026-01-01T00:00:00Z".into(),
            plate_size_m: [0.2, 0.16, 0.003],
            patch_centres_m: centres,
            patch_size_m: [0.03, 0.03],
            camera: CameraMeta {
                width: 20,
                height: 15,
                plate_corners_px: corners,
                points_px: points,
                noise_std_k: None,
            },
            params: Vec::new(),
        };
        let mut w = RecordingWriter::create(path, &meta)?;
        if field {
            w.enable_field(10, 8)?;
        }
        for k in 0..frames {
            let t = k as f64 * 0.1;
            let px: Vec<u16> =
                (0..300).map(|i| celsius_to_counts(25.0 + (i % 20) as f64 * 0.1 + t)).collect();
            let flags = if k == 5 || k == 6 { FLAG_FFC_IN_PROGRESS } else { 0 };
            w.push_frame(t, k as u32, flags, &px)?;
            if k % 5 == 0 {
                let mut u = [0i16; N_PATCHES];
                u[3] = 4000 - 400 * k as i16;
                w.push_command(t, &u)?;
            }
            if field && k % 10 == 0 {
                let f: Vec<f32> = (0..80).map(|i| 25.0 + (i / 10) as f32 * 0.5 + t as f32).collect();
                w.push_field(t, &f)?;
            }
        }
        w.write_labels(&[
            Fault {
                kind: FaultKind::PeltierOpen,
                channel: 3,
                t_start_s: 0.5,
                t_end_s: 1.5,
                magnitude: f64::NAN,
            },
            Fault { kind: FaultKind::CameraFfc, channel: -1, t_start_s: 0.5, t_end_s: 0.7, magnitude: 0.1 },
        ])?;
        if let Some(shape) = controller {
            let m = shape[0];
            let time: Vec<f64> = (0..m).map(|i| i as f64 * 0.5).collect();
            let sp: Vec<f64> =
                (0..shape.iter().product()).map(|i| if i % 16 == 3 { 26.0 } else { f64::NAN }).collect();
            w.write_extra_f64("/controller", "time", &time, &[m])?;
            w.write_extra_f64("/controller", "setpoint_c", &sp, shape)?;
        }
        w.finish()?;
        Ok(())
    }

    /// Width and height from a PNG's IHDR chunk, which must come first.
    fn png_size(path: &Path) -> Result<(u32, u32)> {
        let b = std::fs::read(path)?;
        anyhow::ensure!(
            b.len() > 24 && b[..8] == *b"\x89PNG\r\n\x1a\n" && b[12..16] == *b"IHDR",
            "not a PNG"
        );
        let be = |r: std::ops::Range<usize>| -> Result<u32> { Ok(u32::from_be_bytes(b[r].try_into()?)) };
        Ok((be(16..20)?, be(20..24)?))
    }

    fn options(dir: &Path, times_s: &[f64]) -> PlotOptions {
        PlotOptions { out_dir: dir.join("plots"), times_s: times_s.to_vec(), width_px: 800, height_px: 500 }
    }

    #[test]
    fn writes_points_field_and_camera_figures_at_the_requested_times() -> Result<()> {
        let dir = tempfile::tempdir()?;
        let rec = dir.path().join("twin.h5");
        small_recording(&rec, 20, true, Some(&[4, N_PATCHES]))?;
        let opts = options(dir.path(), &[0.5, 1.0, 1.0004]);
        let files = plot_recording(&rec, &opts)?;
        let names: Vec<String> =
            files.iter().filter_map(|f| f.file_name()).map(|n| n.to_string_lossy().into_owned()).collect();
        assert_eq!(
            names,
            ["points.png", "field_0.5s.png", "field_1s.png", "camera_0.5s.png", "camera_1s.png"]
        );
        for f in &files {
            assert_eq!(f.parent(), Some(opts.out_dir.as_path()));
            assert_eq!(png_size(f)?, (800, 500), "{}", f.display());
        }
        Ok(())
    }

    #[test]
    fn a_recording_without_field_gets_no_field_figures_and_default_times() -> Result<()> {
        let dir = tempfile::tempdir()?;
        let rec = dir.path().join("rig.h5");
        small_recording(&rec, 20, false, None)?;
        let files = plot_recording(&rec, &options(dir.path(), &[]))?;
        let names: Vec<String> =
            files.iter().filter_map(|f| f.file_name()).map(|n| n.to_string_lossy().into_owned()).collect();
        // Frames span 0 ..= 1.9 s: a quarter, half, three quarters, the last.
        assert_eq!(
            names,
            ["points.png", "camera_0.5s.png", "camera_1s.png", "camera_1.4s.png", "camera_1.9s.png"]
        );
        Ok(())
    }

    #[test]
    fn a_controller_group_of_another_shape_is_left_out_not_an_error() -> Result<()> {
        let dir = tempfile::tempdir()?;
        let rec = dir.path().join("other.h5");
        small_recording(&rec, 20, false, Some(&[4, 8]))?;
        let why = read_setpoints(&RecordingReader::open(&rec)?).err().unwrap_or_default();
        assert!(why.contains("shape [4, 8]"), "{why}");
        assert_eq!(plot_recording(&rec, &options(dir.path(), &[1.0]))?.len(), 2);
        Ok(())
    }

    #[test]
    fn a_recording_without_frames_is_an_error_naming_the_file() -> Result<()> {
        let dir = tempfile::tempdir()?;
        let rec = dir.path().join("empty.h5");
        small_recording(&rec, 0, false, None)?;
        let err = plot_recording(&rec, &options(dir.path(), &[])).err().map(|e| format!("{e:#}"));
        let err = err.unwrap_or_default();
        assert!(err.contains(&rec.display().to_string()) && err.contains("no frames"), "{err}");
        assert!(!dir.path().join("plots").exists(), "nothing written");
        Ok(())
    }

    #[test]
    fn figures_smaller_than_the_minimum_are_refused() {
        let opts = PlotOptions { width_px: 200, ..PlotOptions::new("/nonexistent") };
        let err = plot_recording(Path::new("/nonexistent.h5"), &opts).err().map(|e| e.to_string());
        assert!(err.is_some_and(|e| e.contains("200 x 1000")));
    }

    #[test]
    fn decimation_keeps_ends_and_extremes_within_the_budget() {
        let mut pts: Vec<(f64, f64)> = (0..100_000).map(|i| (i as f64, (i as f64 * 0.01).sin())).collect();
        pts[54_321].1 = 10.0; // a one-sample spike must survive
        pts[77_777].1 = -10.0;
        let d = decimate(&pts, 1000);
        assert!(d.len() <= 1002, "{} points", d.len());
        assert_eq!(d.first(), pts.first());
        assert_eq!(d.last(), pts.last());
        assert!(d.contains(&(54_321.0, 10.0)));
        assert!(d.contains(&(77_777.0, -10.0)));
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0), "time order kept");
        let short = &pts[..500];
        assert_eq!(decimate(short, 1000), short.to_vec());
    }

    #[test]
    fn steps_hold_each_value_until_the_next_row() {
        // 0 before the first row; rows at 2 s (100) and 5 s (-50, then 30 at
        // the same time: the later holds).
        let segs = step_segments(&[2.0, 5.0, 5.0], &[100.0, -50.0, 30.0], 0.0, 0.0, 10.0);
        assert_eq!(
            segs,
            vec![vec![
                (0.0, 0.0),
                (2.0, 0.0),
                (2.0, 100.0),
                (5.0, 100.0),
                (5.0, -50.0),
                (5.0, -50.0),
                (5.0, 30.0),
                (10.0, 30.0)
            ]]
        );
        // NaN (an uncontrolled channel) breaks the line; times clamp to the axis.
        let segs = step_segments(&[-1.0, 3.0, 4.0], &[20.0, f64::NAN, 25.0], f64::NAN, 0.0, 6.0);
        assert_eq!(segs, vec![vec![(0.0, 20.0), (3.0, 20.0)], vec![(4.0, 25.0), (6.0, 25.0)]]);
    }

    #[test]
    fn short_intervals_widen_and_overlapping_ones_merge() {
        let m = merge_intervals(
            &[(5.0, 5.1), (0.0, 1.0), (0.5, 2.0), (5.5, f64::INFINITY), (f64::NAN, 1.0)],
            0.3,
        );
        assert_eq!(m, vec![(0.0, 2.0), (5.0, 5.3), (5.5, f64::INFINITY)]);
    }

    #[test]
    fn ffc_intervals_run_to_the_next_frame() {
        let t = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5];
        let f = [0, 2, 2 | 1, 4, 2, 2];
        assert_eq!(flag_intervals(&t, &f, FLAG_FFC_IN_PROGRESS), vec![(0.1, 0.3), (0.4, 0.5)]);
    }

    #[test]
    fn default_times_spread_over_the_frames_and_end_at_the_last() -> Result<()> {
        let t: Vec<f64> = (0..991).map(|k| k as f64 / 9.0).collect(); // 0 ..= 110 s
        let times = heatmap_times(&t, &[])?;
        assert_eq!(times, vec![28.0, 55.0, 83.0, 110.0]);
        assert_eq!(heatmap_times(&t, &[5.0, 5.0004, 7.5])?, vec![5.0, 7.5]);
        assert!(heatmap_times(&t, &[f64::NAN]).is_err());
        Ok(())
    }

    #[test]
    fn time_labels_and_nearest_frames() {
        assert_eq!(time_label(110.0), "110");
        assert_eq!(time_label(27.5), "27.5");
        assert_eq!(time_label(109.93), "109.93");
        assert_eq!(time_label(-0.0001), "0");
        assert_eq!(nearest_index(&[0.0, 1.0, 2.0], 1.4), Some(1));
        assert_eq!(nearest_index(&[0.0, 1.0, 2.0], 99.0), Some(2));
        assert_eq!(nearest_index(&[], 1.0), None);
    }

    #[test]
    fn tick_labels_have_the_decimals_the_ticks_need() {
        let t = [24.7, 24.8, 24.900000000000002, 25.0];
        assert_eq!(t.map(|v| tick_text(v, &t)), ["24.7", "24.8", "24.9", "25.0"]);
        let t = [0.0, 0.25, 0.5];
        assert_eq!(tick_text(0.25, &t), "0.25");
        let t = [-4000.0, -2000.0, 0.0, 2000.0];
        assert_eq!(t.map(|v| tick_text(v, &t)), ["-4000", "-2000", "0", "2000"]);
        assert_eq!(tick_text(-0.0001, &[-0.0001, 1.0]), "-0.0001");
        assert_eq!(tick_text(-0.0, &[-0.0, 1.0]), "0");
    }

    #[test]
    fn colour_map_runs_dark_to_bright() {
        let lum = |c: RGBColor| 0.2126 * f64::from(c.0) + 0.7152 * f64::from(c.1) + 0.0722 * f64::from(c.2);
        let l: Vec<f64> = (0..=20).map(|k| lum(inferno(k as f64 / 20.0))).collect();
        assert!(l.windows(2).all(|w| w[1] > w[0]), "{l:?}");
        assert_eq!(inferno(-1.0), inferno(0.0));
        assert_eq!(inferno(2.0), RGBColor(252, 255, 164));
    }
}
