//! One Levenberg-Marquardt solver for the crate's nonlinear least squares:
//! the step-response fits of [`crate::fit`] (identification) and the
//! plate model's variable projection in [`crate::calibrate`].
//!
//! As in argmin, the problem and the solver are apart: a
//! [`LeastSquaresProblem`] evaluates the cost `||r||^2` at a point and
//! gives the Gauss-Newton normal equations there (`J^T J` and the gradient
//! `J^T r`, however it forms them: the calibration never forms `J`); the
//! [`LevenbergMarquardt`] value holds the options (damping rule, bounds
//! handling, stopping tests) and returns an [`LmReport`] with the last
//! point, the iterations, the evaluations and the [`StopReason`].
//!
//! The parameters live in a box `[lo, hi]`: every trial point is clamped
//! to it, and with [`LevenbergMarquardt::hold_at_bounds`] a parameter on a
//! bound whose step points outward is left out of that step's solve.

/// A nonlinear least-squares problem in `n` parameters within bounds.
pub trait LeastSquaresProblem {
    /// What an evaluation at a point keeps (the cost, and whatever the
    /// normal equations and the caller need later).
    type Point;
    /// The problem's error.
    type Error;

    /// Lower and upper bounds of every parameter (`n` each).
    fn bounds(&self) -> (Vec<f64>, Vec<f64>);

    /// Evaluates the cost at `x`.
    fn evaluate(&self, x: &[f64]) -> Result<Self::Point, Self::Error>;

    /// The parameters of a point.
    fn x<'p>(&self, point: &'p Self::Point) -> &'p [f64];

    /// The cost `||r||^2` of a point (NaN or infinite for a failed one).
    fn cost(&self, point: &Self::Point) -> f64;

    /// The Gauss-Newton normal equations at a point: `J^T J` (row-major
    /// n x n) and the gradient `J^T r` of `cost / 2`. `None` when the point
    /// has no usable linearization (a degenerate model). The point may
    /// keep what it computes.
    #[allow(clippy::type_complexity)]
    fn normal_equations(&self, point: &mut Self::Point) -> Result<Option<(Vec<f64>, Vec<f64>)>, Self::Error>;

    /// The unit of the statistical stopping tests, e.g. the noise variance
    /// `cost / (m - p)`: see [`LevenbergMarquardt::gradient_step_tol`] and
    /// [`LevenbergMarquardt::small_decrease`]. Default 1.
    fn cost_unit(&self, _point: &Self::Point) -> f64 {
        1.0
    }
}

/// How the damping changes after a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Damping {
    /// Nielsen's rule: after an accepted step with gain ratio rho,
    /// `mu *= max(1/3, 1 - (2 rho - 1)^3)`; after a rejected one
    /// `mu *= nu`, `nu *= 2`.
    Nielsen {
        /// Starting damping.
        initial: f64,
    },
    /// A fixed factor each way: `mu = max(mu * down, floor)` after an
    /// accepted step, `mu *= up` after a rejected one.
    Factor {
        /// Starting damping.
        initial: f64,
        /// Factor after an accepted step (< 1).
        down: f64,
        /// Factor after a rejected step (> 1).
        up: f64,
        /// Smallest damping.
        floor: f64,
    },
}

/// Why the iteration stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The gradient is orthogonal to the residual to within the tolerance.
    GradientTolerance,
    /// The Gauss-Newton step would lower the cost by less than the
    /// tolerance times the noise variance: the parameters are within a
    /// fraction of a standard error of the minimum.
    StepTolerance,
    /// Three accepted steps in a row lowered the cost by less than the
    /// tolerance times the noise variance: statistically, nothing is left
    /// to gain.
    CostTolerance,
    /// An accepted step changed the cost and every parameter by less than
    /// the relative tolerances ([`LevenbergMarquardt::relative_tol`]).
    RelativeTolerance,
    /// A rejected step was already negligible: the point is the minimum
    /// to within [`LevenbergMarquardt::negligible_step`].
    NegligibleStep,
    /// The iteration limit was reached.
    MaxIterations,
    /// No step along the damped direction reduced the cost.
    NoDecrease,
    /// The problem had no linearization at the point (a degenerate model).
    Degenerate,
    /// Nothing nonlinear to fit: the linear solve is the answer.
    LinearOnly,
}

