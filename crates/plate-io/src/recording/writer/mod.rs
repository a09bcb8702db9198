//! The streaming recording writer: pushing rows, flushing, the full-disk
//! guard and closing; the file's creation is in `create.rs`, the
//! producer's own groups in `extra.rs`.

use std::path::{Path, PathBuf};

use hdf5::types::VarLenUnicode;
use hdf5::{Group, Location};
use ndarray::{ArrayViewD, IxDyn};
use plate_model::{Fault, N_PATCHES};

mod create;
mod extra;

use super::error::RecordingError;
use super::meta::{ParamValue, RecordingMeta, check_label, check_meta};
use super::space::{self, CLOSE_RESERVE_BYTES};
use super::tables::{
    AmbientTable, Column, CommandTable, ExtraTable, FieldTable, FrameTable, Inner, Rows, Which,
};
use super::{COMMAND_LIMIT_COUNTS, FORMAT_NAME, FORMAT_VERSION, is_rfc3339};

/// Frames kept in memory before they are written as one batch, at most:
/// few, large writes, because every HDF5 call of every thread of the
/// process goes through one global lock (hdf5-metno's), and a sweep's
/// runs on other threads wait for it at each batch.
const FRAME_BATCH_ROWS: usize = 64;
/// ... and at most this many bytes of pixels (large frames: fewer rows).
const FRAME_BATCH_BYTES: usize = 1 << 20;
/// Rows of the smaller tables (commands, ambient) kept before a batch write.
const SMALL_BATCH_ROWS: usize = 64;
/// Field snapshots kept before a batch write.
const FIELD_BATCH_ROWS: usize = 4;
/// Chunk length of the 1-D time-like datasets.
const CHUNK_ROWS_1D: usize = 1024;
/// Chunk rows of `/actuators/command`.
const CHUNK_ROWS_COMMAND: usize = 256;

/// Room counted for new groups and datasets, bytes (their object
/// headers, a B-tree and heaps: a few KiB each).
const CREATE_BYTES: u64 = 64 << 10;

/// Group names of the spec, reserved for this writer.
const SPEC_GROUPS: [&str; 6] = ["camera", "actuators", "ambient", "labels", "field", "params"];

/// Writes a recording as it happens, with memory independent of its length.
///
/// Rows are kept in memory and written in batches (at most 64 frames or
/// 1 MiB of pixels, and never more than 8 s of data per batch).
/// [`RecordingWriter::flush`] writes what is pending and flushes the HDF5
/// file: call it about once a second, and a crash or `kill -9` leaves a
/// readable file holding every row pushed before the last flush, with all
/// datasets of a group the same length. [`RecordingWriter::finish`] closes
/// the file and reports errors; dropping the writer does the same on a
/// best-effort basis, silently.
///
/// A full disk does not cost the rows on it (`space.rs`): before every
/// write the room left (free space, the file-size limit) is checked, and
/// when the write, what the library still holds and a 256 KiB close
/// reserve do not fit, the writer drops the pending frames and field
/// snapshots, closes the file cleanly and returns
/// [`RecordingError::DiskFull`]. After an HDF5 error, or with no room to
/// close, the file is sealed as of its last flush. Either way the writer
/// is stopped: later calls, [`RecordingWriter::finish`] included, return
/// [`RecordingError::Stopped`] with the first error.
///
/// Writers on several threads of one process (a sweep) share the HDF5
/// library, which hdf5-metno guards with one global lock: each batch,
/// flush, creation and close takes that lock once for all its calls, and
/// batches are large, so that threads rarely wait for each other. Frames
/// stay one per chunk, as the recording spec asks, whatever the batch.
///
/// ```no_run
/// # fn demo(meta: &plate_io::RecordingMeta) -> Result<(), plate_io::RecordingError> {
/// let mut w = plate_io::RecordingWriter::create("session.h5", meta)?;
/// let frame = vec![29315u16; 80 * 60];
/// w.push_command(0.0, &[0; 16])?;
/// w.push_frame(0.11, 1, 0, &frame)?;
/// w.flush()?;
/// w.finish()?;
/// # Ok(())
/// # }
/// ```
pub struct RecordingWriter {
    path: PathBuf,
    inner: Option<Inner>,
    /// The message of the error that stopped the writer.
    failed: Option<String>,
}

