//! Separable nonlinear least squares for `K / (T s^alpha + 1) e^(-L s)`
//! driven by piecewise-constant inputs.
//!
//! The data are one or more segments, each a series of samples `(t, y)` and
//! the jumps `(t_k, du_k)` of the input, all on the segment's own clock, with
//! the system at rest before its first jump. By linearity and time
//! invariance the model output is the superposition of step responses,
//!
//! ```text
//! y_model(t) = K sum_k du_k S(t - t_k - L; T, alpha),
//! ```
//!
//! `S` the unit step response: for the fractional models the implicit
//! Grünwald-Letnikov one on a uniform grid ([`StepTable::fractional`], so the
//! result is exactly the GL simulation of the zero-order-hold input when the
//! jumps lie on the grid, interpolated linearly when they do not), for the
//! first-order model the exact `1 - e^(-t/T)`. One table per trial
//! parameter set, whatever the number of jumps and samples.
//!
//! `K` enters linearly and is eliminated (variable projection, Golub and
//! Pereyra 1973, with Kaufman's 1975 Jacobian): for given `(T, alpha, L)` it
//! is the least-squares `K = <m, y> / <m, m>`, `m` the response with
//! `K = 1`. The remaining parameters `(ln T, alpha, L)` are found by
//! Levenberg-Marquardt (Marquardt's diagonal scaling) within bounds, started
//! from the best point of a coarse grid over `(alpha, T, L)`.

use crate::error::CalibError;
use crate::fractional::{FoModel, StepTable};
use crate::lm::{Damping, LeastSquaresProblem, LevenbergMarquardt, StopReason};

/// Which model family to fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelKind {
    /// `K / (T s^alpha + 1)`, no delay (the PHELP paper's Table 2).
    #[default]
    Fo,
    /// `K e^(-L s) / (T s + 1)`: first order plus dead time, `alpha = 1`.
    Fopdt,
    /// `K e^(-L s) / (T s^alpha + 1)`.
    FoDelay,
}

impl std::str::FromStr for ModelKind {
    type Err = String;

    /// `fo`, `fopdt` or `fo-delay` (`twin identify --model`); the error says what is allowed.
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "fo" => Ok(ModelKind::Fo),
            "fopdt" => Ok(ModelKind::Fopdt),
            "fo-delay" => Ok(ModelKind::FoDelay),
            _ => Err("allowed: fo, fopdt, fo-delay".into()),
        }
    }
}

impl ModelKind {
    fn has_alpha(self) -> bool {
        !matches!(self, ModelKind::Fopdt)
    }
    fn has_delay(self) -> bool {
        !matches!(self, ModelKind::Fo)
    }
}

/// One stretch of data with the system at rest before its first input jump.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SegmentData {
    /// Sample times, s, on the segment's clock (0 = segment start).
    pub times_s: Vec<f64>,
    /// Output samples, baseline removed.
    pub y: Vec<f64>,
    /// Input jumps `(time_s, change)` on the same clock, in time order; the
    /// input is 0 before the first.
    pub jumps: Vec<(f64, f64)>,
}

/// Settings of [`fit_segments`]; every default is stated on its field.
#[derive(Debug, Clone, PartialEq)]
pub struct FitSettings {
    /// Lower bound of `alpha` (default 0.3).
    pub alpha_min: f64,
    /// Upper bound of `alpha` (default 1.2).
    pub alpha_max: f64,
    /// Upper bound of the delay `L`, s (default: a quarter of the longest
    /// segment, at most 60 s).
    pub max_delay_s: Option<f64>,
    /// Grid step of the Grünwald-Letnikov step response, s (default: half
    /// the median sample interval, coarsened if needed so that the grid has
    /// at most [`FitSettings::max_grid_points`] points).
    pub grid_step_s: Option<f64>,
    /// Largest grid of the step response (default 12 000 points: about
    /// 0.06 s per table with its derivatives).
    pub max_grid_points: usize,
    /// Levenberg-Marquardt iteration limit (default 100).
    pub max_iterations: usize,
}

