//! `plate_twin.Twin`: the twin as an interactive rig, TCLab-style. The
//! caller sets the 16 commands; `advance` runs the plate, the camera (noise,
//! FFC, faults) and returns what the camera saw at the 16 points.

use crate::{errors, scenario};
use numpy::{PyArray1, PyArrayMethods};
use plate_model::{Fault, FaultKind, Method, N_PATCHES, PWM_FULL_COUNTS, Scenario};
use plate_sim::camera::Frame;
use plate_sim::{Recorder, RecorderError, Simulation};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// How far a twin can run, simulated s (7 days): the camera's FFC schedule
/// and the fault events are laid out up to this horizon when it is built.
const HORIZON_S: f64 = 7.0 * 86_400.0;

/// Longest stretch advanced without looking at Ctrl-C, simulated s.
const CHUNK_S: f64 = 5.0;

/// Keeps the newest camera frame.
#[derive(Default)]
struct LastFrame {
    frame: Option<Frame>,
    frames: u64,
}

impl Recorder for LastFrame {
    fn frame(&mut self, f: &Frame) -> Result<(), RecorderError> {
        match &mut self.frame {
            Some(last) if last.pixels.len() == f.pixels.len() => {
                last.pixels.copy_from_slice(&f.pixels);
                (last.time_s, last.frame_id, last.flags) = (f.time_s, f.frame_id, f.flags);
            }
            _ => self.frame = Some(f.clone()),
        }
        self.frames += 1;
        Ok(())
    }
}

/// The plate twin as an interactive rig (TCLab-style).
///
/// Build one, set commands, advance time, read the camera::
///
///     import plate_twin
///     with plate_twin.Twin(model="reduced") as rig:
///         rig.command([2000] * 16)       # PWM counts, -4000..4000 per Peltier
///         for _ in range(87):            # 10 s at the camera's 8.7 Hz
///             y = rig.advance(1 / 8.7)   # the 16 point temperatures, deg C
///         print(rig.time, y)
///
/// Arguments (all optional):
///
/// - ``params``: a parameter file (``plate_twin.calibrate(..., output=...)``
///   writes one): the rig's physics and camera mapping.
/// - ``scenario``: a scenario file or dict: the rig, the camera, the grid,
///   the solver and its faults (its inputs and controller are not used:
///   you are the controller). ``params`` goes on top of it.
/// - ``grid``: ``(nx, ny)`` finite-volume cells. ``seed``: the camera's noise.
/// - ``model``: ``"full"`` (the scenario's solver, default Crank-Nicolson)
///   or ``"reduced"`` (the exact reduced model: much faster, linear rigs
///   only).
///
/// Commands hold until changed (zero-order hold). ``advance(dt)`` returns
/// the camera's reading at the 16 measurement points of the last frame
/// taken by then (noise and quantization included); ``true_points`` is
/// the noise-free plate. ``frame`` is the last camera frame (H, W) deg C.
/// ``inject(kind, channel, magnitude, duration)`` starts a fault now
/// (kinds of spec/recording.md, e.g. ``"peltier_open"``). A twin runs up
/// to 7 simulated days. ``close()`` (or leaving the ``with`` block) sets
/// every command to 0 and ends it.
// `unsendable`: the solver is Send but not Sync; a Twin stays on its thread.
#[pyclass(module = "plate_twin", name = "Twin", unsendable)]
pub struct Twin {
    sim: Simulation,
    last: LastFrame,
    width: usize,
    height: usize,
    u: [i16; N_PATCHES],
    closed: bool,
}

fn build_scenario(
    params: Option<&Bound<'_, PyAny>>,
    scenario: Option<&Bound<'_, PyAny>>,
    grid: Option<(usize, usize)>,
    model: &str,
) -> PyResult<Scenario> {
    let mut s = match scenario {
        Some(sc) => scenario::load(sc, &scenario::overrides(None, grid)?)?,
        None => Scenario::default(),
    };
    if let Some(p) = params {
        let path: PathBuf = scenario::path_arg(p, "params")?;
        plate_io::load_params(&path).map_err(errors::scenario)?.apply_to(&mut s);
    }
    if let (None, Some((nx, ny))) = (scenario, grid) {
        (s.grid.nx, s.grid.ny) = (nx, ny);
    }
    match model {
        "full" => {}
        "reduced" => s.solver.method = Method::Reduced,
        m => return Err(errors::value_error(format!("model {m:?}: allowed: \"full\", \"reduced\""))),
    }
    // The caller is the controller; the twin runs as long as it is driven.
    s.drive_from_outside(HORIZON_S);
    Ok(s)
}

