//! `plate_twin.open`: a recording (any writer's) as numpy arrays. Frames
//! are read on demand: `rec.frames[1000:2000]` reads those frames only.

use crate::errors;
use numpy::{PyArray1, PyArrayMethods};
use plate_io::RecordingReader;
use plate_io::recording::{ParamValue, counts_to_celsius};
use pyo3::exceptions::PyIndexError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PySlice};
use std::path::PathBuf;

/// A recording: camera frames, commands, labels, the twin's field.
///
/// Times are seconds since the start of the recording; temperatures deg C.
///
/// - ``time`` (N,), ``frame_id`` (N,), ``flags`` (N,): per frame.
/// - ``frames``: (N, H, W) float32, read lazily: ``rec.frames[1000:2000]``
///   reads those frames only; ``numpy.asarray(rec.frames)`` reads them all.
/// - ``points`` (N, 16): the 16 measurement pixels of every frame.
/// - ``command_time`` (M,), ``commands`` (M, 16) int16: PWM counts
///   -4000..4000, zero-order hold from each row's time.
/// - ``labels``: list of dicts (kind, channel, t_start, t_end, magnitude).
/// - ``field_time`` (K,), ``field`` (K, ny, nx): the twin's plate field.
/// - ``attrs``: the file's metadata and ``/params``.
/// - ``to_xarray()``: an ``xarray.Dataset`` (needs xarray).
#[pyclass(module = "plate_twin", name = "Recording", unsendable)]
pub struct Recording {
    reader: RecordingReader,
    // Declared after the reader: dropped after the file is closed.
    _tmp: Option<tempfile::TempDir>,
}

impl Recording {
    /// Opens `path`; `tmp` is the directory to delete with the recording.
    pub fn open(path: PathBuf, tmp: Option<tempfile::TempDir>) -> PyResult<Self> {
        let reader = RecordingReader::open(&path).map_err(errors::recording)?;
        Ok(Self { reader, _tmp: tmp })
    }

    fn frame_shape(&self) -> (usize, usize) {
        let c = &self.reader.meta().camera;
        (c.height as usize, c.width as usize)
    }

    /// Frames `start..stop`, deg C, as a (len, H, W) float32 array.
    fn frames_c<'py>(&self, py: Python<'py>, start: usize, stop: usize) -> PyResult<Bound<'py, PyAny>> {
        let counts = self.reader.read_frames(start..stop).map_err(errors::recording)?;
        let (h, w) = self.frame_shape();
        let data: Vec<f32> = counts.iter().map(|&c| counts_to_celsius(f64::from(c)) as f32).collect();
        Ok(PyArray1::from_vec(py, data).reshape([stop - start, h, w])?.into_any())
    }
}

/// A label (a fault or a flat-field correction) as a dict with kind,
/// channel, t_start, t_end, magnitude: one shape for `Recording.labels`
/// and `Twin.labels`.
pub(crate) fn label_dict<'py>(py: Python<'py>, f: &plate_model::Fault) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("kind", f.kind.as_str())?;
    d.set_item("channel", f.channel)?;
    d.set_item("t_start", f.t_start_s)?;
    d.set_item("t_end", f.t_end_s)?;
    d.set_item("magnitude", f.magnitude)?;
    Ok(d)
}

fn array2<'py, T: numpy::Element>(py: Python<'py>, data: Vec<T>, cols: usize) -> PyResult<Bound<'py, PyAny>> {
    let rows = data.len().checked_div(cols).unwrap_or(0);
    Ok(PyArray1::from_vec(py, data).reshape([rows, cols])?.into_any())
}

#[pymethods]
impl Recording {
    /// The file's path.
    #[getter]
    fn path(&self) -> String {
        self.reader.path().display().to_string()
    }

