//! Simulation of `K / (T s^alpha + 1) e^(-L s)` and of the first-order
//! model with dead time, driven by sampled inputs.
//!
//! The fractional model is the equation `T D^alpha y + y = K u(t - L)`, with
//! the system at rest before `t = 0` (so the Riemann-Liouville and Caputo
//! derivatives agree). It is discretized by Grünwald-Letnikov on a uniform
//! grid `h` in the implicit form (Podlubny 1999, section 7.3):
//!
//! ```text
//! D^alpha y(t_n) ~ h^-alpha sum_{j=0..n} w_j y_(n-j),  w_0 = 1,  w_j = w_(j-1) (1 - (alpha + 1) / j)
//! (T h^-alpha + 1) y_n = K u~_n - T h^-alpha sum_{j=1..n} w_j y_(n-j)
//! ```
//!
//! with the full memory (no short-memory truncation, so no truncation error
//! to bound). The forcing `u~_n` is the mean of the delayed zero-order-hold
//! input over `(t_(n-1), t_n]`, which makes the scheme consistent with a
//! system at rest at `t = 0` and continuous in `L`.
//!
//! Accuracy (measured in this module's tests against the exact step response
//! `K [1 - E_alpha(-t^alpha / T)]`, [`crate::special::MittagLeffler`]): the
//! scheme is first order in `h` away from the step, and of order `h^alpha`
//! in the first few steps after it, where the response grows like
//! `t^alpha`. Unit step of `1 / (10 s^alpha + 1)`, `h = 0.05 s`, largest
//! error over 0..200 s (from 1 s on): alpha 0.5: 2.9e-3 (6.9e-4); 0.65:
//! 1.6e-3 (6.9e-4); 0.9: 6.8e-4; 1.0: 9.2e-4 (of a final value of 1). The
//! identification's fits use `h` = half the frame interval, which biases
//! `K`, `T` by under 0.6 % and `alpha` by under 0.002 on the paper's models
//! (`tests/identify_paper.rs`).
//!
//! Cost: a simulation of `n` steps is `n^2 / 2` multiply-adds (about 0.03 s
//! for `n = 10^4`). The fitter ([`crate::identify`]) needs only the *step
//! response* on a grid ([`StepTable`]), computed once per trial parameter
//! set with its derivatives, and superposes it at the input's jumps, so its
//! cost does not grow with the number of frames or input changes.

use crate::error::CalibError;

/// The Grünwald-Letnikov weights `w_j = (-1)^j binom(alpha, j)`,
/// `j = 0..=n`, by the recurrence `w_j = w_(j-1) (1 - (alpha + 1) / j)`.
pub fn gl_weights(alpha: f64, n: usize) -> Vec<f64> {
    let mut w = vec![0.0; n + 1];
    w[0] = 1.0;
    for j in 1..=n {
        w[j] = w[j - 1] * (1.0 - (alpha + 1.0) / j as f64);
    }
    w
}

/// The weights and their derivatives with respect to `alpha`.
fn gl_weights_with_derivative(alpha: f64, n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut w = vec![0.0; n + 1];
    let mut dw = vec![0.0; n + 1];
    w[0] = 1.0;
    for j in 1..=n {
        let f = 1.0 - (alpha + 1.0) / j as f64;
        w[j] = w[j - 1] * f;
        dw[j] = dw[j - 1] * f - w[j - 1] / j as f64;
    }
    (w, dw)
}

