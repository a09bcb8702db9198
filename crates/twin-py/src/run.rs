//! `plate_twin.run`: a scenario run into a recording, as `twin run` does
//! (same metadata and preamble: `plate_io::recording::run_meta`,
//! `write_run_preamble`), with Ctrl-C stopping it cleanly.

use crate::recording::Recording;
use crate::{errors, interrupt, scenario};
use plate_io::recording::{RecordingWriter, WriterOptions, run_meta, write_run_preamble};
use plate_model::{N_PATCHES, Scenario};
use plate_sim::camera::Frame;
use plate_sim::{Recorder, RecorderError, Simulation};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How often the file is flushed, wall time (as `twin run`).
const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// Streams a run into a recording; stops when the flag is raised.
struct FileRecorder {
    writer: RecordingWriter,
    last_flush: Instant,
    stop: Arc<AtomicBool>,
}

impl Recorder for FileRecorder {
    fn frame(&mut self, f: &Frame) -> Result<(), RecorderError> {
        Ok(self.writer.push_frame(f.time_s, f.frame_id, f.flags, &f.pixels)?)
    }

    fn command(&mut self, t_s: f64, counts: &[i16; N_PATCHES]) -> Result<(), RecorderError> {
        Ok(self.writer.push_command(t_s, counts)?)
    }

    fn field(&mut self, t_s: f64, field_c: &[f64]) -> Result<(), RecorderError> {
        let buf: Vec<f32> = field_c.iter().map(|&v| v as f32).collect();
        Ok(self.writer.push_field(t_s, &buf)?)
    }

    fn ambient(&mut self, t_s: f64, temp_c: f64) -> Result<(), RecorderError> {
        Ok(self.writer.push_ambient(t_s, temp_c)?)
    }

    fn progress(&mut self, _t_s: f64) -> ControlFlow<()> {
        if self.last_flush.elapsed() >= FLUSH_EVERY {
            self.last_flush = Instant::now();
            // A failed flush surfaces at the next push or at finish().
            let _ = self.writer.flush();
        }
        if self.stop.load(Ordering::Relaxed) { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
    }
}

/// Runs `s` into `out`; the file is closed whatever happens.
fn run_to_file(s: &Scenario, out: &Path, stop: Arc<AtomicBool>) -> PyResult<()> {
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| errors::os_error(Some(e.kind()), format!("creating {}: {e}", dir.display())))?;
    }
    let mut sim = Simulation::new(s, None).map_err(errors::sim)?;
    let mut writer = RecordingWriter::create_with(out, &run_meta(s), &WriterOptions::default())
        .map_err(errors::recording)?;
    let grid = *sim.grid();
    write_run_preamble(&mut writer, s, (grid.nx, grid.ny), Some(&sim.labels())).map_err(errors::recording)?;
    let mut rec = FileRecorder { writer, last_flush: Instant::now(), stop };
    let result = sim.run(&mut rec);
    let closed = rec.writer.finish();
    result.map_err(errors::sim)?;
    closed.map_err(errors::recording)
}

/// Runs a scenario, as ``twin run`` does, and returns its recording.
///
/// ``scenario``: a scenario file (TOML) or a dict in the TOML's shape.
/// ``set``: overrides like ``--set``, e.g. ``{"grid.nx": 60}``.
/// ``grid``: ``(nx, ny)``. ``seed``: replaces ``run.seed``.
/// ``output``: where to write the recording (HDF5); without it the
/// recording lives in a temporary directory deleted with the object.
///
/// Raises ValueError for a bad scenario or override (the message names the
/// file, line and key), OSError when a file cannot be read or written.
/// Ctrl-C stops the run, closes the recording with everything simulated so
/// far, and raises KeyboardInterrupt.
#[pyfunction]
#[pyo3(signature = (scenario, *, set = None, grid = None, seed = None, output = None))]
pub fn run(
    py: Python<'_>,
    scenario: &Bound<'_, PyAny>,
    set: Option<&Bound<'_, PyDict>>,
    grid: Option<(usize, usize)>,
    seed: Option<u64>,
    output: Option<&Bound<'_, PyAny>>,
) -> PyResult<Recording> {
    let overrides = scenario::overrides(set, grid)?;
    let mut s = scenario::load(scenario, &overrides)?;
    if let Some(seed) = seed {
        s.run.seed = seed;
    }
    let (path, tmp): (PathBuf, _) = match output {
        Some(o) => (scenario::path_arg(o, "output")?, None),
        None => {
            let dir = tempfile::Builder::new().prefix("plate-twin-run-").tempdir().map_err(|e| {
                errors::os_error(Some(e.kind()), format!("creating a temporary directory: {e}"))
            })?;
            (dir.path().join(format!("{}.h5", s.name)), Some(dir))
        }
    };
    let stop = Arc::new(AtomicBool::new(false));
    let (job_path, job_stop) = (path.clone(), stop.clone());
    interrupt::run_blocking(py, Some(stop), move || run_to_file(&s, &job_path, job_stop))??;
    Recording::open(path, tmp)
}