    /// Frame times, s, shape (N,).
    #[getter]
    fn time<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.reader.frame_times())
    }

    /// Camera frame counter of each frame, shape (N,).
    #[getter]
    fn frame_id<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u32>> {
        PyArray1::from_slice(py, self.reader.frame_ids())
    }

    /// Flag bits of each frame (spec/recording.md), shape (N,).
    #[getter]
    fn flags<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u16>> {
        PyArray1::from_slice(py, self.reader.frame_flags())
    }

    /// The camera frames, deg C, (N, H, W) float32, read lazily by slice.
    #[getter]
    fn frames(slf: Bound<'_, Self>) -> Frames {
        Frames { rec: slf.unbind() }
    }

    /// Temperatures at the 16 measurement pixels, deg C, shape (N, 16).
    #[getter]
    fn points<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let pixels = self.reader.meta().camera.point_pixels();
        let series = self.reader.read_pixel_series(&pixels).map_err(errors::recording)?;
        array2(py, series.iter().copied().collect(), pixels.len())
    }

    /// Times of the command rows, s, shape (M,).
    #[getter]
    fn command_time<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.reader.commands().0)
    }

    /// Host commands, PWM counts -4000..4000, shape (M, 16) int16.
    #[getter]
    fn commands<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let rows = self.reader.commands().1;
        array2(py, rows.iter().flatten().copied().collect(), plate_model::N_PATCHES)
    }

    /// Ground-truth labels: dicts with kind, channel, t_start, t_end, magnitude.
    #[getter]
    fn labels<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let list = PyList::empty(py);
        for f in self.reader.labels().unwrap_or(&[]) {
            list.append(label_dict(py, f)?)?;
        }
        Ok(list)
    }

    /// Times of the field snapshots, s, shape (K,) (empty without /field).
    #[getter]
    fn field_time<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.reader.field_times().unwrap_or(&[]))
    }

    /// The twin's plate field, deg C, shape (K, ny, nx) float32.
    #[getter]
    fn field<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let Some((nx, ny, k)) = self.reader.field_dims() else {
            return Ok(PyArray1::<f32>::zeros(py, [0], false).reshape([0, 0, 0])?.into_any());
        };
        let data = self.reader.read_field(0..k).map_err(errors::recording)?;
        Ok(PyArray1::from_vec(py, data.iter().copied().collect()).reshape([k, ny, nx])?.into_any())
    }

    /// The file's metadata: source, created, plate and patch geometry,
    /// camera (size, mapping, noise) and params (``/params``, dotted names).
    #[getter]
    fn attrs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let m = self.reader.meta();
        let d = PyDict::new(py);
        d.set_item("source", &m.source)?;
        d.set_item("created", &m.created)?;
        d.set_item("plate_size_m", m.plate_size_m.to_vec())?;
        d.set_item("patch_centres_m", m.patch_centres_m.iter().map(|c| c.to_vec()).collect::<Vec<_>>())?;
        d.set_item("patch_size_m", m.patch_size_m.to_vec())?;
        let cam = PyDict::new(py);
        cam.set_item("width", m.camera.width)?;
        cam.set_item("height", m.camera.height)?;
        cam.set_item(
            "plate_corners_px",
            m.camera.plate_corners_px.iter().map(|c| c.to_vec()).collect::<Vec<_>>(),
        )?;
        cam.set_item("points_px", m.camera.points_px.iter().map(|c| c.to_vec()).collect::<Vec<_>>())?;
        cam.set_item("noise_std_k", m.camera.noise_std_k)?;
        d.set_item("camera", cam)?;
        let params = PyDict::new(py);
        for (k, v) in self.reader.params() {
            match v {
                ParamValue::F64(x) => params.set_item(k, x)?,
                ParamValue::F64s(x) => params.set_item(k, x)?,
                ParamValue::Str(x) => params.set_item(k, x)?,
                ParamValue::I64(x) => params.set_item(k, x)?,
            }
        }
        d.set_item("params", params)?;
        Ok(d)
    }

    /// An ``xarray.Dataset``: points (time, point), commands
    /// (command_time, channel), field (field_time, y, x), labels and attrs
    /// in ``attrs``; with ``frames=True`` also the frames (time, row, col),
    /// read whole (about 19 kB a frame).
    #[pyo3(signature = (*, frames = false))]
    fn to_xarray<'py>(slf: &Bound<'py, Self>, frames: bool) -> PyResult<Bound<'py, PyAny>> {
        let py = slf.py();
        let xr = py.import("xarray").map_err(|_| {
            pyo3::exceptions::PyImportError::new_err("Recording.to_xarray needs xarray: pip install xarray")
        })?;
        let this = slf.borrow();
        let vars = PyDict::new(py);
        vars.set_item("points", (("time", "point"), this.points(py)?))?;
        vars.set_item("commands", (("command_time", "channel"), this.commands(py)?))?;
        if this.reader.field_dims().is_some() {
            vars.set_item("field", (("field_time", "y", "x"), this.field(py)?))?;
        }
        if frames {
            let n = this.reader.n_frames();
            vars.set_item("frames", (("time", "row", "col"), this.frames_c(py, 0, n)?))?;
        }
        let coords = PyDict::new(py);
        coords.set_item("time", this.time(py))?;
        coords.set_item("command_time", this.command_time(py))?;
        coords.set_item("field_time", this.field_time(py))?;
        let attrs = PyDict::new(py);
        let meta = this.attrs(py)?;
        attrs.set_item("source", meta.get_item("source")?)?;
        attrs.set_item("created", meta.get_item("created")?)?;
        attrs.set_item("path", this.path())?;
        let ds = xr.call_method1("Dataset", (vars, coords, attrs))?;
        // Nested values (labels, params) do not fit netCDF attributes: kept beside them.
        ds.getattr("attrs")?.set_item("labels", this.labels(py)?)?;
        ds.getattr("attrs")?.set_item("params", meta.get_item("params")?)?;
        Ok(ds)
    }

    fn __len__(&self) -> usize {
        self.reader.n_frames()
    }

    fn __repr__(&self) -> String {
        let (h, w) = self.frame_shape();
        let t = self.reader.frame_times();
        format!(
            "<plate_twin.Recording {}: {} frames {}x{} over {:.1} s, {} command rows, {} labels>",
            self.reader.path().display(),
            t.len(),
            w,
            h,
            t.last().copied().unwrap_or(0.0) - t.first().copied().unwrap_or(0.0),
            self.reader.commands().0.len(),
            self.reader.labels().map_or(0, <[_]>::len)
        )
    }
}

