//! Special functions: the gamma function and the one-parameter
//! Mittag-Leffler function on the negative real axis, `E_alpha(-x)`.
//!
//! `E_alpha(-x)` is what the step response of `K / (T s^alpha + 1)` is made
//! of: `y(t) = K [1 - E_alpha(-t^alpha / T)]` (Podlubny, *Fractional
//! Differential Equations*, 1999, eq. 1.80 and 5.6). It is evaluated in the
//! natural time `t = x^(1/alpha)` by one of three methods, each used only
//! where it is accurate to about 1e-13 absolute:
//!
//! - `t <= 6`: the power series `sum_k (-x)^k / Gamma(alpha k + 1)`; its
//!   largest term is about `e^t / alpha`, so cancellation costs at most
//!   three to four digits;
//! - `t >= 40`: the asymptotic series `sum_k (-1)^(k+1) x^-k / Gamma(1 - alpha k)`,
//!   truncated at its smallest term, whose error is of order `e^-t`;
//! - in between: the Laplace-type integral of Gorenflo and Mainardi
//!   ("Fractional calculus: integral and differential equations of
//!   fractional order", 1997, eq. 3.23; for `1 < alpha < 2` plus the two
//!   damped oscillating exponentials of their eq. 3.26),
//!   `E_alpha(-t^alpha) = int_0^inf e^(-r t) K_alpha(r) dr`,
//!   `K_alpha(r) = sin(alpha pi) / pi * r^(alpha-1) / (r^(2 alpha) + 2 r^alpha cos(alpha pi) + 1)`,
//!   by the trapezoidal rule in `v = ln(r t)`, which converges
//!   geometrically with a step set by the distance of the integrand's poles
//!   from the real axis, `pi |1 - alpha| / alpha`. The nodes do not depend
//!   on `x`, so they are computed once per `alpha` ([`MittagLeffler::new`]).
//!
//! Near `alpha = 1` the poles approach the axis and the number of nodes grows
//! like `1 / |1 - alpha|`; within 1e-9 of 1 the function is `e^-x`.

use std::f64::consts::PI;

/// Lanczos coefficients, g = 7, n = 9 (Numerical Recipes, 3rd ed., 6.1;
/// relative accuracy about 1e-15 on the positive axis).
const LANCZOS_G: f64 = 7.0;
const LANCZOS: [f64; 9] = [
    0.999_999_999_999_809_9,
    676.520_368_121_885_1,
    -1_259.139_216_722_402_8,
    771.323_428_777_653_1,
    -176.615_029_162_140_6,
    12.507_343_278_686_905,
    -0.138_571_095_265_720_12,
    9.984_369_578_019_572e-6,
    1.505_632_735_149_311_6e-7,
];

/// `sin(pi x)`, exactly 0 at integers (reduces the argument first, so that
/// `1 / Gamma` is exactly 0 at its zeros).
pub fn sin_pi(x: f64) -> f64 {
    let n = x.round();
    let r = x - n;
    let s = (PI * r).sin();
    if (n as i64) % 2 == 0 { s } else { -s }
}

/// The gamma function `Gamma(x)` (Lanczos approximation with the reflection
/// formula below 1/2). Infinite at 0 and at the negative integers;
/// overflows to infinity above about 171.6.
pub fn gamma(x: f64) -> f64 {
    if x < 0.5 {
        let s = sin_pi(x);
        if s == 0.0 {
            return f64::INFINITY;
        }
        return PI / (s * gamma(1.0 - x));
    }
    let x = x - 1.0;
    let mut a = LANCZOS[0];
    for (i, &p) in LANCZOS.iter().enumerate().skip(1) {
        a += p / (x + i as f64);
    }
    let t = x + LANCZOS_G + 0.5;
    // Split the power so that t^(x+1/2) e^-t does not overflow before Gamma does.
    let half = t.powf(0.5 * (x + 0.5));
    (2.0 * PI).sqrt() * half * (half * (-t).exp()) * a
}

