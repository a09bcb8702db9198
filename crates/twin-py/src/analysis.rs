//! `calibrate`, `identify`, `replay`, `score`: the library calls behind
//! `twin calibrate`, `twin identify`, `twin live --replay` and `twin score`,
//! with JSON reports handed to Python as dicts and lists.

use crate::{errors, interrupt, scenario};
use plate_calib::calibrate::{CalibrateOptions, FitParam};
use plate_calib::{ChannelSelection, IdentifyOptions, ModelKind};
use plate_fdi::Alarm;
use plate_io::RecordingReader;
use plate_live::{Control, Pipeline, ReplaySource, Speed};
use plate_model::RigParams;
use pyo3::prelude::*;
use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};

/// A serializable report as a Python object (through JSON: non-finite
/// numbers become None, as in the CLI's JSON files).
fn to_py<'py>(py: Python<'py>, value: &impl serde::Serialize) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value).map_err(|e| errors::value_error(format!("report: {e}")))?;
    py.import("json")?.call_method1("loads", (text,))
}

fn window(w: Option<(f64, f64)>, name: &str) -> PyResult<Option<[f64; 2]>> {
    match w {
        // NaN too: (a < b) is false.
        Some((a, b)) if a.partial_cmp(&b) != Some(std::cmp::Ordering::Less) => Err(errors::value_error(
            format!("{name} ({a}, {b}): expected (t0, t1) in seconds with t0 < t1, e.g. (0, 600)"),
        )),
        Some((a, b)) => Ok(Some([a, b])),
        None => Ok(None),
    }
}

/// ``fit`` as `twin calibrate --fit` takes it: a comma list or a list of names.
fn fit_list(fit: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<FitParam>> {
    let Some(fit) = fit else { return Ok(FitParam::defaults()) };
    let names: String = match fit.extract::<String>() {
        Ok(s) => s,
        Err(_) => fit
            .extract::<Vec<String>>()
            .map_err(|_| {
                errors::value_error(format!("fit: expected names (str or list of str), found {fit}"))
            })?
            .join(","),
    };
    FitParam::parse_list(&names).map_err(errors::calib)
}

/// Calibrates the twin's parameters against a recording, as
/// ``twin calibrate`` does, and returns its JSON report as a dict.
///
/// ``fit``: what to fit (``"conductivity,gain,sink_conductance,loss"`` by
/// default; a comma string or a list). ``window``, ``validate``: ``(t0,
/// t1)`` s of the fit and of a held-out check. ``pixels``: ``"points"``
/// (the 16 measurement pixels, default) or ``"all"`` (every plate pixel).
/// ``grid``: ``(nx, ny)`` of the fit model (default 40 x 40). ``init``: a
/// parameter file to start from. ``output``: where to write the fitted
/// parameter file (``Twin(params=...)`` and scenarios' ``params_file``
/// read it). Ctrl-C raises KeyboardInterrupt at once (the fit's thread
/// finishes in the background).
#[pyfunction]
#[pyo3(signature = (path, *, fit = None, window = None, validate = None, pixels = None, grid = None, init = None, output = None))]
pub fn calibrate<'py>(
    py: Python<'py>,
    path: &Bound<'py, PyAny>,
    fit: Option<&Bound<'py, PyAny>>,
    window: Option<(f64, f64)>,
    validate: Option<(f64, f64)>,
    pixels: Option<&str>,
    grid: Option<(usize, usize)>,
    init: Option<&Bound<'py, PyAny>>,
    output: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let path = scenario::path_arg(path, "path")?;
    let mut opts = CalibrateOptions { fit: fit_list(fit)?, ..CalibrateOptions::default() };
    opts.window_s = self::window(window, "window")?;
    opts.validate_s = self::window(validate, "validate")?;
    opts.pixels_all = match pixels.unwrap_or("points") {
        "points" => false,
        "all" => true,
        p => return Err(errors::value_error(format!("pixels {p:?}: allowed: \"points\", \"all\""))),
    };
    if let Some((nx, ny)) = grid {
        opts.grid = [nx, ny];
    }
    if let Some(p) = init {
        opts.base =
            Some(plate_io::load_params(&scenario::path_arg(p, "init")?).map_err(errors::scenario)?.rig);
    }
    let output: Option<PathBuf> = output.map(|o| scenario::path_arg(o, "output")).transpose()?;
    // Ctrl-C raises the flag; the fit stops at its next model evaluation.
    let stop = Arc::new(AtomicBool::new(false));
    opts.cancel = Some(stop.clone());
    let report =
        interrupt::run_blocking(py, Some(stop), move || plate_calib::calibrate::calibrate(&path, &opts))?
            .map_err(errors::calib)?;
    if let Some(out) = &output {
        plate_io::write_params(out, &report.params_file).map_err(errors::scenario)?;
    }
    to_py(py, &report)
}

/// Identifies the PHELP paper's transfer functions from step data in a
/// recording, as ``twin identify`` does; returns the report as a dict.
///
/// ``model``: ``"fo"`` (K / (T s^alpha + 1)), ``"fopdt"`` or
/// ``"fo-delay"``. ``channels``: ``"diag"`` (G_ii) or ``"all"`` (G_ji).
#[pyfunction]
#[pyo3(signature = (path, *, model = "fo", channels = "diag"))]
pub fn identify<'py>(
    py: Python<'py>,
    path: &Bound<'py, PyAny>,
    model: &str,
    channels: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let path = scenario::path_arg(path, "path")?;
    let model: ModelKind = model.parse().map_err(|e| errors::value_error(format!("model {model:?}: {e}")))?;
    let channels: ChannelSelection =
        channels.parse().map_err(|e| errors::value_error(format!("channels {channels:?}: {e}")))?;
    let options = IdentifyOptions { model, channels, ..Default::default() };
    let report = interrupt::run_blocking(py, None, move || plate_calib::identify_recording(&path, &options))?
        .map_err(errors::calib)?;
    to_py(py, &report)
}

