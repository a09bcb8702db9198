//! Where the outer iteration starts when the sink node is fitted: a staged
//! fit with a scan of the sink's time constant and conductance, several
//! joint fits from the best of them, the lowest cost kept.
//!
//! From the nominal start the joint Levenberg-Marquardt iteration over the
//! plate (k, g_p, h) and the sink node (C, G) often ends in a poor local
//! minimum: the data determine the sink's time constant C / G and the ratio
//! of its Joule heat to G well, but its scale (C, G and the Joule heat
//! together) only weakly, and along that valley h and the g_p trade
//! against the sink's warming. The stages:
//!
//! 1. `plate`: the plate's parameters alone, the sink node held at the
//!    start's C and G (the gains, cooling gains and Joule heat, linear,
//!    are always eliminated);
//! 2. `scan`: the cost at every pair of [`SCAN_TAUS_S`] x [`SCAN_G_W_PER_K`]
//!    with the plate stage's parameters (one model evaluation each);
//! 3. `joint`: all parameters from the [`JOINT_STARTS`] best scan points,
//!    and from the start itself (the one path before this module);
//! 4. the full problem from the lowest-cost joint optimum.
//!
//! Stages 1-3 run on the problem thinned to every [`super::solve::WARM_STRIDE`]-th frame
//! (when the window has enough frames); every start and its outcome is in
//! the report ([`StartOutcome`]).

use super::CalibError;
use super::engine::{Nl, Problem, bounds, rig_for};
use super::report::StartOutcome;
use super::solve::{LmResult, LmSettings, levenberg_marquardt, warm_problem};

/// Sink time constants C / G that the scan tries, s (rigs span about
/// 20..500 s: a bare module base to a heavy block on a slow fan).
pub(crate) const SCAN_TAUS_S: [f64; 5] = [20.0, 50.0, 120.0, 300.0, 700.0];

/// Sink conductances to ambient that the scan tries, W/K.
pub(crate) const SCAN_G_W_PER_K: [f64; 3] = [0.5, 1.5, 4.5];

/// Joint fits started from the best scan points.
pub(crate) const JOINT_STARTS: usize = 3;

/// The sink node's positions in the nonlinear parameters, when it is fitted.
pub(crate) fn sink_indices(nl: &[Nl]) -> Option<(usize, usize)> {
    let ic = nl.iter().position(|&p| p == Nl::SinkCapacity)?;
    let ig = nl.iter().position(|&p| p == Nl::SinkToAmbient)?;
    Some((ic, ig))
}

/// `theta` with the sink node at time constant `tau_s` and conductance
/// `g`, each clamped to its bounds.
fn with_sink(theta: &[f64], (ic, ig): (usize, usize), tau_s: f64, g: f64) -> Vec<f64> {
    let [glo, ghi] = bounds(Nl::SinkToAmbient);
    let [clo, chi] = bounds(Nl::SinkCapacity);
    let g = g.clamp(glo, ghi);
    let mut t = theta.to_vec();
    t[ig] = g.ln();
    t[ic] = (tau_s * g).clamp(clo, chi).ln();
    t
}

/// The outcome of a fit on the (thinned) problem, for the report.
fn outcome(label: String, start: &[f64], sink: (usize, usize), lm: &LmResult, m: usize) -> StartOutcome {
    let (ic, ig) = sink;
    StartOutcome {
        label,
        start_sink_time_constant_s: (start[ic] - start[ig]).exp(),
        start_sink_conductance_to_ambient_w_per_k: start[ig].exp(),
        end_sink_time_constant_s: (lm.eval.theta[ic] - lm.eval.theta[ig]).exp(),
        end_sink_conductance_to_ambient_w_per_k: lm.eval.theta[ig].exp(),
        rmse_k: (lm.eval.cost / m.max(1) as f64).sqrt(),
        stop_reason: lm.stop,
        iterations: lm.iterations,
        chosen: false,
    }
}

/// The plate stage: the problem without the sink node's parameters, the
/// sink held at `theta`'s; returns `theta` with the plate's optimum.
fn plate_stage(
    pb: &Problem<'_>,
    theta: &[f64],
    sink: (usize, usize),
    s: &LmSettings,
) -> Result<(Vec<f64>, LmResult), CalibError> {
    let (ic, ig) = sink;
    let keep: Vec<usize> = (0..theta.len()).filter(|&i| i != ic && i != ig).collect();
    let mut layout = pb.layout.clone();
    layout.nl = keep.iter().map(|&i| pb.layout.nl[i]).collect();
    // The base carries the held sink (and every other given value).
    let base = rig_for(&pb.base, &pb.layout.nl, theta);
    let sub = Problem { base, layout, ..pb.clone_on(pb.data) };
    let t0: Vec<f64> = keep.iter().map(|&i| theta[i]).collect();
    let lm = levenberg_marquardt(&sub, t0, s)?;
    let mut out = theta.to_vec();
    for (k, &i) in keep.iter().enumerate() {
        out[i] = lm.eval.theta[k];
    }
    Ok((out, lm))
}

