//! The twin's errors as Python exceptions, with the twin's own messages:
//! files that cannot be read or written raise `OSError` (a missing one
//! `FileNotFoundError`), everything else a caller got wrong `ValueError`.

use plate_calib::CalibError;
use plate_io::{RecordingError, ScenarioError};
use plate_live::LiveError;
use plate_sim::SimError;
use pyo3::PyErr;
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyValueError};

/// `OSError` (or `FileNotFoundError`) with `msg`, from an I/O error's kind.
pub fn os_error(kind: Option<std::io::ErrorKind>, msg: String) -> PyErr {
    match kind {
        Some(std::io::ErrorKind::NotFound) => PyFileNotFoundError::new_err(msg),
        _ => PyOSError::new_err(msg),
    }
}

/// `ValueError` with `msg`.
pub fn value_error(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

/// A recording error: I/O and HDF5 failures are `OSError`, a file that
/// breaks the spec or a bad request is `ValueError`.
pub fn recording(e: RecordingError) -> PyErr {
    let msg = e.to_string();
    match &e {
        RecordingError::Io { source, .. } => os_error(Some(source.kind()), msg),
        RecordingError::Locked { .. }
        | RecordingError::DiskFull { .. }
        | RecordingError::Stopped { .. }
        | RecordingError::Hdf5 { .. } => os_error(None, msg),
        _ => value_error(msg),
    }
}

/// A scenario or parameter file error.
pub fn scenario(e: ScenarioError) -> PyErr {
    let msg = e.to_string();
    match &e {
        ScenarioError::Read { source, .. } => os_error(Some(source.kind()), msg),
        _ => value_error(msg),
    }
}

/// A simulation error: the recorder's (file) failures are `OSError`.
pub fn sim(e: SimError) -> PyErr {
    match e {
        SimError::Recorder { .. } => os_error(None, e.to_string()),
        _ => value_error(e.to_string()),
    }
}

/// A calibration or identification error.
pub fn calib(e: CalibError) -> PyErr {
    match e {
        CalibError::Recording(r) => recording(r),
        e => value_error(e.to_string()),
    }
}

/// A replay error.
pub fn live(e: LiveError) -> PyErr {
    match e {
        LiveError::Recording(r) => recording(r),
        LiveError::Alarms(io) => os_error(Some(io.kind()), format!("writing alarms: {io}")),
        e => value_error(e.to_string()),
    }
}
