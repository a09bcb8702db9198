//! The open file's tables: growable datasets with the rows not yet
//! written, and the byte counts the free-space guard needs (`space.rs`).

use hdf5::{Dataset, Extent, Group, H5Type, Hyperslab, SliceOrIndex};
use ndarray::{ArrayViewD, IxDyn};

/// No batch holds rows spanning more than this, s (of the rows' own
/// time), for producers that flush rarely.
const MAX_BATCH_SPAN_S: f64 = 8.0;
/// The HDF5 library's raw-data chunk cache of one dataset (its default,
/// 1 MiB): rows written since the last flush that may still be in memory
/// and need disk space when the file is flushed or closed.
const CHUNK_CACHE_BYTES: u64 = 1 << 20;
/// Chunk-index (B-tree) bytes counted per new chunk: a v1 B-tree entry of
/// a 3-D chunk is 52 bytes, its node is allocated half full.
const INDEX_BYTES_PER_CHUNK: u64 = 128;

/// One growable dataset along its first axis, with the rows not yet written.
pub(super) struct Column<T> {
    ds: Dataset,
    inner: Vec<usize>,
    pub(super) row_len: usize,
    pub(super) buf: Vec<T>,
    /// Bytes of one chunk.
    chunk_bytes: u64,
    /// Bytes handed to the library since the last flush.
    unflushed_bytes: u64,
}

impl<T: H5Type + Copy> Column<T> {
    pub(super) fn create(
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
        let row_len: usize = inner.iter().product();
        let chunk_bytes = (chunk_rows * row_len * std::mem::size_of::<T>()) as u64;
        Ok(Column { ds, inner: inner.to_vec(), row_len, buf: Vec::new(), chunk_bytes, unflushed_bytes: 0 })
    }

    pub(super) fn push(&mut self, row: &[T]) {
        debug_assert_eq!(row.len(), self.row_len);
        self.buf.extend_from_slice(row);
    }
}

/// What the tables and the guard need of a column, whatever its type.
pub(super) trait Col {
    /// Grows the dataset to `start + pending rows` and writes the pending
    /// rows there.
    fn write_pending(&mut self, start: usize) -> hdf5::Result<()>;
    /// Upper bound of the file growth writing the pending rows causes.
    fn pending_bytes(&self) -> u64;
    /// Written rows the library may still have to put on disk.
    fn unflushed_bytes(&self) -> u64;
    /// Forgets the pending rows.
    fn clear(&mut self);
    /// Notes a successful flush.
    fn flushed(&mut self);
}

impl<T: H5Type + Copy> Col for Column<T> {
    fn write_pending(&mut self, start: usize) -> hdf5::Result<()> {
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
        self.ds.write_slice(&view, Hyperslab::from(sel))?;
        self.unflushed_bytes += (self.buf.len() * std::mem::size_of::<T>()) as u64;
        Ok(())
    }

    fn pending_bytes(&self) -> u64 {
        if self.buf.is_empty() {
            return 0;
        }
        let data = (self.buf.len() * std::mem::size_of::<T>()) as u64;
        // New chunks: as many as the data fills, plus one partly filled.
        let chunks = data / self.chunk_bytes.max(1) + 1;
        data + self.chunk_bytes + chunks * INDEX_BYTES_PER_CHUNK
    }

    fn unflushed_bytes(&self) -> u64 {
        self.unflushed_bytes.min(CHUNK_CACHE_BYTES + self.chunk_bytes)
    }

    fn clear(&mut self) {
        self.buf.clear();
    }

    fn flushed(&mut self) {
        self.unflushed_bytes = 0;
    }
}

/// Row bookkeeping of a table: rows on file, rows pending, batch policy.
pub(super) struct Rows {
    pub(super) written: usize,
    pub(super) pending: usize,
    first_pending_t: f64,
    batch_rows: usize,
}

