//! The [`Simulation`]: its state and what can be read of it. Its methods
//! are split by concern, each file an `impl Simulation` on this struct
//! (they depend on this module only, never on each other's types):
//!
//! - `build`: checking a scenario and preparing a run ([`Simulation::new`]);
//! - `events`: the event loop ([`Simulation::advance_to`]: frames, field
//!   snapshots, the controller, command changes);
//! - `integrate`: stepping the plate between two events;
//! - `external`: what comes from outside the scenario during a run (host
//!   commands, injected faults) and the labels;
//! - `lazy`: frames synthesized at the 16 points only.

mod build;
mod events;
mod external;
mod integrate;
mod lazy;

use crate::ambient::AmbientPath;
use crate::camera::CameraSim;
use crate::error::SimError;
use crate::recorder::Recorder;
use crate::summary::RunSummary;
use plate_model::{Controller, Fault, Grid, N_PATCHES, RigParams, Scenario, Sink, disturbance_footprint};
use plate_solver::{Operator, ReducedModel, ReducedState, Stepper};

/// How the plate is stepped: the full model with its source vector, or the
/// reduced model's modal coordinates.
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
    /// The 16 measurement pixels (col, row); None without a camera.
    point_pixels: Option<[(usize, usize); N_PATCHES]>,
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
    /// The last frame's image, kept for a controller that reads it
    /// (`Controller::reads_image`; empty otherwise and without a frame).
    measured_image: Vec<u16>,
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
}

/// The cells a disturbance acts on, with their areas.
fn disturbance_cells(rig: &RigParams, grid: &Grid, channel: i32) -> Vec<(usize, f64)> {
    grid.overlap_cells(&disturbance_footprint(rig, channel))
}

/// Keeps the finite times within 0..=`end`, sorted, one per event.
fn sort_dedup(v: &mut Vec<f64>, end: f64) {
    v.retain(|t| t.is_finite() && (0.0..=end).contains(t));
    v.sort_by(f64::total_cmp);
    v.dedup_by(|a, b| (*a - *b).abs() <= EVENT_EPS_S);
}
