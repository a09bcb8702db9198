//! The session recorder: what the runner saw, as a recording of
//! `spec/recording.md`, with the twin's prediction and residuals.
//!
//! Frames, commands and the twin's rows all stream into one
//! [`RecordingWriter`], flushed at least once a second of wall time, so a
//! `kill -9` loses at most the last second of any of them. The twin's rows,
//! one per frame pushed, form the table `/twin`: `time` [N] (the frame's),
//! `predicted_c` [N, 16], `residual_k` [N, 16] (NaN for frames the detector
//! skipped) and, in the live modes, `receive_time_s` [N, 1] (the runner's
//! monotonic receive time, s since it started).
//!
//! Active mode adds `/twin/exit_stop`, one row for the STOP the runner sent
//! on its way out ([`ExitStop`]): `time` [1] (when it was first tried),
//! `confirmed` [1, 1] (1: the rig confirmed zeros, which are then the last
//! `/actuators` row; 0: it did not answer), `stops_sent` [1, 1],
//! `last_line_s` [1, 1] (the last line the runner handed the actuator
//! link; NaN if none) and `watchdog_zeroed_by_s` [1, 1] (unconfirmed only,
//! else NaN: `last_line_s` plus the protocol's 2 s watchdog period, when the
//! rig has zeroed the modules by itself at the latest). `/actuators` itself
//! keeps only what the rig reported applied, as the spec defines it: an
//! unconfirmed STOP adds no row there.

use plate_io::recording::{RecordingError, RecordingMeta, RecordingWriter};
use plate_model::N_PATCHES;
use std::path::Path;
use std::time::{Duration, Instant};

/// How often the recording is flushed, wall time.
pub const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// Group of the twin's own datasets.
pub const TWIN_GROUP: &str = "twin";

/// Table of the exit STOP, under [`TWIN_GROUP`].
pub const EXIT_STOP_TABLE: &str = "/twin/exit_stop";

/// The rig's watchdog period of spec/rig-protocol.md (its default), s: a rig
/// that hears no line for this long sets every command to 0.
pub const WATCHDOG_PERIOD_S: f64 = 2.0;

/// What is known of the STOP sent on the way out of an active session.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExitStop {
    /// Session time at which it was first tried, s.
    pub t_s: f64,
    /// The rig confirmed zeros (an `APPLIED` of zeros or the STOP's `OK`).
    pub confirmed: bool,
    /// STOP lines handed to the link.
    pub stops_sent: u32,
    /// Session time of the last line handed to the link (None: none was).
    pub last_line_s: Option<f64>,
}

impl ExitStop {
    /// Unconfirmed: when the rig's watchdog has zeroed the modules at the
    /// latest (the last line it can have heard plus its period), s.
    pub fn watchdog_zeroed_by_s(&self) -> Option<f64> {
        if self.confirmed { None } else { self.last_line_s.map(|t| t + WATCHDOG_PERIOD_S) }
    }
}

/// Streams a session into a recording.
pub struct SessionRecorder {
    writer: RecordingWriter,
    last_flush: Instant,
    pixels_per_frame: usize,
    twin: usize,
    with_receive: bool,
    last_command_s: f64,
}

impl SessionRecorder {
    /// Creates (or truncates) the recording at `path`; `with_receive_times`
    /// adds `/twin/receive_time_s` (the live modes).
    pub fn create(
        path: &Path,
        meta: &RecordingMeta,
        with_receive_times: bool,
    ) -> Result<Self, RecordingError> {
        let mut writer = RecordingWriter::create(path, meta)?;
        let mut columns = vec![("predicted_c", N_PATCHES), ("residual_k", N_PATCHES)];
        if with_receive_times {
            columns.push(("receive_time_s", 1));
        }
        let twin = writer.create_extra_table(TWIN_GROUP, &columns)?;
        writer.flush()?;
        Ok(Self {
            writer,
            last_flush: Instant::now(),
            pixels_per_frame: meta.camera.width as usize * meta.camera.height as usize,
            twin,
            with_receive: with_receive_times,
            last_command_s: f64::NEG_INFINITY,
        })
    }

    /// Pixels a frame must have (width x height of the recording).
    pub fn pixels_per_frame(&self) -> usize {
        self.pixels_per_frame
    }

    /// Appends a command row; a time before the previous row's is moved up
    /// to it (rows must be in time order; the later row holds).
    pub fn push_command(&mut self, t_s: f64, counts: &[i16; N_PATCHES]) -> Result<(), RecordingError> {
        let t = t_s.max(self.last_command_s);
        self.last_command_s = t;
        self.writer.push_command(t, counts)?;
        self.maybe_flush()
    }

    /// Appends an air temperature sample to `/ambient` (times in order, as
    /// the pipeline hands them).
    pub fn push_air(&mut self, t_s: f64, air_c: f64) -> Result<(), RecordingError> {
        self.writer.push_ambient(t_s, air_c)?;
        self.maybe_flush()
    }

    /// Appends a frame and the twin's row for it (a missing receive time is
    /// written as NaN when the table has the column).
    pub fn push_frame(
        &mut self,
        t_s: f64,
        frame_id: u32,
        flags: u16,
        pixels: &[u16],
        predicted_c: &[f64; N_PATCHES],
        residual_k: &[f64; N_PATCHES],
        receive_s: Option<f64>,
    ) -> Result<(), RecordingError> {
        self.writer.push_frame(t_s, frame_id, flags, pixels)?;
        let receive = [receive_s.unwrap_or(f64::NAN)];
        let row: [&[f64]; 3] = [predicted_c, residual_k, &receive];
        let n = if self.with_receive { 3 } else { 2 };
        self.writer.push_extra_row(self.twin, t_s, &row[..n])?;
        self.maybe_flush()
    }

    /// Writes the exit STOP's row in `/twin/exit_stop` and flushes: it is
    /// the session's last word on what the rig holds.
    pub fn push_exit_stop(&mut self, stop: &ExitStop) -> Result<(), RecordingError> {
        let one = |x: f64| [x];
        let columns = [("confirmed", 1), ("stops_sent", 1), ("last_line_s", 1), ("watchdog_zeroed_by_s", 1)];
        let table = self.writer.create_extra_table(EXIT_STOP_TABLE, &columns)?;
        let row = [
            one(if stop.confirmed { 1.0 } else { 0.0 }),
            one(f64::from(stop.stops_sent)),
            one(stop.last_line_s.unwrap_or(f64::NAN)),
            one(stop.watchdog_zeroed_by_s().unwrap_or(f64::NAN)),
        ];
        let refs: Vec<&[f64]> = row.iter().map(|r| r.as_slice()).collect();
        self.writer.push_extra_row(table, stop.t_s, &refs)?;
        self.last_flush = Instant::now();
        self.writer.flush()
    }

    /// Flushes if the last flush is [`FLUSH_EVERY`] ago (call it when idle too).
    pub fn maybe_flush(&mut self) -> Result<(), RecordingError> {
        if self.last_flush.elapsed() >= FLUSH_EVERY {
            self.last_flush = Instant::now();
            self.writer.flush()?;
        }
        Ok(())
    }

    /// Flushes and closes the file.
    pub fn finish(self) -> Result<(), RecordingError> {
        self.writer.finish()
    }
}