impl Rows {
    pub(super) fn new(batch_rows: usize) -> Self {
        Rows { written: 0, pending: 0, first_pending_t: 0.0, batch_rows }
    }

    /// Notes a pushed row at `t_s`; true if the batch should be written now.
    pub(super) fn pushed(&mut self, t_s: f64) -> bool {
        if self.pending == 0 {
            self.first_pending_t = t_s;
        }
        self.pending += 1;
        self.pending >= self.batch_rows || (t_s - self.first_pending_t).abs() >= MAX_BATCH_SPAN_S
    }
}

/// A table: its columns in write order (values first, times last:
/// whatever a reader sees after a crash, it has values for every time
/// stamp) and its rows.
pub(super) trait Table {
    /// The columns in write order, and the row bookkeeping.
    fn parts(&mut self) -> (Vec<&mut dyn Col>, &mut Rows);

    /// Writes the pending rows.
    fn write_pending(&mut self) -> hdf5::Result<()> {
        let (mut cols, rows) = self.parts();
        if rows.pending == 0 {
            return Ok(());
        }
        for c in cols.iter_mut() {
            c.write_pending(rows.written)?;
        }
        for c in cols.iter_mut() {
            c.clear();
        }
        rows.written += rows.pending;
        rows.pending = 0;
        Ok(())
    }

    /// Upper bound of the file growth [`Table::write_pending`] causes.
    fn pending_bytes(&mut self) -> u64 {
        self.parts().0.iter().map(|c| c.pending_bytes()).sum()
    }

    /// Written rows the library may still have to put on disk.
    fn unflushed_bytes(&mut self) -> u64 {
        self.parts().0.iter().map(|c| c.unflushed_bytes()).sum()
    }

    /// Forgets the pending rows.
    fn drop_pending(&mut self) {
        let (mut cols, rows) = self.parts();
        cols.iter_mut().for_each(|c| c.clear());
        rows.pending = 0;
    }

    /// Notes a successful flush.
    fn flushed(&mut self) {
        self.parts().0.iter_mut().for_each(|c| c.flushed());
    }
}

/// `/camera`.
pub(super) struct FrameTable {
    pub(super) pixels: Column<u16>,
    pub(super) time: Column<f64>,
    pub(super) id: Column<u32>,
    pub(super) flags: Column<u16>,
    pub(super) rows: Rows,
}

impl Table for FrameTable {
    fn parts(&mut self) -> (Vec<&mut dyn Col>, &mut Rows) {
        (vec![&mut self.pixels, &mut self.id, &mut self.flags, &mut self.time], &mut self.rows)
    }
}

/// `/actuators`.
pub(super) struct CommandTable {
    pub(super) command: Column<i16>,
    pub(super) time: Column<f64>,
    pub(super) rows: Rows,
    pub(super) last_t: f64,
}

impl Table for CommandTable {
    fn parts(&mut self) -> (Vec<&mut dyn Col>, &mut Rows) {
        (vec![&mut self.command, &mut self.time], &mut self.rows)
    }
}

/// `/ambient`.
pub(super) struct AmbientTable {
    pub(super) time: Column<f64>,
    pub(super) temp: Column<f64>,
    pub(super) rows: Rows,
}

impl Table for AmbientTable {
    fn parts(&mut self) -> (Vec<&mut dyn Col>, &mut Rows) {
        (vec![&mut self.temp, &mut self.time], &mut self.rows)
    }
}

/// `/field`.
pub(super) struct FieldTable {
    pub(super) data: Column<f32>,
    pub(super) time: Column<f64>,
    pub(super) nx: usize,
    pub(super) ny: usize,
    pub(super) rows: Rows,
}

impl Table for FieldTable {
    fn parts(&mut self) -> (Vec<&mut dyn Col>, &mut Rows) {
        (vec![&mut self.data, &mut self.time], &mut self.rows)
    }
}