/// The frames of a recording, (N, H, W) float32 deg C, read on indexing:
/// ``frames[k]`` one frame, ``frames[a:b]`` (any step) those frames,
/// ``frames[a:b, r, c]`` numpy indexing after the first axis.
#[pyclass(module = "plate_twin", name = "Frames", unsendable)]
pub struct Frames {
    rec: Py<Recording>,
}

#[pymethods]
impl Frames {
    /// (N, H, W).
    #[getter]
    fn shape(&self, py: Python<'_>) -> (usize, usize, usize) {
        let rec = self.rec.borrow(py);
        let (h, w) = rec.frame_shape();
        (rec.reader.n_frames(), h, w)
    }

    /// numpy.float32.
    #[getter]
    fn dtype<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        py.import("numpy")?.getattr("float32")
    }

    /// 3.
    #[getter]
    fn ndim(&self) -> usize {
        3
    }

    fn __len__(&self, py: Python<'_>) -> usize {
        self.rec.borrow(py).reader.n_frames()
    }

    fn __getitem__<'py>(&self, py: Python<'py>, key: Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let (first, rest) = match key.cast::<pyo3::types::PyTuple>() {
            Ok(t) if !t.is_empty() => (t.get_item(0)?, Some(t.get_slice(1, t.len()))),
            _ => (key.clone(), None),
        };
        let rec = self.rec.borrow(py);
        let n = rec.reader.n_frames();
        let out = if let Ok(slice) = first.cast::<PySlice>() {
            let idx = slice.indices(n as isize)?;
            let (start, stop, step) = (idx.start, idx.stop, idx.step);
            if step == 1 || idx.slicelength == 0 {
                let (a, b) = if idx.slicelength == 0 { (0, 0) } else { (start as usize, stop as usize) };
                rec.frames_c(py, a, b)?
            } else {
                // Read the span once, then take the frames the slice names.
                let ks: Vec<isize> = (0..idx.slicelength as isize).map(|i| start + i * step).collect();
                let lo = *ks.iter().min().unwrap_or(&0);
                let hi = *ks.iter().max().unwrap_or(&0) + 1;
                let span = rec.frames_c(py, lo as usize, hi as usize)?;
                let local: Vec<i64> = ks.iter().map(|&k| (k - lo) as i64).collect();
                span.get_item(PyArray1::from_vec(py, local))?
            }
        } else {
            let k: isize = first.extract().map_err(|_| {
                PyIndexError::new_err(format!("frames index: expected an int or a slice, found {first}"))
            })?;
            let k = if k < 0 { k + n as isize } else { k };
            if k < 0 || k as usize >= n {
                return Err(PyIndexError::new_err(format!("frame index {k} is outside 0..{n}")));
            }
            rec.frames_c(py, k as usize, k as usize + 1)?.get_item(0)?
        };
        match rest {
            Some(r) if !r.is_empty() => {
                let mut full = vec![PySlice::full(py).into_any()];
                full.extend(r.iter());
                out.get_item(pyo3::types::PyTuple::new(py, full)?)
            }
            _ => Ok(out),
        }
    }

    #[pyo3(signature = (dtype = None, copy = None))]
    fn __array__<'py>(
        &self,
        py: Python<'py>,
        dtype: Option<Bound<'py, PyAny>>,
        copy: Option<bool>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let _ = copy; // always a fresh array
        let n = self.rec.borrow(py).reader.n_frames();
        let all = self.rec.borrow(py).frames_c(py, 0, n)?;
        match dtype {
            Some(d) => all.call_method1("astype", (d,)),
            None => Ok(all),
        }
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        let (n, h, w) = self.shape(py);
        format!("<plate_twin.Frames ({n}, {h}, {w}) float32 deg C, read on indexing>")
    }
}
