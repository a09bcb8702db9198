//! Closed-loop metrics of `twin control compare`, from noise-free series
//! sampled at a fixed period: the 16 points against their setpoints, the
//! field's spread over all plate cells, the commands.
//!
//! Windows (from `from_s`, the step being judged): errors and ITAE are
//! integrated from `from_s` to the end, with time measured from `from_s`;
//! "after the rise" starts at the first sample where every point is within
//! 0.5 K of its setpoint; the transient spread is the largest max - min over
//! the first `transient_s` after `from_s`, the steady spread the mean over
//! the last `steady_s` of the run. Channel metrics are means over the 16
//! channels (per channel, as the paper reports ITAE).

use plate_model::{N_PATCHES, PWM_FULL_COUNTS};
use serde::Serialize;

/// Sampled noise-free series of one run.
#[derive(Debug, Clone, Default)]
pub struct Trace {
    /// Sample times, s (uniform).
    pub t_s: Vec<f64>,
    /// Noise-free points, deg C.
    pub points_c: Vec<[f64; N_PATCHES]>,
    /// Setpoints (None: not controlled), deg C.
    pub setpoints_c: Vec<[Option<f64>; N_PATCHES]>,
    /// Max - min of the field over all plate cells, K.
    pub maxmin_k: Vec<f64>,
    /// Standard deviation of the field over the plate cells, K.
    pub std_k: Vec<f64>,
    /// Host commands, counts.
    pub commands: Vec<[i16; N_PATCHES]>,
}

/// What `twin control compare --json` writes per controller.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metrics {
    /// Integral of (t - from) |e| dt, K s^2, mean over channels.
    pub itae: f64,
    /// The same from the first time every point is within 0.5 K, K s^2.
    pub itae_after_rise: f64,
    /// When that was, s after `from_s` (None: never).
    pub rise_s: Option<f64>,
    /// Integral of |e| dt, K s, mean over channels.
    pub iae: f64,
    /// Last time any point is outside 2 % of the step, s after `from_s`
    /// (None: still outside at the end).
    pub settling_s: Option<f64>,
    /// Largest excursion of a point beyond its setpoint, in the step's direction, K.
    pub overshoot_k: f64,
    /// Largest max - min over all cells in the transient window, K.
    pub maxmin_transient_k: f64,
    /// Mean max - min over all cells in the steady window, K.
    pub maxmin_steady_k: f64,
    /// Largest spatial standard deviation in the transient window, K.
    pub std_transient_k: f64,
    /// Mean spatial standard deviation in the steady window, K.
    pub std_steady_k: f64,
    /// Mean |setpoint - point| over the steady window, K (mean over channels).
    pub steady_error_k: f64,
    /// Sum of |P| dt over the modules from `from_s`, J (from the simulation).
    pub energy_j: f64,
    /// Time with at least one command at its limit (+-4000), s.
    pub saturated_s: f64,
    /// Largest |command| seen, counts.
    pub max_command_counts: i32,
}