impl Twin {
    fn check_open(&self) -> PyResult<()> {
        if self.closed { Err(errors::value_error("the twin is closed")) } else { Ok(()) }
    }

    fn measured(&mut self) -> [f64; N_PATCHES] {
        match self.sim.last_frame_points_c() {
            Some(p) => p,
            None => self.sim.points_c(),
        }
    }

    fn counts(u: &Bound<'_, PyAny>) -> PyResult<[i16; N_PATCHES]> {
        let v: Vec<f64> = u.extract().map_err(|_| {
            errors::value_error(format!("command: expected 16 numbers (PWM counts), found {u}"))
        })?;
        if v.len() != N_PATCHES {
            return Err(errors::value_error(format!(
                "command: found {} values; allowed: 16 (one per Peltier, PWM counts -4000..4000)",
                v.len()
            )));
        }
        let mut out = [0i16; N_PATCHES];
        for (c, &x) in v.iter().enumerate() {
            out[c] = Self::one_count(c, x)?;
        }
        Ok(out)
    }

    fn one_count(channel: usize, x: f64) -> PyResult<i16> {
        let full = f64::from(PWM_FULL_COUNTS);
        if !(x.is_finite() && (-full..=full).contains(&x)) {
            return Err(errors::value_error(format!(
                "command for channel {channel}: found {x}; allowed: PWM counts -4000..4000"
            )));
        }
        Ok(x.round() as i16)
    }

    fn apply(&mut self) {
        self.sim.set_external_commands(Some(self.u));
    }
}

#[pymethods]
impl Twin {
    #[new]
    #[pyo3(signature = (params = None, *, scenario = None, grid = None, seed = None, model = "full"))]
    fn new(
        params: Option<&Bound<'_, PyAny>>,
        scenario: Option<&Bound<'_, PyAny>>,
        grid: Option<(usize, usize)>,
        seed: Option<u64>,
        model: &str,
    ) -> PyResult<Self> {
        let s = build_scenario(params, scenario, grid, model)?;
        let mut sim = Simulation::new(&s, seed).map_err(errors::sim)?;
        let mapping = s.camera.mapping();
        sim.set_external_commands(Some([0; N_PATCHES]));
        // Points every frame, the image only when `.frame` is read.
        sim.set_lazy_frames();
        let mut twin = Self {
            sim,
            last: LastFrame::default(),
            width: mapping.width as usize,
            height: mapping.height as usize,
            u: [0; N_PATCHES],
            closed: false,
        };
        // The t = 0 event: the first frame, the zero commands.
        twin.sim.advance_to(0.0, &mut twin.last).map_err(errors::sim)?;
        Ok(twin)
    }

    /// Sets all 16 commands, PWM counts -4000..4000 (a sequence or array).
    fn command(&mut self, u: &Bound<'_, PyAny>) -> PyResult<()> {
        self.check_open()?;
        self.u = Self::counts(u)?;
        self.apply();
        Ok(())
    }

    /// Sets one channel's command (0..15), PWM counts -4000..4000.
    fn set(&mut self, channel: i64, counts: f64) -> PyResult<()> {
        self.check_open()?;
        if !(0..N_PATCHES as i64).contains(&channel) {
            return Err(errors::value_error(format!("channel {channel}: allowed: 0..15")));
        }
        self.u[channel as usize] = Self::one_count(channel as usize, counts)?;
        self.apply();
        Ok(())
    }