/// A producer's own time series (e.g. `/twin`): a `time` column and
/// fixed-width f64 columns, streamed like the spec's tables.
pub(super) struct ExtraTable {
    pub(super) time: Column<f64>,
    pub(super) columns: Vec<Column<f64>>,
    pub(super) rows: Rows,
}

impl Table for ExtraTable {
    fn parts(&mut self) -> (Vec<&mut dyn Col>, &mut Rows) {
        let mut cols: Vec<&mut dyn Col> = Vec::with_capacity(self.columns.len() + 1);
        for c in &mut self.columns {
            cols.push(c);
        }
        cols.push(&mut self.time);
        (cols, &mut self.rows)
    }
}

/// The open file and its tables.
pub(super) struct Inner {
    pub(super) file: hdf5::File,
    pub(super) width: usize,
    pub(super) height: usize,
    pub(super) frames: FrameTable,
    pub(super) commands: CommandTable,
    pub(super) ambient: Option<AmbientTable>,
    pub(super) field: Option<FieldTable>,
    pub(super) extras: Vec<ExtraTable>,
    pub(super) labels_written: bool,
    /// Frames and command rows on disk as of the last successful flush.
    pub(super) flushed_rows: (usize, usize),
    /// The file's identity, to seal it even if it was renamed.
    pub(super) file_id: Option<super::space::FileId>,
}

/// Which table a batch belongs to.
#[derive(Debug, Clone, Copy)]
pub(super) enum Which {
    Frames,
    Commands,
    Ambient,
    Field,
    Extra(usize),
}

impl Inner {
    /// Every table, the bulky ones (frames, field) first.
    fn tables(&mut self) -> Vec<&mut dyn Table> {
        let mut t: Vec<&mut dyn Table> = vec![&mut self.frames];
        if let Some(f) = &mut self.field {
            t.push(f);
        }
        t.push(&mut self.commands);
        if let Some(a) = &mut self.ambient {
            t.push(a);
        }
        for e in &mut self.extras {
            t.push(e);
        }
        t
    }

    /// One table.
    pub(super) fn table(&mut self, which: Which) -> Option<&mut dyn Table> {
        match which {
            Which::Frames => Some(&mut self.frames),
            Which::Commands => Some(&mut self.commands),
            Which::Ambient => self.ambient.as_mut().map(|t| t as &mut dyn Table),
            Which::Field => self.field.as_mut().map(|t| t as &mut dyn Table),
            Which::Extra(i) => self.extras.get_mut(i).map(|t| t as &mut dyn Table),
        }
    }

    /// Upper bound of the file growth writing every pending row causes.
    pub(super) fn pending_bytes(&mut self) -> u64 {
        self.tables().into_iter().map(|t| t.pending_bytes()).sum()
    }

    /// Written rows the library may still have to put on disk.
    pub(super) fn unflushed_bytes(&mut self) -> u64 {
        self.tables().into_iter().map(|t| t.unflushed_bytes()).sum()
    }

    /// Forgets the pending frames and field snapshots (the bulky rows),
    /// keeping the small tables' rows to be written.
    pub(super) fn drop_bulky_pending(&mut self) {
        self.frames.drop_pending();
        if let Some(f) = &mut self.field {
            f.drop_pending();
        }
    }

    /// Writes every pending row and flushes the file (H5Fflush).
    ///
    /// The library's lock is taken once per batch, creation, flush and
    /// close (`hdf5::sync::sync`; the calls inside re-enter it without
    /// waiting) instead of once per call, each a chance to queue behind
    /// another thread's writer.
    pub(super) fn write_all_and_flush(&mut self) -> hdf5::Result<()> {
        hdf5::sync::sync(|| {
            for t in self.tables() {
                t.write_pending()?;
            }
            self.file.flush()?;
            for t in self.tables() {
                t.flushed();
            }
            self.flushed_rows = (self.frames.rows.written, self.commands.rows.written);
            Ok(())
        })
    }
}
