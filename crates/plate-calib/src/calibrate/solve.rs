//! The outer iteration of the variable projection: the plate problem as a
//! [`LeastSquaresProblem`] for the crate's one Levenberg-Marquardt solver
//! ([`crate::lm`]), started from the optimum of a thinned problem and,
//! with the sink node fitted, from several sink time constants.

use super::CalibError;
use super::engine::{Derivs, Eval, Nl, Problem, bounds, normal_equations};
use crate::lm::{Damping, LeastSquaresProblem, LevenbergMarquardt, StopReason};

/// Settings of the outer iteration (see [`super::CalibrateOptions`]).
#[derive(Debug, Clone, Copy)]
pub(crate) struct LmSettings {
    pub max_iterations: usize,
    pub gradient_tol: f64,
    pub step_tol_chi2: f64,
    pub cost_tol_chi2: f64,
}

/// The result of the outer iteration.
pub(crate) struct LmResult {
    pub eval: Eval,
    /// Derivatives at the optimum.
    pub d: Derivs,
    pub stop: StopReason,
    pub iterations: usize,
    /// Model evaluations: full ones and finite-difference ones.
    pub evaluations: usize,
}

/// Consecutive small accepted steps that stop the iteration.
const COST_TOL_STEPS: usize = 3;

/// Fit frames per frame of the thinned problem that [`fit`] starts on.
pub(crate) const WARM_STRIDE: usize = 8;

/// Fewest fit frames for which [`fit`] starts on a thinned problem.
const WARM_MIN_FRAMES: usize = 64 * WARM_STRIDE;

/// A point of the outer iteration: the evaluation, and the derivatives
/// once the solver asked for them.
pub(crate) struct Point {
    eval: Eval,
    derivs: Option<Derivs>,
}

/// The projected problem on ln k, ln g_p, ln h and the sink node's ln C,
/// ln G, with the statistical tests in units of the noise variance
/// s^2 = cost / (m - p).
struct Projected<'p, 'a> {
    pb: &'p Problem<'a>,
    /// Degrees of freedom m - p (nonlinear, gains, offsets), at least 1.
    dof: f64,
}

impl LeastSquaresProblem for Projected<'_, '_> {
    type Point = Point;
    type Error = CalibError;

    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        self.pb
            .layout
            .nl
            .iter()
            .map(|&p| {
                let [a, b] = bounds(p);
                (a.ln(), b.ln())
            })
            .unzip()
    }

    fn evaluate(&self, x: &[f64]) -> Result<Point, CalibError> {
        Ok(Point { eval: self.pb.eval(x)?, derivs: None })
    }

    fn x<'q>(&self, point: &'q Point) -> &'q [f64] {
        &point.eval.theta
    }

    fn cost(&self, point: &Point) -> f64 {
        point.eval.cost
    }

    fn normal_equations(&self, point: &mut Point) -> Result<Option<(Vec<f64>, Vec<f64>)>, CalibError> {
        if point.derivs.is_none() {
            point.derivs = Some(self.pb.derivatives(&point.eval)?);
        }
        Ok(point.derivs.as_ref().map(|d| normal_equations(&point.eval.ls, d)))
    }

    fn cost_unit(&self, point: &Point) -> f64 {
        point.eval.cost / self.dof
    }
}

/// [`levenberg_marquardt`], started from the optimum of the same problem on
/// every [`WARM_STRIDE`]-th frame: that problem costs a fraction of the
/// full one per iteration (fewer residuals and time steps; the model
/// builds stay) and its optimum lies within a few standard errors of the
/// full one's, so that the full iteration needs only one or two steps.
/// The evaluations of both are counted.
pub(crate) fn fit(pb: &Problem<'_>, theta0: Vec<f64>, s: &LmSettings) -> Result<LmResult, CalibError> {
    if pb.layout.nl.is_empty() || pb.data.fit.n_frames() < WARM_MIN_FRAMES {
        return levenberg_marquardt(pb, theta0, s);
    }
    let thin = pb.data.thinned(WARM_STRIDE);
    let pb_thin = Problem {
        data: &thin,
        base: pb.base.clone(),
        grid: pb.grid,
        reduced: pb.reduced.clone(),
        layout: pb.layout.clone(),
        par: pb.par,
        parallel: pb.parallel,
        fd_step: pb.fd_step,
        cancel: pb.cancel.clone(),
    };
    // The thinned problem from each start; the lowest cost wins.
    let mut best: Option<LmResult> = None;
    let mut evaluations = 0;
    for t0 in sink_starts(&pb.layout.nl, &theta0) {
        let warm = levenberg_marquardt(&pb_thin, t0, s)?;
        evaluations += warm.evaluations;
        if warm.eval.cost.is_finite() && best.as_ref().is_none_or(|b| warm.eval.cost < b.eval.cost) {
            best = Some(warm);
        }
    }
    let start = best.map_or(theta0, |b| b.eval.theta);
    let mut lm = levenberg_marquardt(pb, start, s)?;
    lm.evaluations += evaluations;
    Ok(lm)
}

