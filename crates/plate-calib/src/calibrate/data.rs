//! What calibration reads from a recording: the geometry, the camera
//! mapping, the usable frames with their FFC interval, the pixel series,
//! and the time line of command changes. `/params` and `/labels` are never
//! read.

use std::path::Path;

use plate_io::RecordingReader;
use plate_io::recording::{FLAG_FFC_FINISHED, FLAG_FFC_IN_PROGRESS};
use plate_model::{CameraMapping, Grid, N_PATCHES, PixelFootprints, PlateGeometry};
use plate_solver::Functional;

use super::CalibError;
use super::model::Timeline;

/// Fewest usable frames a window must hold.
pub(crate) const MIN_FRAMES: usize = 20;

/// Frames read from the file at once.
const READ_BLOCK: usize = 2048;

/// The frames of one time window.
#[derive(Debug, Clone)]
pub(crate) struct FrameSet {
    /// The window, s (clipped to the frames).
    pub window: [f64; 2],
    /// Event index of each frame on the time line (non-decreasing).
    pub events: Vec<usize>,
    /// Local FFC interval of each frame, 0..n_int.
    pub interval: Vec<usize>,
    /// Number of local intervals.
    pub n_int: usize,
    /// The recording's FFC interval (0 = before the first FFC) of each local one.
    pub global_interval: Vec<usize>,
    /// Measured temperatures, deg C, frame-major: `y[f * n_out + o]`.
    pub y: Vec<f64>,
}

impl FrameSet {
    /// Number of frames.
    pub(crate) fn n_frames(&self) -> usize {
        self.events.len()
    }
}

/// A recording read for calibration.
#[derive(Debug, Clone)]
pub(crate) struct Data {
    /// Plate size from the root attributes.
    pub plate: PlateGeometry,
    /// Patch centres, m.
    pub patch_centres_m: [[f64; 2]; N_PATCHES],
    /// Patch footprint, m.
    pub patch_size_m: [f64; 2],
    /// The camera mapping of `/camera`.
    pub mapping: CameraMapping,
    /// Each output: the pixels it averages (indices into the pixels read,
    /// the 16 measurement points first, one pixel each).
    pub outputs: Vec<Vec<usize>>,
    /// The fit grid.
    pub grid: Grid,
    /// The camera pixels the outputs average, (column, row).
    pub pixels: Vec<(usize, usize)>,
    /// Output functionals on the fit grid: cell weights and background fraction.
    pub functionals: Vec<(Functional, f64)>,
    /// Events the model is stepped through.
    pub timeline: Timeline,
    /// Ambient temperature at the start, deg C, when `/ambient` exists.
    pub ambient_ref_c: Option<f64>,
    /// The fit window's frames.
    pub fit: FrameSet,
    /// The validation window's frames.
    pub validate: Option<FrameSet>,
    /// Start time of each of the recording's FFC intervals (its first
    /// usable frame), s.
    pub interval_starts_s: Vec<f64>,
    /// Number of frames left out because an FFC was in progress.
    pub ffc_frames_excluded: usize,
}

/// What the loader needs from the options.
pub(crate) struct LoadSpec {
    pub window: Option<[f64; 2]>,
    pub validate: Option<[f64; 2]>,
    pub grid: [usize; 2],
    pub pixels_all: bool,
    pub pixel_bin: usize,
    pub frame_stride: usize,
}

impl Data {
    /// Number of outputs.
    pub(crate) fn n_out(&self) -> usize {
        self.outputs.len()
    }

    /// The same data seen through a model on another grid.
    pub(crate) fn on_grid(&self, nx: usize, ny: usize) -> Data {
        let grid = Grid::new(&self.plate, nx, ny);
        let fp = PixelFootprints::new(&self.mapping, &self.plate, &grid);
        let functionals = functionals_for(&fp, &grid, &self.pixels, &self.outputs);
        Data { grid, functionals, ..self.clone() }
    }
}