impl Default for FitSettings {
    fn default() -> Self {
        FitSettings {
            alpha_min: 0.3,
            alpha_max: 1.2,
            max_delay_s: None,
            grid_step_s: None,
            max_grid_points: 12_000,
            max_iterations: 100,
        }
    }
}

/// The outcome of a fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitResult {
    /// The fitted model (`alpha = 1` for FOPDT, `L = 0` for `fo`).
    pub model: FoModel,
    /// `100 (1 - ||y - y_model|| / ||y - mean(y)||)` over all samples.
    pub fit_percent: f64,
    /// True if Levenberg-Marquardt stopped on its convergence test (relative
    /// cost decrease below 1e-10 and a scaled step below 1e-7) rather than on
    /// the iteration limit, with a well-defined gain.
    pub converged: bool,
    /// True if the optimum lies on a bound of `T` (1e-3 or 1e7) or of
    /// `alpha`: the data do not determine the model (an output that does not
    /// respond, a drift the model explains by an endless ramp) or want an
    /// order outside the bounds. The delay's bound `L = 0` does not count.
    pub at_bound: bool,
    /// Levenberg-Marquardt iterations taken.
    pub iterations: usize,
    /// Root-mean-square residual, output unit.
    pub rms_residual: f64,
    /// Number of samples fitted.
    pub samples: usize,
    /// Grid step of the step response used, s (0 for FOPDT).
    pub grid_step_s: f64,
}

/// Grids larger than this are first fitted on a 4 times coarser grid.
const COARSE_FROM_POINTS: usize = 2000;

/// Nonlinear parameters: `[ln T, alpha, L]` (unused ones stay fixed).
type Params = [f64; 3];

#[derive(Clone, Copy)]
struct Problem<'a> {
    segs: &'a [SegmentData],
    kind: ModelKind,
    h: f64,
    n_grid: usize,
    lo: Params,
    hi: Params,
    free: [bool; 3],
    n_samples: usize,
}

/// Model response with `K = 1` and its derivatives with respect to the
/// three nonlinear parameters, for every sample in order.
struct Eval {
    m: Vec<f64>,
    dm: [Vec<f64>; 3],
}

impl Problem<'_> {
    fn table(&self, p: &Params, with_derivatives: bool) -> StepTable {
        let t = p[0].exp();
        match self.kind {
            ModelKind::Fopdt => StepTable::first_order(t, self.h, self.n_grid),
            _ => StepTable::fractional(t, p[1], self.h, self.n_grid, with_derivatives),
        }
    }

    fn evaluate(&self, p: &Params, with_derivatives: bool) -> Eval {
        let table = self.table(p, with_derivatives);
        let t_const = p[0].exp();
        let l = p[2];
        let n = self.n_samples;
        let mut m = Vec::with_capacity(n);
        let mut dm = if with_derivatives {
            [Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n)]
        } else {
            [Vec::new(), Vec::new(), Vec::new()]
        };
        for seg in self.segs {
            for &t in &seg.times_s {
                let mut acc = [0.0; 4];
                for &(tk, du) in &seg.jumps {
                    let tau = t - tk - l;
                    if tau <= 0.0 {
                        break;
                    }
                    let e = table.eval(tau);
                    for (a, v) in acc.iter_mut().zip(e) {
                        *a += du * v;
                    }
                }
                m.push(acc[0]);
                if with_derivatives {
                    dm[0].push(acc[2] * t_const);
                    dm[1].push(acc[3]);
                    dm[2].push(-acc[1]);
                }
            }
        }
        Eval { m, dm }
    }

    fn y(&self) -> impl Iterator<Item = f64> + '_ {
        self.segs.iter().flat_map(|s| s.y.iter().copied())
    }

    /// Least-squares gain and cost `||y - K m||^2` for `m`.
    fn project(&self, m: &[f64]) -> (f64, f64) {
        let (mut my, mut mm, mut yy) = (0.0, 0.0, 0.0);
        for (mi, yi) in m.iter().zip(self.y()) {
            my += mi * yi;
            mm += mi * mi;
            yy += yi * yi;
        }
        if mm <= 0.0 || !mm.is_finite() {
            return (f64::NAN, yy);
        }
        let k = my / mm;
        ((k), (yy - k * my).max(0.0))
    }

    fn cost(&self, p: &Params) -> (f64, f64) {
        let e = self.evaluate(p, false);
        self.project(&e.m)
    }

    fn clamp(&self, p: &mut Params) {
        for i in 0..3 {
            p[i] = p[i].clamp(self.lo[i], self.hi[i]);
        }
    }
}