/// `sum_k a[k] b[n-1-k]` over `k < n`, i.e. `a[0] b[n-1] + ... + a[n-1] b[0]`,
/// with independent accumulators so that the loop vectorizes.
#[inline]
pub(crate) fn dot_rev(a: &[f64], b: &[f64]) -> f64 {
    debug_assert_eq!(a.len(), b.len());
    let mut acc = [0.0; 4];
    let n = a.len();
    let chunks = n / 4;
    for c in 0..chunks {
        let i = 4 * c;
        for l in 0..4 {
            acc[l] += a[i + l] * b[n - 1 - i - l];
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for i in 4 * chunks..n {
        s += a[i] * b[n - 1 - i];
    }
    s
}

/// Parameters of `K / (T s^alpha + 1) e^(-L s)`; with `alpha = 1` the
/// first-order model with dead time.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FoModel {
    /// Static gain `K`, output unit per input unit.
    #[serde(rename = "K")]
    pub k: f64,
    /// The coefficient `T` of `s^alpha`, s^alpha (a time constant in s when `alpha = 1`).
    #[serde(rename = "T")]
    pub t: f64,
    /// Fractional order `alpha`, in (0, 2).
    pub alpha: f64,
    /// Dead time `L`, s, `>= 0`.
    #[serde(rename = "L")]
    pub l: f64,
}

impl FoModel {
    /// Checks `K` finite, `T > 0`, `0 < alpha < 2`, `L >= 0`, all finite.
    pub fn validate(&self) -> Result<(), CalibError> {
        let bad = |name, value, allowed| Err(CalibError::InvalidParameter { name, value, allowed });
        if !self.k.is_finite() {
            return bad("K", self.k, "a finite gain");
        }
        if !(self.t.is_finite() && self.t > 0.0) {
            return bad("T", self.t, "a finite T > 0");
        }
        if !(self.alpha.is_finite() && self.alpha > 0.0 && self.alpha < 2.0) {
            return bad("alpha", self.alpha, "0 < alpha < 2");
        }
        if !(self.l.is_finite() && self.l >= 0.0) {
            return bad("L", self.l, "a finite delay L >= 0 s");
        }
        Ok(())
    }

    /// The characteristic time `T^(1/alpha)`, s: the step response depends
    /// on `t` only through `t / T^(1/alpha)`.
    pub fn time_scale_s(&self) -> f64 {
        self.t.powf(1.0 / self.alpha)
    }
}

fn check_step(h: f64) -> Result<(), CalibError> {
    if h.is_finite() && h > 0.0 {
        Ok(())
    } else {
        Err(CalibError::InvalidParameter { name: "h", value: h, allowed: "a finite time step h > 0 s" })
    }
}

/// The forcing of step `n`: the mean over `(t_(n-1), t_n]` of the input
/// `u(t - L)`, `u` held at `u[i]` on `[i h, (i+1) h)` and 0 before `t = 0`.
fn delayed_mean(u: &[f64], n: usize, delay_steps: usize, frac: f64) -> f64 {
    let at = |i: isize| if i >= 0 { u.get(i as usize).copied().unwrap_or(0.0) } else { 0.0 };
    let i = n as isize - delay_steps as isize - 1;
    (1.0 - frac) * at(i) + frac * at(i - 1)
}

/// Simulates `T D^alpha y + y = K u(t - L)` by implicit Grünwald-Letnikov
/// with full memory (module docs). `u[i]` is the input held on
/// `[i h, (i+1) h)` (zero-order hold; the system is at rest before 0);
/// returns `y` at `t = i h` for every `i` (`y[0] = 0`). `O(n^2)`.
///
/// Refuses an invalid model or `h`.
pub fn simulate_fo(model: &FoModel, h: f64, u: &[f64]) -> Result<Vec<f64>, CalibError> {
    model.validate()?;
    check_step(h)?;
    let n = u.len();
    let w = gl_weights(model.alpha, n);
    let c = model.t * h.powf(-model.alpha);
    let steps = model.l / h;
    let (delay_steps, frac) = (steps.floor() as usize, steps - steps.floor());
    let mut y = vec![0.0; n];
    for i in 1..n {
        let memory = dot_rev(&w[1..=i], &y[..i]);
        y[i] = (model.k * delayed_mean(u, i, delay_steps, frac) - c * memory) / (c + 1.0);
    }
    Ok(y)
}

/// Simulates `K e^(-L s) / (T s + 1)` exactly for a zero-order-hold input
/// (`u[i]` held on `[i h, (i+1) h)`, rest before 0, any `L >= 0`): returns
/// `y` at `t = i h`. `O(n)`.
pub fn simulate_fopdt(k: f64, t_const: f64, delay_s: f64, h: f64, u: &[f64]) -> Result<Vec<f64>, CalibError> {
    FoModel { k, t: t_const, alpha: 1.0, l: delay_s }.validate()?;
    check_step(h)?;
    let steps = delay_s / h;
    let (m, f) = (steps.floor() as isize, steps - steps.floor());
    let at = |i: isize| if i >= 0 { u.get(i as usize).copied().unwrap_or(0.0) } else { 0.0 };
    let a = (-h / t_const).exp();
    let a_late = (-(1.0 - f) * h / t_const).exp();
    let mut y = vec![0.0; u.len()];
    for i in 1..u.len() {
        // Over (t_(i-1), t_i] the delayed input is u[i-m-2] for f h, then u[i-m-1].
        let (u_early, u_late) = (at(i as isize - m - 2), at(i as isize - m - 1));
        y[i] = a * y[i - 1] + k * (u_early * (a_late - a) + u_late * (1.0 - a_late));
    }
    Ok(y)
}

/// Resamples a zero-order-hold signal given at non-uniform, non-decreasing
/// times onto the uniform grid `t0 + i h`, `i < n`: the value at each grid
/// time is the last sample at or before it (0 before the first sample; of
/// equal times the last holds).
pub fn resample_zoh(
    times_s: &[f64],
    values: &[f64],
    t0: f64,
    h: f64,
    n: usize,
) -> Result<Vec<f64>, CalibError> {
    if times_s.len() != values.len() {
        return Err(CalibError::LengthMismatch {
            what: "values",
            found: values.len(),
            expected: times_s.len(),
        });
    }
    check_step(h)?;
    let mut out = Vec::with_capacity(n);
    let mut k = 0;
    for i in 0..n {
        let t = t0 + i as f64 * h;
        while k < times_s.len() && times_s[k] <= t {
            k += 1;
        }
        out.push(if k == 0 { 0.0 } else { values[k - 1] });
    }
    Ok(out)
}

/// The unit step response (`K = 1`, `L = 0`) of `1 / (T s^alpha + 1)` on a
/// uniform grid, computed by implicit Grünwald-Letnikov, with its exact
/// derivatives (of the discrete scheme) with respect to `T` and `alpha`.
///
/// The derivatives come from the sensitivity recurrences obtained by
/// differentiating the scheme (with `c = T h^-alpha`, `S_n = sum_j w_j y_(n-j)`):
/// `dy/dT` solves the scheme with forcing `-(1 - y_n) / T`, and `dy/dalpha`
/// with forcing `ln(h) (1 - y_n) - c sum_j (dw_j/dalpha) y_(n-j)`. The four
/// memory sums share one pass, so the table costs about twice a plain
/// simulation.
#[derive(Debug, Clone)]
pub struct StepTable {
    h: f64,
    y: Vec<f64>,
    dy_dt: Vec<f64>,
    dy_dalpha: Vec<f64>,
}

impl StepTable {
    /// The GL step response of `1 / (T s^alpha + 1)` at `t = i h`, `i <= n`.
    pub fn fractional(t_const: f64, alpha: f64, h: f64, n: usize, with_derivatives: bool) -> Self {
        let (w, dw) = gl_weights_with_derivative(alpha, n);
        let c = t_const * h.powf(-alpha);
        let ln_h = h.ln();
        let mut y = vec![0.0; n + 1];
        let (mut z, mut q) =
            if with_derivatives { (vec![0.0; n + 1], vec![0.0; n + 1]) } else { (Vec::new(), Vec::new()) };
        for i in 1..=n {
            if with_derivatives {
                let (sy, swy, sz, sq) = dot_rev4(&w[1..=i], &dw[1..=i], &y[..i], &z[..i], &q[..i]);
                y[i] = (1.0 - c * sy) / (c + 1.0);
                z[i] = (-(1.0 - y[i]) / t_const - c * sz) / (c + 1.0);
                q[i] = (ln_h * (1.0 - y[i]) - c * swy - c * sq) / (c + 1.0);
            } else {
                let sy = dot_rev(&w[1..=i], &y[..i]);
                y[i] = (1.0 - c * sy) / (c + 1.0);
            }
        }
        StepTable { h, y, dy_dt: z, dy_dalpha: q }
    }

    /// The exact step response of `1 / (T s + 1)`, `1 - e^(-t/T)`, on the
    /// same kind of grid (derivative with respect to `alpha` left 0).
    pub fn first_order(t_const: f64, h: f64, n: usize) -> Self {
        let y = (0..=n).map(|i| 1.0 - (-(i as f64) * h / t_const).exp()).collect::<Vec<_>>();
        let dy_dt = (0..=n)
            .map(|i| {
                let t = i as f64 * h;
                -(t / (t_const * t_const)) * (-t / t_const).exp()
            })
            .collect();
        StepTable { h, dy_dalpha: vec![0.0; n + 1], y, dy_dt }
    }

    /// Grid step, s.
    pub fn step_s(&self) -> f64 {
        self.h
    }

    /// The values `y(i h)`.
    pub fn values(&self) -> &[f64] {
        &self.y
    }

    /// Last time covered, s.
    pub fn end_s(&self) -> f64 {
        (self.y.len() - 1) as f64 * self.h
    }

    /// Linear interpolation: `(y, dy/dt, dy/dT, dy/dalpha)` at `t` (all 0 for
    /// `t <= 0`; held at the last grid point beyond the end). The derivative
    /// in time is the slope of the interpolant.
    #[inline]
    pub fn eval(&self, t: f64) -> [f64; 4] {
        if t <= 0.0 {
            return [0.0; 4];
        }
        let x = t / self.h;
        let last = self.y.len() - 1;
        let i = x.floor() as usize;
        if i >= last {
            let d = |v: &Vec<f64>| v.get(last).copied().unwrap_or(0.0);
            return [self.y[last], 0.0, d(&self.dy_dt), d(&self.dy_dalpha)];
        }
        let f = x - i as f64;
        let lerp = |v: &Vec<f64>| if v.is_empty() { 0.0 } else { v[i] + f * (v[i + 1] - v[i]) };
        [lerp(&self.y), (self.y[i + 1] - self.y[i]) / self.h, lerp(&self.dy_dt), lerp(&self.dy_dalpha)]
    }
}

/// Four reversed dot products in one pass: `(w.y, dw.y, w.z, w.q)`.
#[inline]
fn dot_rev4(w: &[f64], dw: &[f64], y: &[f64], z: &[f64], q: &[f64]) -> (f64, f64, f64, f64) {
    let n = w.len();
    let (mut a, mut b, mut c, mut d) = ([0.0; 2], [0.0; 2], [0.0; 2], [0.0; 2]);
    let chunks = n / 2;
    for k in 0..chunks {
        let i = 2 * k;
        for l in 0..2 {
            let r = n - 1 - i - l;
            a[l] += w[i + l] * y[r];
            b[l] += dw[i + l] * y[r];
            c[l] += w[i + l] * z[r];
            d[l] += w[i + l] * q[r];
        }
    }
    let (mut sa, mut sb, mut sc, mut sd) = (a[0] + a[1], b[0] + b[1], c[0] + c[1], d[0] + d[1]);
    if n % 2 == 1 {
        let (i, r) = (n - 1, 0);
        sa += w[i] * y[r];
        sb += dw[i] * y[r];
        sc += w[i] * z[r];
        sd += w[i] * q[r];
    }
    (sa, sb, sc, sd)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::special::MittagLeffler;

    #[test]
    fn gl_weights_are_binomial() {
        let w = gl_weights(0.5, 3);
        assert!((w[1] + 0.5).abs() < 1e-15 && (w[2] + 0.125).abs() < 1e-15 && (w[3] + 0.0625).abs() < 1e-15);
        let w = gl_weights(1.0, 3);
        assert_eq!(w, vec![1.0, -1.0, 0.0, 0.0]);
    }

    /// Largest error of the GL unit step response of `1 / (10 s^alpha + 1)`
    /// over 0..200 s against `1 - E_alpha(-t^alpha / 10)`: overall and from
    /// t = 1 s on.
    fn gl_error(alpha: f64, h: f64) -> (f64, f64) {
        let model = FoModel { k: 1.0, t: 10.0, alpha, l: 0.0 };
        let n = (200.0 / h) as usize + 1;
        let y = simulate_fo(&model, h, &vec![1.0; n]).unwrap();
        let ml = MittagLeffler::new(alpha);
        let (mut worst, mut late) = (0f64, 0f64);
        for (i, &yi) in y.iter().enumerate() {
            let e = (yi - ml.step_response(model.t, i as f64 * h)).abs();
            worst = worst.max(e);
            if i as f64 * h >= 1.0 {
                late = late.max(e);
            }
        }
        (worst, late)
    }

    #[test]
    fn gl_step_response_matches_mittag_leffler() {
        // Measured (max over 0..200 s; from 1 s on), h = 0.1 / 0.05 / 0.025 s:
        // alpha 0.5:  4.1e-3 1.4e-3 / 2.9e-3 6.9e-4 / 2.0e-3 3.5e-4
        // alpha 0.65: 2.6e-3 1.4e-3 / 1.6e-3 6.9e-4 / 1.0e-3 3.5e-4
        // alpha 0.9:  1.4e-3 1.4e-3 / 6.8e-4 6.8e-4 / 3.4e-4 3.4e-4
        // alpha 1.0:  1.8e-3 1.8e-3 / 9.2e-4 9.2e-4 / 4.6e-4 4.6e-4
        // First order from 1 s on; of order h^alpha in the first steps.
        for alpha in [0.5, 0.65, 0.9, 1.0] {
            let errs: Vec<(f64, f64)> = [0.1, 0.05, 0.025].iter().map(|&h| gl_error(alpha, h)).collect();
            eprintln!(
                "alpha {alpha}: {:?}",
                errs.iter().map(|(a, b)| format!("{a:.1e} {b:.1e}")).collect::<Vec<_>>()
            );
            assert!(errs[1].0 < 3e-3 && errs[1].1 < 1e-3, "alpha {alpha}: {errs:?}");
            for w in errs.windows(2) {
                // Late error halves with h; the early one shrinks at least like h^alpha.
                assert!(w[1].1 < 0.55 * w[0].1, "alpha {alpha}: {errs:?}");
                assert!(w[1].0 < 2f64.powf(-alpha) * 1.05 * w[0].0, "alpha {alpha}: {errs:?}");
            }
        }
    }

    #[test]
    fn step_table_derivatives_match_finite_differences() {
        let (t, a, h, n) = (8.0, 0.7, 0.1, 400);
        let base = StepTable::fractional(t, a, h, n, true);
        let (dt, da) = (1e-5 * t, 1e-6);
        let tp = StepTable::fractional(t + dt, a, h, n, false);
        let tm = StepTable::fractional(t - dt, a, h, n, false);
        let ap = StepTable::fractional(t, a + da, h, n, false);
        let am = StepTable::fractional(t, a - da, h, n, false);
        for i in [1, 5, 50, 400] {
            let fd_t = (tp.y[i] - tm.y[i]) / (2.0 * dt);
            let fd_a = (ap.y[i] - am.y[i]) / (2.0 * da);
            assert!(
                (base.dy_dt[i] - fd_t).abs() < 1e-7 * (1.0 + fd_t.abs()),
                "{i}: {} {fd_t}",
                base.dy_dt[i]
            );
            assert!((base.dy_dalpha[i] - fd_a).abs() < 1e-6, "{i}: {} {fd_a}", base.dy_dalpha[i]);
        }
    }

    #[test]
    fn delay_shifts_the_gl_response_and_interpolates_between_steps() {
        let h = 0.1;
        let u: Vec<f64> = (0..300).map(|i| if i >= 10 { 1.0 } else { 0.0 }).collect();
        let m = FoModel { k: 1.5, t: 4.0, alpha: 0.7, l: 0.0 };
        let y0 = simulate_fo(&m, h, &u).unwrap();
        let y3 = simulate_fo(&FoModel { l: 3.0 * h, ..m }, h, &u).unwrap();
        for i in 3..300 {
            assert!((y3[i] - y0[i - 3]).abs() < 1e-12);
        }
        // Half a step of delay lies between none and one step.
        let yh = simulate_fo(&FoModel { l: 0.5 * h, ..m }, h, &u).unwrap();
        let y1 = simulate_fo(&FoModel { l: h, ..m }, h, &u).unwrap();
        assert!((11..300).all(|i| yh[i] <= y0[i] + 1e-15 && yh[i] >= y1[i] - 1e-15));
    }

    #[test]
    fn resampling_holds_the_last_sample() {
        let v = resample_zoh(&[0.25, 1.0, 1.0, 2.5], &[1.0, 2.0, 3.0, 4.0], 0.0, 0.5, 7).unwrap();
        assert_eq!(v, vec![0.0, 1.0, 3.0, 3.0, 3.0, 4.0, 4.0]);
        assert!(resample_zoh(&[0.0], &[], 0.0, 0.5, 3).is_err());
    }

    #[test]
    fn fopdt_is_exact_for_zoh_steps_with_fractional_delay() {
        let (k, t, l, h) = (2.0, 3.0, 0.37, 0.1);
        let u: Vec<f64> = (0..200).map(|i| if (20..120).contains(&i) { 1.5 } else { 0.0 }).collect();
        let y = simulate_fopdt(k, t, l, h, &u).unwrap();
        for (i, &yi) in y.iter().enumerate() {
            let tt = i as f64 * h;
            let s = |t0: f64| if tt > t0 { 1.0 - (-(tt - t0) / t).exp() } else { 0.0 };
            let exact = k * 1.5 * (s(2.0 + l) - s(12.0 + l));
            assert!((yi - exact).abs() < 1e-12, "{i}: {yi} {exact}");
        }
    }
}
