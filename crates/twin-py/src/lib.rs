//! `plate_twin`, the plate twin from Python (built by maturin; see
//! crates/twin-py/README.md): the same crates as the `twin` binary behind a
//! Python API. Wiring only: every piece of physics, file format and
//! analysis is a library crate's; this crate converts arguments, results
//! and errors, and keeps long calls off the interpreter.

mod analysis;
mod errors;
mod interrupt;
mod recording;
mod run;
mod scenario;
mod twin;

use pyo3::prelude::*;

/// Opens a recording (any writer's, spec/recording.md) without reading
/// its frames: see ``Recording``. Raises OSError (FileNotFoundError) for a
/// file that cannot be read, ValueError for one that breaks the spec.
#[pyfunction]
fn open(path: &Bound<'_, PyAny>) -> PyResult<recording::Recording> {
    recording::Recording::open(scenario::path_arg(path, "path")?, None)
}

/// The native module; `plate_twin/__init__.py` re-exports it.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(run::run, m)?)?;
    m.add_function(wrap_pyfunction!(open, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::calibrate, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::identify, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::replay, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::score, m)?)?;
    m.add_class::<twin::Twin>()?;
    m.add_class::<recording::Recording>()?;
    m.add_class::<recording::Frames>()?;
    Ok(())
}