/// The reciprocal gamma function `1 / Gamma(x)`, an entire function: exactly
/// 0 at 0 and at the negative integers.
pub fn rgamma(x: f64) -> f64 {
    if x < 0.5 {
        // 1/Gamma(x) = sin(pi x) Gamma(1 - x) / pi.
        let s = sin_pi(x);
        if s == 0.0 {
            return 0.0;
        }
        return s * gamma(1.0 - x) / PI;
    }
    1.0 / gamma(x)
}

/// Natural time below which the power series is used.
const T_SERIES: f64 = 6.0;
/// Natural time above which the asymptotic series is used.
const T_ASYMPTOTIC: f64 = 40.0;
/// Largest `alpha k` kept in the coefficient tables (Gamma overflows at 171).
const MAX_ALPHA_K: f64 = 160.0;

/// The Mittag-Leffler function `E_alpha(-x)` for one `alpha` in (0, 2) and
/// any `x >= 0`, with its coefficient tables and quadrature nodes computed
/// once. Absolute accuracy about 1e-13 (measured in the tests against the
/// closed forms `E_1(-x) = e^-x` and `E_1/2(-x) = e^(x^2) erfc(x)`, 5e-15
/// over 0..10, and between the methods where their ranges meet, within
/// 1e-12 for alpha from 0.3 to 1.2).
///
/// ```
/// use plate_calib::special::MittagLeffler;
/// let ml = MittagLeffler::new(0.5);
/// // E_1/2(-1) = e erfc(1) = 0.427583576155807...
/// assert!((ml.eval_neg(1.0) - 0.427_583_576_155_807).abs() < 1e-13);
/// ```
#[derive(Debug, Clone)]
pub struct MittagLeffler {
    alpha: f64,
    exponential: bool,
    /// `1 / Gamma(alpha k + 1)`, k = 0, 1, ...
    series: Vec<f64>,
    /// `1 / Gamma(1 - alpha k)`, k = 1, 2, ...
    asymptotic: Vec<f64>,
    /// `Gamma(alpha k) / pi >= |1 / Gamma(1 - alpha k)|`: the envelope that
    /// decides where the divergent asymptotic series is cut.
    envelope: Vec<f64>,
    /// Quadrature: weights `h e^(-s_i) sin(alpha pi) / pi` and `e^(alpha v_i)`.
    quad_w: Vec<f64>,
    quad_b: Vec<f64>,
    cos_api: f64,
}

impl MittagLeffler {
    /// Prepares `E_alpha` for `0 < alpha < 2`; other values are clamped into
    /// `[0.05, 1.95]` (the callers validate their parameters; outside that
    /// range the tables would be impractically large).
    pub fn new(alpha: f64) -> Self {
        let alpha = if alpha.is_finite() { alpha.clamp(0.05, 1.95) } else { 1.0 };
        let exponential = (alpha - 1.0).abs() < 1e-9;
        let n_series = (MAX_ALPHA_K / alpha) as usize;
        let series = (0..=n_series).map(|k| rgamma(alpha * k as f64 + 1.0)).collect();
        let asymptotic = (1..=n_series).map(|k| rgamma(1.0 - alpha * k as f64)).collect();
        let envelope = (1..=n_series).map(|k| gamma(alpha * k as f64) / PI).collect();
        let (mut quad_w, mut quad_b) = (Vec::new(), Vec::new());
        if !exponential {
            // Trapezoidal rule in v = ln s, s = r t. Strip of analyticity:
            // e^(-e^v) stays bounded for |Im v| < pi/2; the poles of K lie at
            // |Im v| = pi |1 - alpha| / alpha. Error ~ e^(-2 pi d / h).
            let d = 0.8 * (PI / 2.0).min(PI * (1.0 - alpha).abs() / alpha);
            let h = 2.0 * PI * d / 38.0;
            let v_min = -38.0 / alpha.min(1.0);
            let v_max = 40f64.ln();
            let n = ((v_max - v_min) / h).ceil() as usize;
            let c = (alpha * PI).sin() / PI;
            for i in 0..=n {
                let v = v_min + i as f64 * h;
                let s = v.exp();
                quad_w.push(h * (-s).exp() * c);
                quad_b.push((alpha * v).exp());
            }
        }
        MittagLeffler {
            alpha,
            exponential,
            series,
            asymptotic,
            envelope,
            quad_w,
            quad_b,
            cos_api: (alpha * PI).cos(),
        }
    }

