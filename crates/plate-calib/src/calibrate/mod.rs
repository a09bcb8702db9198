//! Calibration of the plate model against a recording: the core of
//! `twin calibrate`.
//!
//! [`calibrate`] reads any recording that follows `spec/recording.md`
//! (mirrored cameras, dropped frames, jittered frame times; `/params` and
//! `/labels` are never read), fits the rig's physical parameters to the
//! camera's measurement pixels and returns a [`CalibrationReport`]: every
//! fitted value with its standard error and 95 % interval, their
//! correlations, FIT % and RMSE on the fit and validation windows, and a
//! [`ParamsFile`] that `twin run` accepts.
//!
//! # Model
//!
//! The finite-volume plate model (`plate_solver::Operator`) on the fit grid,
//! reduced to ~100 modes and integrated exactly
//! (`plate_solver::ReducedModel`) through the recorded commands (zero-order
//! hold), from rest at the ambient temperature at the recording's start,
//! with the linear actuator model P_p = G_p u_p / 4000 (with
//! `gain_cooling`, separate gains for the positive and negative parts of
//! u_p). A measurement pixel reads the exact area average of the cells
//! under it, mixed with the background (ambient) by area
//! (`plate_model::PixelFootprints::pixel_functional`). The sink is held at
//! the ambient temperature, or, with `sink_dynamics` (or a lumped sink in
//! the base), is one node with a heat capacity and a conductance to
//! ambient that starts at ambient and gives the plate what the modules
//! pump into it (plus their Joule heat, taken as known). The heat capacity (density, specific heat and
//! thickness) is taken as known: with the gains free, only the ratios of
//! the other parameters to it are identifiable.
//!
//! Frames flagged "FFC in progress" (bit 1) are left out, and every
//! interval between flat-field corrections (a new one starts at a frame
//! flagged "FFC finished", bit 2, or at the first frame after a run of
//! bit-1 frames) has its own free offset. The first interval's offset is
//! the ambient level plus any camera bias; the two can be told apart only
//! when the recording has `/ambient` (then option `camera_bias` fits the
//! bias, otherwise it is reported unidentified).
//!
//! # Method
//!
//! Separable least squares (variable projection): for given conductivity
//! k, sink conductances g_p and loss h the prediction is linear in the
//! gains and the offsets, which a linear least-squares solve eliminates; an
//! outer Levenberg-Marquardt iteration on ln k, ln g_p, ln h and the sink
//! node's ln C, ln G (within k 50..400 W/(m K), g 0..2000 and h 0..100
//! W/(m^2 K), C 1..1e6 J/K, G 0..1000 W/K) minimizes the
//! projected residual, with a forward-difference Jacobian (Kaufman's
//! approximation). With the sink node fitted the iteration's start is
//! chosen by a staged fit ([`CalibrateOptions::staged_sink_fit`]): the
//! plate's parameters with the sink held, a scan of the sink's time
//! constant C / G and conductance G, joint fits from the best scan points
//! and from the base's values, the lowest cost kept (the report's
//! `starts` lists them all). Standard errors come from the Jacobian of all
//! parameters at the optimum with the noise estimated from the residuals,
//! s^2 = RSS / (n - p); they assume white noise. The model's own error is
//! estimated by refitting on a grid of half the resolution
//! ([`CalibrateOptions::grid_error`]) and combined into every standard
//! uncertainty and interval. With `pixels_all` the single-pixel points and
//! the block averages (of bin^2 pixels, so less noisy) are weighted
//! equally (inefficient for the points); the covariance is then the
//! sandwich form with each class's own residual variance, since one
//! pooled s^2 would understate what the noisier points contribute.
//!
//! # What the data determine
//!
//! On synthetic 20-minute recordings of an 80 x 80 model (0.05 K noise,
//! FFC, jitter, a PRBS of 0..4000 counts on all channels;
//! `tests/calibrate.rs`), the default 40 x 40 fit recovers k and every
//! gain to within about 0.5 %, and its FIT % equals the true parameters'.
//! The face loss h and the sink conductances g_p are strongly
//! anti-correlated with 16 measurement points (each patch's heat leaves
//! either way; only the spread of the losses between the points tells
//! them apart): g_p come out within about 15 %, h within tens of per cent,
//! with intervals to match, while each patch's whole loss
//! g_p A_p + h A / 16 ([`Derived`]) is within a few per cent. A zero-mean
//! excitation (PRBS of +/-4000) leaves h nearly undetermined: it then
//! follows the model's discretization error to a bound. `pixels_all`
//! adds the information between the points and separates them: on 20
//! such recordings (truth on 80 x 80, parameters drawn in k 120..200,
//! gains 0.5..1.5 W, g_p 100..400, h 5..20;
//! validation/calibration/results.md) k within 0.13 %, gains 0.12 %, g_p
//! 1.18 %, h 3.48 %, the intervals (with the grid error) covering the
//! truth for 100 % of each family.
//!
//! # Assumptions
//!
//! The plate is at rest at the ambient temperature when the recording
//! starts (a window that starts later still simulates from the start, so
//! that the commands before it count). The sink is held at the ambient
//! temperature, or, with a lumped sink, starts there. Frame times and
//! command times share one clock.
//!
//! Not implemented: the thermoelectric actuator model, conductivity
//! fields, priors on the parameters, weights per output.

