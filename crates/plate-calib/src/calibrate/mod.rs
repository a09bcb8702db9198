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
//! approximation). Standard errors come from the Jacobian of all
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
//! them apart): g_p come out within about 10 %, h within tens of per cent,
//! with intervals to match, while each patch's whole loss
//! g_p A_p + h A / 16 ([`Derived`]) is within a few per cent. A zero-mean
//! excitation (PRBS of +/-4000) leaves h nearly undetermined: it then
//! follows the model's discretization error to a bound. `pixels_all`
//! adds the information between the points and separates them: on 20
//! such recordings (truth on 80 x 80, parameters drawn in k 120..200,
//! gains 0.5..1.5 W, g_p 100..400, h 5..20; validation/calibration/) k
//! within 0.13 %, gains 0.12 %, g_p 1.2 %, h 3.4 %, the intervals (with
//! the grid error) covering the truth for 96-100 % of each family.
//!
//! # Assumptions
//!
//! The plate is at rest at the ambient temperature when the recording
//! starts (a window that starts later still simulates from the start, so
//! that the commands before it count). The sink stays at ambient. Frame
//! times and command times share one clock.
//!
//! Not implemented: the thermoelectric actuator model, conductivity
//! fields, priors on the parameters, weights per output.

mod data;
mod engine;
mod linalg;
mod model;
mod series;

use std::path::Path;
use std::str::FromStr;
use std::time::Instant;

use faer::Par;
use plate_io::ParamsFile;
use plate_model::{ActuatorModel, N_PATCHES, PerPatch, RigParams, Sink};
use plate_solver::ReducedParams;
use serde::{Deserialize, Serialize};

pub use crate::error::CalibError;
pub use engine::StopReason;
pub use series::{FittedSeries, ResidualMap, WindowSeries, fitted_series};

use data::{Data, FrameSet, LoadSpec};
use engine::{Layout, LmSettings, Nl, Problem, gains_with, predict_with_offsets, scores};
use model::Side;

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
    /// A constant camera offset, K (needs `/ambient`).
    CameraBias,
}

/// The names [`FitParam::from_str`] accepts.
pub const FIT_PARAM_NAMES: &str =
    "conductivity, gain, gain_cooling, sink_conductance, loss, sink_dynamics, camera_bias";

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
        }
    }
}

/// Whether a reported value was fitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EstimateStatus {
    /// Fitted; `std` and `ci95` are set.
    Fitted,
    /// Not fitted: the base value, used as given.
    Fixed,
    /// Asked for but not identifiable from this recording: no value.
    Unidentified,
}

/// One parameter's value, standard error and 95 % confidence interval.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// The value (None when unidentified).
    pub value: Option<f64>,
    /// Standard uncertainty (fitted values only): the statistical standard
    /// error combined with the estimated discretization error of the fit
    /// grid, sqrt(se^2 + grid_error^2).
    pub std: Option<f64>,
    /// 95 % confidence interval [lo, hi] (fitted values only), value
    /// +/- 1.96 std; for the log-parametrized k, g_p, h and the sink it is
    /// exp(ln v +/- 1.96 std(ln v)).
    pub ci95: Option<[f64; 2]>,
    /// The estimated discretization error of the fit grid, in the value's
    /// units (see [`CalibrateOptions::grid_error`]), when estimated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grid_error: Option<f64>,
    /// Fitted, fixed or unidentified.
    pub status: EstimateStatus,
}

impl Estimate {
    fn fixed(v: f64) -> Self {
        Estimate { value: Some(v), std: None, ci95: None, grid_error: None, status: EstimateStatus::Fixed }
    }
    fn unidentified() -> Self {
        Estimate {
            value: None,
            std: None,
            ci95: None,
            grid_error: None,
            status: EstimateStatus::Unidentified,
        }
    }
    /// A linear parameter with statistical variance `var` and grid error `bias`.
    fn linear(v: f64, var: f64, bias: Option<f64>) -> Self {
        let s = (var + bias.map_or(0.0, |b| b * b)).sqrt();
        let ci = s.is_finite().then_some([v - 1.96 * s, v + 1.96 * s]);
        Estimate {
            value: Some(v),
            std: s.is_finite().then_some(s),
            ci95: ci,
            grid_error: bias.map(f64::abs),
            status: EstimateStatus::Fitted,
        }
    }
    /// A log-parametrized one: variance and grid error of ln v.
    fn log(v: f64, var_log: f64, bias_log: Option<f64>) -> Self {
        let s = (var_log + bias_log.map_or(0.0, |b| b * b)).sqrt();
        let ci = s.is_finite().then_some([v * (-1.96 * s).exp(), v * (1.96 * s).exp()]);
        Estimate {
            value: Some(v),
            std: s.is_finite().then_some(v * s),
            ci95: ci,
            grid_error: bias_log.map(|b| v * b.abs()),
            status: EstimateStatus::Fitted,
        }
    }
}