/// The staged fit from `theta0` (see the module's documentation): the full
/// problem's optimum and every start's outcome (the chosen one marked).
/// Without the sink node fitted: the warm-started fit alone, no outcomes.
pub(crate) fn fit_with_starts(
    pb: &Problem<'_>,
    theta0: Vec<f64>,
    s: &LmSettings,
) -> Result<(LmResult, Vec<StartOutcome>), CalibError> {
    let Some(sink) = sink_indices(&pb.layout.nl) else {
        return Ok((super::solve::fit(pb, theta0, s)?, Vec::new()));
    };
    let thin_data = warm_problem(pb);
    let thin = match &thin_data {
        Some(d) => pb.clone_on(d),
        None => pb.clone_on(pb.data),
    };
    let m = thin.data.fit.y.len();
    let mut evaluations = 0;
    let mut outcomes = Vec::new();
    let mut results: Vec<LmResult> = Vec::new();

    // 1. The plate with the sink held at the start.
    let (theta_p, plate) = plate_stage(&thin, &theta0, sink, s)?;
    evaluations += plate.evaluations;

    // 2. The scan of the sink node at the plate's optimum.
    let mut scan: Vec<(f64, Vec<f64>)> = Vec::new();
    for &tau in &SCAN_TAUS_S {
        for &g in &SCAN_G_W_PER_K {
            let t = with_sink(&theta_p, sink, tau, g);
            let cost = thin.eval(&t)?.cost;
            evaluations += 1;
            if cost.is_finite() {
                scan.push((cost, t));
            }
        }
    }
    scan.sort_by(|a, b| a.0.total_cmp(&b.0));

    // 3. Joint fits: the start itself, then the best scan points.
    let mut starts: Vec<(String, Vec<f64>)> = vec![("nominal start".to_string(), theta0.clone())];
    for (_, t) in scan.into_iter().take(JOINT_STARTS) {
        let (tau, g) = ((t[sink.0] - t[sink.1]).exp(), t[sink.1].exp());
        starts.push((format!("plate stage, then sink scan: tau {tau:.0} s, G {g:.2} W/K"), t));
    }
    for (label, t) in starts {
        let lm = levenberg_marquardt(&thin, t.clone(), s)?;
        evaluations += lm.evaluations;
        outcomes.push(outcome(label, &t, sink, &lm, m));
        results.push(lm);
    }
    let best = (0..results.len())
        .filter(|&i| results[i].eval.cost.is_finite())
        .min_by(|&a, &b| results[a].eval.cost.total_cmp(&results[b].eval.cost));
    let Some(best) = best else {
        // Every start failed: the plain fit reports why.
        return Ok((super::solve::fit(pb, theta0, s)?, outcomes));
    };
    outcomes[best].chosen = true;
    let start = results.swap_remove(best).eval.theta;

    // 4. The full problem from the winner (already done when not thinned).
    let mut lm = levenberg_marquardt(pb, start, s)?;
    lm.evaluations += evaluations;
    Ok((lm, outcomes))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The scan's starts hold the time constant and conductance asked for,
    /// within the bounds, and leave the plate's parameters alone.
    #[test]
    fn a_sink_start_sets_the_time_constant_and_the_conductance() {
        let nl = [Nl::Conductivity, Nl::SinkCapacity, Nl::SinkToAmbient];
        let sink = sink_indices(&nl).unwrap_or((9, 9));
        assert_eq!(sink, (1, 2));
        let theta = [150f64.ln(), 900f64.ln(), 3f64.ln()];
        for &tau in &SCAN_TAUS_S {
            for &g in &SCAN_G_W_PER_K {
                let t = with_sink(&theta, sink, tau, g);
                assert_eq!(t[0], theta[0]);
                assert!(((t[1] - t[2]).exp() - tau).abs() < 1e-9 * tau);
                assert!((t[2].exp() - g).abs() < 1e-12 * g);
            }
        }
        // A capacity beyond its bound is clamped, not extrapolated.
        let t = with_sink(&theta, sink, 1e9, 10.0);
        assert!((t[1].exp() - bounds(Nl::SinkCapacity)[1]).abs() < 1e-6);
        assert_eq!(sink_indices(&nl[..2]), None);
    }
}