/// The metrics of `trace` for the step at `from_s`.
pub fn metrics(trace: &Trace, from_s: f64, transient_s: f64, steady_s: f64, energy_j: f64) -> Metrics {
    let n = trace.t_s.len();
    let dt = if n > 1 { trace.t_s[1] - trace.t_s[0] } else { 0.0 };
    let end = trace.t_s.last().copied().unwrap_or(0.0);
    let idx: Vec<usize> = (0..n).filter(|&k| trace.t_s[k] >= from_s - 1e-9).collect();
    let err = |k: usize, p: usize| trace.setpoints_c[k][p].map(|s| s - trace.points_c[k][p]);
    // The step: setpoint at from_s minus the points just before.
    let k0 = idx.first().copied().unwrap_or(0);
    let before = k0.saturating_sub(1);
    let step: [f64; N_PATCHES] = std::array::from_fn(|p| {
        trace.setpoints_c.get(k0).and_then(|s| s[p]).map_or(0.0, |s| s - trace.points_c[before][p])
    });
    let rise_k =
        idx.iter().copied().find(|&k| (0..N_PATCHES).all(|p| err(k, p).is_none_or(|e| e.abs() <= 0.5)));
    let (mut itae, mut itae_after, mut iae, mut over) = (0.0, 0.0, 0.0, 0.0f64);
    let mut last_out: Option<f64> = None;
    let (mut tr_mm, mut tr_sd, mut st_mm, mut st_sd, mut st_e, mut st_n) =
        (0.0f64, 0.0f64, 0.0, 0.0, 0.0, 0usize);
    let (mut sat, mut peak) = (0.0, 0i32);
    for &k in &idx {
        let t = trace.t_s[k] - from_s;
        let mut e_sum = 0.0;
        let mut outside = false;
        for p in 0..N_PATCHES {
            let Some(e) = err(k, p) else { continue };
            e_sum += e.abs();
            itae += t * e.abs() * dt / N_PATCHES as f64;
            iae += e.abs() * dt / N_PATCHES as f64;
            if rise_k.is_some_and(|r| k >= r) {
                itae_after += t * e.abs() * dt / N_PATCHES as f64;
            }
            if step[p].abs() > 0.1 {
                over = over.max(-e * step[p].signum());
                outside |= e.abs() > 0.02 * step[p].abs();
            }
        }
        if outside {
            last_out = Some(t);
        }
        if t <= transient_s {
            tr_mm = tr_mm.max(trace.maxmin_k[k]);
            tr_sd = tr_sd.max(trace.std_k[k]);
        }
        if trace.t_s[k] >= end - steady_s {
            st_mm += trace.maxmin_k[k];
            st_sd += trace.std_k[k];
            st_e += e_sum / N_PATCHES as f64;
            st_n += 1;
        }
        let c = trace.commands[k];
        if c.iter().any(|v| v.unsigned_abs() as i32 >= PWM_FULL_COUNTS) {
            sat += dt;
        }
        peak = c.iter().fold(peak, |m, v| m.max(v.unsigned_abs() as i32));
    }
    let st = st_n.max(1) as f64;
    Metrics {
        itae,
        itae_after_rise: itae_after,
        rise_s: rise_k.map(|k| trace.t_s[k] - from_s),
        iae,
        settling_s: match last_out {
            None => Some(0.0),
            Some(t) if t < end - from_s - dt / 2.0 => Some(t + dt),
            Some(_) => None,
        },
        overshoot_k: over.max(0.0),
        maxmin_transient_k: tr_mm,
        maxmin_steady_k: st_mm / st,
        std_transient_k: tr_sd,
        std_steady_k: st_sd / st,
        steady_error_k: st_e / st,
        energy_j,
        saturated_s: sat,
        max_command_counts: peak,
    }
}

/// Whether a closed loop is stable on a run, from its noise-free points:
/// the plant is stable open loop and the commands are bounded, so an
/// unstable loop shows as a limit cycle or drift, not a blow-up; what is
/// checked is that the points stayed near their setpoints and settled.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stability {
    /// Every point finite and never beyond its setpoint by more than the overshoot allowed.
    pub bounded: bool,
    /// Every point within the tolerance of its setpoint over the whole steady window.
    pub converged: bool,
    /// Largest |setpoint - point| over the steady window and the channels, K.
    pub peak_steady_error_k: f64,
    /// Largest excursion beyond a setpoint, in the step's direction, from `from_s`, K.
    pub overshoot_k: f64,
}

impl Stability {
    /// Bounded and converged.
    pub fn stable(&self) -> bool {
        self.bounded && self.converged
    }
}

/// The [`Stability`] of `trace` for the step at `from_s`: converged when
/// every point stays within `tolerance_k` over the last `steady_s`, bounded
/// when no point overshoots by more than `max_overshoot_k`.
pub fn stability(
    trace: &Trace,
    from_s: f64,
    steady_s: f64,
    tolerance_k: f64,
    max_overshoot_k: f64,
) -> Stability {
    let m = metrics(trace, from_s, 0.0, steady_s, 0.0);
    let end = trace.t_s.last().copied().unwrap_or(0.0);
    let mut peak = 0.0f64;
    let mut finite = !trace.t_s.is_empty();
    for (k, t) in trace.t_s.iter().enumerate() {
        finite &= trace.points_c[k].iter().all(|v| v.is_finite());
        if *t < end - steady_s || *t < from_s {
            continue;
        }
        for (p, sp) in trace.setpoints_c[k].iter().enumerate() {
            if let Some(sp) = sp {
                peak = peak.max((sp - trace.points_c[k][p]).abs());
            }
        }
    }
    Stability {
        bounded: finite && m.overshoot_k <= max_overshoot_k,
        converged: finite && peak <= tolerance_k,
        peak_steady_error_k: if finite { peak } else { f64::INFINITY },
        overshoot_k: m.overshoot_k,
    }
}

