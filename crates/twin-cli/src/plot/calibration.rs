//! `twin calibrate --plot`: figures of a calibration.
//!
//! - `calibration_points.png`: measured and fitted temperatures at the 16
//!   measurement points (one panel per patch as on the plate), the
//!   validation window shaded, FIT % per panel.
//! - `calibration_residuals.png`: measured - fitted at the 16 points, on
//!   one symmetric scale for all panels, RMSE per panel.
//! - `calibration_residual_rms.png` and `calibration_residual_mean.png`:
//!   the RMS and the mean of the residual at every camera pixel wholly on
//!   the plate over the fit window: where the model's error lies (the mean
//!   shows its systematic pattern, e.g. a loss misplaced between the face
//!   and the patches).

use anyhow::{Context, Result, bail};
use plate_io::recording::{CameraMeta, RecordingReader};
use plate_model::N_PATCHES;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

use super::axes::*;
use super::colors::*;
use super::maps::{HeatMap, camera_marks, draw_heatmap};
use super::options::{PlotOptions, check_options, create_out_dir, figure_context};
use super::series::*;
use super::text::*;
use plate_calib::calibrate::{CalibrationReport, FittedSeries, WindowSeries};

const MEASURED_COLOR: RGBColor = TEMPERATURE_COLOR;
const FITTED_COLOR: RGBColor = RGBColor(0, 0, 0);
const RESIDUAL_COLOR: RGBColor = RGBColor(84, 39, 143);
const VALIDATION_COLOR: RGBColor = RGBColor(65, 171, 93);
const VALIDATION_ALPHA: f64 = 0.14;

/// Draws the figures of a calibration (`report`, and `series` from
/// `plate_calib::calibrate::fitted_series` with the fitted parameters) of
/// the recording at `recording` into `opts.out_dir`; returns the PNGs.
pub fn plot_calibration(
    recording: &Path,
    report: &CalibrationReport,
    series: &FittedSeries,
    opts: &PlotOptions,
) -> Result<Vec<PathBuf>> {
    check_options(opts)?;
    let rec = RecordingReader::open(recording)?;
    create_out_dir(opts)?;
    let ctx = Figures { name: display_name(recording), report, series };
    let mut written = Vec::new();
    for (name, panel) in
        [("calibration_points.png", Panels::Temperatures), ("calibration_residuals.png", Panels::Residuals)]
    {
        let file = opts.out_dir.join(name);
        plot_panels(&ctx, panel, &file, opts).with_context(|| figure_context(&file, recording))?;
        written.push(file);
    }
    for (name, stat) in
        [("calibration_residual_rms.png", MapStat::Rms), ("calibration_residual_mean.png", MapStat::Mean)]
    {
        let file = opts.out_dir.join(name);
        plot_map(&ctx, &rec.meta().camera, stat, &file, opts)
            .with_context(|| figure_context(&file, recording))?;
        written.push(file);
    }
    Ok(written)
}

struct Figures<'a> {
    name: String,
    report: &'a CalibrationReport,
    series: &'a FittedSeries,
}

impl Figures<'_> {
    fn windows(&self) -> impl Iterator<Item = &WindowSeries> {
        std::iter::once(&self.series.fit).chain(self.series.validation.as_ref())
    }

    /// What was fitted and how well, for the figures' descriptions.
    fn summary(&self) -> String {
        let r = self.report;
        let k = r.parameters.conductivity_w_per_m_k.value.map_or("-".into(), |v| format!("{v:.1}"));
        let h = r.parameters.loss_w_per_m2_k.value.map_or("-".into(), |v| format!("{v:.2}"));
        let mut s = format!(
            "k {k} W/(m K), h {h} W/(m² K); {} after {} iterations on a {} x {} grid; fit window {:.0}..{:.0} s \
             ({} frames, RMSE {:.3} K)",
            if r.converged { "converged" } else { "NOT converged" },
            r.iterations,
            r.grid[0],
            r.grid[1],
            r.fit.window_s[0],
            r.fit.window_s[1],
            r.fit.frames,
            r.fit.rmse_k
        );
        if let Some(v) = &r.validation {
            s.push_str(&format!(
                ", validation {:.0}..{:.0} s ({} frames, RMSE {:.3} K)",
                v.window_s[0], v.window_s[1], v.frames, v.rmse_k
            ));
        }
        s
    }
}

/// A series in display units and its colour.
type Line = (Vec<(f64, f64)>, RGBColor);

