//! A producer's own groups beside the spec's (the twin's `/twin` table):
//! streamed tables and whole arrays.

use super::*;

impl RecordingWriter {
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
        let context = format!("creating {group_path}");
        let table = self.create_objects(0, &context, |inner| {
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
        })?;
        let inner = self.inner()?;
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
            self.write_batch(Which::Extra(handle), "writing an extra table".into())?;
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
        let context = format!("writing {group_path}/{name}");
        self.create_objects(8 * data.len() as u64, &context, |inner| {
            let mut g: Group = inner.file.group("/")?;
            for p in &parts {
                g = if g.link_exists(p) { g.group(p)? } else { g.create_group(p)? };
            }
            let view = ArrayViewD::from_shape(IxDyn(shape), data)?;
            g.new_dataset_builder().with_data(&view).create(name)?;
            Ok(())
        })
    }
}