/// Max - min and standard deviation of a field.
pub fn spread(field: &[f64]) -> (f64, f64) {
    if field.is_empty() {
        return (0.0, 0.0);
    }
    let (lo, hi) = field.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| (l.min(v), h.max(v)));
    let mean = field.iter().sum::<f64>() / field.len() as f64;
    let var = field.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / field.len() as f64;
    (hi - lo, var.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A first-order rise to +10 K with time constant tau on every channel.
    fn first_order(tau: f64) -> Trace {
        let mut tr = Trace::default();
        for k in 0..=6000 {
            let t = k as f64 * 0.1;
            tr.t_s.push(t);
            tr.points_c.push([20.0 + 10.0 * (1.0 - (-t / tau).exp()); N_PATCHES]);
            tr.setpoints_c.push([Some(30.0); N_PATCHES]);
            tr.maxmin_k.push(if t < 50.0 { 2.0 } else { 0.5 });
            tr.std_k.push(0.1);
            tr.commands.push([if t < 10.0 { 4000 } else { 100 }; N_PATCHES]);
        }
        tr
    }

    #[test]
    fn metrics_of_a_first_order_rise_match_their_closed_forms() {
        let tau = 20.0;
        let m = metrics(&first_order(tau), 0.0, 100.0, 60.0, 1.0);
        // IAE = 10 tau, ITAE = 10 tau^2 (tails beyond 600 s are negligible).
        assert!((m.iae - 10.0 * tau).abs() < 0.6, "{}", m.iae);
        assert!((m.itae - 10.0 * tau * tau).abs() < 15.0, "{}", m.itae);
        // Within 2 % (0.2 K) from tau ln 50 = 78.2 s; within 0.5 K from tau ln 20.
        let settle = m.settling_s.expect("settles");
        assert!((settle - tau * 50f64.ln()).abs() < 0.2, "{settle}");
        let rise = m.rise_s.expect("rises");
        assert!((rise - tau * 20f64.ln()).abs() < 0.2, "{rise}");
        // After the rise: 10 exp(-t/tau) (t) integrated from t_r.
        let tr = tau * 20f64.ln();
        let after = 10.0 * tau * (tr + tau) * (-tr / tau).exp();
        assert!((m.itae_after_rise - after).abs() < 0.02 * after, "{} vs {after}", m.itae_after_rise);
        assert_eq!((m.overshoot_k, m.maxmin_transient_k, m.maxmin_steady_k), (0.0, 2.0, 0.5));
        assert!((m.saturated_s - 10.0).abs() < 0.15 && m.max_command_counts == 4000, "{}", m.saturated_s);
    }

    #[test]
    fn a_settled_rise_is_stable_and_a_limit_cycle_is_not() {
        let tr = first_order(20.0);
        let s = stability(&tr, 0.0, 60.0, 0.05, 0.5);
        assert!(s.stable() && s.peak_steady_error_k < 1e-6, "{s:?}");
        // A 0.2 K oscillation that never decays: bounded, not converged.
        let mut cyc = tr.clone();
        for (k, p) in cyc.points_c.iter_mut().enumerate() {
            *p = [30.0 + 0.2 * (k as f64 * 0.05).sin(); N_PATCHES];
        }
        let s = stability(&cyc, 0.0, 60.0, 0.05, 0.5);
        assert!(s.bounded && !s.converged && (s.peak_steady_error_k - 0.2).abs() < 0.01, "{s:?}");
        // Overshooting by 1 K is not bounded by 0.5 K; a NaN is neither.
        let mut over = tr.clone();
        over.points_c[3000] = [31.0; N_PATCHES];
        assert!(!stability(&over, 0.0, 60.0, 0.05, 0.5).bounded);
        over.points_c[5990][2] = f64::NAN;
        let s = stability(&over, 0.0, 60.0, 0.05, 0.5);
        assert!(!s.bounded && !s.converged, "{s:?}");
    }

    #[test]
    fn spread_is_range_and_population_std() {
        let (r, s) = spread(&[1.0, 3.0, 1.0, 3.0]);
        assert_eq!((r, s), (2.0, 1.0));
    }
}
