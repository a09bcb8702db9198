//! The streaming recording writer.

use std::path::{Path, PathBuf};

use hdf5::types::VarLenUnicode;
use hdf5::{Dataset, Extent, Group, H5Type, Hyperslab, Location, SliceOrIndex};
use ndarray::{ArrayViewD, IxDyn};
use plate_model::{Fault, N_PATCHES};

use super::error::RecordingError;
use super::meta::{ParamValue, RecordingMeta, check_label, check_meta};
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
/// No batch holds rows spanning more than this, s (of the rows' own
/// time), for producers that flush rarely.
const MAX_BATCH_SPAN_S: f64 = 8.0;
/// Chunk length of the 1-D time-like datasets.
const CHUNK_ROWS_1D: usize = 1024;
/// Chunk rows of `/actuators/command`.
const CHUNK_ROWS_COMMAND: usize = 256;

/// Group names of the spec, reserved for this writer.
const SPEC_GROUPS: [&str; 6] = ["camera", "actuators", "ambient", "labels", "field", "params"];

/// One growable dataset along its first axis, with the rows not yet written.
struct Column<T> {
    ds: Dataset,
    inner: Vec<usize>,
    row_len: usize,
    buf: Vec<T>,
}

impl<T: H5Type + Copy> Column<T> {
    fn create(
        g: &Group,
        name: &str,
        inner: &[usize],
        chunk_rows: usize,
        deflate: Option<u8>,
    ) -> hdf5::Result<Self> {
        let mut extents: Vec<Extent> = vec![Extent::resizable(0)];
        extents.extend(inner.iter().map(|&d| Extent::fixed(d)));
        let mut chunk = vec![chunk_rows];
        chunk.extend_from_slice(inner);
        let mut builder = g.new_dataset::<T>().chunk(chunk);
        if let Some(level) = deflate {
            builder = builder.deflate(level);
        }
        let ds = builder.shape(extents).create(name)?;
        Ok(Column { ds, inner: inner.to_vec(), row_len: inner.iter().product(), buf: Vec::new() })
    }

    fn push(&mut self, row: &[T]) {
        debug_assert_eq!(row.len(), self.row_len);
        self.buf.extend_from_slice(row);
    }

    /// Grows the dataset to `start + pending rows` and writes the pending
    /// rows there. Idempotent, so a failed batch can be retried.
    fn write_pending(&self, start: usize) -> hdf5::Result<()> {
        let rows = self.buf.len() / self.row_len.max(1);
        if rows == 0 {
            return Ok(());
        }
        let mut shape = vec![start + rows];
        shape.extend_from_slice(&self.inner);
        self.ds.resize(shape.as_slice())?;
        shape[0] = rows;
        let view = ArrayViewD::from_shape(IxDyn(&shape), &self.buf)?;
        let mut sel = vec![SliceOrIndex::from(start..start + rows)];
        sel.extend(self.inner.iter().map(|_| SliceOrIndex::from(..)));
        self.ds.write_slice(&view, Hyperslab::from(sel))
    }
}

struct Inner {
    file: hdf5::File,
    width: usize,
    height: usize,
    frames: FrameTable,
    commands: CommandTable,
    ambient: Option<AmbientTable>,
    field: Option<FieldTable>,
    extras: Vec<ExtraTable>,
    labels_written: bool,
}

struct FrameTable {
    pixels: Column<u16>,
    time: Column<f64>,
    id: Column<u32>,
    flags: Column<u16>,
    rows: Rows,
}

struct CommandTable {
    command: Column<i16>,
    time: Column<f64>,
    rows: Rows,
    last_t: f64,
}

struct AmbientTable {
    time: Column<f64>,
    temp: Column<f64>,
    rows: Rows,
}

/// A producer's own time series (e.g. `/twin`): a `time` column and
/// fixed-width f64 columns, streamed like the spec's tables.
struct ExtraTable {
    time: Column<f64>,
    columns: Vec<Column<f64>>,
    rows: Rows,
}

impl ExtraTable {
    fn write_pending(&mut self) -> hdf5::Result<()> {
        if self.rows.pending == 0 {
            return Ok(());
        }
        let at = self.rows.written;
        // Values first, times last, as for the frames.
        for c in &self.columns {
            c.write_pending(at)?;
        }
        self.time.write_pending(at)?;
        for c in &mut self.columns {
            c.buf.clear();
        }
        self.time.buf.clear();
        self.rows.done();
        Ok(())
    }
}

struct FieldTable {
    data: Column<f32>,
    time: Column<f64>,
    nx: usize,
    ny: usize,
    rows: Rows,
}