impl Data {
    /// Every `stride`-th fit frame (the first and the last always), on a
    /// time line thinned to the events that still matter: command and
    /// ambient changes and the frames kept (the zero-order hold makes the
    /// merged intervals exact). No validation window. A cheap problem whose
    /// optimum is near the full one's: the start of the full fit.
    pub(crate) fn thinned(&self, stride: usize) -> Data {
        let fs = &self.fit;
        let n = fs.n_frames();
        let stride = stride.max(1);
        let mut picked: Vec<usize> = (0..n).step_by(stride).collect();
        if n > 0 && picked.last() != Some(&(n - 1)) {
            picked.push(n - 1);
        }
        let tl = &self.timeline;
        let mut keep = vec![false; tl.len()];
        if let Some(k) = keep.first_mut() {
            *k = true;
        }
        for j in 1..tl.len() {
            let amb = tl.ambient_dev.as_ref().is_some_and(|a| a[j] != a[j - 1]);
            keep[j] = tl.u[j] != tl.u[j - 1] || amb;
        }
        for &f in &picked {
            keep[fs.events[f]] = true;
        }
        // New index of every kept event.
        let mut index = vec![0usize; tl.len()];
        let mut next = 0;
        for j in 0..tl.len() {
            index[j] = next;
            if keep[j] {
                next += 1;
            }
        }
        let pick = |v: &[f64]| -> Vec<f64> { (0..tl.len()).filter(|&j| keep[j]).map(|j| v[j]).collect() };
        let timeline = Timeline {
            t: pick(&tl.t),
            u: (0..tl.len()).filter(|&j| keep[j]).map(|j| tl.u[j]).collect(),
            ambient_dev: tl.ambient_dev.as_ref().map(|a| pick(a)),
        };
        let n_out = self.n_out();
        let mut y = Vec::with_capacity(picked.len() * n_out);
        for &f in &picked {
            y.extend_from_slice(&fs.y[f * n_out..(f + 1) * n_out]);
        }
        // An interval with fewer than `stride` frames may lose all: renumber.
        let mut global_interval: Vec<usize> =
            picked.iter().map(|&f| fs.global_interval[fs.interval[f]]).collect();
        global_interval.sort_unstable();
        global_interval.dedup();
        let interval: Vec<usize> = picked
            .iter()
            .map(|&f| global_interval.partition_point(|&g| g < fs.global_interval[fs.interval[f]]))
            .collect();
        let fit = FrameSet {
            window: fs.window,
            events: picked.iter().map(|&f| index[fs.events[f]]).collect(),
            interval,
            n_int: global_interval.len(),
            global_interval,
            y,
        };
        Data { timeline, fit, validate: None, ..self.clone() }
    }
}

/// Each output's cell weights on `grid` and its background fraction: the
/// mean of its pixels' exact footprints.
fn functionals_for(
    fp: &PixelFootprints,
    grid: &Grid,
    pixels: &[(usize, usize)],
    outputs: &[Vec<usize>],
) -> Vec<(Functional, f64)> {
    outputs
        .iter()
        .map(|members| {
            let w = 1.0 / members.len() as f64;
            let mut cells: std::collections::BTreeMap<usize, f64> = Default::default();
            let mut bg = 0.0;
            for &i in members {
                let (c, r) = pixels[i];
                let (f, b) = fp.pixel_functional(grid, c, r);
                for (cell, v) in f {
                    *cells.entry(cell).or_default() += w * v;
                }
                bg += w * b;
            }
            (cells.into_iter().collect(), bg)
        })
        .collect()
}

fn window_of(
    path: &Path,
    option: &'static str,
    w: Option<[f64; 2]>,
    span: [f64; 2],
) -> Result<Option<[f64; 2]>, CalibError> {
    let Some([a, b]) = w else { return Ok(None) };
    if !(a.is_finite() && b.is_finite() && a < b && a <= span[1] && b >= span[0]) {
        return Err(CalibError::WindowOutsideData {
            path: path.to_owned(),
            option,
            start_s: a,
            end_s: b,
            data_start_s: span[0],
            data_end_s: span[1],
        });
    }
    Ok(Some([a.max(span[0]), b.min(span[1])]))
}

/// The pixels fully on the plate (no background), row by row.
fn plate_pixels(fp: &PixelFootprints, grid: &Grid) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    for row in 0..fp.height {
        for col in 0..fp.width {
            let (_, bg) = fp.pixel_functional(grid, col, row);
            if bg.abs() < 1e-9 {
                out.push((col, row));
            }
        }
    }
    out
}

