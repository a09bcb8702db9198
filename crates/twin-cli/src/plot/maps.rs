//! Heat maps: `field_<t>s.png` (the twin's field) and `camera_<t>s.png`
//! (a camera frame with the measurement points).

use std::path::Path;

use anyhow::{Result, anyhow, bail};
use plate_io::recording::{CameraMeta, FLAG_FFC_IN_PROGRESS, RecordingReader, counts_to_celsius};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use super::axes::*;
use super::colors::*;
use super::options::PlotOptions;
use super::series::*;
use super::text::*;

/// A heat map on an equal-aspect chart with a colour bar: `values` row-major
/// `[ny][nx]`, cell `(i, j)` drawn as `cell(i, j)` in chart coordinates.
pub(super) struct HeatMap<'a> {
    pub(super) title: String,
    pub(super) subtitle: String,
    pub(super) x: (f64, f64),
    pub(super) y: (f64, f64),
    pub(super) nx: usize,
    pub(super) ny: usize,
    pub(super) values: &'a [f64],
    pub(super) cell: &'a dyn Fn(usize, usize) -> [(f64, f64); 2],
    pub(super) x_desc: &'a str,
    pub(super) y_desc: &'a str,
    pub(super) y_text: &'a dyn Fn(f64, &[f64]) -> String,
    /// Unit of the values, over the colour bar.
    pub(super) unit: &'a str,
    /// Colour of a value scaled to 0..1.
    pub(super) palette: fn(f64) -> RGBColor,
    /// Colour-bar range; default: the values' finite range.
    pub(super) range: Option<(f64, f64)>,
}

/// Draws `map`, then `overlay` on its chart (which also gets the root area
/// for text, in pixels).
pub(super) fn draw_heatmap(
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

pub(super) fn plot_field(rec: &RecordingReader, t: f64, file: &Path, opts: &PlotOptions) -> Result<()> {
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

pub(super) fn plot_camera(rec: &RecordingReader, t: f64, file: &Path, opts: &PlotOptions) -> Result<()> {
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
pub(super) fn camera_marks(root: &Area, chart: &mut Chart, cam: &CameraMeta, sz: &Sizes) -> Result<()> {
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
pub(super) fn marker(chart: &mut Chart, pos: (f64, f64), sz: &Sizes) -> Result<()> {
    let r = (0.35 * sz.tick).max(3.0) as i32;
    chart.draw_series(std::iter::once(Circle::new(pos, r + 1, BLACK.stroke_width(3))))?;
    chart.draw_series(std::iter::once(Circle::new(pos, r, WHITE.stroke_width(1))))?;
    Ok(())
}
