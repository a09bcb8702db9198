//! PI tuning on an identified channel `P(s) = K e^(-L s) / (T s^alpha + 1)`
//! with `C(s) = Kp + Ki / s`: stability margins, the ITAE of the closed-loop
//! unit step, and a search for gains in a phase-margin and a gain-margin
//! band with the least ITAE (the PHELP paper's criteria, `docs/design.md`).
//!
//! Units: the plant's input is % duty and its output deg C (as
//! [`crate::identify`] reports with [`crate::InputUnit::Percent`]), so `Kp`
//! is % per K and `Ki` % per (K s), the units of the paper's gains.
//!
//! The open loop is `L(jw) = C(jw) P(jw)`, with `(jw)^alpha = w^alpha
//! e^(j alpha pi / 2)`; its phase is unwrapped (continuous in `w`). Phase
//! margin: `180 deg + arg L` at the gain crossovers `|L| = 1`, the smallest
//! if there are several. Gain margin: `-20 log10 |L|` at the phase
//! crossovers `arg L = -180 deg - k 360 deg`, the smallest; without a delay
//! and with `alpha <= 1` the phase of `L` stays above -180 deg
//! (`arg C > -90`, `arg P > -alpha 90`), so the gain margin is infinite,
//! reported as `None`.
//!
//! The closed loop is simulated by the implicit Grünwald-Letnikov scheme of
//! [`crate::fractional`], with the PI's integral by backward Euler and the
//! loop solved exactly at each step (no algebraic-loop delay).

use crate::error::CalibError;
use crate::fractional::{FoModel, dot_rev, gl_weights};

/// PI gains: `C(s) = Kp + Ki / s`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PiGains {
    /// Proportional gain, % per K.
    pub kp: f64,
    /// Integral gain, % per (K s).
    pub ki: f64,
}

/// Stability margins of `C P` ([module docs](self)).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Margins {
    /// Phase margin, degrees (the smallest over the gain crossovers):
    /// `180 + arg L` with the phase unwrapped from its low-frequency limit
    /// of -90 deg (the integrator), so that a loop whose phase has turned
    /// past -180 deg at the crossover shows a negative margin.
    pub phase_margin_deg: f64,
    /// Frequency of that gain crossover, rad/s.
    pub gain_crossover_rad_s: f64,
    /// Gain margin, dB; `None` when the phase never reaches -180 deg: the
    /// gain margin is infinite.
    pub gain_margin_db: Option<f64>,
    /// Frequency of the phase crossover that sets the gain margin, rad/s.
    pub phase_crossover_rad_s: Option<f64>,
}

/// Frequencies scanned for crossovers, rad/s.
const W_MIN: f64 = 1e-6;
const W_MAX: f64 = 1e5;
const PER_DECADE: usize = 200;

fn check_plant(plant: &FoModel) -> Result<(), CalibError> {
    plant.validate()?;
    if plant.k <= 0.0 {
        return Err(CalibError::InvalidParameter {
            name: "K",
            value: plant.k,
            allowed: "a gain K > 0 (heating raises the temperature)",
        });
    }
    Ok(())
}

fn check_gains(pi: PiGains) -> Result<(), CalibError> {
    if !(pi.kp.is_finite() && pi.kp > 0.0) {
        return Err(CalibError::InvalidParameter { name: "Kp", value: pi.kp, allowed: "a finite Kp > 0" });
    }
    if !(pi.ki.is_finite() && pi.ki >= 0.0) {
        return Err(CalibError::InvalidParameter { name: "Ki", value: pi.ki, allowed: "a finite Ki >= 0" });
    }
    Ok(())
}

/// `|L(jw)|` and the unwrapped `arg L(jw)`, rad.
fn open_loop(plant: &FoModel, pi: PiGains, w: f64) -> (f64, f64) {
    let wa = plant.t * w.powf(plant.alpha);
    let (s, c) = (plant.alpha * std::f64::consts::FRAC_PI_2).sin_cos();
    let (re, im) = (1.0 + wa * c, wa * s);
    let mag_p = plant.k / re.hypot(im);
    let arg_p = -im.atan2(re) - w * plant.l;
    let mag_c = pi.kp.hypot(pi.ki / w);
    let arg_c = -(pi.ki / w).atan2(pi.kp);
    (mag_c * mag_p, arg_c + arg_p)
}