mod assemble;
mod covariance;
mod data;
mod engine;
mod grid_error;
mod linalg;
mod model;
mod report;
mod series;
mod setup;
mod solve;
mod starts;

use std::path::Path;
use std::str::FromStr;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use faer::Par;
use plate_model::{ActuatorModel, N_PATCHES, RigParams, Sink};
use plate_solver::ReducedParams;
use serde::{Deserialize, Serialize};

pub use crate::error::CalibError;
pub use crate::lm::StopReason;
pub use report::{
    CalibrationReport, Correlation, Derived, Estimate, EstimateStatus, Evaluation, FitStats, Parameters,
    StartOutcome,
};
pub use series::{FittedSeries, ResidualMap, WindowSeries, fitted_series};

use assemble::Solution;
use data::{Data, FrameSet, LoadSpec};
use engine::{Problem, check_cancel, scores};
use grid_error::{GRID_ERROR_ITERATIONS, GridError, coarse_cells};
use setup::Setup;
use solve::LmSettings;

/// A parameter (or family of parameters) that calibration can fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FitParam {
    /// Plate conductivity k, W/(m K).
    Conductivity,
    /// The 16 module gains G_p, W at full duty (heating; also cooling
    /// unless `gain_cooling` is fitted or the base gives cooling gains).
    Gain,
    /// The 16 cooling gains G_p-, W at full duty.
    GainCooling,
    /// The 16 plate-to-sink conductances g_p, W/(m^2 K).
    SinkConductance,
    /// The face loss h, W/(m^2 K).
    Loss,
    /// A lumped sink node: its heat capacity and its conductance to ambient.
    SinkDynamics,
    /// The Joule heat each module puts into the lumped sink at full duty,
    /// W (one value for all modules; P = J (u / 4000)^2): needs a lumped
    /// sink (`sink_dynamics`, or one in the base).
    Joule,
    /// A constant camera offset, K (needs `/ambient`).
    CameraBias,
}

/// The names [`FitParam::from_str`] accepts.
pub const FIT_PARAM_NAMES: &str =
    "conductivity, gain, gain_cooling, sink_conductance, loss, sink_dynamics, joule, camera_bias";

impl FromStr for FitParam {
    type Err = CalibError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Ok(match s.trim() {
            "conductivity" => FitParam::Conductivity,
            "gain" => FitParam::Gain,
            "gain_cooling" => FitParam::GainCooling,
            "sink_conductance" => FitParam::SinkConductance,
            "loss" => FitParam::Loss,
            "sink_dynamics" => FitParam::SinkDynamics,
            "joule" => FitParam::Joule,
            "camera_bias" => FitParam::CameraBias,
            other => {
                return Err(CalibError::UnknownParameter {
                    name: other.to_string(),
                    allowed: FIT_PARAM_NAMES,
                });
            }
        })
    }
}

impl FitParam {
    /// Parses a comma-separated list such as `"conductivity,gain,loss"`.
    pub fn parse_list(s: &str) -> Result<Vec<FitParam>, CalibError> {
        let mut out: Vec<FitParam> = Vec::new();
        for name in s.split(',').filter(|x| !x.trim().is_empty()) {
            let p: FitParam = name.parse()?;
            if !out.contains(&p) {
                out.push(p);
            }
        }
        Ok(out)
    }

    /// The default set: conductivity, gain, sink_conductance, loss.
    pub fn defaults() -> Vec<FitParam> {
        vec![FitParam::Conductivity, FitParam::Gain, FitParam::SinkConductance, FitParam::Loss]
    }
}