/// Fits `kind` to the segments; see the module docs.
///
/// Refuses settings out of range and data without samples or jumps.
pub fn fit_segments(
    segments: &[SegmentData],
    kind: ModelKind,
    settings: &FitSettings,
) -> Result<FitResult, CalibError> {
    fit_segments_from(segments, kind, settings, None)
}

/// [`fit_segments`] started from `start` (clamped to the bounds; `K` is
/// ignored, it is eliminated) instead of the best point of the coarse grid:
/// for refits of a model on slightly changed data, as in the alternating
/// fits of [`crate::identify`]. With `start` `None` it is [`fit_segments`].
pub fn fit_segments_from(
    segments: &[SegmentData],
    kind: ModelKind,
    settings: &FitSettings,
    start: Option<&FoModel>,
) -> Result<FitResult, CalibError> {
    check_settings(settings)?;
    let mut n_samples = 0;
    let mut t_max: f64 = 0.0;
    let mut intervals = Vec::new();
    for s in segments {
        if s.times_s.len() != s.y.len() {
            return Err(CalibError::LengthMismatch {
                what: "y",
                found: s.y.len(),
                expected: s.times_s.len(),
            });
        }
        n_samples += s.times_s.len();
        if let (Some(&(t0, _)), Some(&tl)) = (s.jumps.first(), s.times_s.last()) {
            t_max = t_max.max(tl - t0);
        }
        intervals.extend(s.times_s.windows(2).map(|w| w[1] - w[0]).filter(|d| *d > 0.0));
    }
    if n_samples < 4 || t_max <= 0.0 {
        return Err(CalibError::InvalidParameter {
            name: "segments",
            value: n_samples as f64,
            allowed: "at least 4 samples after an input jump",
        });
    }
    intervals.sort_by(f64::total_cmp);
    let dt = intervals.get(intervals.len() / 2).copied().unwrap_or(t_max / n_samples as f64);
    let max_points = settings.max_grid_points.max(100);
    let h = match settings.grid_step_s {
        Some(h) => h,
        None => (0.5 * dt).max(t_max / max_points as f64),
    };
    let n_grid = ((t_max / h).ceil() as usize + 1).max(2);
    let l_max = settings.max_delay_s.unwrap_or((0.25 * t_max).min(60.0)).max(0.0);
    let (a_lo, a_hi) = if kind.has_alpha() { (settings.alpha_min, settings.alpha_max) } else { (1.0, 1.0) };
    let free = [true, kind.has_alpha(), kind.has_delay()];
    let problem = Problem {
        segs: segments,
        kind,
        h,
        n_grid,
        lo: [(1e-3f64).ln(), a_lo, 0.0],
        hi: [(1e7f64).ln(), a_hi, if kind.has_delay() { l_max } else { 0.0 }],
        free,
        n_samples,
    };
    let mut start =
        match start.filter(|m| m.t > 0.0 && m.t.is_finite() && m.alpha.is_finite() && m.l.is_finite()) {
            Some(m) => {
                let mut p = [m.t.ln(), if kind.has_alpha() { m.alpha } else { 1.0 }, m.l];
                problem.clamp(&mut p);
                p
            }
            None => initial_guess(&problem, t_max),
        };
    let mut iterations = 0;
    // Coarse to fine: most iterations on a grid 4 times coarser (16 times
    // cheaper), the last ones on the fine grid.
    if kind != ModelKind::Fopdt && n_grid > COARSE_FROM_POINTS {
        let coarse = Problem { h: 4.0 * h, n_grid: n_grid.div_ceil(4) + 1, ..problem };
        let (p, it, _) = levenberg_marquardt(&coarse, start, settings.max_iterations);
        start = p;
        iterations += it;
    }
    let (p, it, converged) = levenberg_marquardt(&problem, start, settings.max_iterations);
    iterations += it;
    let e = problem.evaluate(&p, false);
    let (k, cost) = problem.project(&e.m);
    let mean = problem.y().sum::<f64>() / n_samples as f64;
    let spread = problem.y().map(|v| (v - mean) * (v - mean)).sum::<f64>().sqrt();
    let fit_percent = 100.0 * (1.0 - cost.sqrt() / spread);
    Ok(FitResult {
        model: FoModel { k, t: p[0].exp(), alpha: p[1], l: p[2] },
        fit_percent,
        converged: converged && k.is_finite(),
        at_bound: (0..2).any(|j| problem.free[j] && (p[j] <= problem.lo[j] || p[j] >= problem.hi[j])),
        iterations,
        rms_residual: (cost / n_samples as f64).sqrt(),
        samples: n_samples,
        grid_step_s: if kind == ModelKind::Fopdt { 0.0 } else { h },
    })
}