/// The estimated parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Parameters {
    /// Plate conductivity k, W/(m K).
    pub conductivity_w_per_m_k: Estimate,
    /// Face loss h, W/(m^2 K).
    pub loss_w_per_m2_k: Estimate,
    /// Heating gains G_p (also cooling unless `gain_cooling_w` is given), W.
    pub gain_w: Vec<Estimate>,
    /// Cooling gains G_p-, W, when fitted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain_cooling_w: Option<Vec<Estimate>>,
    /// Plate-to-sink conductances g_p, W/(m^2 K).
    pub sink_conductance_w_per_m2_k: Vec<Estimate>,
    /// Camera bias, K, when asked for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_bias_k: Option<Estimate>,
    /// Ambient (and sink) temperature, deg C: the first FFC interval's
    /// offset (which includes any camera bias), or the recording's
    /// `/ambient` at the start.
    pub ambient_c: Estimate,
    /// Heat capacity of the lumped sink node, J/K, when the model has one
    /// (`sink_dynamics` fitted, or a lumped sink in the base).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sink_capacity_j_per_k: Option<Estimate>,
    /// The lumped sink node's conductance to ambient, W/K, when the model has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sink_conductance_to_ambient_w_per_k: Option<Estimate>,
}

/// Combinations of the parameters that the data determine better than
/// the parameters themselves.
///
/// With the 16 measurement points the face loss h and the sink
/// conductances g_p are strongly anti-correlated: heat leaves a patch's
/// neighbourhood either way, and only the spread of the losses between the
/// points tells them apart. What each patch loses in all is well
/// determined.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Derived {
    /// g_p A_p + h A / 16: the loss conductance of patch p and its share of
    /// the plate's faces, W/K.
    pub patch_loss_w_per_k: Vec<Estimate>,
    /// sum_p g_p A_p + h A: the plate's whole loss conductance, W/K.
    pub total_loss_w_per_k: Estimate,
}

/// Correlations of the fitted parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Correlation {
    /// Parameter names (`conductivity_w_per_m_k`, `gain_w[3]`, ...).
    pub names: Vec<String>,
    /// The correlation matrix, row by row (NaN where a variance is infinite).
    pub matrix: Vec<Vec<f64>>,
}

/// Goodness of fit on one window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitStats {
    /// The window, s.
    pub window_s: [f64; 2],
    /// Frames used.
    pub frames: usize,
    /// FIT % = 100 (1 - ||y - y_model|| / ||y - mean y||) per measurement point.
    pub fit_percent: Vec<f64>,
    /// RMSE over the 16 points, K.
    pub rmse_k: f64,
    /// RMSE per point, K.
    pub rmse_per_point_k: Vec<f64>,
    /// Start of each FFC interval of the window, s.
    pub interval_starts_s: Vec<f64>,
    /// The camera offset fitted for each FFC interval of the window
    /// (deg C: the ambient level plus bias and FFC steps).
    pub interval_offsets_c: Vec<f64>,
}