/// Row bookkeeping of a table: rows on file, rows pending, batch policy.
struct Rows {
    written: usize,
    pending: usize,
    first_pending_t: f64,
    batch_rows: usize,
}

impl Rows {
    fn new(batch_rows: usize) -> Self {
        Rows { written: 0, pending: 0, first_pending_t: 0.0, batch_rows }
    }

    /// Notes a pushed row at `t_s`; true if the batch should be written now.
    fn pushed(&mut self, t_s: f64) -> bool {
        if self.pending == 0 {
            self.first_pending_t = t_s;
        }
        self.pending += 1;
        self.pending >= self.batch_rows || (t_s - self.first_pending_t).abs() >= MAX_BATCH_SPAN_S
    }

    fn done(&mut self) {
        self.written += self.pending;
        self.pending = 0;
    }
}

impl FrameTable {
    fn write_pending(&mut self) -> hdf5::Result<()> {
        if self.rows.pending == 0 {
            return Ok(());
        }
        let at = self.rows.written;
        // Pixels first, times last: whatever a reader sees, it has pixels
        // for every time stamp.
        self.pixels.write_pending(at)?;
        self.id.write_pending(at)?;
        self.flags.write_pending(at)?;
        self.time.write_pending(at)?;
        self.pixels.buf.clear();
        self.id.buf.clear();
        self.flags.buf.clear();
        self.time.buf.clear();
        self.rows.done();
        Ok(())
    }
}

impl CommandTable {
    fn write_pending(&mut self) -> hdf5::Result<()> {
        if self.rows.pending == 0 {
            return Ok(());
        }
        let at = self.rows.written;
        self.command.write_pending(at)?;
        self.time.write_pending(at)?;
        self.command.buf.clear();
        self.time.buf.clear();
        self.rows.done();
        Ok(())
    }
}

impl AmbientTable {
    fn write_pending(&mut self) -> hdf5::Result<()> {
        if self.rows.pending == 0 {
            return Ok(());
        }
        let at = self.rows.written;
        self.temp.write_pending(at)?;
        self.time.write_pending(at)?;
        self.temp.buf.clear();
        self.time.buf.clear();
        self.rows.done();
        Ok(())
    }
}

impl FieldTable {
    fn write_pending(&mut self) -> hdf5::Result<()> {
        if self.rows.pending == 0 {
            return Ok(());
        }
        let at = self.rows.written;
        self.data.write_pending(at)?;
        self.time.write_pending(at)?;
        self.data.buf.clear();
        self.time.buf.clear();
        self.rows.done();
        Ok(())
    }
}

impl Inner {
    fn write_all_pending(&mut self) -> hdf5::Result<()> {
        hdf5::sync::sync(|| self.write_all_pending_locked())
    }

    /// The library's lock is taken once per batch, creation, flush and
    /// close (`hdf5::sync::sync`; the calls inside re-enter it without
    /// waiting) instead of once per call, each a chance to queue behind
    /// another thread's writer.
    fn write_all_pending_locked(&mut self) -> hdf5::Result<()> {
        self.frames.write_pending()?;
        self.commands.write_pending()?;
        if let Some(a) = &mut self.ambient {
            a.write_pending()?;
        }
        if let Some(f) = &mut self.field {
            f.write_pending()?;
        }
        for e in &mut self.extras {
            e.write_pending()?;
        }
        Ok(())
    }
}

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
}

impl std::fmt::Debug for RecordingWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingWriter")
            .field("path", &self.path)
            .field("open", &self.inner.is_some())
            .finish()
    }
}

fn str_attr(loc: &Location, name: &str, value: &str) -> hdf5::Result<()> {
    let v: VarLenUnicode = value.parse().map_err(|e| hdf5::Error::from(format!("{e}")))?;
    loc.new_attr::<VarLenUnicode>().create(name)?.write_scalar(&v)
}

fn f64_attr(loc: &Location, name: &str, value: &[f64], shape: &[usize]) -> hdf5::Result<()> {
    let view = ArrayViewD::from_shape(IxDyn(shape), value)?;
    loc.new_attr_builder().with_data(&view).create(name)?;
    Ok(())
}