fn check_settings(s: &FitSettings) -> Result<(), CalibError> {
    let bad = |name, value, allowed| Err(CalibError::InvalidParameter { name, value, allowed });
    if !(s.alpha_min > 0.0 && s.alpha_min <= s.alpha_max && s.alpha_max < 2.0) {
        return bad("alpha_min", s.alpha_min, "0 < alpha_min <= alpha_max < 2");
    }
    if let Some(l) = s.max_delay_s
        && !(l.is_finite() && l >= 0.0)
    {
        return bad("max_delay_s", l, "a finite delay >= 0 s");
    }
    if let Some(h) = s.grid_step_s
        && !(h.is_finite() && h > 0.0)
    {
        return bad("grid_step_s", h, "a finite step > 0 s");
    }
    Ok(())
}

/// The best point of a coarse grid: alpha in steps of 0.15, the time scale
/// `T^(1/alpha)` over four decades around the data's length, the delay over
/// a few values. Each alpha needs one step response (in time scaled by
/// `T^(1/alpha)`, which makes every T a rescaling of it).
fn initial_guess(pb: &Problem, t_max: f64) -> Params {
    let alphas: Vec<f64> = if pb.kind.has_alpha() {
        let mut v: Vec<f64> = [0.35, 0.5, 0.65, 0.8, 0.95, 1.1]
            .into_iter()
            .filter(|a| (pb.lo[1]..=pb.hi[1]).contains(a))
            .collect();
        if v.is_empty() {
            v.push(0.5 * (pb.lo[1] + pb.hi[1]));
        }
        v
    } else {
        vec![1.0]
    };
    let delays: Vec<f64> = if pb.kind.has_delay() {
        [0.0, 0.01, 0.03, 0.1, 0.3].iter().map(|f| f * pb.hi[2] / 0.3).collect()
    } else {
        vec![0.0]
    };
    // Time scales from t_max / 300 to 10 t_max.
    let scales: Vec<f64> = (0..16).map(|i| t_max / 300.0 * 3000f64.powf(i as f64 / 15.0)).collect();
    let x_max = t_max / scales[0];
    let n = 3000;
    let hx = x_max / n as f64;
    let mut best = (f64::INFINITY, [0.0, 1.0, 0.0]);
    for &a in &alphas {
        let table = if pb.kind.has_alpha() {
            StepTable::fractional(1.0, a, hx, n, false)
        } else {
            StepTable::first_order(1.0, hx, n)
        };
        for &tau in &scales {
            for &l in &delays {
                let mut m = Vec::with_capacity(pb.n_samples);
                for seg in pb.segs {
                    for &t in &seg.times_s {
                        let mut acc = 0.0;
                        for &(tk, du) in &seg.jumps {
                            let x = (t - tk - l) / tau;
                            if x <= 0.0 {
                                break;
                            }
                            acc += du * table.eval(x)[0];
                        }
                        m.push(acc);
                    }
                }
                let (_, cost) = pb.project(&m);
                if cost < best.0 {
                    best = (cost, [a * tau.ln(), a, l]);
                }
            }
        }
    }
    let mut p = best.1;
    pb.clamp(&mut p);
    p
}

