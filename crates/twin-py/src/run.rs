//! `plate_twin.run`: a scenario run into a recording, as `twin run` does
//! (the same recorder: `plate_sim::file_recorder`), with Ctrl-C stopping
//! it cleanly.

use crate::recording::Recording;
use crate::{errors, interrupt, scenario};
use plate_io::recording::WriterOptions;
use plate_model::Scenario;
use plate_sim::Simulation;
use plate_sim::file_recorder::FileRecorder;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

/// Runs `s` into `out`; the file is closed whatever happens.
fn run_to_file(s: &Scenario, out: &Path, stop: Arc<AtomicBool>) -> PyResult<()> {
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| errors::os_error(Some(e.kind()), format!("creating {}: {e}", dir.display())))?;
    }
    let mut sim = Simulation::new(s, None).map_err(errors::sim)?;
    let mut rec =
        FileRecorder::create(out, &sim, &WriterOptions::default(), stop, true).map_err(errors::recording)?;
    let result = sim.run(&mut rec);
    let closed = rec.finish();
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
