//! The outer iteration of the variable projection: the plate problem as a
//! [`LeastSquaresProblem`] for the crate's one Levenberg-Marquardt solver
//! ([`crate::lm`]), started from the optimum of a thinned problem (with the
//! sink node fitted, [`super::starts`] chooses the start).

use super::CalibError;
use super::data::Data;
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

/// A point of the outer iteration: the evaluation, its coordinates in the
/// iteration's parametrization, and the derivatives once the solver asked
/// for them.
pub(crate) struct Point {
    eval: Eval,
    x: Vec<f64>,
    derivs: Option<Derivs>,
}

/// The projected problem on ln k, ln g_p, ln h and the sink node's
/// ln (C / G), ln G, with the statistical tests in units of the noise
/// variance s^2 = cost / (m - p).
///
/// The sink node is iterated on in its time constant and conductance
/// rather than its capacity and conductance: the data determine
/// tau = C / G well and the scale of C, G and the Joule heat together only
/// weakly, so that in (ln tau, ln G) the weak direction is one coordinate,
/// which Marquardt's diagonal scaling lets the step follow; in (ln C,
/// ln G) it is a diagonal, which the damping of both coordinates holds back.
struct Projected<'p, 'a> {
    pb: &'p Problem<'a>,
    /// Degrees of freedom m - p (nonlinear, gains, offsets), at least 1.
    dof: f64,
    /// Positions of ln C and ln G, when the sink node is fitted.
    sink: Option<(usize, usize)>,
}

impl Projected<'_, '_> {
    /// The iteration's coordinates of theta (ln C replaced by ln C - ln G).
    fn to_x(&self, theta: &[f64]) -> Vec<f64> {
        let mut x = theta.to_vec();
        if let Some((ic, ig)) = self.sink {
            x[ic] = theta[ic] - theta[ig];
        }
        x
    }

    /// theta of the iteration's coordinates, within theta's bounds.
    fn to_theta(&self, x: &[f64]) -> Vec<f64> {
        let mut theta = x.to_vec();
        if let Some((ic, ig)) = self.sink {
            let [lo, hi] = bounds(Nl::SinkCapacity);
            theta[ic] = (x[ic] + x[ig]).clamp(lo.ln(), hi.ln());
        }
        theta
    }
}

impl LeastSquaresProblem for Projected<'_, '_> {
    type Point = Point;
    type Error = CalibError;

    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let (mut lo, mut hi): (Vec<f64>, Vec<f64>) = self
            .pb
            .layout
            .nl
            .iter()
            .map(|&p| {
                let [a, b] = bounds(p);
                (a.ln(), b.ln())
            })
            .unzip();
        if let Some((ic, ig)) = self.sink {
            // ln tau spans what the boxes of ln C and ln G allow; theta is
            // clamped to C's box ([`Self::to_theta`]).
            lo[ic] -= hi[ig];
            hi[ic] -= lo[ig];
        }
        (lo, hi)
    }

    fn evaluate(&self, x: &[f64]) -> Result<Point, CalibError> {
        let eval = self.pb.eval(&self.to_theta(x))?;
        let x = self.to_x(&eval.theta);
        Ok(Point { eval, x, derivs: None })
    }

    fn x<'q>(&self, point: &'q Point) -> &'q [f64] {
        &point.x
    }

    fn cost(&self, point: &Point) -> f64 {
        point.eval.cost
    }

    fn normal_equations(&self, point: &mut Point) -> Result<Option<(Vec<f64>, Vec<f64>)>, CalibError> {
        if point.derivs.is_none() {
            point.derivs = Some(self.pb.derivatives(&point.eval)?);
        }
        Ok(point.derivs.as_ref().map(|d| {
            let (h, g) = normal_equations(&point.eval.ls, d);
            match self.sink {
                Some(s) => to_time_constant(h, g, s),
                None => (h, g),
            }
        }))
    }

    fn cost_unit(&self, point: &Point) -> f64 {
        point.eval.cost / self.dof
    }
}

/// The normal equations in theta (row-major `h`, gradient `g`) carried to
/// the coordinates with ln tau = ln C - ln G in place of ln C: theta =
/// T^-1 x with T^-1 = I + e_c e_g^T, so the Jacobian's column g becomes
/// J_g + J_c (the others stay): H_x = T^-T H T^-1, g_x = T^-T g.
fn to_time_constant(mut h: Vec<f64>, mut g: Vec<f64>, (ic, ig): (usize, usize)) -> (Vec<f64>, Vec<f64>) {
    let n = g.len();
    // Row ig += row ic, then column ig += column ic.
    for k in 0..n {
        h[ig * n + k] += h[ic * n + k];
    }
    for k in 0..n {
        h[k * n + ig] += h[k * n + ic];
    }
    g[ig] += g[ic];
    (h, g)
}

/// The problem thinned to every [`WARM_STRIDE`]-th fit frame, when the fit
/// window has enough frames for it to pay.
pub(crate) fn warm_problem(pb: &Problem<'_>) -> Option<Data> {
    (!pb.layout.nl.is_empty() && pb.data.fit.n_frames() >= WARM_MIN_FRAMES)
        .then(|| pb.data.thinned(WARM_STRIDE))
}