impl std::fmt::Debug for RecordingWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingWriter")
            .field("path", &self.path)
            .field("open", &self.inner.is_some())
            .field("failed", &self.failed)
            .finish()
    }
}

/// How a [`RecordingWriter`] stores its data.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct WriterOptions {
    /// Deflate level of `/camera/frames` (None: uncompressed, the default).
    /// Level 1 makes noisy 0.05 K frames about 2.2 times smaller and costs
    /// about 140 us per 80 x 60 frame, more than the whole simulation step.
    pub frame_deflate_level: Option<u8>,
}

impl RecordingWriter {
    /// Creates (or truncates) the file and writes the root and `/camera`
    /// attributes, `/params` and the empty, growable datasets of `/camera`
    /// and `/actuators`. Refuses metadata the reader would refuse (points
    /// outside the image, non-finite sizes, a `created` that is not RFC 3339,
    /// ...).
    pub fn create(path: impl AsRef<Path>, meta: &RecordingMeta) -> Result<Self, RecordingError> {
        Self::create_with(path, meta, &WriterOptions::default())
    }

    /// [`RecordingWriter::create`] with options (frame compression).
    pub fn create_with(
        path: impl AsRef<Path>,
        meta: &RecordingMeta,
        options: &WriterOptions,
    ) -> Result<Self, RecordingError> {
        let path = path.as_ref().to_owned();
        check_meta(meta).map_err(|v| v.at(&path))?;
        if !is_rfc3339(&meta.created) {
            return Err(RecordingError::Invalid {
                path,
                object: "root attribute `created`".into(),
                found: format!("{:?}", meta.created),
                allowed: "an RFC 3339 time stamp such as 2026-12-13T08:51:14Z".into(),
            });
        }
        let mut names: Vec<&str> = meta.params.iter().map(|(n, _)| n.as_str()).collect();
        names.sort_unstable();
        if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
            return Err(RecordingError::Usage {
                path,
                what: format!("parameter `{}` is given twice; /params attribute names must be unique", w[0]),
            });
        }
        if let Some(n) = names.iter().find(|n| n.is_empty()) {
            return Err(RecordingError::Usage { path, what: format!("parameter name {n:?} is empty") });
        }
        // The library lock once for the whole layout (see FRAME_BATCH_ROWS).
        let inner = hdf5::sync::sync(|| Self::create_inner(&path, meta, options)).map_err(|source| {
            // A file that could not be laid out holds nothing: none is left.
            let _ = std::fs::remove_file(&path);
            RecordingError::Hdf5 { path: path.clone(), context: "creating the file (removed)".into(), source }
        })?;
        let mut w = RecordingWriter { path, inner: Some(inner), failed: None };
        w.check_room(0, "creating the file")?;
        Ok(w)
    }

    fn usage(&self, what: impl Into<String>) -> RecordingError {
        RecordingError::Usage { path: self.path.clone(), what: what.into() }
    }

    fn inner(&mut self) -> Result<&mut Inner, RecordingError> {
        match (self.inner.as_mut(), &self.failed) {
            (Some(i), _) => Ok(i),
            (None, Some(first)) => {
                Err(RecordingError::Stopped { path: self.path.clone(), first: first.clone() })
            }
            (None, None) => {
                Err(RecordingError::Usage { path: self.path.clone(), what: "the writer is closed".into() })
            }
        }
    }

    /// Checks that `new_bytes` more, what the library has not yet put on
    /// disk and [`CLOSE_RESERVE_BYTES`] fit in the room left (`space.rs`).
    /// If not, stops the writer: drops the pending frames and field
    /// snapshots and closes the file cleanly when that still fits, else
    /// seals it as of its last flush; returns [`RecordingError::DiskFull`].
    fn check_room(&mut self, new_bytes: u64, context: &str) -> Result<(), RecordingError> {
        let path = self.path.clone();
        let inner = self.inner()?;
        let eof = std::fs::metadata(&path).map_or(0, |m| m.len());
        let end = hdf5::sync::sync(|| inner.file.size()).max(eof);
        let Some((room, limit)) = space::room(&path, eof) else { return Ok(()) };
        // Allocated by the library but not yet on disk, and written rows
        // it may still hold: both land on disk at the next flush.
        let owed = (end - eof) + inner.unflushed_bytes() + CLOSE_RESERVE_BYTES;
        if room >= owed + new_bytes {
            return Ok(());
        }
        let Some(mut inner) = self.inner.take() else { return Err(self.usage("the writer is closed")) };
        inner.drop_bulky_pending();
        let kept = if room >= owed + inner.pending_bytes() {
            match close_cleanly(inner) {
                Ok((f, c)) => format!("the file was closed with {f} frames and {c} command rows"),
                Err(e) => format!("closing the file failed too ({e}); it may not open"),
            }
        } else {
            let (f, c) = inner.flushed_rows;
            let sealed = seal_and_drop(inner);
            format!(
                "no room to close it cleanly: {sealed} as of its last flush ({f} frames, {c} command rows)"
            )
        };
        let err = RecordingError::DiskFull {
            path: self.path.clone(),
            context: context.to_string(),
            available_bytes: room,
            limit: limit.to_string(),
            needed_bytes: owed + new_bytes,
            kept,
        };
        self.failed = Some(err.to_string());
        Err(err)
    }

    /// After an HDF5 error: seals the file as of its last flush, stops the
    /// writer and returns the error.
    fn abandon(&mut self, context: String, source: hdf5::Error) -> RecordingError {
        let kept = match self.inner.take() {
            Some(inner) => {
                let (f, c) = inner.flushed_rows;
                let sealed = seal_and_drop(inner);
                format!("; {sealed} as of its last flush ({f} frames, {c} command rows)")
            }
            None => String::new(),
        };
        let err =
            RecordingError::Hdf5 { path: self.path.clone(), context: format!("{context}{kept}"), source };
        self.failed = Some(err.to_string());
        err
    }

    /// Writes the pending rows of one table, after checking the room.
    fn write_batch(&mut self, which: Which, context: String) -> Result<(), RecordingError> {
        let need = self.inner()?.table(which).map_or(0, |t| t.pending_bytes());
        self.check_room(need, &context)?;
        let inner = self.inner()?;
        let res = hdf5::sync::sync(|| inner.table(which).map_or(Ok(()), |t| t.write_pending()));
        res.map_err(|source| self.abandon(context, source))
    }

    /// Runs `make` on the open file after checking room for `bytes` more
    /// (new groups, datasets, attributes); an HDF5 error stops the writer.
    fn create_objects<R>(
        &mut self,
        bytes: u64,
        context: &str,
        make: impl FnOnce(&mut Inner) -> hdf5::Result<R>,
    ) -> Result<R, RecordingError> {
        self.check_room(bytes + CREATE_BYTES, context)?;
        let inner = self.inner()?;
        let res = hdf5::sync::sync(|| make(inner));
        res.map_err(|source| self.abandon(context.to_string(), source))
    }

    fn h5(&self, context: impl Into<String>) -> impl FnOnce(hdf5::Error) -> RecordingError + '_ {
        let context = context.into();
        move |source| RecordingError::Hdf5 { path: self.path.clone(), context, source }
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one camera frame: its time, s, the camera's frame counter,
    /// the `FLAG_*` bits and `width * height` counts in row-major order.
    /// On an error from a batch write the frame is kept and written with
    /// the next batch.
    pub fn push_frame(
        &mut self,
        time_s: f64,
        frame_id: u32,
        flags: u16,
        pixels: &[u16],
    ) -> Result<(), RecordingError> {
        if !time_s.is_finite() {
            return Err(self.usage(format!("frame time {time_s} is not finite")));
        }
        let inner = self.inner()?;
        let (w, h) = (inner.width, inner.height);
        if pixels.len() != w * h {
            return Err(self.usage(format!(
                "frame has {} pixels; allowed: width x height = {w} x {h} = {}",
                pixels.len(),
                w * h
            )));
        }
        let inner = self.inner()?;
        let t = &mut inner.frames;
        t.pixels.push(pixels);
        t.time.push(&[time_s]);
        t.id.push(&[frame_id]);
        t.flags.push(&[flags]);
        if t.rows.pushed(time_s) {
            let n = t.rows.written;
            self.write_batch(Which::Frames, format!("writing frames from {n} to /camera"))?;
        }
        Ok(())
    }

    /// Appends one row of `/actuators`: the commands, PWM counts per Peltier
    /// (-4000..=4000), that took effect at `time_s`. Times must not go
    /// backwards.
    pub fn push_command(&mut self, time_s: f64, command: &[i16; N_PATCHES]) -> Result<(), RecordingError> {
        if !time_s.is_finite() {
            return Err(self.usage(format!("command time {time_s} is not finite")));
        }
        if let Some(ch) = command.iter().position(|c| c.abs() > COMMAND_LIMIT_COUNTS) {
            return Err(self.usage(format!(
                "command {} on channel {ch} at t = {time_s} s is outside -4000..=4000",
                command[ch]
            )));
        }
        let last = self.inner()?.commands.last_t;
        if time_s < last {
            return Err(self.usage(format!(
                "command time {time_s} s is before the previous command's {last} s; rows must be in time order"
            )));
        }
        let t = &mut self.inner()?.commands;
        t.last_t = time_s;
        t.command.push(command);
        t.time.push(&[time_s]);
        if t.rows.pushed(time_s) {
            let n = t.rows.written;
            self.write_batch(Which::Commands, format!("writing commands from row {n} to /actuators"))?;
        }
        Ok(())
    }

    /// Appends one ambient air temperature, deg C, at `time_s` (creates
    /// `/ambient` on first use).
    pub fn push_ambient(&mut self, time_s: f64, temp_c: f64) -> Result<(), RecordingError> {
        if !time_s.is_finite() {
            return Err(self.usage(format!("ambient time {time_s} is not finite")));
        }
        if self.inner()?.ambient.is_none() {
            let table = self.create_objects(0, "creating /ambient", |inner| {
                let g = inner.file.create_group("ambient")?;
                Ok(AmbientTable {
                    time: Column::create(&g, "time", &[], CHUNK_ROWS_1D, None)?,
                    temp: Column::create(&g, "temperature_c", &[], CHUNK_ROWS_1D, None)?,
                    rows: Rows::new(SMALL_BATCH_ROWS),
                })
            })?;
            self.inner()?.ambient = Some(table);
        }
        let Some(t) = self.inner()?.ambient.as_mut() else { return Err(self.usage("no /ambient")) };
        t.time.push(&[time_s]);
        t.temp.push(&[temp_c]);
        if t.rows.pushed(time_s) {
            self.write_batch(Which::Ambient, "writing /ambient".into())?;
        }
        Ok(())
    }

    /// Creates `/field` for the twin's state on an `nx` x `ny` grid
    /// (attributes `nx`, `ny`; `temperature_c` `[K, ny, nx]` f32 and `time`).
    pub fn enable_field(&mut self, nx: usize, ny: usize) -> Result<(), RecordingError> {
        if nx == 0 || ny == 0 || nx > u32::MAX as usize || ny > u32::MAX as usize {
            return Err(self.usage(format!("field grid {nx} x {ny}; allowed: 1..=2^32-1 cells per axis")));
        }
        if self.inner()?.field.is_some() {
            return Err(self.usage("enable_field was already called"));
        }
        let table = self.create_objects(0, "creating /field", |inner| {
            let g = inner.file.create_group("field")?;
            g.new_attr::<i64>().create("nx")?.write_scalar(&(nx as i64))?;
            g.new_attr::<i64>().create("ny")?.write_scalar(&(ny as i64))?;
            Ok(FieldTable {
                data: Column::create(&g, "temperature_c", &[ny, nx], 1, None)?,
                time: Column::create(&g, "time", &[], CHUNK_ROWS_1D, None)?,
                nx,
                ny,
                rows: Rows::new(FIELD_BATCH_ROWS),
            })
        })?;
        self.inner()?.field = Some(table);
        Ok(())
    }

    /// Appends one snapshot of the twin's field, deg C, `ny * nx` values in
    /// row-major order (row j, column i at `j * nx + i`).
    pub fn push_field(&mut self, time_s: f64, temperature_c: &[f32]) -> Result<(), RecordingError> {
        if !time_s.is_finite() {
            return Err(self.usage(format!("field time {time_s} is not finite")));
        }
        let Some(t) = self.inner()?.field.as_mut() else {
            return Err(self.usage("push_field before enable_field"));
        };
        if temperature_c.len() != t.nx * t.ny {
            let (nx, ny) = (t.nx, t.ny);
            return Err(self.usage(format!(
                "field snapshot has {} values; allowed: nx x ny = {nx} x {ny} = {}",
                temperature_c.len(),
                nx * ny
            )));
        }
        t.data.push(temperature_c);
        t.time.push(&[time_s]);
        if t.rows.pushed(time_s) {
            self.write_batch(Which::Field, "writing /field".into())?;
        }
        Ok(())
    }

    /// Writes `/labels` (once; typically at the end of a synthetic run).
    /// Each label is checked as the reader checks it.
    pub fn write_labels(&mut self, labels: &[Fault]) -> Result<(), RecordingError> {
        for (i, f) in labels.iter().enumerate() {
            check_label(i, f).map_err(|v| v.at(&self.path))?;
        }
        if self.inner()?.labels_written {
            return Err(self.usage("write_labels was already called"));
        }
        // A label is 36 bytes of numbers and a short string.
        let bytes = 64 * labels.len() as u64;
        self.create_objects(bytes, "writing /labels", |inner| {
            let g = inner.file.create_group("labels")?;
            let kinds = labels
                .iter()
                .map(|f| f.kind.as_str().parse::<VarLenUnicode>())
                .collect::<Result<Vec<_>, _>>()
                .map_err(|e| hdf5::Error::from(e.to_string()))?;
            g.new_dataset_builder().with_data(&kinds).create("kind")?;
            let channel: Vec<i32> = labels.iter().map(|f| f.channel).collect();
            g.new_dataset_builder().with_data(&channel).create("channel")?;
            let col = |get: fn(&Fault) -> f64| -> Vec<f64> { labels.iter().map(get).collect() };
            g.new_dataset_builder().with_data(&col(|f| f.t_start_s)).create("t_start")?;
            g.new_dataset_builder().with_data(&col(|f| f.t_end_s)).create("t_end")?;
            g.new_dataset_builder().with_data(&col(|f| f.magnitude)).create("magnitude")?;
            inner.labels_written = true;
            Ok(())
        })
    }

    /// Writes every pending row and flushes the file (H5Fflush). After it
    /// returns, a crash or `kill -9` leaves a readable file with everything
    /// pushed so far and consistent dataset lengths. Call about once a second.
    ///
    /// Like every write, it first checks the room left on the disk (see
    /// [`RecordingWriter`]); an error stops the writer.
    pub fn flush(&mut self) -> Result<(), RecordingError> {
        let need = self.inner()?.pending_bytes();
        self.check_room(need, "flushing")?;
        let res = self.inner()?.write_all_and_flush();
        res.map_err(|source| self.abandon("flushing".into(), source))
    }

    /// Writes every pending row, flushes and closes the file. After an
    /// error that stopped the writer it returns
    /// [`RecordingError::Stopped`], which repeats that first error.
    pub fn finish(mut self) -> Result<(), RecordingError> {
        if self.inner.is_none() && self.failed.is_none() {
            return Ok(());
        }
        self.flush()?;
        let Some(inner) = self.inner.take() else { return Ok(()) };
        let res = hdf5::sync::sync(|| {
            let file = inner.file.clone();
            drop(inner);
            file.close()
        });
        res.map_err(self.h5("closing"))
    }
}

