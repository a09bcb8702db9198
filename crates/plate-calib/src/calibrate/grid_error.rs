//! The discretization error of the fit grid, estimated by a refit on a
//! grid of half the resolution ([`super::CalibrateOptions::grid_error`]).

use super::engine::{Eval, Layout, Nl};
use super::model::Side;

/// LM iterations of the half-resolution fit of [`super::CalibrateOptions::grid_error`]
/// (it starts next to its optimum).
pub(crate) const GRID_ERROR_ITERATIONS: usize = 3;

/// Cells of the coarse grid of [`super::CalibrateOptions::grid_error`] along an
/// axis of `n`: half. (Measured on the PHELP layout: a 30 x 30 grid against
/// the 40 x 40 fit, whose cells do not line up with the patch edges, gives
/// an erratic estimate; 20 x 20 gives one about 3 times the true error of
/// the 40 x 40 fit against an 80 x 80 truth, conservative but steady.)
pub(crate) fn coarse_cells(n: usize) -> usize {
    n / 2
}

/// The estimated discretization error of the fit grid's optimum.
pub(crate) struct GridError {
    /// Of each nonlinear parameter (log units).
    pub theta: Vec<f64>,
    /// Of each gain column (W), where both fits kept it.
    pub coef: Vec<Option<f64>>,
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
    pub(crate) fn new(
        fine: &plate_model::Grid,
        coarse: &plate_model::Grid,
        layout: &Layout,
        ev: &Eval,
        ev_c: &Eval,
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