/// The frequency response of the plant, `(|P(jw)|, arg P(jw))` (rad,
/// unwrapped, including the delay's `-w L`).
pub fn plant_response(plant: &FoModel, w_rad_s: f64) -> (f64, f64) {
    open_loop(plant, PiGains { kp: 1.0, ki: 0.0 }, w_rad_s)
}

/// Bisection for a zero of `f` in `[a, b]` (log scale), where `f` changes sign.
fn bisect(f: impl Fn(f64) -> f64, mut a: f64, mut b: f64) -> f64 {
    let fa0 = f(a);
    for _ in 0..100 {
        let m = (a * b).sqrt();
        if (f(m) > 0.0) == (fa0 > 0.0) {
            a = m;
        } else {
            b = m;
        }
        if b / a - 1.0 < 1e-13 {
            break;
        }
    }
    (a * b).sqrt()
}

/// Phase and gain margins of `C(s) P(s)` ([module docs](self)).
///
/// Refuses an invalid plant (or `K <= 0`) and gains that are not
/// `Kp > 0`, `Ki >= 0`.
pub fn margins(plant: &FoModel, pi: PiGains) -> Result<Margins, CalibError> {
    check_plant(plant)?;
    check_gains(pi)?;
    let n = ((W_MAX / W_MIN).log10() * PER_DECADE as f64) as usize;
    let ws: Vec<f64> = (0..=n).map(|i| W_MIN * (W_MAX / W_MIN).powf(i as f64 / n as f64)).collect();
    let mag = |w: f64| open_loop(plant, pi, w).0.ln();
    let mut pm: Option<(f64, f64)> = None;
    let mut gm: Option<(f64, f64)> = None;
    let pi_ = std::f64::consts::PI;
    // Phase crossovers: arg L + pi + 2 pi k = 0 for some k >= 0.
    let branch = |w: f64| ((-open_loop(plant, pi, w).1 - pi_) / (2.0 * pi_)).floor();
    for pair in ws.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        if (mag(a) > 0.0) != (mag(b) > 0.0) {
            let w = bisect(mag, a, b);
            // Unwrapped: a margin below 0 (even below -180) means unstable.
            let margin = 180.0 + open_loop(plant, pi, w).1.to_degrees();
            if pm.is_none_or(|(m, _)| margin < m) {
                pm = Some((margin, w));
            }
        }
        let (ka, kb) = (branch(a), branch(b));
        if kb > ka && kb >= 0.0 {
            let target = -pi_ - 2.0 * pi_ * kb;
            let w = bisect(|w| open_loop(plant, pi, w).1 - target, a, b);
            let g = -20.0 * open_loop(plant, pi, w).0.log10();
            if gm.is_none_or(|(m, _)| g < m) {
                gm = Some((g, w));
            }
        }
    }
    // |L| -> infinity at w -> 0 (integrator) and -> 0 at w -> infinity, so a
    // gain crossover exists whenever Ki > 0; with Ki = 0 and K Kp < 1 there is none.
    let (phase_margin_deg, gain_crossover_rad_s) = pm.unwrap_or((f64::INFINITY, f64::NAN));
    Ok(Margins {
        phase_margin_deg,
        gain_crossover_rad_s,
        gain_margin_db: gm.map(|g| g.0),
        phase_crossover_rad_s: gm.map(|g| g.1),
    })
}