impl StopReason {
    /// True for the reasons that mean a minimum was found.
    pub fn converged(self) -> bool {
        !matches!(self, StopReason::MaxIterations | StopReason::NoDecrease | StopReason::Degenerate)
    }
}

/// The solver and its options (each test is off when `None`).
#[derive(Debug, Clone, PartialEq)]
pub struct LevenbergMarquardt {
    /// Iterations (damped solves and their trial steps) at most.
    pub max_iterations: usize,
    /// The damping rule.
    pub damping: Damping,
    /// Trial steps per iteration at most before [`StopReason::NoDecrease`].
    pub max_trials: usize,
    /// The damping is `mu max(H_kk, floor H_max)` on each diagonal
    /// element (Marquardt's scaling; the floor keeps a parameter whose
    /// column vanishes damped).
    pub diagonal_floor: f64,
    /// Leave a parameter on a bound whose step points outward out of that
    /// step's solve (instead of only clamping the trial point).
    pub hold_at_bounds: bool,
    /// Stop when every column's cosine with the residual,
    /// `|g_k| / (sqrt(H_kk) ||r||)`, is below this.
    pub gradient_tol: Option<f64>,
    /// Stop when the undamped Gauss-Newton step would lower the cost by
    /// less than this many [`LeastSquaresProblem::cost_unit`]s.
    pub gradient_step_tol: Option<f64>,
    /// Stop when this many accepted steps in a row (the second field) each
    /// lower the cost by less than this many cost units (the first).
    pub small_decrease: Option<(f64, usize)>,
    /// Stop when an accepted step lowers the cost by less than the first
    /// field relatively and moves every parameter by less than the second
    /// times (1 + |x|).
    pub relative_tol: Option<(f64, f64)>,
    /// A trial step whose clamped change is below this in every parameter
    /// ends the iteration ([`StopReason::NoDecrease`]) without evaluating.
    pub zero_step: f64,
    /// After a rejected step smaller than this times (1 + |x|) in every
    /// parameter, stop: [`StopReason::NegligibleStep`].
    pub negligible_step: Option<f64>,
}

/// What [`LevenbergMarquardt::minimize`] returns.
#[derive(Debug)]
pub struct LmReport<P> {
    /// The last accepted point.
    pub point: P,
    /// Why the iteration stopped.
    pub stop: StopReason,
    /// Iterations taken (damped solves).
    pub iterations: usize,
    /// Cost evaluations ([`LeastSquaresProblem::evaluate`] calls).
    pub evaluations: usize,
    /// Normal-equation builds ([`LeastSquaresProblem::normal_equations`] calls).
    pub linearizations: usize,
}

impl LevenbergMarquardt {
    /// Minimizes the problem's cost from `x0` (clamped to the bounds by the
    /// caller).
    pub fn minimize<P: LeastSquaresProblem>(
        &self,
        pb: &P,
        x0: &[f64],
    ) -> Result<LmReport<P::Point>, P::Error> {
        let point = pb.evaluate(x0)?;
        let mut rep = self.minimize_from(pb, point)?;
        rep.evaluations += 1;
        Ok(rep)
    }

