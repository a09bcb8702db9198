//! What to draw and where, checked; the output directory; error context.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use super::text::register_embedded_font;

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

/// Smallest figure that still has room for the panels' labels.
const MIN_SIZE_PX: (u32, u32) = (480, 360);

/// Refuses figures smaller than [`MIN_SIZE_PX`]; makes the font ready.
pub(super) fn check_options(opts: &PlotOptions) -> Result<()> {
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

pub(super) fn create_out_dir(opts: &PlotOptions) -> Result<()> {
    std::fs::create_dir_all(&opts.out_dir)
        .with_context(|| format!("cannot create the output directory `{}`", opts.out_dir.display()))?;
    Ok(())
}

pub(super) fn figure_context(file: &Path, recording: &Path) -> String {
    format!("cannot draw `{}` from `{}`", file.display(), recording.display())
}
