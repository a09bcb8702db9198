//! What a finished (or stopped) run reports.

use plate_model::N_PATCHES;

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

impl RunSummary {
    /// Nothing run yet: no frame, no step, peaks below any temperature.
    pub(crate) fn empty() -> Self {
        Self {
            simulated_s: 0.0,
            stopped_early: false,
            final_points_c: [f64::NAN; N_PATCHES],
            peak_points_c: [f64::NEG_INFINITY; N_PATCHES],
            tracking_rms_k: None,
            pumped_heat_j: 0.0,
            frames: 0,
            steps: 0,
        }
    }
}
