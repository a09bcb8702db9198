//! Axes, legends, shading, headers and the 4 x 4 panel grid.

use anyhow::{Result, bail};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use super::options::PlotOptions;

use super::colors::*;
use super::series::*;
use super::text::*;

/// How many ticks fit along `length_px` with labels like `sample`.
pub(super) fn tick_count(length_px: i32, sample: &str, size: f64, vertical: bool) -> Result<usize> {
    let (w, h) = text_size(sample, size)?;
    let per = if vertical { 2.2 * h } else { w + 1.5 * size };
    Ok(((f64::from(length_px) / per) as usize).clamp(2, 10))
}

/// Pixel of `v` on an axis mapping `range` linearly onto `a..=b`.
pub(super) fn to_px(v: f64, range: (f64, f64), a: i32, b: i32) -> i32 {
    a + ((v - range.0) / (range.1 - range.0) * f64::from(b - a)).round() as i32
}

/// Which sides of a chart get tick labels.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct TickSides {
    pub(super) bottom: bool,
    pub(super) left: bool,
    /// The secondary axis (counts), on the right.
    pub(super) right: Option<(f64, f64)>,
}

/// Draws the mesh (grid lines, axis lines and ticks, by plotters, without
/// its text) and the tick labels (by [`put`]).
pub(super) fn draw_axes(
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
pub(super) enum Swatch {
    Line(RGBColor),
    Dashed(RGBColor),
    Fill(RGBAColor),
}

/// Draws legend items left to right from `(x, y)` (vertical centre),
/// wrapping before `x_max`; returns the y of the last line.
pub(super) fn draw_legend(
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

/// Shades intervals (display time units) over the height of a panel, each
/// at least 2 pixels wide. When many would cover more than a fifth of the
/// panel (FFCs every few minutes over hours) they shade a strip at the
/// bottom only, so that the data stay readable.
pub(super) fn shade(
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

/// A figure's title, description (wrapped) and legend; returns the height
/// they take.
pub(super) fn draw_header(
    root: &Area,
    title: &str,
    about: &str,
    items: &[(Swatch, String)],
    sz: &Sizes,
) -> Result<i32> {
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
pub(super) fn panel_title(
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
pub(super) struct PanelGrid {
    pub(super) pad: i32,
    pub(super) size: (i32, i32),
    pub(super) x0: i32,
    pub(super) x1: i32,
    pub(super) y0: i32,
    pub(super) y1: i32,
    pub(super) pw: i32,
    pub(super) ph: i32,
    pub(super) left_ticks: i32,
    pub(super) right_ticks: i32,
    pub(super) bottom_ticks: i32,
    pub(super) gap: i32,
}

impl PanelGrid {
    /// The layout under a header of `header_h` pixels, with room for a
    /// secondary axis on the right when `right_axis`.
    pub(super) fn new(opts: &PlotOptions, header_h: i32, right_axis: bool) -> Result<Self> {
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
    pub(super) fn patch(gr: usize, gc: usize) -> usize {
        4 * (3 - gr) + gc
    }

    /// How many ticks fit along a panel's x (time range `x`) and y.
    pub(super) fn tick_counts(&self, x: (f64, f64), sz: &Sizes) -> Result<(usize, usize)> {
        let sample = tick_text(x.1, &ticks(x, 6));
        Ok((tick_count(self.pw, &sample, sz.tick, false)?, tick_count(self.ph, "0", sz.tick, true)?))
    }

    /// The drawing area of panel (gr, gc), its tick-label strips included.
    pub(super) fn cell<'a>(&self, root: &Area<'a>, gr: usize, gc: usize) -> Area<'a> {
        let (gr, gc) = (gr as i32, gc as i32);
        let x = self.x0 + if gc == 0 { 0 } else { self.left_ticks + gc * self.pw };
        let w =
            self.pw + if gc == 0 { self.left_ticks } else { 0 } + if gc == 3 { self.right_ticks } else { 0 };
        let y = self.y0 + gr * self.ph;
        let h = self.ph + if gr == 3 { self.bottom_ticks } else { 0 };
        root.clone().shrink((x, y), (w, h))
    }

    /// A chart builder on `cell` with the panel's margins and label areas.
    pub(super) fn builder<'c, 'b>(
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
    pub(super) fn axis_titles(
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
