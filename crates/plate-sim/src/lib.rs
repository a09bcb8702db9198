//! Runs a scenario: the plate solver stepped from event to event, the
//! actuators with their faults (`plate_model::actuators`), the camera, the
//! controller, and a [`Recorder`] that receives frames, commands and field
//! snapshots.
//!
//! The simulator knows nothing of files or terminals: the recorder decides
//! what to do with the data (write HDF5, draw a progress bar, check a
//! residual) and may ask the run to stop.
//!
//! ```no_run
//! # use plate_sim::{Simulation, NullRecorder};
//! let scenario = plate_model::Scenario::default();
//! let mut sim = Simulation::new(&scenario, None).expect("valid scenario");
//! let summary = sim.run(&mut NullRecorder).expect("runs");
//! println!("{:?}", summary.final_points_c);
//! ```

pub mod ambient;
pub mod camera;
pub mod file_recorder;

use ambient::AmbientPath;
use camera::{CameraSim, Frame};
use plate_model::inputs::to_pwm_counts;
use plate_model::{
    ActuatorModel, Controller, Fault, FaultKind, Grid, INPUT_AMBIENT, Method, N_INPUTS, N_PATCHES, PerPatch,
    RigParams, Scenario, Sink, disturbance_footprint, disturbance_heat_w, effective_commands, module_heat,
};
use plate_solver::{Operator, ReducedModel, ReducedParams, ReducedState, SolverError, Stepper};
use std::ops::ControlFlow;

/// An error a recorder returns; the run stops and hands it back.
pub type RecorderError = Box<dyn std::error::Error + Send + Sync>;

/// Receives what a run produces, in time order.
pub trait Recorder {
    /// A camera frame (not called during a dropout).
    fn frame(&mut self, _frame: &Frame) -> Result<(), RecorderError> {
        Ok(())
    }
    /// The host commands changed at `t_s` (always called at t = 0).
    fn command(&mut self, _t_s: f64, _counts: &[i16; N_PATCHES]) -> Result<(), RecorderError> {
        Ok(())
    }
    /// A snapshot of the plate (cells, deg C) at `t_s`.
    fn field(&mut self, _t_s: f64, _field_c: &[f64]) -> Result<(), RecorderError> {
        Ok(())
    }
    /// The air temperature, deg C, at `t_s` (only when the scenario's
    /// `[ambient]` drifts, every `ambient.record_interval_s`).
    fn ambient(&mut self, _t_s: f64, _temp_c: f64) -> Result<(), RecorderError> {
        Ok(())
    }
    /// Called after every frame (or event); `Break` stops the run cleanly.
    fn progress(&mut self, _t_s: f64) -> ControlFlow<()> {
        ControlFlow::Continue(())
    }
    /// Whether [`Self::truth`] should be called (it costs one more render of
    /// the image per frame): a view of the emulated rig's own state.
    fn wants_truth(&self) -> bool {
        false
    }
    /// The noise-free view at a frame's time, just before [`Self::frame`]
    /// (only when [`Self::wants_truth`]): the camera's image as its optics
    /// see the plate (deg C per pixel, row-major; no bias, FFC offset,
    /// freeze, noise or quantization) and the 16 points read from it.
    fn truth(
        &mut self,
        _t_s: f64,
        _points_c: &[f64; N_PATCHES],
        _image_c: &[f64],
    ) -> Result<(), RecorderError> {
        Ok(())
    }
}

/// A recorder that keeps nothing.
pub struct NullRecorder;
impl Recorder for NullRecorder {}

