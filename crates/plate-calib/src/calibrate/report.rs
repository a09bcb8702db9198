//! What a calibration returns: every value with its uncertainty, the
//! well-determined combinations, the correlations and the goodness of fit.

use plate_io::ParamsFile;
use serde::{Deserialize, Serialize};

use super::StopReason;
#[cfg(doc)]
use super::{CalibrateOptions, calibrate, evaluate};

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
    pub(crate) fn fixed(v: f64) -> Self {
        Estimate { value: Some(v), std: None, ci95: None, grid_error: None, status: EstimateStatus::Fixed }
    }
    pub(crate) fn unidentified() -> Self {
        Estimate {
            value: None,
            std: None,
            ci95: None,
            grid_error: None,
            status: EstimateStatus::Unidentified,
        }
    }
    /// A linear parameter with statistical variance `var` and grid error `bias`.
    pub(crate) fn linear(v: f64, var: f64, bias: Option<f64>) -> Self {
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
    pub(crate) fn log(v: f64, var_log: f64, bias_log: Option<f64>) -> Self {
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
    /// The Joule heat per module at full duty, W, when `joule` is fitted
    /// (the parameter file's `patches.joule_w_at_full_duty`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joule_w_at_full_duty: Option<Estimate>,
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

/// One start of the outer iteration with the sink node fitted, and where
/// its fit on the thinned problem ended (see `calibrate::starts`): the
/// report lists every start, the chosen one (lowest cost) marked.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StartOutcome {
    /// How the start was made: "nominal start" (the base's values), or the
    /// plate stage followed by a point of the sink scan.
    pub label: String,
    /// The start's sink time constant C / G, s.
    pub start_sink_time_constant_s: f64,
    /// The start's sink conductance to ambient, W/K.
    pub start_sink_conductance_to_ambient_w_per_k: f64,
    /// The fit's sink time constant, s.
    pub end_sink_time_constant_s: f64,
    /// The fit's sink conductance to ambient, W/K.
    pub end_sink_conductance_to_ambient_w_per_k: f64,
    /// Root-mean-square residual of the fit on the problem the starts are
    /// compared on (every 8th frame of long windows), K.
    pub rmse_k: f64,
    /// Why its iteration stopped.
    pub stop_reason: StopReason,
    /// Its iterations.
    pub iterations: usize,
    /// Whether the full fit continued from this one (the lowest cost).
    pub chosen: bool,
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
    /// With the sink node fitted: every start of the staged fit and its
    /// outcome, the chosen one marked (empty otherwise).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub starts: Vec<StartOutcome>,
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
    /// The fitted parameters this recording does not determine (named in
    /// `warnings` too): those at a bound of their range, those whose 95 %
    /// interval spans more than a factor 2 either way, and those of the
    /// sink's capacity, conductance to ambient and Joule heat that the data
    /// cannot tell apart (correlation beyond 0.95 in magnitude).
    #[serde(default)]
    pub poorly_determined: Vec<String>,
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