    /// Runs the twin ``seconds`` further (camera frames in between taken
    /// as in a run) and returns the 16 point temperatures, deg C, of the
    /// last frame. Long advances release the GIL and stop on Ctrl-C.
    fn advance<'py>(&mut self, py: Python<'py>, seconds: f64) -> PyResult<Bound<'py, PyArray1<f64>>> {
        self.check_open()?;
        if !(seconds.is_finite() && seconds >= 0.0) {
            return Err(errors::value_error(format!(
                "advance: found {seconds} s; allowed: a finite time >= 0"
            )));
        }
        let t_end = self.sim.time_s() + seconds;
        if t_end > HORIZON_S {
            return Err(errors::value_error(format!(
                "advance to t = {t_end} s: a twin runs up to {HORIZON_S} s (7 days); build a new one"
            )));
        }
        if seconds <= CHUNK_S {
            self.sim.advance_to(t_end, &mut self.last).map_err(errors::sim)?;
        } else {
            while self.sim.time_s() < t_end - 1e-9 {
                let next = (self.sim.time_s() + CHUNK_S).min(t_end);
                let (sim, last) = (&mut self.sim, &mut self.last);
                py.detach(|| sim.advance_to(next, last)).map_err(errors::sim)?;
                py.check_signals()?;
            }
        }
        Ok(PyArray1::from_slice(py, &self.measured()))
    }

    /// The 16 point temperatures of the last camera frame, deg C.
    #[getter]
    fn points<'py>(&mut self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.measured())
    }

    /// The noise-free plate temperature at the 16 points now, deg C.
    #[getter]
    fn true_points<'py>(&mut self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.sim.points_c())
    }

    /// The last camera frame, (H, W) float32 deg C (None without a camera).
    /// Built when read (pixel noise is drawn by position, so it is the
    /// frame a run would have taken); its points are ``points``.
    #[getter]
    fn frame<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let Some(pixels) = self.sim.last_frame_pixels() else { return Ok(None) };
        let data: Vec<f32> =
            pixels.iter().map(|&c| plate_io::recording::counts_to_celsius(f64::from(c)) as f32).collect();
        Ok(Some(PyArray1::from_vec(py, data).reshape([self.height, self.width])?.into_any()))
    }

    /// Time of the last camera frame, s.
    #[getter]
    fn frame_time(&self) -> Option<f64> {
        self.last.frame.as_ref().map(|f| f.time_s)
    }

    /// When the camera takes its next frame, s (None without a camera):
    /// ``advance(rig.next_frame_time - rig.time)`` lands on it, so that a
    /// controller acts at each frame as the scenario's PI does.
    #[getter]
    fn next_frame_time(&self) -> Option<f64> {
        self.sim.next_frame_time_s()
    }

    /// Simulated time now, s.
    #[getter]
    fn time(&self) -> f64 {
        self.sim.time_s()
    }

    /// The 16 commands in force, PWM counts.
    #[getter]
    fn commands<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i16>> {
        PyArray1::from_slice(py, &self.sim.commands())
    }

    /// The plate's cell temperatures now, (ny, nx) deg C.
    #[getter]
    fn field<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let (nx, ny) = (self.sim.grid().nx, self.sim.grid().ny);
        let data = self.sim.field_c().to_vec();
        Ok(PyArray1::from_vec(py, data).reshape([ny, nx])?.into_any())
    }

    /// Starts a fault now, for ``duration`` s (default: for good). Kinds
    /// and magnitudes as spec/recording.md lists them, e.g.
    /// ``inject("peltier_open", 5)``, ``inject("peltier_degraded", 3, 0.5, 60)``.
    #[pyo3(signature = (kind, channel = -1, magnitude = f64::NAN, duration = f64::INFINITY))]
    fn inject(&mut self, kind: &str, channel: i32, magnitude: f64, duration: f64) -> PyResult<()> {
        self.check_open()?;
        // The parse error already lists the allowed kinds.
        let kind: FaultKind =
            kind.parse().map_err(|e: plate_model::UnknownFaultKind| errors::value_error(e.to_string()))?;
        // NaN too: refused.
        if duration.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return Err(errors::value_error(format!("fault duration: found {duration} s; allowed: > 0")));
        }
        let t0 = self.sim.time_s();
        let fault = Fault { kind, channel, t_start_s: t0, t_end_s: t0 + duration, magnitude };
        self.sim.inject_fault(fault).map_err(errors::sim)
    }

    /// The faults so far (injected and the scenario's) and the camera's
    /// flat-field corrections, as ``Recording.labels``.
    #[getter]
    fn labels<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        self.sim.labels().iter().map(|f| crate::recording::label_dict(py, f)).collect()
    }

    /// Camera frames taken so far.
    #[getter]
    fn frames_taken(&self) -> u64 {
        self.last.frames
    }

    /// Sets every command to 0 (as the rig's STOP) and ends the twin.
    fn close(&mut self) {
        if !self.closed {
            self.u = [0; N_PATCHES];
            self.apply();
            self.closed = true;
        }
    }

    fn __enter__(slf: Py<Self>) -> Py<Self> {
        slf
    }

    #[pyo3(signature = (*_args))]
    fn __exit__(&mut self, _args: &Bound<'_, pyo3::types::PyTuple>) -> bool {
        self.close();
        false
    }

    fn __repr__(&self) -> String {
        let g = self.sim.grid();
        format!(
            "<plate_twin.Twin t = {:.3} s, {}x{} cells, {:?}, commands {:?}{}>",
            self.sim.time_s(),
            g.nx,
            g.ny,
            self.sim.scenario().solver.method,
            self.u,
            if self.closed { ", closed" } else { "" }
        )
    }
}