/// What [`calibrate`] found.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CalibrationReport {
    /// The recording.
    pub recording: String,
    /// The parameters.
    pub parameters: Parameters,
    /// Well-determined combinations of the parameters.
    pub derived: Derived,
    /// Correlations of the fitted parameters.
    pub correlation: Correlation,
    /// Fit window statistics.
    pub fit: FitStats,
    /// Validation window statistics (physics fixed at the fit, offsets
    /// re-fitted per FFC interval of the window).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub validation: Option<FitStats>,
    /// Whether the outer iteration found a minimum.
    pub converged: bool,
    /// Why it stopped.
    pub stop_reason: StopReason,
    /// Outer iterations.
    pub iterations: usize,
    /// Model evaluations (full ones and finite-difference ones).
    pub evaluations: usize,
    /// Wall time of the whole calibration, s.
    pub wall_s: f64,
    /// Residual standard deviation sqrt(RSS / (n - p)), K.
    pub noise_std_k: f64,
    /// Number of residuals n and parameters p.
    pub n_residuals: usize,
    /// Number of parameters, nuisance offsets included.
    pub n_parameters: usize,
    /// Fit grid (nx, ny).
    pub grid: [usize; 2],
    /// Modes of the reduced model at the optimum.
    pub reduced_dim: usize,
    /// Outputs fitted (16, or more with `pixels_all`).
    pub outputs: usize,
    /// FFC intervals in the fit window.
    pub ffc_intervals: usize,
    /// Frames left out because an FFC was in progress.
    pub ffc_frames_excluded: usize,
    /// What the caller should know: unidentified parameters, parameters at
    /// a bound, options that were ignored.
    pub warnings: Vec<String>,
    /// The fitted parameter file (the recording's camera mapping included).
    #[serde(skip)]
    pub params_file: ParamsFile,
}

/// Goodness of fit of given parameters (see [`evaluate`]).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Evaluation {
    /// Fit window statistics.
    pub fit: FitStats,
    /// Validation window statistics.
    pub validation: Option<FitStats>,
}

/// Standard error of ln v above which a fitted value is reported as
/// poorly determined (its 95 % interval spans more than a factor 2 either way).
const POORLY_DETERMINED_STD_LOG: f64 = 0.35;

/// LM iterations of the half-resolution fit of [`CalibrateOptions::grid_error`]
/// (it starts next to its optimum).
const GRID_ERROR_ITERATIONS: usize = 3;

/// Cells of the coarse grid of [`CalibrateOptions::grid_error`] along an
/// axis of `n`: half. (Measured on the PHELP layout: a 30 x 30 grid against
/// the 40 x 40 fit, whose cells do not line up with the patch edges, gives
/// an erratic estimate; 20 x 20 gives one about 3 times the true error of
/// the 40 x 40 fit against an 80 x 80 truth, conservative but steady.)
fn coarse_cells(n: usize) -> usize {
    n / 2
}

/// The estimated discretization error of the fit grid's optimum.
struct GridError {
    /// Of each nonlinear parameter (log units).
    theta: Vec<f64>,
    /// Of each gain column (W), where both fits kept it.
    coef: Vec<Option<f64>>,
}

impl GridError {
    /// From the optima on the fit grid and on the coarse one: errors
    /// ~ dx^2 + dy^2, so the fit grid's is their difference over
    /// (h_coarse^2 / h_fit^2 - 1).
    ///
    /// Within a family of 16 (the g_p, the heating gains, the cooling
    /// gains) each member's estimate is then raised to at least the
    /// family's root-mean-square (relative, for the gains): the magnitude
    /// over the family is steady, the split between members is not. (On a
    /// dynamic-sink recording, against the 40 x 40 fit's true error, that
    /// of the 80 x 80 fit to the same data: the cooling gains' errors were
    /// all +0.02..+0.11 %, their estimates 0.002..0.21 %, rms 0.092 %
    /// against the true 0.065 %, and 9 of 16 below the true error.)
    fn new(
        fine: &plate_model::Grid,
        coarse: &plate_model::Grid,
        layout: &Layout,
        ev: &engine::Eval,
        ev_c: &engine::Eval,
    ) -> Self {
        let h2 = |g: &plate_model::Grid| g.dx_m * g.dx_m + g.dy_m * g.dy_m;
        let denom = h2(coarse) / h2(fine) - 1.0;
        let mut theta: Vec<f64> = ev.theta.iter().zip(&ev_c.theta).map(|(a, b)| (a - b) / denom).collect();
        let mut coef: Vec<Option<f64>> = (0..ev.ls.coef.len())
            .map(|c| {
                (!ev.dropped.contains(&c) && !ev_c.dropped.contains(&c))
                    .then(|| (ev.ls.coef[c] - ev_c.ls.coef[c]) / denom)
            })
            .collect();
        let floor = |v: f64, rms: f64| v.signum() * v.abs().max(rms);
        let sinks: Vec<usize> = (0..theta.len()).filter(|&i| matches!(layout.nl[i], Nl::Sink(_))).collect();
        let rms_sink = rms(sinks.iter().map(|&i| theta[i]));
        for &i in &sinks {
            theta[i] = floor(theta[i], rms_sink);
        }
        for side in [Side::Both, Side::Heating, Side::Cooling] {
            let members: Vec<usize> = (0..coef.len())
                .filter(|&c| layout.cols[c].1 == side && coef[c].is_some() && ev.ls.coef[c] != 0.0)
                .collect();
            let rel = rms(members.iter().filter_map(|&c| coef[c].map(|b| b / ev.ls.coef[c])));
            for &c in &members {
                coef[c] = coef[c].map(|b| floor(b, rel * ev.ls.coef[c].abs()));
            }
        }
        GridError { theta, coef }
    }
}