/// The fit as a [`LeastSquaresProblem`] in its free parameters (the
/// others stay at `fixed`).
struct Free<'a, 'b> {
    pb: &'a Problem<'b>,
    idx: Vec<usize>,
    fixed: Params,
}

/// A point of [`Free`]: its free parameters, all three, and the cost.
struct FreePoint {
    x: Vec<f64>,
    p: Params,
    cost: f64,
}

impl Free<'_, '_> {
    fn params(&self, x: &[f64]) -> Params {
        let mut p = self.fixed;
        for (&j, &v) in self.idx.iter().zip(x) {
            p[j] = v;
        }
        p
    }
}

impl LeastSquaresProblem for Free<'_, '_> {
    type Point = FreePoint;
    type Error = std::convert::Infallible;

    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (self.idx.iter().map(|&j| self.pb.lo[j]).collect(), self.idx.iter().map(|&j| self.pb.hi[j]).collect())
    }

    fn evaluate(&self, x: &[f64]) -> Result<FreePoint, Self::Error> {
        let p = self.params(x);
        let (_, cost) = self.pb.cost(&p);
        Ok(FreePoint { x: x.to_vec(), p, cost })
    }

    fn x<'p>(&self, point: &'p FreePoint) -> &'p [f64] {
        &point.x
    }

    fn cost(&self, point: &FreePoint) -> f64 {
        point.cost
    }

    /// Kaufman: d(y_model)/dp ~ K (I - m m^T / m^T m) dm/dp; the gradient
    /// of the residual r = y - K m is its negative.
    fn normal_equations(&self, point: &mut FreePoint) -> Result<Option<(Vec<f64>, Vec<f64>)>, Self::Error> {
        let pb = self.pb;
        let e = pb.evaluate(&point.p, true);
        let (k, _) = pb.project(&e.m);
        if !k.is_finite() {
            return Ok(None);
        }
        let mm: f64 = e.m.iter().map(|v| v * v).sum();
        let d: Vec<Vec<f64>> = self
            .idx
            .iter()
            .map(|&j| {
                let dj = &e.dm[j];
                let proj: f64 = dj.iter().zip(&e.m).map(|(a, b)| a * b).sum::<f64>() / mm;
                dj.iter().zip(&e.m).map(|(a, b)| k * (a - proj * b)).collect()
            })
            .collect();
        let r: Vec<f64> = pb.y().zip(&e.m).map(|(yi, mi)| yi - k * mi).collect();
        let nf = d.len();
        let mut a = vec![0.0; nf * nf];
        let mut g = vec![0.0; nf];
        for i in 0..nf {
            g[i] = -d[i].iter().zip(&r).map(|(u, v)| u * v).sum::<f64>();
            for j in 0..=i {
                a[i * nf + j] = d[i].iter().zip(&d[j]).map(|(u, v)| u * v).sum();
                a[j * nf + i] = a[i * nf + j];
            }
        }
        Ok(Some((a, g)))
    }
}