/// [`levenberg_marquardt`], started from the optimum of the same problem on
/// every [`WARM_STRIDE`]-th frame: that problem costs a fraction of the
/// full one per iteration (fewer residuals and time steps; the model
/// builds stay) and its optimum lies within a few standard errors of the
/// full one's, so that the full iteration needs only one or two steps.
/// The evaluations of both are counted. One start (`theta0`): with the sink
/// node fitted, [`super::starts::fit_with_starts`] chooses it.
pub(crate) fn fit(pb: &Problem<'_>, theta0: Vec<f64>, s: &LmSettings) -> Result<LmResult, CalibError> {
    let Some(thin) = warm_problem(pb) else {
        return levenberg_marquardt(pb, theta0, s);
    };
    let warm = levenberg_marquardt(&pb.clone_on(&thin), theta0.clone(), s)?;
    let start = if warm.eval.cost.is_finite() { warm.eval.theta } else { theta0 };
    let mut lm = levenberg_marquardt(pb, start, s)?;
    lm.evaluations += warm.evaluations;
    Ok(lm)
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
    let sink = super::starts::sink_indices(&pb.layout.nl);
    let problem = Projected { pb, dof, sink };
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
    let x0 = problem.to_x(&ev0.theta);
    let rep = solver.minimize_from(&problem, Point { eval: ev0, x: x0, derivs: None })?;
    let mut evaluations = 1 + rep.evaluations + n * rep.linearizations;
    let Point { eval, derivs, .. } = rep.point;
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
#[allow(clippy::unwrap_used)]
mod tests {

    use plate_model::{Method, PerPatch, Scenario, Sink};

    use super::*;
    use crate::calibrate::{CalibrateOptions, FitParam, base_rig, load, problem, setup};

    /// With the Joule heat fitted (a linear column) beside the sink node,
    /// the gradient the iteration uses is the projected cost's: a central
    /// difference of the cost in each nonlinear parameter agrees with it.
    /// (The derivatives once left the Joule column's response out: the
    /// gradient was then off in every parameter and no step lowered the
    /// cost.)
    #[test]
    fn the_gradient_with_the_joule_heat_fitted_is_the_costs() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("joule.h5");
        let mut s = Scenario::default();
        s.grid.nx = 16;
        s.grid.ny = 16;
        s.solver.method = Method::Reduced;
        s.camera.noise_std_k = 0.05;
        s.run.duration_s = 240.0;
        s.sink =
            Sink::Lumped { capacity_j_per_k: 200.0, conductance_to_ambient_w_per_k: 1.5, initial_c: None };
        s.patches.joule_w_at_full_duty = PerPatch::All(0.8);
        s.inputs = vec![plate_test_kit::prbs(4000.0, 0.0, 9)];
        plate_test_kit::record_frames(&s, &path, "joule test", "2026-01-01T00:00:00Z");

        let fit = vec![
            FitParam::Conductivity,
            FitParam::Gain,
            FitParam::Loss,
            FitParam::SinkDynamics,
            FitParam::Joule,
        ];
        let o = CalibrateOptions { grid: [12, 12], fit, ..CalibrateOptions::default() };
        let data = load(&path, &o).unwrap();
        let st = setup::setup(&o, &data, base_rig(&o, &data));
        let pb = problem(&o, &data, &st);
        // Away from the optimum (the nominal start), where the Joule
        // column's coefficient is far from 0.
        let ev = pb.eval(&st.theta0).unwrap();
        let joule = pb.fitted_joule_w(&ev.ls.coef).unwrap();
        assert!(joule.abs() > 0.1, "the Joule column is fitted: {joule}");
        let d = pb.derivatives(&ev).unwrap();
        let (_, g) = super::super::engine::normal_equations(&ev.ls, &d);
        let h = 1e-4;
        for (k, &gk) in g.iter().enumerate() {
            let at = |dx: f64| {
                let mut t = st.theta0.clone();
                t[k] += dx;
                pb.eval(&t).unwrap().cost
            };
            // The gradient of cost / 2.
            let fd = (at(h) - at(-h)) / (4.0 * h);
            assert!(
                (gk - fd).abs() <= 0.02 * fd.abs().max(1e-3 * ev.cost),
                "{:?}: gradient {gk}, central difference {fd}",
                pb.layout.nl[k]
            );
        }
    }

    /// The normal equations carried to ln tau are those of the Jacobian
    /// J T^-1 formed directly.
    #[test]
    fn the_time_constant_coordinates_transform_the_normal_equations() {
        // A 4 x 3 Jacobian (parameters: k, ln C, ln G) and a residual.
        let j = [[1.0, 0.5, -0.2], [0.3, 2.0, 1.0], [-1.0, 0.1, 0.7], [0.4, -0.6, 0.2]];
        let r = [0.1, -0.3, 0.2, 0.05];
        let normal = |j: &[[f64; 3]; 4]| {
            let mut h = vec![0.0; 9];
            let mut g = vec![0.0; 3];
            for a in 0..3 {
                for b in 0..3 {
                    h[a * 3 + b] = (0..4).map(|i| j[i][a] * j[i][b]).sum();
                }
                g[a] = (0..4).map(|i| j[i][a] * r[i]).sum();
            }
            (h, g)
        };
        let (h, g) = normal(&j);
        let (hx, gx) = to_time_constant(h, g, (1, 2));
        let mut jx = j;
        for row in &mut jx {
            row[2] += row[1];
        }
        let (hd, gd) = normal(&jx);
        for (a, b) in hx.iter().zip(&hd).chain(gx.iter().zip(&gd)) {
            assert!((a - b).abs() < 1e-12, "{hx:?} vs {hd:?}, {gx:?} vs {gd:?}");
        }
    }
}
