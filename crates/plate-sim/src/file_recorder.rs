//! A run streamed into a recording of spec/recording.md: the one recorder
//! `twin run`, `twin emulate`, `twin identify --from-twin` and the Python
//! package's `run` share. It flushes about once a second of wall time (a
//! crash leaves a readable file) and stops the run when its flag is raised.

use crate::camera::Frame;
use crate::{Recorder, RecorderError, Simulation};
use plate_io::recording::{RecordingError, RecordingWriter, WriterOptions, run_meta, write_run_preamble};
use plate_model::{Fault, N_PATCHES};
use std::ops::ControlFlow;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How often the file is flushed, wall time.
pub const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// Called about once a second with the run's time, s (a progress bar).
pub type OnProgress = Box<dyn FnMut(f64) + Send>;

/// Streams a run into a recording.
pub struct FileRecorder {
    writer: RecordingWriter,
    last_flush: Instant,
    stop: Arc<AtomicBool>,
    on_progress: Option<OnProgress>,
    field_buf: Vec<f32>,
}

impl FileRecorder {
    /// Creates the recording for `sim` at `path` and writes what is known
    /// before the run: metadata, `/params`, setpoints and, if
    /// `labels_now`, `/labels` (otherwise [`Self::finish_with_labels`]
    /// writes them: for runs whose faults are injected while they run, as
    /// the emulator's). The run stops when `stop` is raised.
    pub fn create(
        path: &Path,
        sim: &Simulation,
        options: &WriterOptions,
        stop: Arc<AtomicBool>,
        labels_now: bool,
    ) -> Result<Self, RecordingError> {
        let scenario = sim.scenario();
        let mut writer = RecordingWriter::create_with(path, &run_meta(scenario), options)?;
        let grid = *sim.grid();
        let labels = labels_now.then(|| sim.labels());
        write_run_preamble(&mut writer, scenario, (grid.nx, grid.ny), labels.as_deref())?;
        writer.flush()?;
        Ok(Self { writer, last_flush: Instant::now(), stop, on_progress: None, field_buf: Vec::new() })
    }

    /// Calls `f` with the run's time at every flush.
    pub fn on_progress(mut self, f: OnProgress) -> Self {
        self.on_progress = Some(f);
        self
    }

    /// Flushes and closes the recording.
    pub fn finish(self) -> Result<(), RecordingError> {
        self.writer.finish()
    }

    /// Writes `/labels`, then flushes and closes the recording (closed even
    /// if the labels fail, so that the rest is kept).
    pub fn finish_with_labels(mut self, labels: &[Fault]) -> Result<(), RecordingError> {
        let written = self.writer.write_labels(labels);
        let closed = self.writer.finish();
        written?;
        closed
    }
}

impl Recorder for FileRecorder {
    fn frame(&mut self, f: &Frame) -> Result<(), RecorderError> {
        Ok(self.writer.push_frame(f.time_s, f.frame_id, f.flags, &f.pixels)?)
    }

    fn command(&mut self, t_s: f64, counts: &[i16; N_PATCHES]) -> Result<(), RecorderError> {
        Ok(self.writer.push_command(t_s, counts)?)
    }

    fn field(&mut self, t_s: f64, field_c: &[f64]) -> Result<(), RecorderError> {
        self.field_buf.clear();
        self.field_buf.extend(field_c.iter().map(|&v| v as f32));
        Ok(self.writer.push_field(t_s, &self.field_buf)?)
    }

    fn ambient(&mut self, t_s: f64, temp_c: f64) -> Result<(), RecorderError> {
        Ok(self.writer.push_ambient(t_s, temp_c)?)
    }

    fn progress(&mut self, t_s: f64) -> ControlFlow<()> {
        if self.last_flush.elapsed() >= FLUSH_EVERY {
            self.last_flush = Instant::now();
            if let Some(f) = &mut self.on_progress {
                f(t_s);
            }
            // A failed flush surfaces at the next push or at finish().
            let _ = self.writer.flush();
        }
        if self.stop.load(Ordering::Relaxed) { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
    }
}
