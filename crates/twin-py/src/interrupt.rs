//! Long calls off the interpreter: the work runs on its own thread while
//! the calling thread waits without the GIL (other Python threads run) and
//! looks at Python's signals every 50 ms, so Ctrl-C raises
//! `KeyboardInterrupt` at once.
//!
//! A job that can stop cleanly (a run, a replay, a calibration) gets a
//! stop flag: on Ctrl-C the flag is raised and the job is waited for, so
//! that a recording being written is closed with everything simulated so
//! far and no fit runs on after the call returned. A job without one (an
//! identification, seconds at most) is left to finish on its own and its
//! result dropped.

use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::time::Duration;

/// How often the waiting thread looks at Python's signals.
const POLL: Duration = Duration::from_millis(50);

/// Runs `job` on a worker thread; Ctrl-C raises `stop` (when given), waits
/// for the job to return, and raises `KeyboardInterrupt`.
pub fn run_blocking<T: Send + 'static>(
    py: Python<'_>,
    stop: Option<Arc<AtomicBool>>,
    job: impl FnOnce() -> T + Send + 'static,
) -> PyResult<T> {
    let (tx, rx) = mpsc::channel();
    std::thread::Builder::new()
        .name("plate-twin".into())
        .spawn(move || {
            // The receiver is gone only after an interrupt: nothing to tell.
            let _ = tx.send(job());
        })
        .map_err(|e| PyRuntimeError::new_err(format!("cannot start a worker thread: {e}")))?;
    let mut rx = rx;
    loop {
        // The receiver goes into the GIL-free closure and back (it is Send, not Sync).
        let (got, back) = py.detach(move || (rx.recv_timeout(POLL), rx));
        rx = back;
        match got {
            Ok(v) => return Ok(v),
            Err(RecvTimeoutError::Timeout) => {
                if let Err(interrupt) = py.check_signals() {
                    if let Some(flag) = &stop {
                        flag.store(true, Ordering::Relaxed);
                        // The job returns promptly once it sees the flag.
                        let _ = py.detach(move || rx.recv());
                    }
                    return Err(interrupt);
                }
            }
            Err(RecvTimeoutError::Disconnected) => {
                return Err(PyRuntimeError::new_err(
                    "the twin's worker thread ended without a result (a bug)",
                ));
            }
        }
    }
}