#[derive(Clone, Copy, PartialEq)]
enum Panels {
    Temperatures,
    Residuals,
}

fn plot_panels(ctx: &Figures, kind: Panels, file: &Path, opts: &PlotOptions) -> Result<()> {
    let (t_lo, t_hi) =
        finite_range(ctx.windows().flat_map(|w| w.time_s.iter().copied())).unwrap_or((0.0, 1.0));
    let (t_lo, t_hi) = if t_hi > t_lo { (t_lo, t_hi) } else { (t_lo - 0.5, t_hi + 0.5) };
    let (div, unit) = time_unit(t_hi - t_lo);
    let x = (t_lo / div, t_hi / div);

    // Per patch, in display time units and decimated: (measured, fitted) or (residual,).
    let line = |w: &WindowSeries, p: usize, f: &dyn Fn(&WindowSeries, usize, usize) -> f64| {
        let pts: Vec<(f64, f64)> = (0..w.time_s.len()).map(|k| (w.time_s[k] / div, f(w, k, p))).collect();
        decimate(&pts, MAX_POINTS_PER_LINE)
    };
    let measured = |w: &WindowSeries, k: usize, p: usize| w.measured_c[k][p];
    let fitted = |w: &WindowSeries, k: usize, p: usize| w.predicted_c[k][p];
    let residual = |w: &WindowSeries, k: usize, p: usize| w.measured_c[k][p] - w.predicted_c[k][p];
    let mut lines: Vec<Vec<Line>> = Vec::with_capacity(N_PATCHES);
    for p in 0..N_PATCHES {
        let mut l = Vec::new();
        for w in ctx.windows() {
            match kind {
                Panels::Temperatures => {
                    l.push((line(w, p, &measured), MEASURED_COLOR));
                    l.push((line(w, p, &fitted), FITTED_COLOR));
                }
                Panels::Residuals => l.push((line(w, p, &residual), RESIDUAL_COLOR)),
            }
        }
        lines.push(l);
    }
    let values = lines.iter().flatten().flat_map(|(l, _)| l.iter().map(|p| p.1));
    let y = match kind {
        Panels::Temperatures => padded(finite_range(values), 0.06, 1.0),
        // One symmetric scale: a panel's misfit reads against the others'.
        Panels::Residuals => {
            let m = values.map(f64::abs).filter(|v| v.is_finite()).fold(0.0, f64::max).max(0.01);
            (-1.08 * m, 1.08 * m)
        }
    };

    let sz = Sizes::new(opts);
    let root = BitMapBackend::new(file, (opts.width_px, opts.height_px)).into_drawing_area();
    root.fill(&WHITE)?;
    let r = ctx.report;
    let (title, what) = match kind {
        Panels::Temperatures => {
            ("calibration: measured and fitted at the measurement points", "temperature (°C)")
        }
        Panels::Residuals => {
            ("calibration: residuals (measured - fitted) at the measurement points", "residual (K)")
        }
    };
    let about = format!(
        "{}; FFC frames left out, one camera offset per FFC interval; one panel per patch as on the plate \
         (p0 at the origin corner, bottom left; y up)",
        ctx.summary()
    );
    let mut items = match kind {
        Panels::Temperatures => vec![
            (Swatch::Line(MEASURED_COLOR), "measured (camera pixel of the point)".to_string()),
            (Swatch::Line(FITTED_COLOR), "fitted twin".to_string()),
        ],
        Panels::Residuals => vec![(Swatch::Line(RESIDUAL_COLOR), "measured - fitted (K)".to_string())],
    };
    let validation: Vec<(f64, f64)> =
        ctx.series.validation.iter().map(|v| (v.window_s[0] / div, v.window_s[1] / div)).collect();
    if !validation.is_empty() {
        items.push((Swatch::Fill(VALIDATION_COLOR.mix(VALIDATION_ALPHA)), "validation window".to_string()));
    }
    let header_h = draw_header(&root, &format!("{}: {title}", ctx.name), &about, &items, &sz)?;

    let grid = PanelGrid::new(opts, header_h, false)?;
    let n_ticks = grid.tick_counts(x, &sz)?;
    for gr in 0..4 {
        for gc in 0..4 {
            let p = PanelGrid::patch(gr, gc);
            let cell = grid.cell(&root, gr, gc);
            let mut chart = grid.builder(&cell, gr, gc).build_cartesian_2d(x.0..x.1, y.0..y.1)?;
            let sides = TickSides { bottom: gr == 3, left: gc == 0, right: None };
            draw_axes(&root, &mut chart, x, y, n_ticks, sides, true, &tick_text, &sz)?;
            shade(&mut chart, &validation, x, y, VALIDATION_COLOR.mix(VALIDATION_ALPHA))?;
            if kind == Panels::Residuals {
                chart
                    .draw_series(LineSeries::new([(x.0, 0.0), (x.1, 0.0)], BLACK.mix(0.5).stroke_width(1)))?;
            }
            // The measured line is wider, so that it shows on both sides of the fitted one.
            for (l, color) in &lines[p] {
                let width = if *color == MEASURED_COLOR { 2 } else { 1 };
                chart.draw_series(LineSeries::new(l.iter().copied(), color.stroke_width(width)))?;
            }
            let title = match kind {
                Panels::Temperatures => panel_text(
                    p,
                    "FIT",
                    "%",
                    1,
                    &r.fit.fit_percent,
                    r.validation.as_ref().map(|v| &v.fit_percent[..]),
                ),
                Panels::Residuals => panel_text(
                    p,
                    "RMSE",
                    "K",
                    3,
                    &r.fit.rmse_per_point_k,
                    r.validation.as_ref().map(|v| &v.rmse_per_point_k[..]),
                ),
            };
            panel_title(&root, chart.plotting_area().get_pixel_range(), &title, &sz)?;
        }
    }
    grid.axis_titles(&root, what, None, &format!("time ({unit})"), &sz)?;
    root.present()?;
    Ok(())
}

