//! The HDF5 recorder of a run: streams frames, commands and field
//! snapshots into a recording, flushes about once a second of wall time so
//! that a crash leaves a readable file, drives the progress bar and stops
//! the run on Ctrl-C.

use indicatif::ProgressBar;
use plate_io::recording::{RecordingWriter, WriterOptions, run_meta, write_run_preamble};
use plate_model::N_PATCHES;
use plate_sim::camera::Frame;
use plate_sim::{Recorder, RecorderError, Simulation};
use std::ops::ControlFlow;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How often the file is flushed, wall time.
const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// Streams a run into a recording.
pub struct H5Recorder {
    writer: Option<RecordingWriter>,
    last_flush: Instant,
    bar: Option<ProgressBar>,
    stop: Arc<AtomicBool>,
    field_buf: Vec<f32>,
}

impl H5Recorder {
    /// Creates the recording for `sim` at `path` and writes what is known
    /// before the run: metadata, `/params`, labels, setpoints.
    pub fn create(
        path: &Path,
        sim: &Simulation,
        options: &WriterOptions,
        bar: Option<ProgressBar>,
        stop: Arc<AtomicBool>,
    ) -> anyhow::Result<Self> {
        Self::create_inner(path, sim, options, bar, stop, true)
    }

    /// As [`Self::create`], but leaves `/labels` to [`Self::finish_with_labels`]:
    /// for runs whose faults are not all known at the start (the emulator's,
    /// injected at run time).
    pub fn create_labels_last(
        path: &Path,
        sim: &Simulation,
        options: &WriterOptions,
        stop: Arc<AtomicBool>,
    ) -> anyhow::Result<Self> {
        Self::create_inner(path, sim, options, None, stop, false)
    }

    fn create_inner(
        path: &Path,
        sim: &Simulation,
        options: &WriterOptions,
        bar: Option<ProgressBar>,
        stop: Arc<AtomicBool>,
        labels_now: bool,
    ) -> anyhow::Result<Self> {
        let scenario = sim.scenario();
        let mut writer = RecordingWriter::create_with(path, &run_meta(scenario), options)?;
        let grid = *sim.grid();
        let labels = labels_now.then(|| sim.labels());
        write_run_preamble(&mut writer, scenario, (grid.nx, grid.ny), labels.as_deref())?;
        writer.flush()?;
        Ok(Self { writer: Some(writer), last_flush: Instant::now(), bar, stop, field_buf: Vec::new() })
    }

    /// Flushes and closes the recording.
    pub fn finish(mut self) -> anyhow::Result<()> {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
        if let Some(w) = self.writer.take() {
            w.finish()?;
        }
        Ok(())
    }

    /// Writes `/labels` (for a recorder made by [`Self::create_labels_last`]),
    /// then flushes and closes the recording.
    pub fn finish_with_labels(mut self, labels: &[plate_model::Fault]) -> anyhow::Result<()> {
        // Close the file even if the labels fail, so that the rest is kept.
        let written = self.writer().write_labels(labels);
        let closed = self.finish();
        written?;
        closed
    }

    fn writer(&mut self) -> &mut RecordingWriter {
        self.writer.as_mut().expect("the writer lives until finish()")
    }
}

impl Recorder for H5Recorder {
    fn frame(&mut self, f: &Frame) -> Result<(), RecorderError> {
        Ok(self.writer().push_frame(f.time_s, f.frame_id, f.flags, &f.pixels)?)
    }

    fn command(&mut self, t_s: f64, counts: &[i16; N_PATCHES]) -> Result<(), RecorderError> {
        Ok(self.writer().push_command(t_s, counts)?)
    }

    fn field(&mut self, t_s: f64, field_c: &[f64]) -> Result<(), RecorderError> {
        let mut buf = std::mem::take(&mut self.field_buf);
        buf.clear();
        buf.extend(field_c.iter().map(|&v| v as f32));
        let res = self.writer().push_field(t_s, &buf);
        self.field_buf = buf;
        Ok(res?)
    }

    fn ambient(&mut self, t_s: f64, temp_c: f64) -> Result<(), RecorderError> {
        Ok(self.writer().push_ambient(t_s, temp_c)?)
    }

    fn progress(&mut self, t_s: f64) -> ControlFlow<()> {
        if self.last_flush.elapsed() >= FLUSH_EVERY {
            self.last_flush = Instant::now();
            if let Some(bar) = &self.bar {
                bar.set_position(t_s as u64);
            }
            // A failed flush surfaces at the next push or at finish().
            let _ = self.writer().flush();
        }
        if self.stop.load(Ordering::Relaxed) { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
    }
}