    /// The `alpha` this evaluator was built for (after clamping).
    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// `E_alpha(-x)` for `x >= 0` (negative `x` is taken as 0; NaN gives NaN).
    pub fn eval_neg(&self, x: f64) -> f64 {
        if x.is_nan() {
            return f64::NAN;
        }
        let x = x.max(0.0);
        if self.exponential {
            return (-x).exp();
        }
        if x == 0.0 {
            return 1.0;
        }
        if x.is_infinite() {
            return 0.0;
        }
        let t = x.powf(1.0 / self.alpha);
        if t <= T_SERIES {
            self.by_series(x)
        } else if t >= T_ASYMPTOTIC {
            self.oscillating(t) + self.by_asymptotic(x)
        } else {
            self.oscillating(t) + self.by_quadrature(x)
        }
    }

    /// The step response of `1 / (T s^alpha + 1)` at time `t_s >= 0`:
    /// `1 - E_alpha(-t^alpha / T)` (0 for `t_s <= 0`).
    pub fn step_response(&self, t_const: f64, t_s: f64) -> f64 {
        if t_s <= 0.0 {
            return 0.0;
        }
        1.0 - self.eval_neg(t_s.powf(self.alpha) / t_const)
    }

    /// For `1 < alpha < 2`: the two damped oscillating exponentials
    /// `(2 / alpha) e^(t cos(pi/alpha)) cos(t sin(pi/alpha))`; 0 otherwise.
    fn oscillating(&self, t: f64) -> f64 {
        if self.alpha <= 1.0 {
            return 0.0;
        }
        let a = PI / self.alpha;
        (2.0 / self.alpha) * (t * a.cos()).exp() * (t * a.sin()).cos()
    }

    pub(crate) fn by_series(&self, x: f64) -> f64 {
        let mut sum = 0.0;
        let mut p = 1.0;
        let mut small = 0;
        for &c in &self.series {
            let term = c * p;
            sum += term;
            if term.abs() < 1e-18 * sum.abs().max(1e-300) {
                small += 1;
                if small >= 3 {
                    break;
                }
            } else {
                small = 0;
            }
            p *= -x;
        }
        sum
    }

    pub(crate) fn by_asymptotic(&self, x: f64) -> f64 {
        let mut sum = 0.0;
        let inv = 1.0 / x;
        let mut p = inv;
        let mut prev = f64::INFINITY;
        for (k, (&c, &env)) in self.asymptotic.iter().zip(&self.envelope).enumerate() {
            // A divergent series: stop where the envelope of its terms
            // (|1/Gamma(1-z)| <= Gamma(z)/pi) is smallest, not where one term
            // happens to be small near a zero of 1/Gamma.
            let bound = env * p;
            if bound > prev {
                break;
            }
            prev = bound;
            let term = c * p;
            sum += if k % 2 == 0 { term } else { -term };
            if bound < 1e-18 * sum.abs() {
                break;
            }
            p *= inv;
        }
        sum
    }