fn flat2<const N: usize>(v: &[[f64; 2]; N]) -> Vec<f64> {
    v.iter().flatten().copied().collect()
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
            RecordingError::Hdf5 { path: path.clone(), context: "creating the file".into(), source }
        })?;
        Ok(RecordingWriter { path, inner: Some(inner) })
    }

    fn create_inner(path: &Path, meta: &RecordingMeta, options: &WriterOptions) -> hdf5::Result<Inner> {
        let file = hdf5::File::create(path)?;
        str_attr(&file, "format", FORMAT_NAME)?;
        file.new_attr::<i64>().create("format_version")?.write_scalar(&FORMAT_VERSION)?;
        str_attr(&file, "source", &meta.source)?;
        str_attr(&file, "created", &meta.created)?;
        f64_attr(&file, "plate_size_m", &meta.plate_size_m, &[3])?;
        f64_attr(&file, "patch_centres_m", &flat2(&meta.patch_centres_m), &[N_PATCHES, 2])?;
        f64_attr(&file, "patch_size_m", &meta.patch_size_m, &[2])?;

        let cam = &meta.camera;
        let (w, h) = (cam.width as usize, cam.height as usize);
        let camera = file.create_group("camera")?;
        camera.new_attr::<i64>().create("width")?.write_scalar(&i64::from(cam.width))?;
        camera.new_attr::<i64>().create("height")?.write_scalar(&i64::from(cam.height))?;
        f64_attr(&camera, "plate_corners_px", &flat2(&cam.plate_corners_px), &[2, 2])?;
        f64_attr(&camera, "points_px", &flat2(&cam.points_px), &[N_PATCHES, 2])?;
        if let Some(s) = cam.noise_std_k {
            camera.new_attr::<f64>().create("noise_std_k")?.write_scalar(&s)?;
        }
        let frames = FrameTable {
            pixels: Column::create(&camera, "frames", &[h, w], 1, options.frame_deflate_level)?,
            time: Column::create(&camera, "time", &[], CHUNK_ROWS_1D, None)?,
            id: Column::create(&camera, "frame_id", &[], CHUNK_ROWS_1D, None)?,
            flags: Column::create(&camera, "flags", &[], CHUNK_ROWS_1D, None)?,
            rows: Rows::new((FRAME_BATCH_BYTES / (2 * w * h).max(1)).clamp(1, FRAME_BATCH_ROWS)),
        };

        let act = file.create_group("actuators")?;
        let commands = CommandTable {
            command: Column::create(&act, "command", &[N_PATCHES], CHUNK_ROWS_COMMAND, None)?,
            time: Column::create(&act, "time", &[], CHUNK_ROWS_1D, None)?,
            rows: Rows::new(SMALL_BATCH_ROWS),
            last_t: f64::NEG_INFINITY,
        };

        if !meta.params.is_empty() {
            let params = file.create_group("params")?;
            for (name, value) in &meta.params {
                match value {
                    ParamValue::F64(x) => params.new_attr::<f64>().create(name.as_str())?.write_scalar(x)?,
                    ParamValue::I64(x) => params.new_attr::<i64>().create(name.as_str())?.write_scalar(x)?,
                    ParamValue::Str(s) => str_attr(&params, name, s)?,
                    ParamValue::F64s(v) => f64_attr(&params, name, v, &[v.len()])?,
                }
            }
        }
        file.flush()?;
        Ok(Inner {
            file,
            width: w,
            height: h,
            frames,
            commands,
            ambient: None,
            field: None,
            extras: Vec::new(),
            labels_written: false,
        })
    }

    fn usage(&self, what: impl Into<String>) -> RecordingError {
        RecordingError::Usage { path: self.path.clone(), what: what.into() }
    }

    fn inner(&mut self) -> Result<&mut Inner, RecordingError> {
        match self.inner.as_mut() {
            Some(i) => Ok(i),
            None => {
                Err(RecordingError::Usage { path: self.path.clone(), what: "the writer is closed".into() })
            }
        }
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
            let res = hdf5::sync::sync(|| t.write_pending());
            res.map_err(self.h5(format!("writing frames from {n} to /camera")))?;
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
            let res = hdf5::sync::sync(|| t.write_pending());
            res.map_err(self.h5(format!("writing commands from row {n} to /actuators")))?;
        }
        Ok(())
    }

    /// Appends one ambient air temperature, deg C, at `time_s` (creates
    /// `/ambient` on first use).
    pub fn push_ambient(&mut self, time_s: f64, temp_c: f64) -> Result<(), RecordingError> {
        if !time_s.is_finite() {
            return Err(self.usage(format!("ambient time {time_s} is not finite")));
        }
        let path = self.path.clone();
        let inner = self.inner()?;
        if inner.ambient.is_none() {
            let make = || -> hdf5::Result<AmbientTable> {
                let g = inner.file.create_group("ambient")?;
                Ok(AmbientTable {
                    time: Column::create(&g, "time", &[], CHUNK_ROWS_1D, None)?,
                    temp: Column::create(&g, "temperature_c", &[], CHUNK_ROWS_1D, None)?,
                    rows: Rows::new(SMALL_BATCH_ROWS),
                })
            };
            let table = make().map_err(|source| RecordingError::Hdf5 {
                path,
                context: "creating /ambient".into(),
                source,
            })?;
            inner.ambient = Some(table);
        }
        let Some(t) = self.inner()?.ambient.as_mut() else { return Err(self.usage("no /ambient")) };
        t.time.push(&[time_s]);
        t.temp.push(&[temp_c]);
        if t.rows.pushed(time_s) {
            let res = hdf5::sync::sync(|| t.write_pending());
            res.map_err(self.h5("writing /ambient"))?;
        }
        Ok(())
    }

    /// Creates `/field` for the twin's state on an `nx` x `ny` grid
    /// (attributes `nx`, `ny`; `temperature_c` `[K, ny, nx]` f32 and `time`).
    pub fn enable_field(&mut self, nx: usize, ny: usize) -> Result<(), RecordingError> {
        if nx == 0 || ny == 0 || nx > u32::MAX as usize || ny > u32::MAX as usize {
            return Err(self.usage(format!("field grid {nx} x {ny}; allowed: 1..=2^32-1 cells per axis")));
        }
        let path = self.path.clone();
        let inner = self.inner()?;
        if inner.field.is_some() {
            return Err(RecordingError::Usage { path, what: "enable_field was already called".into() });
        }
        let make = || -> hdf5::Result<FieldTable> {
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
        };
        let table = make().map_err(|source| RecordingError::Hdf5 {
            path,
            context: "creating /field".into(),
            source,
        })?;
        inner.field = Some(table);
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
            let res = hdf5::sync::sync(|| t.write_pending());
            res.map_err(self.h5("writing /field"))?;
        }
        Ok(())
    }

    /// Writes `/labels` (once; typically at the end of a synthetic run).
    /// Each label is checked as the reader checks it.
    pub fn write_labels(&mut self, labels: &[Fault]) -> Result<(), RecordingError> {
        for (i, f) in labels.iter().enumerate() {
            check_label(i, f).map_err(|v| v.at(&self.path))?;
        }
        let path = self.path.clone();
        let inner = self.inner()?;
        if inner.labels_written {
            return Err(RecordingError::Usage { path, what: "write_labels was already called".into() });
        }
        let write = || -> hdf5::Result<()> {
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
            Ok(())
        };
        write().map_err(|source| RecordingError::Hdf5 { path, context: "writing /labels".into(), source })?;
        inner.labels_written = true;
        Ok(())
    }

    /// Creates a streamed table of a producer's own in `group_path` (not a
    /// group of the spec): a `time` dataset and one `[N, width]` f64
    /// dataset per `(name, width)` column, grown by
    /// [`RecordingWriter::push_extra_row`] and flushed with the rest, so a
    /// crash keeps it up to the last flush. Returns the table's handle.
    pub fn create_extra_table(
        &mut self,
        group_path: &str,
        columns: &[(&str, usize)],
    ) -> Result<usize, RecordingError> {
        let parts = self.extra_group_parts(group_path)?;
        for (name, width) in columns {
            if name.is_empty() || name.contains('/') || *name == "time" || *width == 0 {
                return Err(self.usage(format!(
                    "column {name:?} of width {width}; allowed: a non-empty name without '/', not `time`, width >= 1"
                )));
            }
        }
        let path = self.path.clone();
        let inner = self.inner()?;
        let make = || -> hdf5::Result<ExtraTable> {
            let mut g: Group = inner.file.group("/")?;
            for p in &parts {
                g = if g.link_exists(p) { g.group(p)? } else { g.create_group(p)? };
            }
            let mut cols = Vec::with_capacity(columns.len());
            for (name, width) in columns {
                cols.push(Column::create(&g, name, &[*width], CHUNK_ROWS_COMMAND, None)?);
            }
            Ok(ExtraTable {
                time: Column::create(&g, "time", &[], CHUNK_ROWS_1D, None)?,
                columns: cols,
                rows: Rows::new(CHUNK_ROWS_COMMAND),
            })
        };
        let table = make().map_err(|source| RecordingError::Hdf5 {
            path,
            context: format!("creating {group_path}"),
            source,
        })?;
        inner.extras.push(table);
        Ok(inner.extras.len() - 1)
    }

    /// Appends one row at `time_s` to the table `handle` of
    /// [`RecordingWriter::create_extra_table`]: one slice per column, of
    /// the column's width.
    pub fn push_extra_row(
        &mut self,
        handle: usize,
        time_s: f64,
        values: &[&[f64]],
    ) -> Result<(), RecordingError> {
        let Some(t) = self.inner()?.extras.get(handle) else {
            return Err(self.usage(format!("extra table {handle} does not exist")));
        };
        let widths: Vec<usize> = t.columns.iter().map(|c| c.row_len).collect();
        if values.len() != widths.len() || values.iter().zip(&widths).any(|(v, w)| v.len() != *w) {
            let found: Vec<usize> = values.iter().map(|v| v.len()).collect();
            return Err(
                self.usage(format!("extra row of widths {found:?}; the table's columns are {widths:?}"))
            );
        }
        let t = &mut self.inner()?.extras[handle];
        for (c, v) in t.columns.iter_mut().zip(values) {
            c.push(v);
        }
        t.time.push(&[time_s]);
        if t.rows.pushed(time_s) {
            let res = hdf5::sync::sync(|| t.write_pending());
            res.map_err(self.h5("writing an extra table"))?;
        }
        Ok(())
    }

    fn extra_group_parts(&self, group_path: &str) -> Result<Vec<String>, RecordingError> {
        let parts: Vec<String> =
            group_path.split('/').filter(|p| !p.is_empty()).map(str::to_string).collect();
        match parts.first() {
            None => Err(self.usage("extra data needs a group, not the root")),
            Some(first) if SPEC_GROUPS.contains(&first.as_str()) => Err(self.usage(format!(
                "group {group_path} belongs to the recording format; extra data goes into a group of its own"
            ))),
            _ => Ok(parts),
        }
    }

    /// Writes an f64 dataset `name` of the given shape (C order) into
    /// `group_path` (e.g. `/twin`, created with its parents as needed), for
    /// data of other producers that readers of the spec ignore. The groups
    /// of the spec (`camera`, `actuators`, `ambient`, `labels`, `field`,
    /// `params`) and the root are refused.
    pub fn write_extra_f64(
        &mut self,
        group_path: &str,
        name: &str,
        data: &[f64],
        shape: &[usize],
    ) -> Result<(), RecordingError> {
        let parts: Vec<&str> = group_path.split('/').filter(|p| !p.is_empty()).collect();
        match parts.first() {
            None => return Err(self.usage("write_extra_f64 needs a group, not the root")),
            Some(first) if SPEC_GROUPS.contains(first) => {
                return Err(self.usage(format!(
                    "group {group_path} belongs to the recording format; extra data goes into a group of its own"
                )));
            }
            _ => {}
        }
        if name.is_empty() || name.contains('/') {
            return Err(self.usage(format!("dataset name {name:?}; allowed: a non-empty name without '/'")));
        }
        if shape.iter().product::<usize>() != data.len() {
            return Err(self.usage(format!("{} values do not fill shape {shape:?}", data.len())));
        }
        let path = self.path.clone();
        let inner = self.inner()?;
        let write = || -> hdf5::Result<()> {
            let mut g: Group = inner.file.group("/")?;
            for p in &parts {
                g = if g.link_exists(p) { g.group(p)? } else { g.create_group(p)? };
            }
            let view = ArrayViewD::from_shape(IxDyn(shape), data)?;
            g.new_dataset_builder().with_data(&view).create(name)?;
            Ok(())
        };
        write().map_err(|source| RecordingError::Hdf5 {
            path,
            context: format!("writing {group_path}/{name}"),
            source,
        })
    }

    /// Writes every pending row and flushes the file (H5Fflush). After it
    /// returns, a crash or `kill -9` leaves a readable file with everything
    /// pushed so far and consistent dataset lengths. Call about once a second.
    pub fn flush(&mut self) -> Result<(), RecordingError> {
        let inner = self.inner()?;
        let res = hdf5::sync::sync(|| inner.write_all_pending().and_then(|()| inner.file.flush()));
        res.map_err(self.h5("flushing"))
    }

    /// Writes every pending row, flushes and closes the file.
    pub fn finish(mut self) -> Result<(), RecordingError> {
        let Some(mut inner) = self.inner.take() else { return Ok(()) };
        let res = hdf5::sync::sync(|| {
            let res = inner.write_all_pending().and_then(|()| inner.file.flush());
            let file = inner.file.clone();
            drop(inner);
            res.and_then(|()| file.close())
        });
        res.map_err(self.h5("closing"))
    }
}

impl Drop for RecordingWriter {
    /// Best effort: writes what is pending and flushes; errors are dropped
    /// (use [`RecordingWriter::finish`] to see them).
    fn drop(&mut self) {
        if let Some(mut inner) = self.inner.take() {
            hdf5::sync::sync(|| {
                let _ = inner.write_all_pending();
                let _ = inner.file.flush();
                drop(inner);
            });
        }
    }
}