    /// [`Self::minimize`] from a point already evaluated (not counted in
    /// the report's evaluations).
    pub fn minimize_from<P: LeastSquaresProblem>(
        &self,
        pb: &P,
        mut point: P::Point,
    ) -> Result<LmReport<P::Point>, P::Error> {
        let n = pb.x(&point).len();
        let (lo, hi) = pb.bounds();
        let report = |point, stop, iterations, evaluations, linearizations| LmReport {
            point,
            stop,
            iterations,
            evaluations,
            linearizations,
        };
        let mut evaluations = 0;
        if n == 0 {
            return Ok(report(point, StopReason::LinearOnly, 0, evaluations, 0));
        }
        let (mut mu, mut nu) = match self.damping {
            Damping::Nielsen { initial } | Damping::Factor { initial, .. } => (initial, 2.0),
        };
        let (mut iterations, mut linearizations, mut small_steps) = (0, 0, 0);
        let stop = loop {
            let Some((h, g)) = pb.normal_equations(&mut point)? else {
                break StopReason::Degenerate;
            };
            linearizations += 1;
            let cost = pb.cost(&point);
            if let Some(tol) = self.gradient_tol {
                let rn = cost.sqrt();
                let cos = (0..n)
                    .map(|k| {
                        let jn = h[k * n + k].sqrt();
                        if jn > 0.0 && rn > 0.0 { g[k].abs() / (jn * rn) } else { 0.0 }
                    })
                    .fold(0.0, f64::max);
                if cos <= tol {
                    break StopReason::GradientTolerance;
                }
            }
            let neg_g: Vec<f64> = g.iter().map(|v| -v).collect();
            if let Some(tol) = self.gradient_step_tol
                && let Some(gn) = solve_spd(&h, &neg_g)
            {
                let red: f64 = gn.iter().zip(&g).map(|(a, b)| -a * b).sum::<f64>() / pb.cost_unit(&point);
                if red <= tol {
                    break StopReason::StepTolerance;
                }
            }
            if iterations >= self.max_iterations {
                break StopReason::MaxIterations;
            }
            iterations += 1;
            let x = pb.x(&point).to_vec();
            let h_max = (0..n).map(|i| h[i * n + i]).fold(0.0, f64::max);
            let mut accepted = None;
            let mut negligible = false;
            for _ in 0..self.max_trials {
                let Some(delta) = self.damped_step(&h, &neg_g, mu, h_max, &x, &lo, &hi) else {
                    self.reject(&mut mu, &mut nu);
                    continue;
                };
                let trial: Vec<f64> = (0..n).map(|k| (x[k] + delta[k]).clamp(lo[k], hi[k])).collect();
                let step: Vec<f64> = (0..n).map(|k| trial[k] - x[k]).collect();
                if step.iter().all(|&s| s.abs() < self.zero_step) {
                    break;
                }
                let next = pb.evaluate(&trial)?;
                evaluations += 1;
                let actual = cost - pb.cost(&next);
                if actual > 0.0 {
                    let mut hs = 0.0;
                    for a in 0..n {
                        for b in 0..n {
                            hs += step[a] * h[a * n + b] * step[b];
                        }
                    }
                    let gs: f64 = step.iter().zip(&g).map(|(a, b)| a * b).sum();
                    let predicted = -(2.0 * gs + hs);
                    let rho = if predicted > 0.0 { actual / predicted } else { 1.0 };
                    self.accept(&mut mu, &mut nu, rho);
                    accepted = Some((next, actual, step));
                    break;
                }
                if let Some(tol) = self.negligible_step
                    && (0..n).all(|k| delta[k].abs() < tol * (1.0 + x[k].abs()))
                {
                    negligible = true;
                    break;
                }
                self.reject(&mut mu, &mut nu);
            }
            if negligible {
                break StopReason::NegligibleStep;
            }
            let Some((next, actual, step)) = accepted else {
                break StopReason::NoDecrease;
            };
            let unit = pb.cost_unit(&point);
            point = next;
            if let Some((rel_cost, rel_x)) = self.relative_tol {
                let rel = actual / cost.max(f64::MIN_POSITIVE);
                if rel < rel_cost && (0..n).all(|k| step[k].abs() < rel_x * (1.0 + x[k].abs())) {
                    break StopReason::RelativeTolerance;
                }
            }
            if let Some((tol, count)) = self.small_decrease {
                small_steps = if actual < tol * unit { small_steps + 1 } else { 0 };
                if small_steps >= count {
                    break StopReason::CostTolerance;
                }
            }
        };
        Ok(report(point, stop, iterations, evaluations, linearizations))
    }