/// Options of [`calibrate`] and [`evaluate`], with documented defaults.
#[derive(Debug, Clone)]
pub struct CalibrateOptions {
    /// What to fit. Default [`FitParam::defaults`].
    pub fit: Vec<FitParam>,
    /// Frames used for the fit, `[start, end]` s. Default: all.
    pub window_s: Option<[f64; 2]>,
    /// Frames used for validation only, `[start, end]` s. Default: none.
    pub validate_s: Option<[f64; 2]>,
    /// Fit grid (nx, ny). Default 40 x 40: against a recording of an
    /// 80 x 80 model, gains and k come out within 0.6 %; on 20 x 20 (against
    /// 40 x 40) they are biased by 2-3 %. The reduced model has about 100
    /// modes on any grid, so the grid costs little beyond the model builds.
    pub grid: [usize; 2],
    /// Fit every pixel that lies wholly on the plate as well as the 16
    /// measurement points, averaged in blocks of `pixel_bin` x `pixel_bin`
    /// pixels (FIT % is still reported for the 16 points). Much more
    /// information on how the losses are spread (h against g_p); costs
    /// about (1 + outputs / 16) times more. Default false.
    pub pixels_all: bool,
    /// Block size for `pixels_all`, pixels. Default 4 (on the 52-pixel
    /// PHELP plate: 169 blocks of 7.7 mm).
    pub pixel_bin: usize,
    /// Use every n-th usable frame of each window. Default 1.
    pub frame_stride: usize,
    /// Starting values and the values of everything not fitted (material
    /// density and specific heat, edge loss, parameters left out of `fit`).
    /// The plate size and the patch layout always come from the recording.
    /// Default [`RigParams::default`].
    pub base: Option<RigParams>,
    /// Outer iterations at most. Default 40.
    pub max_iterations: usize,
    /// Stop when every Jacobian column's cosine with the residual is below
    /// this. Default 1e-6.
    pub gradient_tol: f64,
    /// Stop when the Gauss-Newton step would lower the cost by less than
    /// this many noise variances s^2 (a chi-square change: the step is then
    /// about sqrt(this) standard errors in the worst direction). Default 0.05.
    pub step_tol_chi2: f64,
    /// Stop when three accepted steps in a row each lower the cost by less
    /// than this many noise variances s^2 (a chi-square change). Along a
    /// direction the data barely determine (h against the g_p with the 16
    /// points) the iteration otherwise creeps on for dozens of steps, each
    /// gaining a fraction of a chi-square unit. Default 0.5.
    pub cost_tol_chi2: f64,
    /// Forward-difference step in the log parameters. Default 1e-4.
    pub fd_step: f64,
    /// The reduced model's options. Default [`ReducedParams::default`].
    pub reduced: ReducedParams,
    /// Run the independent model evaluations (the finite-difference
    /// columns, the gain columns' responses) in parallel on the caller's
    /// rayon pool, and the products over all residuals in blocks of rows. Default true.
    pub parallel: bool,
    /// Estimate the discretization error of the fit grid and include it in
    /// every standard uncertainty and interval: the fit is repeated on a
    /// grid of half the resolution, started from the optimum, and with the
    /// model's second-order convergence (errors ~ dx^2 + dy^2) the error of
    /// the fit grid's optimum is estimated as the difference of the two
    /// optima divided by (h_coarse^2 / h_fit^2 - 1) = 3, for each of the 16
    /// g_p and gains at least their family's root-mean-square. With the whole
    /// plate in the fit (`pixels_all`) the statistical errors are so small
    /// that this term dominates them; without it the intervals would cover
    /// the truth of a finer-grid recording far less than 95 % of the time.
    /// Costs a few more model evaluations. Default true (ignored on grids
    /// coarser than 8 x 8).
    pub grid_error: bool,
    /// With the sink node fitted (`sink_dynamics`), start the outer
    /// iteration from a staged fit: the plate's parameters with the sink
    /// held, a scan of the sink's time constant and conductance, joint fits
    /// from the best scan points and from the base's values, the lowest
    /// cost kept (the module `starts`; every start is in the report's
    /// `starts`). From the base's values alone the iteration ends in a
    /// poor local minimum on many warming-sink recordings (3 of 4 in
    /// validation/calibration/results-fine-dynamic-20-23.md). Costs about
    /// four thinned fits more. Default true.
    pub staged_sink_fit: bool,
    /// Raised by another thread (a Ctrl-C in Python), the calibration stops
    /// at its next model evaluation with [`CalibError::Cancelled`]: a fit
    /// left running after its caller gave up would hold the cores for
    /// minutes. Default None.
    pub cancel: Option<Arc<AtomicBool>>,
}

