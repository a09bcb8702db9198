//! `twin control compare`'s figure: per controller over time, the plate's
//! max - min over all cells, the mean |setpoint - point| of the 16 points
//! and the mean command, on one time axis.

use std::path::{Path, PathBuf};

use anyhow::Result;
use plate_model::N_PATCHES;
use plotters::prelude::*;

use super::axes::*;
use super::options::{PlotOptions, check_options};
use super::series::tick_text;
use super::text::*;
use crate::control::Run;

const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

/// Writes `compare.png` (whole run) and `compare-transient.png` (the first
/// 600 s after the step) in `dir`.
pub fn plot_compare(runs: &[Run], from_s: f64, dir: &Path) -> Result<Vec<PathBuf>> {
    let opts = PlotOptions { height_px: 1300, ..PlotOptions::new(dir) };
    check_options(&opts)?;
    let end = runs.iter().filter_map(|r| r.trace.t_s.last().copied()).fold(0.0, f64::max);
    let whole = dir.join("compare.png");
    figure(runs, &whole, (0.0, end), "whole run", &opts)?;
    let part = dir.join("compare-transient.png");
    figure(runs, &part, (from_s.max(0.0) - 10.0, (from_s + 600.0).min(end)), "600 s after the step", &opts)?;
    Ok(vec![whole, part])
}

type Series = Vec<(f64, f64)>;
/// A panel: its title and how it reads a run.
type Panel<'a> = (&'static str, Box<dyn Fn(&Run) -> Series + 'a>);

fn figure(runs: &[Run], file: &Path, x: (f64, f64), what: &str, opts: &PlotOptions) -> Result<()> {
    let sz = Sizes::new(opts);
    let root = BitMapBackend::new(file, (opts.width_px, opts.height_px)).into_drawing_area();
    root.fill(&WHITE)?;
    let items: Vec<(Swatch, String)> = runs
        .iter()
        .enumerate()
        .map(|(i, r)| (Swatch::Line(COLORS[i % COLORS.len()]), r.name.clone()))
        .collect();
    let about = "Noise-free simulation: max - min of the field over all plate cells; mean over the 16 points of \
                 |setpoint - point|; mean of the 16 commands.";
    let header_h = draw_header(&root, &format!("Controllers compared: {what}"), about, &items, &sz)?;
    let in_x = |t: f64| t >= x.0 && t <= x.1;
    let panels: [Panel; 3] = [
        (
            "max - min over the plate (K)",
            Box::new(move |r: &Run| {
                r.trace
                    .t_s
                    .iter()
                    .zip(&r.trace.maxmin_k)
                    .filter(|(t, _)| in_x(**t))
                    .map(|(t, v)| (*t, *v))
                    .collect()
            }),
        ),
        (
            "mean |setpoint - point| (K)",
            Box::new(move |r: &Run| {
                (0..r.trace.t_s.len())
                    .filter(|&k| in_x(r.trace.t_s[k]))
                    .filter_map(|k| {
                        let e: Vec<f64> = (0..N_PATCHES)
                            .filter_map(|p| {
                                r.trace.setpoints_c[k][p].map(|s| (s - r.trace.points_c[k][p]).abs())
                            })
                            .collect();
                        (!e.is_empty()).then(|| (r.trace.t_s[k], e.iter().sum::<f64>() / e.len() as f64))
                    })
                    .collect()
            }),
        ),
        (
            "mean command (counts)",
            Box::new(move |r: &Run| {
                (0..r.trace.t_s.len())
                    .filter(|&k| in_x(r.trace.t_s[k]))
                    .map(|k| {
                        (
                            r.trace.t_s[k],
                            r.trace.commands[k].iter().map(|&c| f64::from(c)).sum::<f64>() / 16.0,
                        )
                    })
                    .collect()
            }),
        ),
    ];
    let (w, h) = root.dim_in_pixel();
    let (w, h) = (w as i32, h as i32);
    let left = (5.0 * sz.tick) as i32 + 2 * sz.pad;
    let bottom = (3.0 * sz.tick) as i32;
    let ph = (h - header_h - sz.pad - bottom) / 3;
    for (i, (title, f)) in panels.iter().enumerate() {
        let series: Vec<Series> = runs.iter().map(f).collect();
        let (lo, hi) = series
            .iter()
            .flatten()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, u), &(_, v)| (l.min(v), u.max(v)));
        let (lo, hi) = if lo.is_finite() && hi > lo { (lo.min(0.0), hi * 1.05) } else { (0.0, 1.0) };
        let y0 = header_h + i as i32 * ph;
        let cell = root.clone().shrink((left, y0), (w - left - 2 * sz.pad, ph - bottom));
        let mut chart = ChartBuilder::on(&cell).build_cartesian_2d(x.0..x.1, lo..hi)?;
        let n = (8, 5);
        let sides = TickSides { bottom: true, left: true, right: None };
        draw_axes(&root, &mut chart, x, (lo, hi), n, sides, true, &|v, t| tick_text(v, t), &sz)?;
        for (j, s) in series.iter().enumerate() {
            chart
                .draw_series(LineSeries::new(s.iter().copied(), COLORS[j % COLORS.len()].stroke_width(2)))?;
        }
        panel_title(&root, chart.plotting_area().get_pixel_range(), title, &sz)?;
    }
    put(
        &root,
        "time (s)",
        (left + (w - left) / 2, h - sz.pad),
        Label::new(sz.text)
            .at(plotters::style::text_anchor::HPos::Center, plotters::style::text_anchor::VPos::Bottom),
    )?;
    root.present()?;
    Ok(())
}