/// "p3: FIT 97.2 % | 96.8 % val": the fit window's figure and the validation window's.
fn panel_text(p: usize, what: &str, unit: &str, decimals: usize, fit: &[f64], val: Option<&[f64]>) -> String {
    let v = |s: &[f64]| s.get(p).map_or("-".to_string(), |x| format!("{x:.decimals$} {unit}"));
    match val {
        Some(val) => format!("p{p}: {what} {} | {} val", v(fit), v(val)),
        None => format!("p{p}: {what} {}", v(fit)),
    }
}

#[derive(Clone, Copy, PartialEq)]
enum MapStat {
    Rms,
    Mean,
}

fn plot_map(ctx: &Figures, cam: &CameraMeta, stat: MapStat, file: &Path, opts: &PlotOptions) -> Result<()> {
    let m = &ctx.series.residual_map;
    if m.width != cam.width as usize || m.height != cam.height as usize {
        bail!(
            "the residual map is {} x {} pixels, the camera {} x {}",
            m.width,
            m.height,
            cam.width,
            cam.height
        );
    }
    let values = match stat {
        MapStat::Rms => &m.rms_k,
        MapStat::Mean => &m.mean_k,
    };
    let finite = || values.iter().copied().filter(|v| v.is_finite());
    if finite().next().is_none() {
        bail!("no camera pixel lies wholly on the plate: there is no residual to map");
    }
    let max_abs = finite().map(f64::abs).fold(0.0, f64::max).max(1e-3);
    let (palette, range, what): (fn(f64) -> RGBColor, _, _) = match stat {
        MapStat::Rms => (inferno, padded(finite_range(finite()), 0.0, 1e-3), "RMS"),
        // Zero at the middle of the colour bar: red where the plate is warmer than the twin.
        MapStat::Mean => (diverging, (-max_abs, max_abs), "mean"),
    };
    let cell = |c: usize, r: usize| [(c as f64, -(r as f64)), ((c + 1) as f64, -((r + 1) as f64))];
    let (lo, hi) = finite().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    let map = HeatMap {
        title: format!("{}: {what} residual of the calibration over the plate", ctx.name),
        subtitle: format!(
            "measured - fitted at each camera pixel wholly on the plate, {} frames of {:.0}..{:.0} s \
             (one camera offset per FFC interval, shared by the pixels), {lo:.3} to {hi:.3} K; {}",
            m.frames,
            m.window_s[0],
            m.window_s[1],
            ctx.summary()
        ),
        x: (0.0, m.width as f64),
        y: (-(m.height as f64), 0.0),
        nx: m.width,
        ny: m.height,
        values,
        cell: &cell,
        x_desc: "column (pixels)",
        y_desc: "row (pixels)",
        y_text: &|v, t| tick_text(-v, t),
        unit: "K",
        palette,
        range: Some(range),
    };
    let overlay = |root: &Area, chart: &mut Chart, sz: &Sizes| camera_marks(root, chart, cam, sz);
    draw_heatmap(file, opts, &map, &overlay)
}