/// Writes what is pending, flushes and closes: the rows on file then.
fn close_cleanly(mut inner: Inner) -> hdf5::Result<(usize, usize)> {
    hdf5::sync::sync(|| {
        inner.write_all_and_flush()?;
        let rows = inner.flushed_rows;
        let file = inner.file.clone();
        drop(inner);
        file.close()?;
        Ok(rows)
    })
}

/// Seals the file (`space::seal`) and lets the library close it: nothing
/// it still holds reaches the disk. Says what was done, for messages.
fn seal_and_drop(inner: Inner) -> String {
    hdf5::sync::sync(|| {
        let sealed = match inner.file_id {
            Some(id) => space::seal(id),
            None => Err(std::io::Error::other("its identity was not known")),
        };
        // The close's own flush fails on the read-only descriptor: ignored.
        drop(inner);
        match sealed {
            Ok(n) if n > 0 => "the file was sealed".to_string(),
            Ok(_) => "the file was left (no descriptor found to seal)".to_string(),
            Err(e) => format!("the file was left (sealing failed: {e})"),
        }
    })
}

impl Drop for RecordingWriter {
    /// Best effort: writes what is pending and flushes, as
    /// [`RecordingWriter::flush`] does, room checked; errors are dropped
    /// (use [`RecordingWriter::finish`] to see them).
    fn drop(&mut self) {
        if self.inner.is_some() {
            let _ = self.flush();
        }
        if let Some(inner) = self.inner.take() {
            hdf5::sync::sync(|| drop(inner));
        }
    }
}