pub(crate) fn load(path: &Path, spec: &LoadSpec) -> Result<Data, CalibError> {
    let rec = RecordingReader::open(path)?;
    let meta = rec.meta();
    let plate = PlateGeometry {
        length_x_m: meta.plate_size_m[0],
        length_y_m: meta.plate_size_m[1],
        thickness_m: meta.plate_size_m[2],
    };
    let grid = Grid::new(&plate, spec.grid[0], spec.grid[1]);
    let cam = &meta.camera;
    let mapping = CameraMapping {
        width: cam.width,
        height: cam.height,
        plate_corners_px: cam.plate_corners_px,
        points_px: Some(cam.points_px.to_vec()),
    };

    // Usable frames and their FFC interval (a new one starts at a frame
    // flagged "FFC finished" or at the first frame after a run of frames
    // flagged "in progress").
    let times = rec.frame_times();
    let flags = rec.frame_flags();
    let mut usable: Vec<(usize, f64, usize)> = Vec::new(); // (frame, time, global interval)
    let mut interval = 0usize;
    let mut interval_starts_s = vec![f64::NEG_INFINITY];
    let mut in_ffc = false;
    let mut excluded = 0usize;
    let mut seen_usable = false;
    for (k, (&t, &fl)) in times.iter().zip(flags).enumerate() {
        if fl & FLAG_FFC_IN_PROGRESS != 0 {
            in_ffc = true;
            excluded += 1;
            continue;
        }
        if (in_ffc || fl & FLAG_FFC_FINISHED != 0) && seen_usable {
            interval += 1;
            interval_starts_s.push(t);
        }
        in_ffc = false;
        if t.is_finite() {
            seen_usable = true;
            usable.push((k, t, interval));
        }
    }
    if usable.len() < MIN_FRAMES {
        return Err(CalibError::TooFewFrames {
            path: path.to_owned(),
            what: "the recording (frames flagged FFC in progress left out)".into(),
            found: usable.len(),
            needed: MIN_FRAMES,
        });
    }
    usable.sort_by(|a, b| a.1.total_cmp(&b.1));
    let span = [usable[0].1, usable[usable.len() - 1].1];
    if let Some(first) = interval_starts_s.first_mut() {
        *first = span[0];
    }
    let fit_w = window_of(path, "window", spec.window, span)?.unwrap_or(span);
    let val_w = window_of(path, "validate", spec.validate, span)?;
    let stride = spec.frame_stride.max(1);
    let pick = |w: [f64; 2]| -> Vec<(usize, f64, usize)> {
        usable.iter().filter(|f| f.1 >= w[0] && f.1 <= w[1]).step_by(stride).copied().collect()
    };
    let fit_frames = pick(fit_w);
    let val_frames = val_w.map(pick);
    for (option, w, frames) in
        [("window", fit_w, Some(&fit_frames)), ("validate", val_w.unwrap_or(fit_w), val_frames.as_ref())]
    {
        if let Some(f) = frames
            && f.len() < MIN_FRAMES
        {
            return Err(CalibError::TooFewFrames {
                path: path.to_owned(),
                what: format!("option `{option}` [{}, {}] s", w[0], w[1]),
                found: f.len(),
                needed: MIN_FRAMES,
            });
        }
    }
    let t_end = val_w.map_or(fit_w[1], |v| v[1].max(fit_w[1]));

    // Commands.
    let schedule = rec.command_schedule();
    if schedule.is_empty() {
        return Err(CalibError::NoCommands {
            path: path.to_owned(),
            what: "/actuators/command has no rows".into(),
        });
    }
    let driven = schedule
        .times_s()
        .iter()
        .zip(schedule.rows())
        .any(|(&t, row)| t <= t_end && row.iter().any(|&u| u != 0));
    if !driven {
        return Err(CalibError::NoCommands {
            path: path.to_owned(),
            what: format!("every command is 0 up to t = {t_end} s"),
        });
    }

    // Output pixels and their functionals on the fit grid: the 16 points,
    // then (with `pixels_all`) the pixels wholly on the plate in blocks of
    // bin x bin (blocks that are not complete are left out).
    let fp = PixelFootprints::new(&mapping, &plate, &grid);
    let mut pixels: Vec<(usize, usize)> = cam.point_pixels().to_vec();
    let mut outputs: Vec<Vec<usize>> = (0..N_PATCHES).map(|p| vec![p]).collect();
    if spec.pixels_all {
        let on = plate_pixels(&fp, &grid);
        let bin = spec.pixel_bin.max(1);
        let c0 = on.iter().map(|p| p.0).min().unwrap_or(0);
        let r0 = on.iter().map(|p| p.1).min().unwrap_or(0);
        let mut blocks: std::collections::BTreeMap<(usize, usize), Vec<(usize, usize)>> = Default::default();
        for &px in &on {
            blocks.entry(((px.1 - r0) / bin, (px.0 - c0) / bin)).or_default().push(px);
        }
        for (_, members) in blocks {
            if members.len() < bin * bin {
                continue;
            }
            let idx = members
                .iter()
                .map(|px| match pixels.iter().position(|q| q == px) {
                    Some(i) => i,
                    None => {
                        pixels.push(*px);
                        pixels.len() - 1
                    }
                })
                .collect();
            outputs.push(idx);
        }
    }
    let functionals = functionals_for(&fp, &grid, &pixels, &outputs);

    // Ambient.
    let ambient = rec.ambient().and_then(|(t, v)| {
        let s: Vec<(f64, f64)> =
            t.iter().zip(v).filter(|(t, v)| t.is_finite() && v.is_finite()).map(|(&t, &v)| (t, v)).collect();
        (!s.is_empty()).then_some(s)
    });

    // Time line.
    let mut ev: Vec<f64> = vec![0.0];
    ev.extend(schedule.times_s().iter().copied().filter(|&t| t <= t_end));
    ev.extend(fit_frames.iter().map(|f| f.1));
    if let Some(v) = &val_frames {
        ev.extend(v.iter().map(|f| f.1));
    }
    if let Some(a) = &ambient {
        ev.extend(a.iter().map(|s| s.0).filter(|&t| t <= t_end));
    }
    ev.sort_by(f64::total_cmp);
    ev.dedup();
    let u: Vec<[i16; N_PATCHES]> = ev.iter().map(|&t| schedule.at(t)).collect();
    let amb_at = |a: &[(f64, f64)], t: f64| -> f64 {
        match a.partition_point(|s| s.0 <= t) {
            0 => a[0].1,
            i => a[i - 1].1,
        }
    };
    let ambient_ref_c = ambient.as_ref().map(|a| amb_at(a, ev[0]));
    let ambient_dev = ambient.as_ref().map(|a| {
        let t_ref = amb_at(a, ev[0]);
        ev.iter().map(|&t| amb_at(a, t) - t_ref).collect::<Vec<f64>>()
    });
    let timeline = Timeline { t: ev, u, ambient_dev };

    // Pixel series of the frames used, averaged into the outputs.
    let n_out = outputs.len();
    let average = |row: ndarray::ArrayView1<'_, f64>, y: &mut [f64]| {
        for (o, members) in outputs.iter().enumerate() {
            y[o] = members.iter().map(|&i| row[i]).sum::<f64>() / members.len() as f64;
        }
    };
    let read = |frames: &[(usize, f64, usize)], w: [f64; 2]| -> Result<FrameSet, CalibError> {
        let mut y = vec![0.0; frames.len() * n_out];
        let mut i = 0;
        while i < frames.len() {
            let k0 = frames[i].0;
            let k1 = (k0 + READ_BLOCK).min(rec.n_frames());
            let block = rec.read_pixel_series_range(&pixels, k0..k1)?;
            while i < frames.len() && frames[i].0 < k1 && frames[i].0 >= k0 {
                average(block.row(frames[i].0 - k0), &mut y[i * n_out..(i + 1) * n_out]);
                i += 1;
            }
            // A frame out of file order (times not monotonic): read it alone.
            if i < frames.len() && frames[i].0 < k0 {
                let k = frames[i].0;
                let block = rec.read_pixel_series_range(&pixels, k..k + 1)?;
                average(block.row(0), &mut y[i * n_out..(i + 1) * n_out]);
                i += 1;
            }
        }
        let events = frames.iter().map(|f| timeline.t.partition_point(|&t| t < f.1)).collect::<Vec<usize>>();
        let mut global_interval: Vec<usize> = frames.iter().map(|f| f.2).collect();
        global_interval.sort_unstable();
        global_interval.dedup();
        let interval =
            frames.iter().map(|f| global_interval.partition_point(|&g| g < f.2)).collect::<Vec<usize>>();
        Ok(FrameSet { window: w, events, interval, n_int: global_interval.len(), global_interval, y })
    };
    let fit = read(&fit_frames, fit_w)?;
    let validate = match (&val_frames, val_w) {
        (Some(f), Some(w)) => Some(read(f, w)?),
        _ => None,
    };
    Ok(Data {
        plate,
        patch_centres_m: meta.patch_centres_m,
        patch_size_m: meta.patch_size_m,
        mapping,
        outputs,
        grid,
        pixels,
        functionals,
        timeline,
        ambient_ref_c,
        fit,
        validate,
        interval_starts_s,
        ffc_frames_excluded: excluded,
    })
}
