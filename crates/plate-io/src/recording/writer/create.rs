//! Creating the file: the root and `/camera` attributes, the frame and
//! command tables, `/params`.

use super::*;

impl RecordingWriter {
    /// The new file with its fixed attributes and empty tables (called under
    /// HDF5's lock by `create_with`).
    pub(super) fn create_inner(
        path: &Path,
        meta: &RecordingMeta,
        options: &WriterOptions,
    ) -> hdf5::Result<Inner> {
        let file = hdf5::File::create(path)?;
        let _ = space::close_on_exec(path); // best effort, see there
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
            flushed_rows: (0, 0),
            file_id: space::file_id(path).ok(),
        })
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