/// The closed-loop response `y(i h)`, `i < n`, to a unit setpoint step at
/// `t = 0` (unity feedback, plant at rest, no actuator limit), by implicit
/// Grünwald-Letnikov ([module docs](self)). A delay that is not a multiple
/// of `h` is interpolated linearly in the controller output. `O(n^2)`.
pub fn closed_loop_step(plant: &FoModel, pi: PiGains, h: f64, n: usize) -> Result<Vec<f64>, CalibError> {
    check_plant(plant)?;
    check_gains(pi)?;
    if !(h.is_finite() && h > 0.0) {
        return Err(CalibError::InvalidParameter {
            name: "h",
            value: h,
            allowed: "a finite time step h > 0 s",
        });
    }
    let w = gl_weights(plant.alpha, n);
    let c = plant.t * h.powf(-plant.alpha);
    let g = pi.kp + pi.ki * h;
    let shift = plant.l / h;
    let mut y = vec![0.0; n];
    let mut u = vec![0.0; n];
    let mut integral = 0.0;
    for i in 1..n {
        let memory = dot_rev(&w[1..=i], &y[..i]);
        // Delayed controller output u(t_i - L) = a u_i + b.
        let s = i as f64 - shift;
        let k = s.floor();
        let theta = s - k;
        let at = |j: f64| if j >= 0.0 && (j as usize) < i { u[j as usize] } else { 0.0 };
        let (a, b) = if k as usize + 1 == i && k >= 0.0 {
            (theta, (1.0 - theta) * at(k))
        } else if s >= i as f64 {
            (1.0, 0.0)
        } else {
            (0.0, (1.0 - theta) * at(k) + theta * at(k + 1.0))
        };
        // u_i = g (1 - y_i) + Ki I_(i-1); (c + 1) y_i = K (a u_i + b) - c memory.
        let yi = (plant.k * (a * (g + pi.ki * integral) + b) - c * memory) / (c + 1.0 + plant.k * a * g);
        let e = 1.0 - yi;
        integral += h * e;
        u[i] = pi.kp * e + pi.ki * integral;
        y[i] = yi;
    }
    Ok(y)
}

/// `ITAE = int_0^H t |1 - y(t)| dt` of the closed-loop unit step on the
/// horizon `H = h n` (trapezoidal rule on the simulation grid). The
/// horizon must be stated: with a fractional plant (`alpha < 1`) the error
/// decays only like `t^(-1-alpha)`, so the ITAE grows without bound with
/// `H`, if slowly.
pub fn itae(plant: &FoModel, pi: PiGains, h: f64, n: usize) -> Result<f64, CalibError> {
    let y = closed_loop_step(plant, pi, h, n)?;
    let f = |i: usize| i as f64 * h * (1.0 - y[i]).abs();
    let mut s = 0.0;
    for i in 1..y.len() {
        s += 0.5 * h * (f(i - 1) + f(i));
    }
    Ok(s)
}

/// What [`tune_pi`] looks for; every default is stated on its field.
#[derive(Debug, Clone, PartialEq)]
pub struct TuneSpec {
    /// Phase-margin band, degrees (default 60-65, the paper's).
    pub phase_margin_deg: (f64, f64),
    /// Gain-margin band, dB (default 10-15, the paper's).
    pub gain_margin_db: (f64, f64),
    /// Whether an infinite gain margin satisfies the gain-margin band
    /// (default true: it exceeds any finite margin; set false to demand a
    /// finite margin in the band, which a plant without delay and with
    /// `alpha <= 1` can never give).
    pub accept_infinite_gain_margin: bool,
    /// Gain crossovers searched, rad/s (default 1e-3 to 5: about a tenth of
    /// the camera's sampling rate, 2 pi 8.7 rad/s, above which a sampled
    /// loop no longer behaves like the continuous one).
    pub crossover_rad_s: (f64, f64),
    /// Delay added to the plant's own for the sampled loop, s (default
    /// 1.5 / 8.7 = 0.172: the camera's frame interval, half of it for the
    /// zero-order hold of the command, one for the frame's latency). Without
    /// any delay and with `alpha <= 1` the gain margin is infinite and the
    /// ITAE falls monotonically as the crossover rises, so the optimum would
    /// sit on [`TuneSpec::crossover_rad_s`]'s upper end.
    pub loop_delay_s: f64,
    /// Horizon of the ITAE, s (default 100).
    pub horizon_s: f64,
    /// Simulation steps per `1 / w_c` of each candidate (default 20), with
    /// at most [`TuneSpec::max_steps`] steps.
    pub steps_per_crossover: f64,
    /// Largest simulation (default 8000 steps).
    pub max_steps: usize,
}

impl Default for TuneSpec {
    fn default() -> Self {
        TuneSpec {
            phase_margin_deg: (60.0, 65.0),
            gain_margin_db: (10.0, 15.0),
            accept_infinite_gain_margin: true,
            crossover_rad_s: (1e-3, 5.0),
            loop_delay_s: 1.5 / 8.7,
            horizon_s: 100.0,
            steps_per_crossover: 20.0,
            max_steps: 8000,
        }
    }
}