impl Default for CalibrateOptions {
    fn default() -> Self {
        Self {
            fit: FitParam::defaults(),
            window_s: None,
            validate_s: None,
            grid: [40, 40],
            pixels_all: false,
            pixel_bin: 4,
            frame_stride: 1,
            base: None,
            max_iterations: 40,
            gradient_tol: 1e-6,
            step_tol_chi2: 0.05,
            cost_tol_chi2: 0.5,
            fd_step: 1e-4,
            reduced: ReducedParams::default(),
            parallel: true,
            grid_error: true,
            staged_sink_fit: true,
            cancel: None,
        }
    }
}

fn check_options(o: &CalibrateOptions) -> Result<(), CalibError> {
    let bad = |option, found: String, allowed: &str| CalibError::InvalidOption {
        option,
        found,
        allowed: allowed.to_string(),
    };
    if !(1..=400).contains(&o.grid[0]) || !(1..=400).contains(&o.grid[1]) {
        return Err(bad("grid", format!("{} x {}", o.grid[0], o.grid[1]), "nx, ny integers 1..400"));
    }
    if o.pixel_bin == 0 {
        return Err(bad("pixel_bin", "0".into(), "an integer >= 1"));
    }
    if o.frame_stride == 0 {
        return Err(bad("frame_stride", "0".into(), "an integer >= 1"));
    }
    if !(o.fd_step > 0.0 && o.fd_step <= 0.1) {
        return Err(bad("fd_step", o.fd_step.to_string(), "0 < step <= 0.1"));
    }
    for (name, v) in [
        ("gradient_tol", o.gradient_tol),
        ("step_tol_chi2", o.step_tol_chi2),
        ("cost_tol_chi2", o.cost_tol_chi2),
    ] {
        if !(v >= 0.0 && v.is_finite()) {
            return Err(bad(name, v.to_string(), "a finite value >= 0"));
        }
    }
    Ok(())
}

/// The base rig with the recording's geometry.
fn base_rig(o: &CalibrateOptions, data: &Data) -> RigParams {
    let mut rig = o.base.clone().unwrap_or_default();
    rig.plate = data.plate;
    rig.patches.centres_m = Some(data.patch_centres_m.to_vec());
    rig.patches.size_m = data.patch_size_m;
    rig.patches.actuator = ActuatorModel::Linear;
    let amb = data.ambient_ref_c.unwrap_or(rig.losses.ambient_c);
    rig.losses.ambient_c = amb;
    // The sink starts at ambient: the model predicts deviations from rest.
    rig.sink = match rig.sink {
        Sink::Lumped { capacity_j_per_k, conductance_to_ambient_w_per_k, .. } => {
            Sink::Lumped { capacity_j_per_k, conductance_to_ambient_w_per_k, initial_c: None }
        }
        Sink::Constant { .. } if o.fit.contains(&FitParam::SinkDynamics) => Sink::Lumped {
            capacity_j_per_k: DEFAULT_SINK_CAPACITY_J_PER_K,
            conductance_to_ambient_w_per_k: DEFAULT_SINK_TO_AMBIENT_W_PER_K,
            initial_c: None,
        },
        Sink::Constant { .. } => Sink::Constant { temperature_c: amb },
    };
    rig
}

/// Starting sink capacity for `sink_dynamics` when the base has a constant
/// sink: an aluminium block of about a kilogram, J/K.
const DEFAULT_SINK_CAPACITY_J_PER_K: f64 = 900.0;
/// Starting sink conductance to ambient: a finned block on a fan, W/K.
const DEFAULT_SINK_TO_AMBIENT_W_PER_K: f64 = 3.0;

fn load(path: &Path, o: &CalibrateOptions) -> Result<Data, CalibError> {
    check_options(o)?;
    let spec = LoadSpec {
        window: o.window_s,
        validate: o.validate_s,
        grid: o.grid,
        pixels_all: o.pixels_all,
        pixel_bin: o.pixel_bin,
        frame_stride: o.frame_stride,
    };
    let data = data::load(path, &spec)?;
    let rows = data.fit.n_frames() * data.n_out();
    let bytes = rows as f64 * 8.0 * 2.0 * (N_PATCHES * 3 + 8) as f64;
    if bytes > 8e9 {
        return Err(CalibError::InvalidOption {
            option: if o.pixels_all { "pixels_all" } else { "window" },
            found: format!("{} frames x {} outputs = {rows} residuals", data.fit.n_frames(), data.n_out()),
            allowed: "at most about 2e7 residuals (raise `frame_stride`)".into(),
        });
    }
    Ok(data)
}