/// Levenberg-Marquardt ([`crate::lm`]) on the projected residual with
/// bounds (parameters at a bound whose step points outward are held for
/// that iteration). Returns the parameters, the iterations and whether a
/// convergence test was met (relative cost decrease below 1e-10 and a
/// step below 1e-7 (1 + |p|), or a rejected step already below 1e-9).
fn levenberg_marquardt(pb: &Problem, start: Params, max_iter: usize) -> (Params, usize, bool) {
    let idx: Vec<usize> = (0..3).filter(|&j| pb.free[j]).collect();
    let free = Free { pb, idx, fixed: start };
    let x0: Vec<f64> = free.idx.iter().map(|&j| start[j]).collect();
    let solver = LevenbergMarquardt {
        max_iterations: max_iter,
        damping: Damping::Factor { initial: 1e-3, down: 0.3, up: 10.0, floor: 1e-12 },
        max_trials: 30,
        diagonal_floor: 0.0,
        hold_at_bounds: true,
        gradient_tol: None,
        gradient_step_tol: None,
        small_decrease: None,
        relative_tol: Some((1e-10, 1e-7)),
        zero_step: 0.0,
        negligible_step: Some(1e-9),
    };
    let Ok(rep) = solver.minimize(&free, &x0);
    // Every way but the iteration limit and a degenerate model ends at a
    // minimum: after 30 rejected trials the damping is beyond 1e6, where
    // the step is negligible.
    let degenerate = rep.stop == StopReason::Degenerate;
    let converged = !degenerate && rep.stop != StopReason::MaxIterations;
    // A degenerate model ends the iteration it was found in.
    (rep.point.p, rep.iterations + usize::from(degenerate), converged)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::special::MittagLeffler;

    /// Steps of +1 and -2 held 60 s each with rests, sampled at 5 Hz, exact response.
    fn segment(response: impl Fn(f64) -> f64) -> SegmentData {
        let jumps = vec![(1.3, 1.0), (61.3, -1.0), (121.3, -2.0), (181.3, 2.0)];
        let times_s: Vec<f64> = (0..1200).map(|i| i as f64 * 0.2).collect();
        let y = times_s.iter().map(|&t| jumps.iter().map(|&(tk, du)| du * response(t - tk)).sum()).collect();
        SegmentData { times_s, y, jumps }
    }

    #[test]
    fn fopdt_recovers_gain_time_constant_and_delay() {
        let (k, t, l) = (1.7, 12.0, 2.4);
        let seg = segment(|tau| if tau > l { k * (1.0 - (-(tau - l) / t).exp()) } else { 0.0 });
        let r = fit_segments(&[seg], ModelKind::Fopdt, &FitSettings::default()).unwrap();
        assert!(r.converged);
        assert!((r.model.k / k - 1.0).abs() < 1e-6, "{r:?}");
        assert!((r.model.t / t - 1.0).abs() < 1e-6, "{r:?}");
        assert!((r.model.l - l).abs() < 1e-5, "{r:?}");
        assert_eq!(r.model.alpha, 1.0);
        assert!(r.fit_percent > 99.999);
    }

    #[test]
    fn fo_delay_recovers_the_delay_of_a_fractional_plant() {
        // Exact (Mittag-Leffler) data, GL fit: the tolerance is the GL bias.
        let (k, t, a, l) = (0.8, 6.0, 0.7, 3.0);
        let ml = MittagLeffler::new(a);
        let seg = segment(|tau| k * ml.step_response(t, tau - l));
        let r = fit_segments(&[seg], ModelKind::FoDelay, &FitSettings::default()).unwrap();
        assert!(r.converged, "{r:?}");
        assert!((r.model.k / k - 1.0).abs() < 0.01, "{r:?}");
        assert!((r.model.t / t - 1.0).abs() < 0.01, "{r:?}");
        assert!((r.model.alpha - a).abs() < 0.005, "{r:?}");
        assert!((r.model.l - l).abs() < 0.05, "{r:?}");
    }

    #[test]
    fn fo_keeps_delay_zero_and_alpha_within_bounds() {
        let seg = segment(|tau| if tau > 0.0 { 1.0 - (-tau / 0.5).exp() } else { 0.0 });
        let s = FitSettings { alpha_min: 0.3, alpha_max: 0.8, ..FitSettings::default() };
        let r = fit_segments(&[seg], ModelKind::Fo, &s).unwrap();
        assert_eq!(r.model.l, 0.0);
        assert!(r.model.alpha <= 0.8 && r.model.alpha >= 0.3, "{r:?}");
    }

    #[test]
    fn refuses_bad_settings_and_empty_data() {
        let bad = FitSettings { alpha_min: 1.5, alpha_max: 1.0, ..FitSettings::default() };
        assert!(fit_segments(&[segment(|_| 0.0)], ModelKind::Fo, &bad).is_err());
        assert!(fit_segments(&[], ModelKind::Fo, &FitSettings::default()).is_err());
    }
}