    /// The damped step `(H + mu D) delta = -g`, D the floored diagonal of
    /// H; with [`Self::hold_at_bounds`] parameters on a bound whose step
    /// points outward are held (zero step) and the rest solved again, up
    /// to three times. None when the damped matrix is not positive definite.
    #[allow(clippy::too_many_arguments)]
    fn damped_step(
        &self,
        h: &[f64],
        neg_g: &[f64],
        mu: f64,
        h_max: f64,
        x: &[f64],
        lo: &[f64],
        hi: &[f64],
    ) -> Option<Vec<f64>> {
        let n = neg_g.len();
        let mut active = vec![true; n];
        let mut delta = vec![0.0; n];
        for _ in 0..3 {
            let idx: Vec<usize> = (0..n).filter(|&k| active[k]).collect();
            let m = idx.len();
            let mut a = vec![0.0; m * m];
            for (r, &i) in idx.iter().enumerate() {
                for (c, &j) in idx.iter().enumerate() {
                    a[r * m + c] = h[i * n + j];
                }
                let dk = h[i * n + i].max(self.diagonal_floor * h_max).max(f64::MIN_POSITIVE);
                a[r * m + r] += mu * dk;
            }
            let b: Vec<f64> = idx.iter().map(|&i| neg_g[i]).collect();
            let sol = solve_spd(&a, &b)?;
            delta.fill(0.0);
            for (r, &i) in idx.iter().enumerate() {
                delta[i] = sol[r];
            }
            if !self.hold_at_bounds {
                break;
            }
            let mut changed = false;
            for k in 0..n {
                let outward = (x[k] <= lo[k] && delta[k] < 0.0) || (x[k] >= hi[k] && delta[k] > 0.0);
                if active[k] && outward {
                    active[k] = false;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        Some(delta)
    }

    fn accept(&self, mu: &mut f64, nu: &mut f64, rho: f64) {
        match self.damping {
            Damping::Nielsen { .. } => {
                *mu *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
                *nu = 2.0;
            }
            Damping::Factor { down, floor, .. } => *mu = (*mu * down).max(floor),
        }
    }

    fn reject(&self, mu: &mut f64, nu: &mut f64) {
        match self.damping {
            Damping::Nielsen { .. } => {
                *mu *= *nu;
                *nu *= 2.0;
            }
            Damping::Factor { up, .. } => *mu *= up,
        }
    }
}

/// Solves the symmetric positive definite system `a x = b` (row-major
/// n x n) by Cholesky; None if it is not numerically positive definite.
pub(crate) fn solve_spd(a: &[f64], b: &[f64]) -> Option<Vec<f64>> {
    let n = b.len();
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            if i == j {
                if s.is_nan() || s <= 0.0 {
                    return None;
                }
                l[i * n + i] = s.sqrt();
            } else {
                l[i * n + j] = s / l[j * n + j];
            }
        }
    }
    let mut y = b.to_vec();
    for i in 0..n {
        for k in 0..i {
            y[i] -= l[i * n + k] * y[k];
        }
        y[i] /= l[i * n + i];
    }
    for i in (0..n).rev() {
        for k in i + 1..n {
            y[i] -= l[k * n + i] * y[k];
        }
        y[i] /= l[i * n + i];
    }
    Some(y)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// Rosenbrock's valley as residuals r = (10 (x1 - x0^2), 1 - x0), with
    /// a box; the analytic Jacobian.
    struct Rosenbrock {
        lo: Vec<f64>,
        hi: Vec<f64>,
    }

    impl LeastSquaresProblem for Rosenbrock {
        type Point = (Vec<f64>, f64);
        type Error = ();
        fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
            (self.lo.clone(), self.hi.clone())
        }
        fn evaluate(&self, x: &[f64]) -> Result<Self::Point, ()> {
            let r = [10.0 * (x[1] - x[0] * x[0]), 1.0 - x[0]];
            Ok((x.to_vec(), r[0] * r[0] + r[1] * r[1]))
        }
        fn x<'p>(&self, p: &'p Self::Point) -> &'p [f64] {
            &p.0
        }
        fn cost(&self, p: &Self::Point) -> f64 {
            p.1
        }
        fn normal_equations(&self, p: &mut Self::Point) -> Result<Option<(Vec<f64>, Vec<f64>)>, ()> {
            let x = &p.0;
            let r = [10.0 * (x[1] - x[0] * x[0]), 1.0 - x[0]];
            let j = [[-20.0 * x[0], 10.0], [-1.0, 0.0]];
            let mut h = vec![0.0; 4];
            let mut g = vec![0.0; 2];
            for a in 0..2 {
                for b in 0..2 {
                    h[a * 2 + b] = j[0][a] * j[0][b] + j[1][a] * j[1][b];
                }
                g[a] = j[0][a] * r[0] + j[1][a] * r[1];
            }
            Ok(Some((h, g)))
        }
    }

    fn solver(damping: Damping, hold: bool) -> LevenbergMarquardt {
        LevenbergMarquardt {
            max_iterations: 200,
            damping,
            max_trials: 30,
            diagonal_floor: 0.0,
            hold_at_bounds: hold,
            gradient_tol: Some(1e-9),
            gradient_step_tol: None,
            small_decrease: None,
            relative_tol: None,
            zero_step: 1e-15,
            negligible_step: None,
        }
    }

    /// Both damping rules reach the valley's minimum (1, 1) from the
    /// classic start (-1.2, 1).
    #[test]
    fn both_dampings_find_the_rosenbrock_minimum() {
        let pb = Rosenbrock { lo: vec![-5.0; 2], hi: vec![5.0; 2] };
        for d in [
            Damping::Nielsen { initial: 1e-3 },
            Damping::Factor { initial: 1e-3, down: 0.3, up: 10.0, floor: 1e-12 },
        ] {
            let rep = solver(d, false).minimize(&pb, &[-1.2, 1.0]).unwrap();
            // A zero-residual minimum: the iteration ends when no step lowers the cost.
            assert!(rep.stop != StopReason::MaxIterations, "{d:?}: {:?}", rep.stop);
            assert!(
                (rep.point.0[0] - 1.0).abs() < 1e-6 && (rep.point.0[1] - 1.0).abs() < 1e-6,
                "{:?}",
                rep.point
            );
            assert!(rep.iterations > 1 && rep.evaluations >= rep.iterations);
        }
    }

    /// With x0 held below 0.5 the constrained minimum lies on the bound
    /// x0 = 0.5 (x1 = 0.25): the solver ends on the bound, with or without
    /// holding, and at the minimum when it holds.
    #[test]
    fn a_bound_holds_the_minimum() {
        let pb = Rosenbrock { lo: vec![-5.0, -5.0], hi: vec![0.5, 5.0] };
        for hold in [false, true] {
            let rep = solver(Damping::Nielsen { initial: 1e-3 }, hold).minimize(&pb, &[-1.2, 1.0]).unwrap();
            let x = &rep.point.0;
            assert_eq!(x[0], 0.5, "hold {hold}: {x:?}");
            // Clamping alone keeps solving for the clamped parameter, whose
            // gradient points out of the box, so its steps in y are the
            // coupled ones and it stops near the constrained minimum
            // (measured: y = 0.250107); holding the parameter at its bound
            // solves for y alone and reaches it.
            let tol = if hold { 1e-6 } else { 1e-3 };
            assert!((x[1] - 0.25).abs() < tol, "hold {hold}: {x:?}");
        }
    }

    /// Cholesky solves a positive definite system and refuses one that
    /// is not.
    #[test]
    fn spd_solve_and_refusal() {
        let x = solve_spd(&[4.0, 2.0, 2.0, 3.0], &[2.0, 5.0]).unwrap();
        assert!(
            (4.0 * x[0] + 2.0 * x[1] - 2.0).abs() < 1e-12 && (2.0 * x[0] + 3.0 * x[1] - 5.0).abs() < 1e-12
        );
        assert_eq!(solve_spd(&[1.0, 2.0, 2.0, 1.0], &[1.0, 1.0]), None);
    }
}
