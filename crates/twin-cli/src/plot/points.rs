//! `points.png`: the 16 measurement points over time, with commands,
//! setpoints and shaded FFC and label intervals.

use std::path::Path;

use anyhow::Result;
use plate_io::recording::{FLAG_FFC_IN_PROGRESS, RecordingReader};
use plate_model::{FaultKind, N_PATCHES};
use plotters::prelude::*;

use super::axes::*;
use super::colors::*;
use super::options::PlotOptions;
use super::series::*;
use super::text::*;

/// Half-height of the command axis, counts: a little above the 4000 limit.
pub(super) const COMMAND_AXIS_COUNTS: f64 = 4400.0;

/// The twin's setpoints: row times, s, and `[M, 16]` values, deg C, row-major
/// (NaN: the channel is not controlled).
pub(super) struct Setpoints {
    pub(super) time_s: Vec<f64>,
    pub(super) values_c: Vec<f64>,
}

/// The `/controller` group the twin writes (`time` [M], `setpoint_c`
/// [M, 16], zero-order hold). It is not part of the recording format, so a
/// group of another shape is not an error: the figure says why it was left
/// out.
pub(super) fn read_setpoints(rec: &RecordingReader) -> std::result::Result<Option<Setpoints>, String> {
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

pub(super) fn plot_points(rec: &RecordingReader, file: &Path, opts: &PlotOptions) -> Result<()> {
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
