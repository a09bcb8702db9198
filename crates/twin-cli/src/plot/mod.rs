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

mod axes;
pub mod calibration;
mod colors;
pub mod control;
mod maps;
mod options;
mod points;
mod series;
mod text;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use plate_io::recording::RecordingReader;

use maps::{plot_camera, plot_field};
pub use options::PlotOptions;
use options::{check_options, create_out_dir, figure_context};
use points::plot_points;
use series::{heatmap_times, time_label};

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

#[cfg(test)]
mod tests {
    use super::points::read_setpoints;
    use super::*;
    use plate_io::recording::FLAG_FFC_IN_PROGRESS;
    use plate_io::recording::{CameraMeta, RecordingMeta, RecordingWriter, celsius_to_counts};
    use plate_model::{Fault, FaultKind, N_PATCHES};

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
}