/// The result of [`tune_pi`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TuneResult {
    /// The gains found.
    pub gains: PiGains,
    /// Their margins with the loop delay ([`TuneSpec::loop_delay_s`]),
    /// computed again on the full frequency scan.
    pub margins: Margins,
    /// ITAE on the horizon, K s^2.
    pub itae: f64,
    /// Simulation step used for the ITAE, s.
    pub step_s: f64,
    /// Whether both bands are met; if false, the gains are the candidate
    /// with the least ITAE among those meeting the phase-margin band.
    pub feasible: bool,
    /// Candidates simulated.
    pub candidates: usize,
}

/// Searches PI gains meeting the phase- and gain-margin bands with the least
/// ITAE.
///
/// Each candidate places the gain crossover at a chosen `w_c` with a chosen
/// phase margin `phi`: `C(j w_c) = e^(j(phi - pi)) / P(j w_c)`, which gives
/// `Kp = |C| cos(arg C)`, `Ki = -w_c |C| sin(arg C)` (valid when
/// `-90 < arg C < 0` deg). `w_c` runs over 60 log-spaced values of
/// [`TuneSpec::crossover_rad_s`], `phi` over the band's ends and middle;
/// each candidate's margins are checked on the full scan (another crossover
/// may set them), its ITAE simulated; the best is refined by a golden-section
/// search in `w_c`.
pub fn tune_pi(plant: &FoModel, spec: &TuneSpec) -> Result<TuneResult, CalibError> {
    check_plant(plant)?;
    check_spec(spec)?;
    let loop_plant = FoModel { l: plant.l + spec.loop_delay_s, ..*plant };
    let plant = &loop_plant;
    let (w_lo, w_hi) = spec.crossover_rad_s;
    let phis = [
        spec.phase_margin_deg.0,
        0.5 * (spec.phase_margin_deg.0 + spec.phase_margin_deg.1),
        spec.phase_margin_deg.1,
    ];
    let mut best: Option<TuneResult> = None;
    let mut best_pm_only: Option<TuneResult> = None;
    let mut candidates = 0;
    let evaluate =
        |w: f64, phi: f64, candidates: &mut usize| -> Result<Option<(TuneResult, bool)>, CalibError> {
            let Some(gains) = place_crossover(plant, w, phi) else { return Ok(None) };
            let m = margins(plant, gains)?;
            let pm_ok = m.phase_margin_deg >= spec.phase_margin_deg.0 - 1e-6
                && m.phase_margin_deg <= spec.phase_margin_deg.1 + 1e-6;
            if !pm_ok {
                return Ok(None);
            }
            let gm_ok = match m.gain_margin_db {
                Some(g) => g >= spec.gain_margin_db.0 && g <= spec.gain_margin_db.1,
                None => spec.accept_infinite_gain_margin,
            };
            let (h, n) = grid(spec, m.gain_crossover_rad_s);
            let j = itae(plant, gains, h, n)?;
            *candidates += 1;
            Ok(Some((
                TuneResult { gains, margins: m, itae: j, step_s: h, feasible: gm_ok, candidates: 0 },
                gm_ok,
            )))
        };
    let n_w = 60;
    let mut best_w = (f64::NAN, f64::NAN);
    for &phi in &phis {
        for i in 0..n_w {
            let w = w_lo * (w_hi / w_lo).powf(i as f64 / (n_w - 1) as f64);
            if let Some((r, ok)) = evaluate(w, phi, &mut candidates)? {
                let slot = if ok { &mut best } else { &mut best_pm_only };
                if slot.is_none_or(|b| r.itae < b.itae) {
                    *slot = Some(r);
                    if ok {
                        best_w = (w, phi);
                    }
                }
            }
        }
    }
    // Golden-section refinement of w_c around the best feasible candidate.
    if let Some(b) = best {
        let (w0, phi) = best_w;
        let step = (w_hi / w_lo).powf(1.0 / (n_w - 1) as f64);
        let (mut a, mut c) = ((w0 / step).ln(), (w0 * step).ln());
        let gr = 0.5 * (5f64.sqrt() - 1.0);
        let mut keep = b;
        for _ in 0..12 {
            let x1 = c - gr * (c - a);
            let x2 = a + gr * (c - a);
            let mut f = |x: f64, cand: &mut usize| -> Result<f64, CalibError> {
                Ok(match evaluate(x.exp(), phi, cand)? {
                    Some((r, true)) => {
                        if r.itae < keep.itae {
                            keep = r;
                        }
                        r.itae
                    }
                    _ => f64::INFINITY,
                })
            };
            let (f1, f2) = (f(x1, &mut candidates)?, f(x2, &mut candidates)?);
            if f1 < f2 {
                c = x2;
            } else {
                a = x1;
            }
        }
        best = Some(keep);
    }
    match best.or(best_pm_only) {
        Some(mut r) => {
            r.candidates = candidates;
            Ok(r)
        }
        None => Err(CalibError::InvalidParameter {
            name: "phase_margin_deg",
            value: spec.phase_margin_deg.0,
            allowed: "a band reachable by a PI with its crossover in crossover_rad_s (none was found)",
        }),
    }
}