    pub(crate) fn by_quadrature(&self, x: f64) -> f64 {
        // rho = r^alpha = e^(alpha v) / x;  K(r) r dr-part: rho / (rho^2 + 2 rho cos + 1).
        let (c2, x2) = (2.0 * self.cos_api * x, x * x);
        let mut sum = 0.0;
        for (&w, &b) in self.quad_w.iter().zip(&self.quad_b) {
            sum += w * b * x / (b * b + c2 * b + x2);
        }
        sum
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// erfc(x) e^(x^2) for x >= 0, independent of the code under test: the
    /// Maclaurin series of erf below 2, Lentz's continued fraction above.
    fn erfcx(x: f64) -> f64 {
        if x < 1.5 {
            let mut term = x;
            let mut sum = x;
            for n in 1..200 {
                term *= -x * x / n as f64;
                let add = term / (2 * n + 1) as f64;
                sum += add;
                if add.abs() < 1e-18 {
                    break;
                }
            }
            let erf = 2.0 / PI.sqrt() * sum;
            (1.0 - erf) * (x * x).exp()
        } else {
            // erfc(x) e^{x^2} = (1/sqrt(pi)) 1/(x + 1/2/(x + 1/(x + 3/2/(x + ...)))).
            let mut f = x;
            let tiny = 1e-300;
            let (mut c, mut d) = (f, 0.0);
            for n in 1..500 {
                let a = n as f64 / 2.0;
                d = x + a * d;
                d = if d == 0.0 { tiny } else { d };
                c = x + a / c;
                c = if c == 0.0 { tiny } else { c };
                d = 1.0 / d;
                let delta = c * d;
                f *= delta;
                if (delta - 1.0).abs() < 1e-16 {
                    break;
                }
            }
            1.0 / (PI.sqrt() * f)
        }
    }

    #[test]
    fn gamma_matches_known_values() {
        assert!((gamma(5.0) - 24.0).abs() < 1e-12);
        assert!((gamma(0.5) - PI.sqrt()).abs() < 1e-14);
        assert!((gamma(-0.5) + 2.0 * PI.sqrt()).abs() < 1e-13);
        assert!((gamma(171.0) / 7.257_415_615_307_994e306 - 1.0).abs() < 1e-12);
        assert_eq!(rgamma(-3.0), 0.0);
        assert_eq!(rgamma(0.0), 0.0);
    }

    #[test]
    fn mittag_leffler_half_is_erfcx() {
        let ml = MittagLeffler::new(0.5);
        let mut worst = 0f64;
        for i in 0..=400 {
            let x = 0.025 * i as f64;
            worst = worst.max((ml.eval_neg(x) - erfcx(x)).abs());
        }
        eprintln!("max |E_1/2(-x) - erfcx(x)| over 0..10 = {worst:.1e}");
        assert!(worst < 1e-13, "max |E_1/2(-x) - erfcx(x)| = {worst:e}");
    }

    #[test]
    fn mittag_leffler_one_is_exp() {
        let ml = MittagLeffler::new(1.0);
        for x in [0.0, 0.5, 3.0, 40.0] {
            assert!((ml.eval_neg(x) - (-x).exp()).abs() < 1e-16);
        }
    }

    #[test]
    fn the_three_methods_agree_where_their_ranges_meet() {
        let mut worst = 0f64;
        for alpha in [0.3, 0.5, 0.65, 0.75, 0.86, 0.9, 0.97, 1.1, 1.2] {
            let ml = MittagLeffler::new(alpha);
            for t in [1.0, 2.0, 4.0, 6.0] {
                let x = f64::powf(t, alpha);
                let (a, b) = (ml.by_series(x), ml.oscillating(t) + ml.by_quadrature(x));
                worst = worst.max((a - b).abs());
                assert!((a - b).abs() < 1e-12, "alpha {alpha} t {t}: series {a} quadrature {b}");
            }
            for t in [40.0, 50.0, 80.0] {
                let x = f64::powf(t, alpha);
                let (a, b) = (ml.by_asymptotic(x), ml.by_quadrature(x));
                worst = worst.max((a - b).abs());
                assert!((a - b).abs() < 1e-13, "alpha {alpha} t {t}: asymptotic {a} quadrature {b}");
            }
        }
        eprintln!("largest disagreement between methods: {worst:.1e}");
    }

    #[test]
    fn mittag_leffler_is_continuous_in_alpha_near_one() {
        let x: f64 = 2.0;
        let e1 = (-x).exp();
        for alpha in [0.999, 1.001] {
            let v = MittagLeffler::new(alpha).eval_neg(x);
            assert!((v - e1).abs() < 2e-3, "alpha {alpha}: {v} vs {e1}");
        }
    }
}