fn stats(data: &Data, fs: &FrameSet, yhat: &[f64], offsets: Vec<f64>) -> FitStats {
    let n_out = data.n_out();
    let sc = scores(&fs.y, yhat, n_out, N_PATCHES.min(n_out));
    FitStats {
        window_s: fs.window,
        interval_starts_s: fs
            .global_interval
            .iter()
            .map(|&g| data.interval_starts_s[g].max(fs.window[0]))
            .collect(),
        frames: fs.n_frames(),
        fit_percent: sc.fit_percent,
        rmse_k: sc.rmse_total_k,
        rmse_per_point_k: sc.rmse_k,
        interval_offsets_c: offsets,
    }
}

/// FIT % and RMSE of the given parameters on a recording, with only the
/// camera offsets (one per FFC interval) fitted: what a calibration's
/// result should be compared with, e.g. the true parameters of a
/// synthetic recording. Uses the options' windows, grid and pixels; `fit`
/// and the iteration settings are ignored. The plate geometry comes from
/// the recording; the gains from `params.patches`.
pub fn evaluate(
    path: impl AsRef<Path>,
    params: &RigParams,
    options: &CalibrateOptions,
) -> Result<Evaluation, CalibError> {
    series::evaluate_given(path.as_ref(), params, options)
}

/// Calibrates the plate model against the recording at `path`.
///
/// Errors name the file or the option: a recording that cannot be read, one
/// with no commands or too few usable frames, a window outside the data,
/// an unknown or unsupported parameter, an option out of range. A gain
/// whose channel the commands never excite (or a camera bias without
/// `/ambient`) is not an error: the report lists it as unidentified, with
/// a warning, and the parameter file keeps the base value.
pub fn calibrate(
    path: impl AsRef<Path>,
    options: &CalibrateOptions,
) -> Result<CalibrationReport, CalibError> {
    let start = Instant::now();
    let path = path.as_ref();
    let data = load(path, options)?;
    check_cancel(options.cancel.as_deref())?;
    let setup = setup::setup(options, &data, base_rig(options, &data));
    let pb = problem(options, &data, &setup);
    let sol = solve(options, &data, &pb, &setup)?;
    Ok(assemble::report(path, options, &data, &pb, setup, &sol, || start.elapsed().as_secs_f64()))
}

/// The calibration problem on `data`'s grid.
fn problem<'a>(o: &CalibrateOptions, data: &'a Data, setup: &Setup) -> Problem<'a> {
    Problem {
        data,
        base: setup.base.clone(),
        grid: data.grid,
        reduced: o.reduced.clone(),
        layout: setup.layout.clone(),
        par: Par::Seq,
        parallel: o.parallel,
        fd_step: o.fd_step,
        cancel: o.cancel.clone(),
    }
}

/// The fit, the covariance at its optimum, and (with
/// [`CalibrateOptions::grid_error`]) the refit on the coarse grid.
fn solve(o: &CalibrateOptions, data: &Data, pb: &Problem<'_>, setup: &Setup) -> Result<Solution, CalibError> {
    let settings = LmSettings {
        max_iterations: o.max_iterations,
        gradient_tol: o.gradient_tol,
        step_tol_chi2: o.step_tol_chi2,
        cost_tol_chi2: o.cost_tol_chi2,
    };
    let (lm, starts) = if o.staged_sink_fit {
        starts::fit_with_starts(pb, setup.theta0.clone(), &settings)?
    } else {
        (solve::fit(pb, setup.theta0.clone(), &settings)?, Vec::new())
    };
    let ev = &lm.eval;
    let cov = covariance::covariance(pb, ev, &lm.d);
    let ge = if o.grid_error && o.grid[0] >= 8 && o.grid[1] >= 8 {
        let coarse = data.on_grid(coarse_cells(o.grid[0]), coarse_cells(o.grid[1]));
        let pb_c = problem(o, &coarse, setup);
        let s_c = LmSettings { max_iterations: GRID_ERROR_ITERATIONS, ..settings };
        let lm_c = solve::fit(&pb_c, ev.theta.clone(), &s_c)?;
        Some(GridError::new(&data.grid, &coarse.grid, &pb.layout, ev, &lm_c.eval))
    } else {
        None
    };
    Ok(Solution { lm, cov, ge, starts })
}