/// Simulation grid of a candidate: `steps_per_crossover` steps per `1/w_c`,
/// capped at `max_steps` over the horizon.
fn grid(spec: &TuneSpec, w_c: f64) -> (f64, usize) {
    let mut h = 1.0 / (spec.steps_per_crossover * w_c);
    let mut n = (spec.horizon_s / h).ceil() as usize + 1;
    if n > spec.max_steps {
        n = spec.max_steps;
        h = spec.horizon_s / (n - 1) as f64;
    }
    (h, n.max(2))
}

/// The PI placing the gain crossover at `w` with phase margin `phi_deg`, if
/// both gains come out positive.
fn place_crossover(plant: &FoModel, w: f64, phi_deg: f64) -> Option<PiGains> {
    let (mag_p, arg_p) = plant_response(plant, w);
    let mag_c = 1.0 / mag_p;
    let arg_c = (phi_deg - 180.0).to_radians() - arg_p;
    let (kp, ki) = (mag_c * arg_c.cos(), -w * mag_c * arg_c.sin());
    (kp > 0.0 && ki > 0.0 && kp.is_finite() && ki.is_finite()).then_some(PiGains { kp, ki })
}

fn check_spec(s: &TuneSpec) -> Result<(), CalibError> {
    let bad = |name, value, allowed| Err(CalibError::InvalidParameter { name, value, allowed });
    let (p0, p1) = s.phase_margin_deg;
    if !(p0 > 0.0 && p0 <= p1 && p1 < 90.0) {
        return bad("phase_margin_deg", p0, "a band 0 < min <= max < 90 deg");
    }
    let (g0, g1) = s.gain_margin_db;
    if !(g0.is_finite() && g0 <= g1) {
        return bad("gain_margin_db", g0, "a band min <= max, dB");
    }
    let (w0, w1) = s.crossover_rad_s;
    if !(w0 > 0.0 && w0 < w1 && w1.is_finite()) {
        return bad("crossover_rad_s", w0, "a range 0 < min < max rad/s");
    }
    if !(s.loop_delay_s.is_finite() && s.loop_delay_s >= 0.0) {
        return bad("loop_delay_s", s.loop_delay_s, "a finite delay >= 0 s");
    }
    if !(s.horizon_s.is_finite() && s.horizon_s > 0.0) {
        return bad("horizon_s", s.horizon_s, "a finite horizon > 0 s");
    }
    if !(s.steps_per_crossover >= 2.0 && s.max_steps >= 10) {
        return bad("steps_per_crossover", s.steps_per_crossover, ">= 2, with max_steps >= 10");
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// K/(T s + 1) with Ki/Kp = 1/T cancels the pole: L = w_c e^(-L s) / s, w_c = Kp K / T.
    fn cancelled(l: f64) -> (FoModel, PiGains, f64) {
        let plant = FoModel { k: 2.0, t: 10.0, alpha: 1.0, l };
        let kp = 1.5;
        (plant, PiGains { kp, ki: kp / 10.0 }, kp * 2.0 / 10.0)
    }

    #[test]
    fn margins_of_an_integrator_loop_are_exact() {
        let (plant, pi, wc) = cancelled(0.0);
        let m = margins(&plant, pi).unwrap();
        assert!((m.gain_crossover_rad_s / wc - 1.0).abs() < 1e-9, "{m:?}");
        assert!((m.phase_margin_deg - 90.0).abs() < 1e-7, "{m:?}");
        assert_eq!(m.gain_margin_db, None);
        // With a delay: PM = 90 - w_c L (deg), phase crossover pi / (2 L), GM = w_p / w_c.
        let (plant, pi, wc) = cancelled(0.5);
        let m = margins(&plant, pi).unwrap();
        assert!((m.phase_margin_deg - (90.0 - (wc * 0.5).to_degrees())).abs() < 1e-7, "{m:?}");
        let wp = std::f64::consts::PI / (2.0 * 0.5);
        assert!((m.phase_crossover_rad_s.unwrap() / wp - 1.0).abs() < 1e-9, "{m:?}");
        assert!((m.gain_margin_db.unwrap() - 20.0 * (wp / wc).log10()).abs() < 1e-8, "{m:?}");
    }

    #[test]
    fn fractional_plant_without_delay_has_infinite_gain_margin() {
        let plant = FoModel { k: 1.3026, t: 12.367, alpha: 0.5, l: 0.0 };
        let m = margins(&plant, PiGains { kp: 65.73, ki: 1.17 }).unwrap();
        assert_eq!(m.gain_margin_db, None);
        assert!(m.phase_margin_deg > 90.0, "{m:?}");
    }

    #[test]
    fn closed_loop_of_the_integrator_loop_is_first_order() {
        // Y = w_c / (s + w_c): y = 1 - e^(-w_c t), ITAE = 1 / w_c^2 on an infinite horizon.
        let (plant, pi, wc) = cancelled(0.0);
        let h = 0.01;
        let n = (60.0 / h) as usize;
        let y = closed_loop_step(&plant, pi, h, n).unwrap();
        let worst = y
            .iter()
            .enumerate()
            .map(|(i, &v)| (v - (1.0 - (-wc * i as f64 * h).exp())).abs())
            .fold(0.0, f64::max);
        assert!(worst < 5e-3, "max error {worst}");
        let j = itae(&plant, pi, h, n).unwrap();
        assert!((j * wc * wc - 1.0).abs() < 0.01, "ITAE {j}, expected {}", 1.0 / (wc * wc));
    }

    #[test]
    fn tuning_meets_the_phase_margin_band() {
        let plant = FoModel { k: 1.3026, t: 12.367, alpha: 0.5, l: 0.0 };
        let spec = TuneSpec::default();
        let r = tune_pi(&plant, &spec).unwrap();
        eprintln!("{r:?}");
        let paper = PiGains { kp: 65.73, ki: 1.17 };
        let with_delay = FoModel { l: spec.loop_delay_s, ..plant };
        eprintln!(
            "paper: {:?} (no delay), {:?} (loop delay)",
            margins(&plant, paper).unwrap(),
            margins(&with_delay, paper).unwrap()
        );
        assert!(r.feasible, "{r:?}");
        let pm = r.margins.phase_margin_deg;
        assert!((60.0 - 1e-6..=65.0 + 1e-6).contains(&pm), "{r:?}");
        let gm = r.margins.gain_margin_db.unwrap();
        assert!((10.0..=15.0).contains(&gm), "{r:?}");
        // No feasible neighbour on the search grid does better.
        for f in [0.9, 0.95, 1.05, 1.1] {
            let w = r.margins.gain_crossover_rad_s * f;
            if let Some(g) = place_crossover(&with_delay, w, pm) {
                let m = margins(&with_delay, g).unwrap();
                if m.gain_margin_db.is_some_and(|g| (10.0..=15.0).contains(&g)) {
                    let (h, n) = grid(&spec, w);
                    assert!(itae(&with_delay, g, h, n).unwrap() >= r.itae * 0.999, "{f}");
                }
            }
        }
        // The paper's gains on this reading of the units: crossover far above
        // the camera's Nyquist frequency (27 rad/s), unstable with the loop delay.
        let m = margins(&with_delay, paper).unwrap();
        assert!(m.gain_crossover_rad_s > 27.0 && m.gain_margin_db.unwrap() < 0.0, "{m:?}");
    }
}