/// The alarm lines a pipeline writes, kept in memory.
#[derive(Clone, Default)]
struct SharedBuf(Arc<Mutex<Vec<u8>>>);

impl Write for SharedBuf {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().map_err(|_| std::io::Error::other("alarm buffer poisoned"))?.extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

fn replay_alarms(
    path: PathBuf,
    rig: RigParams,
    mapping: Option<plate_model::CameraMapping>,
    grid: (usize, usize),
    stop: Arc<AtomicBool>,
) -> PyResult<Vec<Alarm>> {
    let rec = RecordingReader::open(&path).map_err(errors::recording)?;
    // The parameter file's mapping, else the recording's own (as `twin live --replay`).
    let mapping = mapping.unwrap_or_else(|| plate_live::mapping_from_meta(&rec.meta().camera));
    let det = plate_live::build_detector(&rig, &mapping, grid.0, grid.1).map_err(errors::live)?;
    let pixels = det.shadow().point_pixels();
    let dropout_s = det.config().dropout_after_s;
    let mut src = ReplaySource::new(rec, pixels, false, dropout_s).map_err(errors::live)?;
    let buf = SharedBuf::default();
    let mut pipe = Pipeline::new(det, Box::new(buf.clone()), None);
    let mut no_status = |_: &plate_live::StatusLine| {};
    let mut ctl = Control { stop: &stop, duration_s: None, status_every: None, on_status: &mut no_status };
    let outcome = plate_live::run_replay(&mut src, &mut pipe, Speed::Max, &mut ctl);
    let closed = pipe.finish();
    outcome.map_err(errors::live)?;
    closed.map_err(errors::live)?;
    let text =
        String::from_utf8_lossy(&buf.0.lock().map_err(|_| errors::value_error("alarm buffer poisoned"))?)
            .into_owned();
    plate_fdi::parse_alarm_lines(&text).map_err(|e| errors::value_error(format!("alarms: {e}")))
}

/// Replays a recording through the fault detector (the shadow model), as
/// ``twin live --replay``, and returns the alarms: dicts with t, event
/// ("raise"/"clear"), kind, channel, score, message.
///
/// ``params``: the rig's parameter file (None: the default rig); its
/// camera mapping, when it has one, is used, else the recording's.
/// ``grid``: the shadow model's ``(nx, ny)`` (default 24 x 24). Ctrl-C
/// stops the replay and raises KeyboardInterrupt.
#[pyfunction]
#[pyo3(signature = (path, params = None, *, grid = (24, 24)))]
pub fn replay<'py>(
    py: Python<'py>,
    path: &Bound<'py, PyAny>,
    params: Option<&Bound<'py, PyAny>>,
    grid: (usize, usize),
) -> PyResult<Bound<'py, PyAny>> {
    let path = scenario::path_arg(path, "path")?;
    let (rig, mapping) = match params {
        Some(p) => {
            let pf = plate_io::load_params(&scenario::path_arg(p, "params")?).map_err(errors::scenario)?;
            (pf.rig, pf.camera)
        }
        None => (RigParams::default(), None),
    };
    let stop = Arc::new(AtomicBool::new(false));
    let job_stop = stop.clone();
    let alarms =
        interrupt::run_blocking(py, Some(stop), move || replay_alarms(path, rig, mapping, grid, job_stop))??;
    to_py(py, &alarms)
}

/// Scores alarms (as ``replay`` returns them) against a recording's
/// ``/labels``, as ``twin score``: detection, isolation, delays, false
/// alarms. ``grace``: seconds after a fault's end during which a raise
/// still counts for it (default 30). Returns the report as a dict.
#[pyfunction]
#[pyo3(signature = (alarms, path, *, grace = 30.0))]
pub fn score<'py>(
    py: Python<'py>,
    alarms: &Bound<'py, PyAny>,
    path: &Bound<'py, PyAny>,
    grace: f64,
) -> PyResult<Bound<'py, PyAny>> {
    if !(grace.is_finite() && grace >= 0.0) {
        return Err(errors::value_error(format!("grace {grace}: allowed: a finite number of seconds >= 0")));
    }
    let text: String = py.import("json")?.call_method1("dumps", (alarms,))?.extract()?;
    let alarms: Vec<Alarm> = serde_json::from_str(&text).map_err(|e| {
        errors::value_error(format!(
            "alarms: {e}; expected a list of dicts with t, event, kind, channel, score, message (as replay returns)"
        ))
    })?;
    let path = scenario::path_arg(path, "path")?;
    let rec = RecordingReader::open(&path).map_err(errors::recording)?;
    let Some(labels) = rec.labels() else {
        return Err(errors::value_error(format!(
            "{}: has no /labels: nothing to score against",
            path.display()
        )));
    };
    let (duration_s, _) = plate_fdi::scoring_duration_s(rec.frame_times(), labels);
    to_py(py, &plate_fdi::score(&alarms, labels, duration_s, grace))
}