/// Time constants C / G of the sink node that [`fit`] starts from, s: a
/// start far from the truth can send the capacity to its bound (a sink so
/// heavy it stays at ambient: a plateau where the capacity's gradient
/// vanishes; seen in 6 of 20 dynamic datasets with the 16 points).
const SINK_START_TAUS_S: [f64; 4] = [30.0, 100.0, 300.0, 1000.0];

/// `theta0`, and with the sink node fitted, `theta0` with its capacity
/// set for each of [`SINK_START_TAUS_S`] at the start's conductance.
fn sink_starts(nl: &[Nl], theta0: &[f64]) -> Vec<Vec<f64>> {
    let ic = nl.iter().position(|&p| p == Nl::SinkCapacity);
    let ig = nl.iter().position(|&p| p == Nl::SinkToAmbient);
    let (Some(ic), Some(ig)) = (ic, ig) else { return vec![theta0.to_vec()] };
    let [lo, hi] = bounds(Nl::SinkCapacity);
    let mut out = vec![theta0.to_vec()];
    for tau in SINK_START_TAUS_S {
        let mut t = theta0.to_vec();
        t[ic] = (tau * theta0[ig].exp()).clamp(lo, hi).ln();
        if (t[ic] - theta0[ic]).abs() > 0.1 {
            out.push(t);
        }
    }
    out
}

/// Levenberg-Marquardt (Nielsen's damping update, Marquardt's diagonal
/// scaling with a floor of 1e-12 of the largest element) on the projected
/// residual, within the log bounds; the derivatives at the optimum are
/// returned for the covariance.
pub(crate) fn levenberg_marquardt(
    pb: &Problem<'_>,
    theta0: Vec<f64>,
    s: &LmSettings,
) -> Result<LmResult, CalibError> {
    let n = theta0.len();
    // Parameters: the nonlinear ones, the kept gain columns and the offsets
    // (the gain count is that of the start's solve).
    let ev0 = pb.eval(&theta0)?;
    let m = ev0.ls.resid.len();
    let p_total = n + ev0.ls.ncols() + pb.data.fit.n_int;
    let dof = (m.saturating_sub(p_total)).max(1) as f64;
    let problem = Projected { pb, dof };
    let solver = LevenbergMarquardt {
        max_iterations: s.max_iterations,
        damping: Damping::Nielsen { initial: 1e-3 },
        max_trials: 30,
        diagonal_floor: 1e-12,
        hold_at_bounds: false,
        gradient_tol: Some(s.gradient_tol),
        gradient_step_tol: Some(s.step_tol_chi2),
        small_decrease: Some((s.cost_tol_chi2, COST_TOL_STEPS)),
        relative_tol: None,
        zero_step: 1e-12,
        negligible_step: None,
    };
    let rep = solver.minimize_from(&problem, Point { eval: ev0, derivs: None })?;
    let mut evaluations = 1 + rep.evaluations + n * rep.linearizations;
    let Point { eval, derivs } = rep.point;
    let d = match derivs {
        Some(d) => d,
        None => {
            // No linearization at the last point (its last step stopped the
            // iteration, or nothing is nonlinear): the covariance needs one.
            evaluations += n;
            pb.derivatives(&eval)?
        }
    };
    Ok(LmResult { eval, d, stop: rep.stop, iterations: rep.iterations, evaluations })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// With the sink node fitted the warm start also tries each time
    /// constant at the start's conductance; without it, the start alone.
    #[test]
    fn sink_starts_span_the_time_constants() {
        let nl = [Nl::Conductivity, Nl::SinkCapacity, Nl::SinkToAmbient];
        let theta0 = [150f64.ln(), 900f64.ln(), 3f64.ln()];
        let starts = sink_starts(&nl, &theta0);
        assert_eq!(starts[0], theta0.to_vec());
        // tau 300 s at G = 3 W/K is the start's own capacity: not repeated.
        let taus: Vec<f64> = starts[1..].iter().map(|t| (t[1] - t[2]).exp()).collect();
        assert_eq!(taus.len(), 3);
        for (tau, want) in taus.iter().zip([30.0, 100.0, 1000.0]) {
            assert!((tau - want).abs() < 1e-9 * want, "{taus:?}");
        }
        assert!(starts.iter().all(|t| t[0] == theta0[0] && t[2] == theta0[2]));
        assert_eq!(sink_starts(&nl[..1], &theta0[..1]), vec![theta0.to_vec()[..1].to_vec()]);
    }
}
