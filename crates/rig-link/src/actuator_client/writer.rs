//! The writer thread of one open connection: lines queued by the caller,
//! written in full, a write that makes no progress or fails reported to the
//! reader (see the module docs of [`crate::actuator_client`]).

use std::io::{self, Write};
use std::sync::mpsc::{self, SyncSender};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// A write that makes no progress for this long declares the link lost.
pub const WRITE_DEADLINE: Duration = Duration::from_secs(1);
/// Lines waiting for the writer thread; a full queue means the link is not draining.
pub const WRITE_QUEUE: usize = 16;

/// A lock that outlives a panicked holder (the data is plain state).
pub(super) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

#[derive(Default)]
pub(super) struct WriterState {
    /// When the write under way began (None: idle).
    busy_since: Mutex<Option<Instant>>,
    /// Why writing failed, once it did.
    pub(super) failed: Mutex<Option<String>>,
}

/// The caller's end of one connection's writer thread.
pub(super) struct Writer {
    pub(super) tx: SyncSender<Vec<u8>>,
    pub(super) state: Arc<WriterState>,
}

/// Starts the writer thread of a connection: it writes each queued line in
/// full (no flush: see the module docs) and stops at the first error.
pub(super) fn spawn_writer(
    mut w: Box<dyn Write + Send>,
    state: Arc<WriterState>,
) -> io::Result<SyncSender<Vec<u8>>> {
    let (tx, rx) = mpsc::sync_channel::<Vec<u8>>(WRITE_QUEUE);
    std::thread::Builder::new().name("rig-link-writer".into()).spawn(move || {
        while let Ok(bytes) = rx.recv() {
            *lock(&state.busy_since) = Some(Instant::now());
            let r = w.write_all(&bytes);
            *lock(&state.busy_since) = None;
            if let Err(e) = r {
                *lock(&state.failed) = Some(format!("write failed: {e}"));
                break;
            }
        }
    })?;
    Ok(tx)
}

impl WriterState {
    /// Why the connection must be given up, from the writer's side.
    pub(super) fn trouble(&self) -> Option<String> {
        if let Some(why) = lock(&self.failed).clone() {
            return Some(why);
        }
        match *lock(&self.busy_since) {
            Some(t) if t.elapsed() >= WRITE_DEADLINE => Some(format!(
                "a write made no progress for {} s (the link is not draining)",
                WRITE_DEADLINE.as_secs_f64()
            )),
            _ => None,
        }
    }
}