/// Root-mean-square of `v` (0 when empty).
fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x * x, n + 1));
    if n == 0 { 0.0 } else { (s / n as f64).sqrt() }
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
    let o = options;
    let data = load(path, o)?;
    let base = base_rig(o, &data);
    let fit = |p: FitParam| o.fit.contains(&p);
    let mut warnings = Vec::new();

    // Nonlinear parameters.
    let mut nl = Vec::new();
    if fit(FitParam::Conductivity) {
        nl.push(Nl::Conductivity);
    }
    if fit(FitParam::SinkConductance) {
        nl.extend((0..N_PATCHES).map(Nl::Sink));
    }
    if fit(FitParam::Loss) {
        nl.push(Nl::Loss);
    }
    if fit(FitParam::SinkDynamics) {
        nl.extend([Nl::SinkCapacity, Nl::SinkToAmbient]);
    }
    let theta0: Vec<f64> = nl
        .iter()
        .map(|&p| {
            let [lo, hi] = engine::bounds(p);
            p.value(&base).clamp(lo, hi).ln()
        })
        .collect();

    // Gain columns.
    let (mut heat, mut cool) = (base.patches.heating_gains_w(), base.patches.cooling_gains_w());
    let shared = fit(FitParam::Gain) && !fit(FitParam::GainCooling) && base.patches.gain_cooling_w.is_none();
    let mut wanted: Vec<(usize, Side)> = Vec::new();
    for p in 0..N_PATCHES {
        if shared {
            wanted.push((p, Side::Both));
            heat[p] = 0.0;
            cool[p] = 0.0;
            continue;
        }
        if fit(FitParam::Gain) {
            wanted.push((p, Side::Heating));
            heat[p] = 0.0;
        }
        if fit(FitParam::GainCooling) {
            wanted.push((p, Side::Cooling));
            cool[p] = 0.0;
        }
    }
    let (cols, unexcited) = engine::excited(&data, &wanted);
    let col_name = |&(p, side): &(usize, Side)| match side {
        Side::Cooling => format!("gain_cooling_w[{p}]"),
        _ => format!("gain_w[{p}]"),
    };
    for c in &unexcited {
        let what = match c.1 {
            Side::Both => "never driven",
            Side::Heating => "never driven positive",
            Side::Cooling => "never driven negative",
        };
        warnings.push(format!(
            "{}: channel {} is {what} up to the end of the fit window: unidentified (the parameter file keeps the base value)",
            col_name(c),
            c.0
        ));
    }
    let layout = Layout { nl: nl.clone(), cols: cols.clone(), fixed: (heat, cool) };
    let parallel = o.parallel;
    let pb = Problem {
        data: &data,
        base: base.clone(),
        grid: data.grid,
        reduced: o.reduced.clone(),
        layout,
        par: Par::Seq,
        parallel,
        fd_step: o.fd_step,
    };
    let settings = LmSettings {
        max_iterations: o.max_iterations,
        gradient_tol: o.gradient_tol,
        step_tol_chi2: o.step_tol_chi2,
        cost_tol_chi2: o.cost_tol_chi2,
    };
    let lm = engine::fit(&pb, theta0, &settings)?;
    let ev = &lm.eval;
    for &c in &ev.dropped {
        warnings.push(format!(
            "{}: its response is a combination of the others' on this recording: unidentified (the parameter file keeps the base value)",
            col_name(&cols[c])
        ));
    }
    let cov = engine::covariance(&pb, ev, &lm.d);
    let ge = if o.grid_error && o.grid[0] >= 8 && o.grid[1] >= 8 {
        let coarse = data.on_grid(coarse_cells(o.grid[0]), coarse_cells(o.grid[1]));
        let pb_c = Problem {
            data: &coarse,
            base: base.clone(),
            grid: coarse.grid,
            reduced: o.reduced.clone(),
            layout: pb.layout.clone(),
            par: Par::Seq,
            parallel,
            fd_step: o.fd_step,
        };
        let s_c = LmSettings { max_iterations: GRID_ERROR_ITERATIONS, ..settings };
        let lm_c = engine::fit(&pb_c, ev.theta.clone(), &s_c)?;
        Some(GridError::new(&data.grid, &coarse.grid, &pb.layout, ev, &lm_c.eval))
    } else {
        None
    };
    let n_th = nl.len();

    // Predictions and offsets.
    let mut gains = gains_with(&pb.layout, &ev.ls.coef);
    let n_out = data.n_out();
    let (yhat, offsets) = predict_with_offsets(&pb, &ev.modal, &ev.prop, &data.fit, &gains);
    let fit_stats = stats(&data, &data.fit, &yhat, offsets.clone());
    let validation = data.validate.as_ref().map(|fs| {
        let (yh, off) = predict_with_offsets(&pb, &ev.modal, &ev.prop, fs, &gains);
        stats(&data, fs, &yh, off)
    });

    // Estimates.
    let theta = &ev.theta;
    let var = |i: usize| cov.cov[(i, i)];
    let nl_est = |p: Nl| -> Option<Estimate> {
        nl.iter()
            .position(|&q| q == p)
            .map(|i| Estimate::log(theta[i].exp(), var(i), ge.as_ref().map(|g| g.theta[i])))
    };
    let bound_hits: Vec<(Nl, f64)> = nl
        .iter()
        .zip(theta)
        .filter_map(|(&p, &t)| {
            let [lo, hi] = engine::bounds(p);
            let v = t.exp();
            ((v - lo).abs() <= 1e-6 * lo || (v - hi).abs() <= 1e-6 * hi).then_some((p, v))
        })
        .collect();
    let k_est =
        nl_est(Nl::Conductivity).unwrap_or_else(|| Estimate::fixed(base.material.conductivity_w_per_m_k));
    let h_est = nl_est(Nl::Loss).unwrap_or_else(|| Estimate::fixed(base.losses.loss_w_per_m2_k));
    let lumped = matches!(base.sink, Sink::Lumped { .. });
    let sink_est = |p: Nl| lumped.then(|| nl_est(p).unwrap_or_else(|| Estimate::fixed(p.value(&base))));
    let (sink_c_est, sink_g_est) = (sink_est(Nl::SinkCapacity), sink_est(Nl::SinkToAmbient));
    let g_est: Vec<Estimate> = (0..N_PATCHES)
        .map(|p| {
            nl_est(Nl::Sink(p))
                .unwrap_or_else(|| Estimate::fixed(base.patches.sink_conductance_w_per_m2_k.get(p)))
        })
        .collect();
    let base_heat = base.patches.heating_gains_w();
    let base_cool = base.patches.cooling_gains_w();
    let col_est = |p: usize, side: Side| -> Option<Estimate> {
        let matches = |s: Side| match side {
            Side::Cooling => s == Side::Cooling,
            _ => s == Side::Both || s == Side::Heating,
        };
        if let Some(c) = cols.iter().position(|&(q, s)| q == p && matches(s)) {
            if ev.dropped.contains(&c) {
                return Some(Estimate::unidentified());
            }
            let bias = ge.as_ref().and_then(|g| g.coef[c]);
            return Some(Estimate::linear(ev.ls.coef[c], var(n_th + c), bias));
        }
        unexcited.iter().any(|&(q, s)| q == p && matches(s)).then(Estimate::unidentified)
    };
    let gain_est: Vec<Estimate> = (0..N_PATCHES)
        .map(|p| col_est(p, Side::Heating).unwrap_or_else(|| Estimate::fixed(base_heat[p])))
        .collect();
    let gain_cool_est: Option<Vec<Estimate>> = fit(FitParam::GainCooling).then(|| {
        (0..N_PATCHES)
            .map(|p| col_est(p, Side::Cooling).unwrap_or_else(|| Estimate::fixed(base_cool[p])))
            .collect()
    });
    // Unidentified gains keep the base value in the parameter file.
    for p in 0..N_PATCHES {
        if gain_est[p].value.is_none() {
            gains.0[p] = base_heat[p];
            if shared {
                gains.1[p] = base_cool[p];
            }
        }
        if let Some(gc) = &gain_cool_est
            && gc[p].value.is_none()
        {
            gains.1[p] = base_cool[p];
        }
    }

    // Offsets: the first interval's, with its variance
    // s^2 / N + xbar^T Cov xbar (the centred regressors make the interval
    // mean and the slopes uncorrelated).
    let offset_var = |j: usize| -> f64 {
        let dim = cov.cov.nrows();
        let xbar: Vec<f64> = (0..dim).map(|i| cov.means[i][j]).collect();
        let mut q = 0.0;
        for a in 0..dim {
            for b in 0..dim {
                let c = cov.cov[(a, b)];
                if xbar[a] != 0.0 && xbar[b] != 0.0 {
                    q += xbar[a] * c * xbar[b];
                }
            }
        }
        cov.s2 / cov.counts[j] + q
    };
    let ambient_est = match data.ambient_ref_c {
        Some(t) => Estimate::fixed(t),
        None => Estimate::linear(offsets[0], offset_var(0), None),
    };
    let bias_est = fit(FitParam::CameraBias).then(|| match data.ambient_ref_c {
        None => {
            warnings.push(
                "camera_bias: without /ambient the camera bias and the ambient level are the same constant: \
                 unidentified (ambient_c holds their sum)"
                    .into(),
            );
            Estimate::unidentified()
        }
        Some(t_ref) => match data.fit.global_interval.first() {
            Some(0) => Estimate::linear(offsets[0] - t_ref, offset_var(0), None),
            _ => {
                warnings.push(
                    "camera_bias: the fit window does not include the frames before the first FFC: unidentified"
                        .into(),
                );
                Estimate::unidentified()
            }
        },
    });
    for &(p, v) in &bound_hits {
        warnings.push(format!("{} = {v} is at its bound: its interval is not meaningful", p.name()));
    }
    // A log-parametrized value the data pin down only to a factor of 2 or
    // worse: it is reported, but the user should not read it as measured.
    for (i, &p) in nl.iter().enumerate() {
        // As in the reported interval: the grid error included.
        let s_log = (var(i) + ge.as_ref().map_or(0.0, |g| g.theta[i] * g.theta[i])).sqrt();
        // A value at its bound has its own warning.
        if s_log.is_finite() && s_log > POORLY_DETERMINED_STD_LOG && !bound_hits.iter().any(|b| b.0 == p) {
            let v = theta[i].exp();
            let hint = match p {
                Nl::Loss | Nl::Sink(_) if !o.pixels_all => {
                    " (with the 16 points the face loss and the sink conductances trade off: try --pixels all)"
                }
                _ => "",
            };
            warnings.push(format!(
                "{} = {v:.4}: poorly determined by this recording, 95 % interval {:.3} .. {:.3} (a factor {:.1} either way){hint}",
                p.name(),
                v * (-1.96 * s_log).exp(),
                v * (1.96 * s_log).exp(),
                (1.96 * s_log).exp()
            ));
        }
    }

    // Derived losses: linear combinations of g_p and h, with the covariance
    // of ln g_p, ln h taken to their own units.
    let area = base.plate.area_m2();
    let patch_area = data.patch_size_m[0] * data.patch_size_m[1];
    let idx_h = nl.iter().position(|&q| q == Nl::Loss);
    let h_val = h_est.value.unwrap_or(base.losses.loss_w_per_m2_k);
    let combo = |weights: &[(Option<usize>, f64)], value: f64| -> Estimate {
        if weights.iter().all(|w| w.0.is_none()) {
            return Estimate::fixed(value);
        }
        let mut v = 0.0;
        for &(a, wa) in weights {
            for &(b, wb) in weights {
                if let (Some(a), Some(b)) = (a, b) {
                    v += wa * wb * theta[a].exp() * theta[b].exp() * cov.cov[(a, b)];
                }
            }
        }
        // The grid error of the combination: that of each term, in its own units.
        let bias = ge.as_ref().map(|g| {
            weights.iter().filter_map(|&(a, w)| a.map(|a| w * theta[a].exp() * g.theta[a])).sum::<f64>()
        });
        Estimate::linear(value, v, bias)
    };
    let g_vals: Vec<f64> = g_est.iter().map(|e| e.value.unwrap_or(0.0)).collect();
    let patch_loss: Vec<Estimate> = (0..N_PATCHES)
        .map(|p| {
            let ig = nl.iter().position(|&q| q == Nl::Sink(p));
            combo(
                &[(ig, patch_area), (idx_h, area / N_PATCHES as f64)],
                g_vals[p] * patch_area + h_val * area / N_PATCHES as f64,
            )
        })
        .collect();
    let mut tot_w: Vec<(Option<usize>, f64)> =
        (0..N_PATCHES).map(|p| (nl.iter().position(|&q| q == Nl::Sink(p)), patch_area)).collect();
    tot_w.push((idx_h, area));
    let total_loss = combo(&tot_w, g_vals.iter().sum::<f64>() * patch_area + h_val * area);
    let derived = Derived { patch_loss_w_per_k: patch_loss, total_loss_w_per_k: total_loss };

    // Correlations of the fitted parameters.
    let mut names: Vec<String> = nl.iter().map(|p| p.name()).collect();
    names.extend(cols.iter().map(col_name));
    let dim = names.len();
    let matrix: Vec<Vec<f64>> = (0..dim)
        .map(|a| {
            (0..dim)
                .map(|b| {
                    let c = cov.cov[(a, b)] / (cov.cov[(a, a)] * cov.cov[(b, b)]).sqrt();
                    if c.is_finite() { c } else { f64::NAN }
                })
                .collect()
        })
        .collect();

    // The parameter file.
    let ambient_c = ambient_est.value.unwrap_or(base.losses.ambient_c);
    let mut rig = engine::rig_for(&base, &nl, theta);
    rig.losses.ambient_c = ambient_c;
    if let Sink::Constant { temperature_c } = &mut rig.sink {
        *temperature_c = ambient_c;
    }
    rig.patches.gain_w = PerPatch::Each(gains.0.to_vec());
    rig.patches.gain_cooling_w = (fit(FitParam::GainCooling) || base.patches.gain_cooling_w.is_some())
        .then(|| PerPatch::Each(gains.1.to_vec()));
    let mut prov = toml::Table::new();
    prov.insert("producer".into(), "plate-calib calibrate".into());
    prov.insert("recording".into(), path.display().to_string().into());
    prov.insert(
        "grid".into(),
        toml::Value::Array(vec![(o.grid[0] as i64).into(), (o.grid[1] as i64).into()]),
    );
    prov.insert("converged".into(), lm.stop.converged().into());
    prov.insert("rmse_k".into(), fit_stats.rmse_k.into());
    let params_file = ParamsFile { rig, camera: Some(data.mapping.clone()), provenance: Some(prov) };

    Ok(CalibrationReport {
        recording: path.display().to_string(),
        parameters: Parameters {
            conductivity_w_per_m_k: k_est,
            loss_w_per_m2_k: h_est,
            gain_w: gain_est,
            gain_cooling_w: gain_cool_est,
            sink_conductance_w_per_m2_k: g_est,
            camera_bias_k: bias_est,
            ambient_c: ambient_est,
            sink_capacity_j_per_k: sink_c_est,
            sink_conductance_to_ambient_w_per_k: sink_g_est,
        },
        derived,
        correlation: Correlation { names, matrix },
        fit: fit_stats,
        validation,
        converged: lm.stop.converged(),
        stop_reason: lm.stop,
        iterations: lm.iterations,
        evaluations: lm.evaluations,
        wall_s: start.elapsed().as_secs_f64(),
        noise_std_k: cov.s2.sqrt(),
        n_residuals: ev.ls.resid.len(),
        n_parameters: cov.n_params,
        grid: o.grid,
        reduced_dim: ev.modal.r,
        outputs: n_out,
        ffc_intervals: data.fit.n_int,
        ffc_frames_excluded: data.ffc_frames_excluded,
        warnings,
        params_file,
    })
}
