//! Text on the bitmap: the embedded font, sizes scaled with the figure,
//! and lines drawn glyph by glyph (see [`put`]); the drawing-area types.

use std::sync::OnceLock;

use ab_glyph::{Font, FontRef, PxScale, ScaleFont};
use anyhow::{Result, anyhow};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};
use plotters::style::{FontStyle, register_font};

use super::options::PlotOptions;

/// The one font family, registered from the embedded file for plotters'
/// own label layout (the bitmap backend has no system font lookup); the
/// text itself is drawn by [`put`].
pub(super) const FONT: &str = "sans-serif";
/// DejaVu Sans (license in `assets/DejaVuSans-LICENSE.txt`).
pub(super) static FONT_BYTES: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

pub(super) fn register_embedded_font() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok());
    if ok {
        typeface().map(|_| ())
    } else {
        Err(anyhow!("the embedded font assets/DejaVuSans.ttf is not a valid font"))
    }
}

/// Font sizes and padding scaled with the figure.
#[derive(Debug, Clone, Copy)]
pub(super) struct Sizes {
    pub(super) title: f64,
    pub(super) text: f64,
    pub(super) tick: f64,
    pub(super) pad: i32,
}

impl Sizes {
    pub(super) fn new(opts: &PlotOptions) -> Self {
        let s = (f64::from(opts.width_px) / 1600.0).min(f64::from(opts.height_px) / 1000.0);
        Sizes {
            title: (24.0 * s).clamp(12.0, 60.0),
            text: (17.0 * s).clamp(10.0, 44.0),
            tick: (15.0 * s).clamp(9.0, 40.0),
            pad: (12.0 * s).clamp(4.0, 30.0) as i32,
        }
    }
}

pub(super) type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
pub(super) type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Direction of a text line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Rot {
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
pub(super) struct Label {
    pub(super) size: f64,
    pub(super) color: RGBColor,
    pub(super) h: HPos,
    pub(super) v: VPos,
    pub(super) rot: Rot,
}

impl Label {
    pub(super) fn new(size: f64) -> Self {
        Label { size, color: BLACK, h: HPos::Left, v: VPos::Top, rot: Rot::None }
    }
    pub(super) fn at(self, h: HPos, v: VPos) -> Self {
        Label { h, v, ..self }
    }
    pub(super) fn color(self, color: RGBColor) -> Self {
        Label { color, ..self }
    }
    pub(super) fn rot(self, rot: Rot) -> Self {
        Label { rot, ..self }
    }
}

pub(super) fn typeface() -> Result<&'static FontRef<'static>> {
    static FACE: OnceLock<Option<FontRef<'static>>> = OnceLock::new();
    FACE.get_or_init(|| FontRef::try_from_slice(FONT_BYTES).ok())
        .as_ref()
        .ok_or_else(|| anyhow!("the embedded font assets/DejaVuSans.ttf is not a valid font"))
}

/// Width and height of a line of text, pixels.
pub(super) fn text_size(text: &str, size: f64) -> Result<(f64, f64)> {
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
pub(super) fn put(area: &Area, text: &str, pos: (i32, i32), label: Label) -> Result<()> {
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
pub(super) fn put_outlined(area: &Area, text: &str, pos: (i32, i32), label: Label) -> Result<()> {
    for (dx, dy) in [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (1, 1), (-1, 1), (1, -1)] {
        put(area, text, (pos.0 + dx, pos.1 + dy), label.color(BLACK))?;
    }
    put(area, text, pos, label.color(WHITE))
}

/// Draws `text` from `pos` (top left), breaking lines at spaces before
/// `max_w` pixels; returns the y below the last line.
pub(super) fn put_wrapped(area: &Area, text: &str, pos: (i32, i32), size: f64, max_w: f64) -> Result<i32> {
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