/// Why a run could not start or go on.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The scenario has values outside what is allowed.
    #[error("invalid scenario: {}", .0.iter().map(|e| e.to_string()).collect::<Vec<_>>().join("; "))]
    Invalid(Vec<plate_model::ValidationError>),
    /// The solver failed.
    #[error(transparent)]
    Solver(#[from] SolverError),
    /// The scenario's controller could not be built (its file, its design).
    #[error(transparent)]
    Control(#[from] plate_control::ControlError),
    /// The reduced method cannot represent this scenario.
    #[error("solver.method = \"reduced\" needs a linear model: {0}; use crank_nicolson or bdf2")]
    NotLinear(&'static str),
    /// A fault injected at run time would start before the present.
    #[error("a `{kind}` fault cannot start at t = {t_start_s} s: the run is already at t = {now_s} s")]
    FaultInPast {
        /// The fault's kind.
        kind: FaultKind,
        /// Its requested start, s.
        t_start_s: f64,
        /// Simulated time now, s.
        now_s: f64,
    },
    /// The recorder failed; what it wrote so far is kept.
    #[error("recording failed at t = {t_s:.3} s: {source}")]
    Recorder {
        /// Simulated time of the failure, s.
        t_s: f64,
        /// The recorder's error.
        source: RecorderError,
    },
}

/// What a finished (or stopped) run reports.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSummary {
    /// Simulated time reached, s.
    pub simulated_s: f64,
    /// Whether the recorder stopped the run before its end.
    pub stopped_early: bool,
    /// Noise-free temperature at the 16 measurement points at the end, deg C.
    pub final_points_c: [f64; N_PATCHES],
    /// Highest noise-free point temperature seen, per point, deg C.
    pub peak_points_c: [f64; N_PATCHES],
    /// RMS of setpoint minus noise-free point temperature while controlled, K (None without controller).
    pub tracking_rms_k: Option<f64>,
    /// Heat pumped by all modules (integral of |P|), J.
    pub pumped_heat_j: f64,
    /// Frames synthesized.
    pub frames: u64,
    /// Solver steps taken.
    pub steps: u64,
}

enum Integrator {
    Full { stepper: Box<dyn Stepper + Send>, source: Vec<f64> },
    Reduced { model: Box<ReducedModel>, z: Box<ReducedState> },
}

/// A scenario being run.
pub struct Simulation {
    scenario: Scenario,
    rig: RigParams,
    grid: Grid,
    op: Operator,
    integ: Integrator,
    state: Vec<f64>,
    state_fresh: bool,
    t_s: f64,
    camera: Option<CameraSim>,
    /// The air temperature over the run.
    ambient: AmbientPath,
    /// When the recorder gets the next `/ambient` sample, s.
    next_ambient_record_s: f64,
    controller: Option<Box<dyn Controller>>,
    faults: Vec<Fault>,
    disturbances: Vec<(Fault, Vec<(usize, f64)>)>,
    point_functionals: Vec<Vec<(usize, f64)>>,
    point_background: Vec<f64>,
    breakpoints: Vec<f64>,
    next_bp: usize,
    field_times: Vec<f64>,
    next_field: usize,
    commands: [i16; N_PATCHES],
    /// Host commands from outside (a live link) that replace the
    /// scenario's inputs and controller while Some.
    external: Option<[i16; N_PATCHES]>,
    /// Command changes made between events, not yet handed to a recorder.
    pending_commands: Vec<(f64, [i16; N_PATCHES])>,
    measured: [Option<f64>; N_PATCHES],
    /// Flags of the last frame (0 without one).
    measured_flags: u16,
    last_controller: [f64; N_PATCHES],
    summary: RunSummary,
    tracking_sum: f64,
    tracking_n: u64,
    started: bool,
    /// The noise-free image for [`Recorder::truth`] (empty until asked for).
    truth_image_c: Vec<f64>,
    /// Frames synthesized lazily (see [`Simulation::set_lazy_frames`]).
    lazy: Option<LazyFrames>,
}

/// What [`Simulation::last_frame_pixels`] needs to build the last frame.
struct LazyFrames {
    /// Row-major pixel index of each measurement point.
    pixels: Vec<usize>,
    /// The plate's state at the last rendered frame: the modal coordinates
    /// (reduced) or the whole state (full), and the camera's background then.
    state: Vec<f64>,
    background_c: f64,
    /// Whether a frame has been rendered.
    rendered: bool,
}

/// Events closer than this are one event, s.
const EVENT_EPS_S: f64 = 1e-9;

impl Simulation {
    /// Prepares a run; `seed` overrides the scenario's.
    pub fn new(scenario: &Scenario, seed: Option<u64>) -> Result<Self, SimError> {
        let errors = scenario.validate();
        if !errors.is_empty() {
            return Err(SimError::Invalid(errors));
        }
        let seed = seed.unwrap_or(scenario.run.seed);
        let rig = operator_rig(&scenario.rig());
        let grid = Grid::new(&rig.plate, scenario.grid.nx, scenario.grid.ny);
        let op = Operator::new(&rig, &grid)?;
        let duration = scenario.run.duration_s;
        let faults = scenario.faults.clone();
        let camera = scenario.camera.enabled.then(|| {
            CameraSim::new(&scenario.camera, &rig.plate, &grid, rig.losses.ambient_c, duration, &faults, seed)
        });
        let centres = rig.patches.centres(&rig.plate);
        let (point_functionals, point_background): (Vec<_>, Vec<_>) = match &camera {
            Some(cam) => {
                let px = scenario.camera.mapping().point_pixels(&rig.plate, &centres);
                px.iter().map(|&(c, r)| cam.footprints().pixel_functional(&grid, c, r)).unzip()
            }
            None => centres.iter().map(|c| (grid.interpolation_weights(c[0], c[1]), 0.0)).unzip(),
        };
        let ambient = AmbientPath::new(rig.losses.ambient_c, &scenario.ambient, duration, seed);
        let mut state = vec![scenario.initial_temperature_c(); op.n_states()];
        if let (Sink::Lumped { initial_c, .. }, Some(last)) = (rig.sink, state.last_mut()) {
            *last = initial_c.unwrap_or(rig.losses.ambient_c);
        }
        let disturbances = faults
            .iter()
            .filter(|f| f.kind == FaultKind::Disturbance)
            .map(|f| (*f, disturbance_cells(&rig, &grid, f.channel)))
            .collect::<Vec<_>>();
        let integ = match scenario.solver.method {
            Method::Reduced => {
                if matches!(rig.patches.actuator, ActuatorModel::Peltier(_)) {
                    return Err(SimError::NotLinear("the thermoelectric actuator model is nonlinear"));
                }
                if !disturbances.is_empty() {
                    return Err(SimError::NotLinear("a disturbance fault changes the operator"));
                }
                let (model, _info) = ReducedModel::build(&op, &point_functionals, &ReducedParams::default())?;
                let z = Box::new(model.init(&state)?);
                Integrator::Reduced { model: Box::new(model), z }
            }
            m => Integrator::Full {
                stepper: plate_solver::make_stepper(&op, m)?,
                source: vec![0.0; op.n_states()],
            },
        };
        let mut breakpoints: Vec<f64> =
            scenario.inputs.iter().flat_map(|i| i.breakpoints(duration)).collect();
        breakpoints.extend(faults.iter().flat_map(|f| [f.t_start_s, f.t_end_s]));
        if let Some(pi) = &scenario.controller {
            breakpoints.extend(pi.setpoints.iter().map(|s| s.t_s));
        }
        let mut field_times = scenario.run.field_times_s.clone();
        if scenario.run.field_interval_s > 0.0 {
            let n = (duration / scenario.run.field_interval_s).floor() as usize;
            field_times.extend((0..=n).map(|k| k as f64 * scenario.run.field_interval_s));
        }
        sort_dedup(&mut field_times, duration);
        breakpoints.extend(&field_times);
        breakpoints.push(duration);
        sort_dedup(&mut breakpoints, duration);
        Ok(Self {
            scenario: scenario.clone(),
            rig,
            grid,
            op,
            integ,
            state,
            state_fresh: true,
            t_s: 0.0,
            camera,
            ambient,
            next_ambient_record_s: 0.0,
            controller: plate_control::build_controller(scenario)?,
            faults,
            disturbances,
            point_functionals,
            point_background,
            breakpoints,
            next_bp: 0,
            field_times,
            next_field: 0,
            commands: [0; N_PATCHES],
            external: None,
            pending_commands: Vec::new(),
            measured: [None; N_PATCHES],
            measured_flags: 0,
            last_controller: [0.0; N_PATCHES],
            summary: RunSummary {
                simulated_s: 0.0,
                stopped_early: false,
                final_points_c: [f64::NAN; N_PATCHES],
                peak_points_c: [f64::NEG_INFINITY; N_PATCHES],
                tracking_rms_k: None,
                pumped_heat_j: 0.0,
                frames: 0,
                steps: 0,
            },
            tracking_sum: 0.0,
            tracking_n: 0,
            started: false,
            truth_image_c: Vec::new(),
            lazy: None,
        })
    }

    /// The grid the plate is solved on.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// The rig as the solver sees it.
    pub fn rig(&self) -> &RigParams {
        &self.rig
    }

    /// The scenario being run.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.t_s
    }

    /// Time of the next camera frame, s (None without a camera).
    pub fn next_frame_time_s(&self) -> Option<f64> {
        self.camera.as_ref().map(CameraSim::next_frame_time_s)
    }

    /// The host commands in force now, PWM counts (before faults act on them).
    pub fn commands(&self) -> [i16; N_PATCHES] {
        self.commands
    }

    /// The external commands in force, if any (see [`Self::set_external_commands`]).
    pub fn external_commands(&self) -> Option<[i16; N_PATCHES]> {
        self.external
    }

    /// Hands the host commands to an outside source (a live link, an
    /// emulated rig) from the current time on, or back to the scenario.
    ///
    /// `Some(counts)`: these commands replace the scenario's inputs and
    /// controller from now on (zero-order hold until the next call); they
    /// are the recording's `/actuators` rows like any command, and the
    /// faults still act downstream of them. Values outside -4000..=4000 are
    /// clamped, as [`plate_model::inputs::to_pwm_counts`] does.
    ///
    /// `None`: the scenario's inputs and controller take over again from
    /// now; the controller restarts from rest (its integrators were not
    /// running meanwhile, and one update over the whole gap would jump).
    ///
    /// A change made between events reaches the recorder, stamped with the
    /// current time, at the start of the next [`Self::advance_to`] (call
    /// `advance_to(self.time_s(), ..)` to hand it over at once).
    pub fn set_external_commands(&mut self, counts: Option<[i16; N_PATCHES]>) {
        let limit = plate_model::PWM_FULL_COUNTS as i16;
        let was_external = self.external.is_some();
        self.external = counts.map(|c| c.map(|v| v.clamp(-limit, limit)));
        let cmd = match self.external {
            Some(c) => c,
            None if was_external => {
                if let Some(c) = &mut self.controller {
                    c.restart();
                }
                self.last_controller = [0.0; N_PATCHES];
                self.scenario_commands(self.t_s)
            }
            None => return,
        };
        // Before the first event, the t = 0 event records whatever is set.
        if self.started && cmd != self.commands {
            self.commands = cmd;
            match self.pending_commands.last_mut() {
                Some(last) if last.0 == self.t_s => last.1 = cmd,
                _ => self.pending_commands.push((self.t_s, cmd)),
            }
        }
    }

    /// Adds a fault during the run: it acts like one of the scenario's
    /// (its boundaries become events, the camera sees `camera_*` kinds)
    /// and appears in [`Self::labels`].
    ///
    /// A fault cannot start in the past: a start before the current time
    /// (beyond 1 ns of rounding, which is clamped to now) is refused with
    /// [`SimError::FaultInPast`] rather than moved, so that a label never
    /// claims a time the plate did not see it. Invalid values (channel,
    /// magnitude, an end before the start) are refused as in a scenario,
    /// and a `disturbance` needs the full integrator: it is refused under
    /// `solver.method = "reduced"`.
    pub fn inject_fault(&mut self, fault: Fault) -> Result<(), SimError> {
        let mut fault = fault;
        if fault.t_start_s < self.t_s - EVENT_EPS_S {
            return Err(SimError::FaultInPast {
                kind: fault.kind,
                t_start_s: fault.t_start_s,
                now_s: self.t_s,
            });
        }
        fault.t_start_s = fault.t_start_s.max(self.t_s);
        // One fault checked with the scenario's own rules.
        let mut probe = self.scenario.clone();
        probe.faults = vec![fault];
        let errors: Vec<_> = probe
            .validate()
            .into_iter()
            .filter_map(|mut e| {
                e.key = e.key.strip_prefix("faults[0]").map(|k| format!("fault{k}"))?;
                Some(e)
            })
            .collect();
        if !errors.is_empty() {
            return Err(SimError::Invalid(errors));
        }
        if fault.kind == FaultKind::Disturbance {
            if matches!(self.integ, Integrator::Reduced { .. }) {
                return Err(SimError::NotLinear("a disturbance fault changes the operator"));
            }
            self.disturbances.push((fault, disturbance_cells(&self.rig, &self.grid, fault.channel)));
        }
        if let Some(cam) = &mut self.camera {
            cam.add_fault(&fault);
        }
        self.faults.push(fault);
        let now = self.t_s;
        let mut ahead = self.breakpoints.split_off(self.next_bp);
        ahead.extend([fault.t_start_s, fault.t_end_s].into_iter().filter(|&t| t > now + EVENT_EPS_S));
        sort_dedup(&mut ahead, self.scenario.run.duration_s);
        self.breakpoints.extend(ahead);
        Ok(())
    }

    /// The labels a recording of this run carries: the fault schedule
    /// (with the faults injected so far) and every flat-field correction.
    pub fn labels(&self) -> Vec<Fault> {
        let mut labels: Vec<Fault> =
            self.faults.iter().filter(|f| f.kind != FaultKind::CameraFfc).copied().collect();
        if let Some(cam) = &self.camera {
            labels.extend(cam.ffc_events().iter().map(|e| Fault {
                kind: FaultKind::CameraFfc,
                channel: -1,
                t_start_s: e.t_start_s,
                t_end_s: e.t_end_s,
                magnitude: e.offset_step_k,
            }));
        }
        labels.sort_by(|a, b| a.t_start_s.total_cmp(&b.t_start_s));
        labels
    }

    /// Synthesizes camera frames lazily from now on (call before the first
    /// [`Self::advance_to`]; no effect without a camera): each frame's
    /// noise-free values are taken at the 16 measurement pixels only (the
    /// reduced model's outputs, no reconstruction of the field), the noise
    /// of every pixel is still drawn, so the random stream and the points
    /// are what a whole frame gives, and the recorder gets frames with no
    /// pixels. [`Self::last_frame_pixels`] builds the last frame's image on
    /// demand, [`Self::last_frame_points_c`] has its points. For a caller
    /// that reads points every frame and images seldom (`plate_twin.Twin`).
    pub fn set_lazy_frames(&mut self) {
        let Some(cam) = &self.camera else { return };
        let width = cam.size().0;
        let pts = self
            .scenario
            .camera
            .mapping()
            .point_pixels(&self.rig.plate, &self.rig.patches.centres(&self.rig.plate));
        let pixels = pts.iter().map(|&(c, r)| r * width + c).collect();
        self.lazy = Some(LazyFrames { pixels, state: Vec::new(), background_c: 0.0, rendered: false });
    }

    /// The 16 points of the last frame, deg C, in lazy mode (None before a frame).
    pub fn last_frame_points_c(&self) -> Option<[f64; N_PATCHES]> {
        let counts = self.camera.as_ref()?.point_counts();
        (counts.len() == N_PATCHES)
            .then(|| std::array::from_fn(|p| counts[p] as f64 / 100.0 - plate_model::KELVIN_OFFSET))
    }

    /// The image of the last frame in lazy mode (row-major counts; the
    /// frozen frames of an FFC repeat the last rendered one), built now;
    /// None before a frame or when not lazy.
    pub fn last_frame_pixels(&self) -> Option<Vec<u16>> {
        let (lazy, cam) = (self.lazy.as_ref()?, self.camera.as_ref()?);
        if !lazy.rendered {
            return None;
        }
        let mut state = vec![0.0; self.op.n_states()];
        match &self.integ {
            // Cannot fail: the lengths are the model's.
            Integrator::Reduced { model, .. } => model.reconstruct_coords(&lazy.state, &mut state).ok()?,
            Integrator::Full { .. } => state.copy_from_slice(&lazy.state),
        }
        let (w, h) = cam.size();
        let mut clean = vec![0.0; w * h];
        cam.footprints().render(&self.grid, &state[..self.grid.n_cells()], lazy.background_c, &mut clean);
        cam.lazy_image(&clean, &lazy.pixels)
    }

    /// Noise-free values at the measurement pixels now, without
    /// reconstructing the reduced model's field when it is stale.
    fn points_fast_c(&mut self) -> [f64; N_PATCHES] {
        match &self.integ {
            Integrator::Reduced { model, z } if !self.state_fresh => {
                let mut out = [0.0; N_PATCHES];
                model.outputs(z, &mut out);
                let bg = self.camera.as_ref().map_or(0.0, CameraSim::background_c);
                std::array::from_fn(|p| out[p] + self.point_background[p] * bg)
            }
            _ => self.points_c(),
        }
    }

    /// The lazy frame due now (see [`Self::set_lazy_frames`]).
    fn capture_lazy(&mut self) -> Option<Frame> {
        let clean = self.points_fast_c();
        let (lazy, cam) = (self.lazy.as_mut()?, self.camera.as_mut()?);
        let frame = cam.capture_points(&lazy.pixels, &clean)?;
        if frame.flags & plate_model::frame_flags::FFC_IN_PROGRESS == 0 {
            lazy.state.clear();
            match &self.integ {
                Integrator::Reduced { z, .. } => lazy.state.extend_from_slice(z.coords()),
                Integrator::Full { .. } => lazy.state.extend_from_slice(&self.state),
            }
            lazy.background_c = cam.background_c();
            lazy.rendered = true;
        }
        Some(frame)
    }

    /// The plate's cell temperatures now, deg C.
    pub fn field_c(&mut self) -> &[f64] {
        self.refresh_state();
        &self.state[..self.grid.n_cells()]
    }

    /// Noise-free temperatures at the 16 measurement points now, deg C.
    pub fn points_c(&mut self) -> [f64; N_PATCHES] {
        self.refresh_state();
        let bg = self.camera.as_ref().map_or(0.0, CameraSim::background_c);
        std::array::from_fn(|p| {
            self.point_functionals[p].iter().map(|&(i, w)| w * self.state[i]).sum::<f64>()
                + self.point_background[p] * bg
        })
    }

    /// The air temperature now, deg C (`losses.ambient_c` unless the
    /// scenario's `[ambient]` drifts).
    pub fn ambient_c(&self) -> f64 {
        self.ambient.temperature_c(self.t_s)
    }

    /// Heat-sink temperature now, deg C (the lumped node's, or the constant).
    pub fn sink_temperature_c(&mut self) -> f64 {
        self.refresh_state();
        match self.rig.sink {
            Sink::Constant { temperature_c } => temperature_c,
            Sink::Lumped { .. } => self.state[self.state.len() - 1],
        }
    }

    fn refresh_state(&mut self) {
        if !self.state_fresh {
            if let Integrator::Reduced { model, z } = &self.integ {
                // Cannot fail: the state has the operator's length.
                let _ = model.reconstruct(z, &mut self.state);
            }
            self.state_fresh = true;
        }
    }

    /// Runs to the scenario's end (or until the recorder says stop).
    pub fn run(&mut self, rec: &mut dyn Recorder) -> Result<RunSummary, SimError> {
        let end = self.scenario.run.duration_s;
        self.advance_to(end, rec)?;
        Ok(self.summary())
    }

    /// The summary so far.
    pub fn summary(&mut self) -> RunSummary {
        let mut s = self.summary.clone();
        s.simulated_s = self.t_s;
        s.final_points_c = self.points_c();
        s.tracking_rms_k = (self.tracking_n > 0).then(|| (self.tracking_sum / self.tracking_n as f64).sqrt());
        s
    }

    /// Handles every event up to and including `t_end_s`, stepping between them.
    pub fn advance_to(&mut self, t_end_s: f64, rec: &mut dyn Recorder) -> Result<(), SimError> {
        let t_end_s = t_end_s.min(self.scenario.run.duration_s);
        for (t, cmd) in std::mem::take(&mut self.pending_commands) {
            rec.command(t, &cmd).map_err(|source| SimError::Recorder { t_s: t, source })?;
        }
        if !self.started {
            self.started = true;
            self.handle_events(rec)?;
        }
        while self.t_s < t_end_s - EVENT_EPS_S && !self.summary.stopped_early {
            let next = self.next_event_time().min(t_end_s);
            self.integrate_to(next)?;
            self.handle_events(rec)?;
        }
        Ok(())
    }

    fn next_event_time(&self) -> f64 {
        let mut t = self.breakpoints.get(self.next_bp).copied().unwrap_or(f64::INFINITY);
        if let Some(cam) = &self.camera {
            t = t.min(cam.next_frame_time_s());
        } else if self.controller.is_some()
            || self.scenario.inputs.iter().any(|i| i.is_continuous())
            || !self.ambient.is_constant()
        {
            // Without a camera, commands (and a drifting air) are taken
            // anew every solver step: the reduced model's one step per
            // interval is exact only for inputs constant over it.
            t = t.min(self.t_s + self.scenario.solver.dt_s);
        }
        t
    }

    /// Everything due at the current time: field snapshot, frame,
    /// controller, new commands.
    fn handle_events(&mut self, rec: &mut dyn Recorder) -> Result<(), SimError> {
        let t = self.t_s;
        let rec_err = |source| SimError::Recorder { t_s: t, source };
        while self.breakpoints.get(self.next_bp).is_some_and(|&b| b <= t + EVENT_EPS_S) {
            self.next_bp += 1;
        }
        if self.field_times.get(self.next_field).is_some_and(|&f| f <= t + EVENT_EPS_S) {
            while self.field_times.get(self.next_field).is_some_and(|&f| f <= t + EVENT_EPS_S) {
                self.next_field += 1;
            }
            self.refresh_state();
            rec.field(t, &self.state[..self.grid.n_cells()]).map_err(rec_err)?;
        }
        if let Some(dt) = self.ambient.record_interval_s()
            && t + EVENT_EPS_S >= self.next_ambient_record_s
        {
            rec.ambient(t, self.ambient.temperature_c(t)).map_err(rec_err)?;
            self.next_ambient_record_s = ((t + EVENT_EPS_S) / dt).floor() * dt + dt;
        }
        let frame_due = self.camera.as_ref().is_some_and(|c| c.next_frame_time_s() <= t + EVENT_EPS_S);
        if frame_due && self.lazy.is_some() {
            if let Some(cam) = self.camera.as_mut().filter(|_| !self.ambient.is_constant()) {
                cam.set_ambient_c(self.ambient.temperature_c(t));
            }
            match self.capture_lazy() {
                Some(frame) => {
                    let pts = self.last_frame_points_c();
                    self.measured = std::array::from_fn(|p| pts.map(|v| v[p]));
                    self.measured_flags = frame.flags;
                    self.summary.frames += 1;
                    rec.frame(&frame).map_err(rec_err)?;
                }
                None => {
                    self.measured = [None; N_PATCHES];
                    self.measured_flags = 0;
                }
            }
        } else if frame_due {
            self.refresh_state();
            let cam = self.camera.as_mut().expect("frame_due implies a camera");
            if !self.ambient.is_constant() {
                cam.set_ambient_c(self.ambient.temperature_c(t));
            }
            if let Some(frame) = cam.capture(&self.grid, &self.state[..self.grid.n_cells()]) {
                let width = cam.size().0;
                let pts = self
                    .scenario
                    .camera
                    .mapping()
                    .point_pixels(&self.rig.plate, &self.rig.patches.centres(&self.rig.plate));
                self.measured = std::array::from_fn(|p| Some(frame.pixel_c(width, pts[p].0, pts[p].1)));
                self.measured_flags = frame.flags;
                self.summary.frames += 1;
                if rec.wants_truth() {
                    let bg = cam.background_c();
                    let n = self.grid.n_cells();
                    self.truth_image_c.resize(frame.pixels.len(), 0.0);
                    cam.footprints().render(&self.grid, &self.state[..n], bg, &mut self.truth_image_c);
                    let img = &self.truth_image_c;
                    let points = std::array::from_fn(|p| img[pts[p].1 * width + pts[p].0]);
                    rec.truth(t, &points, img).map_err(rec_err)?;
                }
                rec.frame(&frame).map_err(rec_err)?;
            } else {
                self.measured = [None; N_PATCHES];
                self.measured_flags = 0;
            }
        }
        let points = if self.lazy.is_some() { self.points_fast_c() } else { self.points_c() };
        for p in 0..N_PATCHES {
            self.summary.peak_points_c[p] = self.summary.peak_points_c[p].max(points[p]);
        }
        if self.camera.is_none() {
            self.measured = points.map(Some);
        }
        let cmd = match self.external {
            Some(c) => c,
            None => {
                let ambient = self.rig.losses.ambient_c;
                if let Some(ctl) = &mut self.controller {
                    if frame_due || self.camera.is_none() {
                        let u = ctl.update(t, &self.measured, self.measured_flags, ambient);
                        self.last_controller = u;
                    }
                    for (c, sp) in ctl.setpoints_c(t, ambient).iter().enumerate() {
                        if let Some(sp) = sp {
                            self.tracking_sum += (sp - points[c]).powi(2);
                            self.tracking_n += 1;
                        }
                    }
                }
                self.scenario_commands(t)
            }
        };
        if cmd != self.commands || t == 0.0 {
            self.commands = cmd;
            rec.command(t, &cmd).map_err(rec_err)?;
        }
        if rec.progress(t).is_break() {
            self.summary.stopped_early = true;
        }
        Ok(())
    }

    /// The scenario's commands at `t_s`: its inputs plus the controller's
    /// latest output.
    fn scenario_commands(&self, t_s: f64) -> [i16; N_PATCHES] {
        let mut counts = [0.0; N_PATCHES];
        for inp in &self.scenario.inputs {
            inp.add_counts(t_s, &mut counts);
        }
        if self.controller.is_some() {
            counts.iter_mut().zip(self.last_controller).for_each(|(c, u)| *c += u);
        }
        to_pwm_counts(&counts)
    }

    /// Steps the plate from the current time to `t_next` with the commands
    /// now in force, in equal sub-steps no longer than `solver.dt_s`.
    fn integrate_to(&mut self, t_next: f64) -> Result<(), SimError> {
        let t0 = self.t_s;
        let span = t_next - t0;
        if span <= EVENT_EPS_S {
            self.t_s = t_next.max(t0);
            return Ok(());
        }
        let linear = matches!(self.rig.patches.actuator, ActuatorModel::Linear);
        let n = match self.integ {
            // Exact for piecewise-constant inputs: one step per interval.
            Integrator::Reduced { .. } => 1,
            Integrator::Full { .. } => ((span / self.scenario.solver.dt_s) - 1e-9).ceil().max(1.0) as usize,
        };
        let h = span / n as f64;
        let mut w = [0.0; N_INPUTS];
        for k in 0..n {
            let t_mid = t0 + (k as f64 + 0.5) * h;
            let ambient = self.ambient.temperature_c(t_mid);
            if k == 0 || !linear {
                let (u, factor) = effective_commands(&self.commands, &self.faults, t_mid);
                let patch_c: [f64; N_PATCHES] = if linear {
                    [0.0; N_PATCHES]
                } else {
                    std::array::from_fn(|p| self.op.patch_mean(&self.state, p))
                };
                let sink_c = match self.rig.sink {
                    Sink::Constant { temperature_c } => temperature_c,
                    Sink::Lumped { .. } => self.state[self.state.len() - 1],
                };
                w = module_heat(&self.rig, &u, &factor, &patch_c, sink_c).inputs(&self.rig);
            }
            w[INPUT_AMBIENT] = ambient;
            self.summary.pumped_heat_j += w[..N_PATCHES].iter().map(|q| q.abs()).sum::<f64>() * h;
            match &mut self.integ {
                Integrator::Full { stepper, source } => {
                    self.op.source_into(&w, source)?;
                    for (f, cells) in &self.disturbances {
                        if f.active_at(t_mid) {
                            for &(i, area) in cells {
                                source[i] += disturbance_heat_w(f.magnitude, area, self.state[i] - ambient);
                            }
                        }
                    }
                    stepper.step(&mut self.state, h, source)?;
                }
                Integrator::Reduced { model, z } => {
                    model.step(z, h, &w)?;
                    self.state_fresh = false;
                }
            }
            self.summary.steps += 1;
        }
        self.t_s = t_next;
        Ok(())
    }
}

/// The rig as the operator needs it: with the thermoelectric model, the
/// module's own conductance K_m takes the place of the patch's sink
/// conductance (spread over its footprint).
fn operator_rig(rig: &RigParams) -> RigParams {
    let mut r = rig.clone();
    if let ActuatorModel::Peltier(pp) = rig.patches.actuator {
        let area = rig.patches.size_m[0] * rig.patches.size_m[1];
        r.patches.sink_conductance_w_per_m2_k = PerPatch::All(pp.conductance_w_per_k / area);
    }
    r
}

/// The cells a disturbance acts on, with their areas.
fn disturbance_cells(rig: &RigParams, grid: &Grid, channel: i32) -> Vec<(usize, f64)> {
    grid.overlap_cells(&disturbance_footprint(rig, channel))
}

fn sort_dedup(v: &mut Vec<f64>, end: f64) {
    v.retain(|t| t.is_finite() && (0.0..=end).contains(t));
    v.sort_by(f64::total_cmp);
    v.dedup_by(|a, b| (*a - *b).abs() <= EVENT_EPS_S);
}
