//! Isolation: which change explains a residual best.
//!
//! Every hypothesis predicts the residual (measured minus twin) from the
//! change's onset on as one scalar times a signature that the twin computes
//! from the commands it saw, by the same reduced model:
//!
//! | hypothesis | signature (response at the 16 points to ...) | parameter |
//! |---|---|---|
//! | module `p` gain | the module's own heat `P_p(t)` | theta: -0.5 = half the gain lost, -1 = open, -2 = reversed |
//! | module `p` stuck | `a - P_p(t)`: a constant heat replacing the commanded one | a, W |
//! | disturbance at `p` | heat `-(T_p(t) - T_amb)` over a square twice the patch | extra loss, W/(m^2 K) |
//! | supply | `sum_p P_p(t)` | theta (-1: all modules off) |
//! | camera bias | 1 K at every point | offset, K |
//! | end of active fault `j` | minus fault `j`'s own effect | c (1: it ended) |
//!
//! Each is a one-parameter weighted least-squares fit (weights: the
//! residuals' predicted variances); the smallest weighted residual sum of
//! squares wins, over a few candidate onsets around the detector's
//! estimate. Ends are tried first and win ties (an ended bias and a new
//! opposite bias fit equally well).

use plate_model::{FaultKind, N_PATCHES};

use crate::shadow::ShadowModel;

/// One frame interval of the detector's history.
#[derive(Debug, Clone)]
pub(crate) struct Sample {
    /// Frame time, s.
    pub(crate) t_s: f64,
    /// Whether the frame is usable (not frozen by an FFC, not settling after one).
    pub(crate) valid: bool,
    /// Measured minus twin minus the offsets in force, K.
    pub(crate) residual_k: [f64; N_PATCHES],
    /// The twin's prediction at the points, deg C.
    pub(crate) predicted_c: [f64; N_PATCHES],
    /// The slow per-point offset estimate in force at this frame, K.
    pub(crate) bias_k: [f64; N_PATCHES],
    /// Command segments since the previous frame: (duration s, module heat W).
    pub(crate) segments: Vec<(f64, [f64; N_PATCHES])>,
}

/// A kind of change, with its channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Family {
    /// Module gain scaled by 1 + theta.
    Gain(usize),
    /// Module heat replaced by a constant a, W.
    Stuck(usize),
    /// Extra loss around a patch, W/(m^2 K).
    Disturbance(usize),
    /// All modules' heat scaled by 1 + theta.
    Supply,
    /// Common offset of the image, K.
    Bias,
    /// The active fault with this index ended.
    End(usize),
}

/// A fault the twin has adopted: its effect is part of the prediction.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ActiveFault {
    /// Label kind raised.
    pub(crate) kind: FaultKind,
    /// Channel raised.
    pub(crate) channel: i32,
    /// Its model (never `End`).
    pub(crate) family: Family,
    /// Its fitted parameter.
    pub(crate) param: f64,
    /// When it was raised, s.
    pub(crate) raised_s: f64,
    /// Modal state of its effect per unit parameter (module faults keep
    /// theirs in [`ActiveFault::module`]).
    pub(crate) q_unit: Vec<f64>,
    /// Least-squares sums since the onset: sum <s, target>, sum <s, s>
    /// (weighted), whose ratio is the parameter.
    pub(crate) ls_num: f64,
    /// See `ls_num`.
    pub(crate) ls_den: f64,
    /// For a module fault (gain or stuck), the modal states of the
    /// module's commanded heat and of 1 W since the onset, and the running
    /// sums that compare the two explanations as data comes in.
    pub(crate) module: Option<ModuleFit>,
}

/// Running comparison of "gain changed" and "stuck" for one module since a
/// fault's onset (weighted least squares, updated every frame).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ModuleFit {
    /// The module.
    pub(crate) patch: usize,
    /// Modal state of the response to the module's commanded heat.
    pub(crate) q_g: Vec<f64>,
    /// Modal state of the response to 1 W on the module.
    pub(crate) q_s: Vec<f64>,
    /// Weighted sums of r0.r0, r0.g, r0.s, g.g, s.s, g.s over the usable
    /// frames (r0: the residual without this fault).
    pub(crate) sums: [f64; 6],
    /// A kind the data has preferred since the given time, not yet reported.
    pub(crate) pending: Option<(FaultKind, f64)>,
}

impl ModuleFit {
    /// Adds one frame: `r0` the residual without this fault, `g`, `s` the
    /// two responses, K.
    pub(crate) fn add(
        &mut self,
        r0: &[f64; N_PATCHES],
        g: &[f64; N_PATCHES],
        s: &[f64; N_PATCHES],
        w: &[f64; N_PATCHES],
    ) {
        for i in 0..N_PATCHES {
            let (r, g, s, w) = (r0[i], g[i], s[i], w[i]);
            self.sums[0] += r * r * w;
            self.sums[1] += r * g * w;
            self.sums[2] += r * s * w;
            self.sums[3] += g * g * w;
            self.sums[4] += s * s * w;
            self.sums[5] += g * s * w;
        }
    }

    /// Gain explanation: (theta, rss), theta limited to what a module can do.
    pub(crate) fn gain(&self) -> Option<(f64, f64)> {
        let [rr, rg, _, gg, _, _] = self.sums;
        (gg > 0.0).then(|| (rg / gg, rr - rg * rg / gg)).filter(|(t, _)| GAIN_RANGE.contains(t))
    }

    /// Stuck explanation: (a W, rss) of r0 = a s - g.
    pub(crate) fn stuck(&self) -> Option<(f64, f64)> {
        let [rr, rg, rs, gg, ss, gs] = self.sums;
        (ss > 0.0).then(|| {
            let a = (rs + gs) / ss;
            (a, rr + 2.0 * rg + gg - a * a * ss)
        })
    }
}

/// What a module's gain factor 1 + theta can be: fatigue or an open
/// circuit lowers it, a polarity swap flips it; more heat than commanded is
/// a stuck module or an external load.
const GAIN_RANGE: std::ops::RangeInclusive<f64> = -2.5..=0.25;

impl ActiveFault {
    /// Adds this fault's modal forcing per unit parameter over a segment
    /// into `unit`, with module
    /// heats `powers_w` and predicted point excess temperatures `excess_k`.
    /// Module faults (gain, stuck) are propagated through their
    /// [`ModuleFit`] instead, and add nothing here.
    pub(crate) fn add_forcing(
        &self,
        shadow: &ShadowModel,
        powers_w: &[f64; N_PATCHES],
        excess_k: &[f64; N_PATCHES],
        unit: &mut [f64],
    ) {
        let mut add = |modal: &[f64], s: f64| unit.iter_mut().zip(modal).for_each(|(f, m)| *f += s * m);
        match self.family {
            Family::Disturbance(p) => add(shadow.disturbance_modal(p), excess_k[p]),
            Family::Supply => {
                for p in 0..N_PATCHES {
                    add(shadow.patch_modal(p), powers_w[p]);
                }
            }
            Family::Gain(_) | Family::Stuck(_) | Family::Bias | Family::End(_) => {}
        }
    }

    /// Adds this fault's modal state (its effect on the plate now) into `out`.
    pub(crate) fn add_modal_effect(&self, out: &mut [f64]) {
        match (&self.module, self.family) {
            (Some(m), Family::Gain(_)) => {
                out.iter_mut().zip(&m.q_g).for_each(|(o, g)| *o += self.param * g);
            }
            (Some(m), Family::Stuck(_)) => {
                out.iter_mut().zip(m.q_s.iter().zip(&m.q_g)).for_each(|(o, (s, g))| *o += self.param * s - g);
            }
            _ => out.iter_mut().zip(&self.q_unit).for_each(|(o, u)| *o += self.param * u),
        }
    }

    /// The constant output offset of this fault, K.
    pub(crate) fn output_offset_k(&self) -> f64 {
        if self.family == Family::Bias { self.param } else { 0.0 }
    }
}

/// The best explanation of a residual window.
#[derive(Debug, Clone)]
pub(crate) struct Diagnosis {
    /// The winning hypothesis.
    pub(crate) family: Family,
    /// Its fitted parameter.
    pub(crate) param: f64,
    /// The label kind (for an `End`, the ended fault's).
    pub(crate) kind: FaultKind,
    /// Module 0..15, or -1.
    pub(crate) channel: i32,
    /// Onset used, s.
    pub(crate) onset_s: f64,
    /// Index in the history of the onset sample.
    pub(crate) onset_index: usize,
    /// The fitted signature at every sample from the onset, K.
    pub(crate) fitted_k: Vec<[f64; N_PATCHES]>,
    /// The fitted signature's modal state at the last sample (add it to the
    /// twin's state when adopting the change).
    pub(crate) modal_state: Vec<f64>,
    /// The winning signature per unit parameter (states and responses).
    unit: Sig,
    /// Least-squares sums of the fit (see [`ActiveFault::ls_num`]).
    ls_num: f64,
    ls_den: f64,
    module: Option<ModuleFit>,
    /// A sentence for the alarm message.
    pub(crate) message: String,
}

impl Diagnosis {
    /// The fault the twin adopts from this diagnosis (not for an `End`).
    pub(crate) fn adopt(&self, raised_s: f64) -> ActiveFault {
        ActiveFault {
            kind: self.kind,
            channel: self.channel,
            family: self.family,
            param: self.param,
            raised_s,
            q_unit: self.unit.q.clone(),
            ls_num: self.ls_num,
            ls_den: self.ls_den,
            module: self.module.clone(),
        }
    }
}

/// Weighted inner product over the valid frames: sum_k sum_i a b / s_i^2.
fn dot(a: &[[f64; N_PATCHES]], b: &[[f64; N_PATCHES]], valid: &[bool], inv_var: &[f64; N_PATCHES]) -> f64 {
    let mut s = 0.0;
    for ((x, y), &v) in a.iter().zip(b).zip(valid) {
        if v {
            for i in 0..N_PATCHES {
                s += x[i] * y[i] * inv_var[i];
            }
        }
    }
    s
}

/// A signature: point responses per sample and the final modal state.
#[derive(Debug, Clone)]
struct Sig {
    y: Vec<[f64; N_PATCHES]>,
    q: Vec<f64>,
}

impl Sig {
    fn zeros(n: usize, r: usize) -> Self {
        Sig { y: vec![[0.0; N_PATCHES]; n], q: vec![0.0; r] }
    }
    fn axpy(&mut self, a: f64, x: &Sig) {
        for (u, v) in self.y.iter_mut().zip(&x.y) {
            for i in 0..N_PATCHES {
                u[i] += a * v[i];
            }
        }
        self.q.iter_mut().zip(&x.q).for_each(|(u, v)| *u += a * v);
    }
    fn scaled(&self, a: f64) -> Sig {
        let mut s = Sig::zeros(self.y.len(), self.q.len());
        s.axpy(a, self);
        s
    }
}

/// The exact modal propagators of every segment of a window.
struct Propagators {
    decay: Vec<Vec<Vec<f64>>>,
    phi: Vec<Vec<Vec<f64>>>,
}

impl Propagators {
    fn new(shadow: &ShadowModel, window: &[Sample]) -> Self {
        let lambda = shadow.model().rates_per_s();
        let table = |f: &dyn Fn(f64, f64) -> f64| -> Vec<Vec<Vec<f64>>> {
            window
                .iter()
                .map(|s| {
                    s.segments.iter().map(|&(dt, _)| lambda.iter().map(|&l| f(l, dt)).collect()).collect()
                })
                .collect()
        };
        let decay = table(&|l, dt| (-l * dt).exp());
        let mut phi = table(&|l, dt| if l * dt < 1e-12 { dt } else { -(-l * dt).exp_m1() / l });
        // The onset frame's own segments happened before the change.
        if let Some(first) = phi.first_mut() {
            first.iter_mut().for_each(|v| v.fill(0.0));
        }
        Self { decay, phi }
    }

    /// Responses to `modal` forced by `forcing(k, seg)`, from a zero state at the onset.
    fn respond(
        &self,
        shadow: &ShadowModel,
        window: &[Sample],
        modal: &[f64],
        mut forcing: impl FnMut(usize, usize) -> f64,
    ) -> Sig {
        let r = modal.len();
        let model = shadow.model();
        let mut q = vec![0.0; r];
        let mut y_all = Vec::with_capacity(window.len());
        for (k, s) in window.iter().enumerate() {
            for seg in 0..s.segments.len() {
                let f = if k == 0 { 0.0 } else { forcing(k, seg) };
                let (d, ph) = (&self.decay[k][seg], &self.phi[k][seg]);
                for i in 0..r {
                    q[i] = d[i] * q[i] + ph[i] * modal[i] * f;
                }
            }
            let mut y = [0.0; N_PATCHES];
            for (i, &qi) in q.iter().enumerate() {
                if qi != 0.0 {
                    for (yo, c) in y.iter_mut().zip(model.mode_outputs(i)) {
                        *yo += c * qi;
                    }
                }
            }
            y_all.push(y);
        }
        Sig { y: y_all, q }
    }
}

struct Fit {
    family: Family,
    param: f64,
    rss: f64,
    rr: f64,
    unit: Sig,
    fixed: Option<Sig>,
    ls: (f64, f64),
    module: Option<ModuleFit>,
}

/// Fits every hypothesis to `window` (its first sample is the onset),
/// residuals re-referenced to the offsets in force at the onset.
fn fit_window(
    shadow: &ShadowModel,
    window: &[Sample],
    active: &[ActiveFault],
    inv_var: &[f64; N_PATCHES],
) -> Option<Fit> {
    if window.len() < 3 {
        return None;
    }
    let n = window.len();
    let r = shadow.dim();
    let prop = Propagators::new(shadow, window);
    let valid: Vec<bool> = window.iter().map(|s| s.valid).collect();
    let bias0 = window[0].bias_k;
    let resid: Vec<[f64; N_PATCHES]> =
        window.iter().map(|s| std::array::from_fn(|i| s.residual_k[i] + s.bias_k[i] - bias0[i])).collect();
    let rr = dot(&resid, &resid, &valid, inv_var);
    if rr <= 0.0 {
        return None;
    }
    let ambient = shadow.ambient_c();
    let mut gains = Vec::with_capacity(N_PATCHES);
    let mut steps = Vec::with_capacity(N_PATCHES);
    let mut dists = Vec::with_capacity(N_PATCHES);
    for p in 0..N_PATCHES {
        let modal = shadow.patch_modal(p);
        gains.push(prop.respond(shadow, window, modal, |k, seg| window[k].segments[seg].1[p]));
        steps.push(prop.respond(shadow, window, modal, |_, _| 1.0));
        dists.push(
            prop.respond(shadow, window, shadow.disturbance_modal(p), |k, _| {
                window[k].predicted_c[p] - ambient
            }),
        );
    }
    let mut supply = Sig::zeros(n, r);
    for g in &gains {
        supply.axpy(1.0, g);
    }
    let ones = Sig { y: vec![[1.0; N_PATCHES]; n], q: vec![0.0; r] };
    // The parts of a family's effect: per unit parameter, and fixed.
    let parts = |fam: Family| -> (Sig, Option<Sig>) {
        match fam {
            Family::Gain(p) => (gains[p].clone(), None),
            Family::Stuck(p) => (steps[p].clone(), Some(gains[p].scaled(-1.0))),
            Family::Disturbance(p) => (dists[p].clone(), None),
            Family::Supply => (supply.clone(), None),
            Family::Bias => (ones.clone(), None),
            Family::End(_) => (Sig::zeros(n, r), None),
        }
    };
    // One-parameter fit of resid - fixed = c * unit: (c, rss, (num, den)).
    let fit1 = |unit: &Sig, fixed: Option<&Sig>| -> Option<(f64, f64, (f64, f64))> {
        let ss = dot(&unit.y, &unit.y, &valid, inv_var);
        if ss <= 0.0 {
            return None;
        }
        let target: Vec<[f64; N_PATCHES]> = match fixed {
            Some(b) => resid.iter().zip(&b.y).map(|(r, b)| std::array::from_fn(|i| r[i] - b[i])).collect(),
            None => resid.clone(),
        };
        let tt = dot(&target, &target, &valid, inv_var);
        let ts = dot(&target, &unit.y, &valid, inv_var);
        Some((ts / ss, tt - ts * ts / ss, (ts, ss)))
    };
    let mut best: Option<Fit> = None;
    let mut best_end: Option<Fit> = None;
    let mut consider = |family: Family, unit: Sig, fixed: Option<Sig>| {
        let Some((param, rss, ls)) = fit1(&unit, fixed.as_ref()) else { return };
        // A module's gain only falls (fatigue, open) or flips (reversed):
        // more heat than commanded is a stuck module or an external load.
        if matches!(family, Family::Gain(_)) && !GAIN_RANGE.contains(&param) {
            return;
        }
        let slot = if matches!(family, Family::End(_)) { &mut best_end } else { &mut best };
        if slot.as_ref().is_none_or(|b| rss < b.rss) {
            *slot = Some(Fit { family, param, rss, rr, unit, fixed, ls, module: None });
        }
    };
    for (j, a) in active.iter().enumerate() {
        // Minus fault j's whole effect (with its parameter) from the onset on.
        let (u, f) = parts(a.family);
        let mut end = u.scaled(-a.param);
        if let Some(f) = &f {
            end.axpy(-1.0, f);
        }
        consider(Family::End(j), end, None);
    }
    let mut gain_rss = [f64::INFINITY; N_PATCHES];
    for p in 0..N_PATCHES {
        let (u, f) = parts(Family::Gain(p));
        if let Some((theta, rss, _)) = fit1(&u, f.as_ref())
            && GAIN_RANGE.contains(&theta)
        {
            gain_rss[p] = rss;
        }
        for fam in [Family::Gain(p), Family::Disturbance(p)] {
            let (u, f) = parts(fam);
            consider(fam, u, f);
        }
        // A stuck module must explain clearly more than a gain change of the
        // same module: under a PI loop that saturates, a reversed module and
        // one stuck at the opposite limit differ only in the first seconds.
        let (u, f) = parts(Family::Stuck(p));
        if let Some((_, rss, _)) = fit1(&u, f.as_ref())
            && rss < gain_rss[p] - STUCK_PREFERENCE * rr
        {
            consider(Family::Stuck(p), u, f);
        }
    }
    for fam in [Family::Supply, Family::Bias] {
        let (u, f) = parts(fam);
        consider(fam, u, f);
    }
    // An adopted fault's end is the simpler story (nothing new happened):
    // it wins unless a new fault explains clearly more.
    let mut chosen = match (best_end, best) {
        (Some(e), Some(b)) if e.rss <= b.rss + END_PREFERENCE * rr => Some(e),
        (e, b) => b.or(e),
    }?;
    if let Family::Gain(p) | Family::Stuck(p) = chosen.family {
        let mut m = ModuleFit {
            patch: p,
            q_g: gains[p].q.clone(),
            q_s: steps[p].q.clone(),
            sums: [0.0; 6],
            pending: None,
        };
        for k in (0..n).filter(|&k| valid[k]) {
            m.add(&resid[k], &gains[p].y[k], &steps[p].y[k], inv_var);
        }
        chosen.module = Some(m);
    }
    Some(chosen)
}

/// How much more of the residual's weighted sum of squares a stuck module
/// must explain than a gain change of the same module.
const STUCK_PREFERENCE: f64 = 0.02;

/// For a module fault, the other explanation of the same module (a gain
/// change for a stuck one, and back) when it fits within
/// [`STUCK_PREFERENCE`] of the chosen one: under a saturating loop a module
/// stuck at a limit, a reversed one and an open one differ only where the
/// commands move. Then the alarm names both rather than one confidently;
/// the detector reclassifies it later if the data comes to tell them apart.
fn undecided_module_kind(shadow: &ShadowModel, chosen: Family, m: &ModuleFit) -> Option<String> {
    let rr = m.sums[0].max(f64::MIN_POSITIVE);
    let (mine, other, other_param, other_rss) = match (chosen, m.gain(), m.stuck()) {
        (Family::Stuck(_), Some((theta, rg)), Some((_, rs))) => (rs, Family::Gain(m.patch), theta, rg),
        (Family::Gain(_), Some((_, rg)), Some((a, rs))) => (rg, Family::Stuck(m.patch), a, rs),
        _ => return None,
    };
    if other_rss - mine >= STUCK_PREFERENCE * rr {
        return None;
    }
    let (kind, _, _, what) = describe(shadow, other, other_param, &[]);
    Some(format!(
        "; or {} ({what}): the two fit within {:.1}% of the residual, the commands have not moved enough to tell them apart",
        kind.as_str(),
        100.0 * (other_rss - mine).abs() / rr
    ))
}

/// How much more of the residual's weighted sum of squares a new fault
/// must explain than an adopted fault's end to be preferred.
const END_PREFERENCE: f64 = 0.05;

/// The diagnosis of the residual since about `onset_s`: tries onsets a few
/// seconds either side and keeps the best fit. `history` is in time order;
/// `inv_var` are the points' 1/s^2, 1/K^2; `active` the faults the twin
/// has adopted (their ends are candidates).
pub(crate) fn diagnose(
    shadow: &ShadowModel,
    history: &[Sample],
    onset_s: f64,
    active: &[ActiveFault],
    inv_var: &[f64; N_PATCHES],
) -> Option<Diagnosis> {
    let mut best: Option<(Fit, usize)> = None;
    for shift in [-8.0, -4.0, -2.0, -1.0, 0.0, 1.0, 2.0] {
        let t0 = onset_s + shift;
        let Some(start) = history.iter().position(|s| s.t_s >= t0) else { continue };
        if let Some(fit) = fit_window(shadow, &history[start..], active, inv_var) {
            // Windows differ: compare by the unexplained fraction.
            if best.as_ref().is_none_or(|(b, _)| fit.rss / fit.rr < b.rss / b.rr) {
                best = Some((fit, start));
            }
        }
    }
    let (fit, start) = best?;
    let explained = (1.0 - fit.rss / fit.rr).clamp(0.0, 1.0);
    let (kind, channel, _magnitude, mut message) = describe(shadow, fit.family, fit.param, active);
    if let Some(other) = fit.module.as_ref().and_then(|m| undecided_module_kind(shadow, fit.family, m)) {
        message.push_str(&other);
    }
    let mut fitted = fit.unit.scaled(fit.param);
    if let Some(f) = &fit.fixed {
        fitted.axpy(1.0, f);
    }
    Some(Diagnosis {
        family: fit.family,
        param: fit.param,
        kind,
        channel,
        onset_s: history[start].t_s,
        onset_index: start,
        fitted_k: fitted.y,
        modal_state: fitted.q,
        unit: fit.unit,
        ls_num: fit.ls.0,
        ls_den: fit.ls.1,
        module: fit.module,
        message: format!("{message}; fit explains {:.0}%", 100.0 * explained),
    })
}

/// Label kind, channel, magnitude and a sentence for a fitted family.
pub(crate) fn describe(
    shadow: &ShadowModel,
    fam: Family,
    param: f64,
    active: &[ActiveFault],
) -> (FaultKind, i32, f64, String) {
    match fam {
        Family::End(j) => {
            let a = &active[j];
            (a.kind, a.channel, f64::NAN, format!("{} on channel {} ended", a.kind.as_str(), a.channel))
        }
        Family::Gain(p) if param < -1.6 => (
            FaultKind::PeltierReversed,
            p as i32,
            f64::NAN,
            format!("module {p} pumps the wrong way (heat {:.2} of what it is told)", 1.0 + param),
        ),
        Family::Gain(p) if param < -0.9 => (
            FaultKind::PeltierOpen,
            p as i32,
            f64::NAN,
            format!("module {p} pumps nothing (heat {:.2} of what it is told)", 1.0 + param),
        ),
        Family::Gain(p) if param < 0.0 => (
            FaultKind::PeltierDegraded,
            p as i32,
            1.0 + param,
            format!("module {p} gives {:.2} of its nominal heat", 1.0 + param),
        ),
        Family::Gain(p) => (
            FaultKind::Disturbance,
            p as i32,
            f64::NAN,
            format!("extra heat near module {p} ({param:.2} of the module's own)"),
        ),
        Family::Stuck(p) if counts_for_power(shadow, p, param).abs() < OPEN_BELOW_COUNTS => (
            FaultKind::PeltierOpen,
            p as i32,
            f64::NAN,
            format!("module {p} pumps nothing whatever it is told ({param:.3} W)"),
        ),
        Family::Stuck(p) => {
            let counts = counts_for_power(shadow, p, param);
            (
                FaultKind::PeltierStuck,
                p as i32,
                counts,
                format!("module {p} ignores its commands; acts like {counts:.0} counts ({param:.3} W)"),
            )
        }
        Family::Disturbance(p) => (
            FaultKind::Disturbance,
            p as i32,
            param,
            format!("external load near module {p}: about {param:.0} W/(m^2 K) extra loss"),
        ),
        Family::Supply => (
            FaultKind::SupplyInterruption,
            -1,
            f64::NAN,
            format!("all modules lost power (heat {:.2} of what they are told)", 1.0 + param),
        ),
        Family::Bias => (
            FaultKind::CameraBias,
            -1,
            param,
            format!("the whole image reads {param:+.2} K off without a flat-field correction"),
        ),
    }
}

/// A module stuck at a command smaller than this is reported open.
const OPEN_BELOW_COUNTS: f64 = 800.0;

/// The command (counts) whose healthy heat is `power_w` on module `p`.
fn counts_for_power(shadow: &ShadowModel, p: usize, power_w: f64) -> f64 {
    let per_count = shadow.rig().patches.linear_power_w(p, if power_w >= 0.0 { 1.0 } else { -1.0 }).abs();
    if per_count > 0.0 { (power_w / per_count).clamp(-4000.0, 4000.0) } else { 0.0 }
}
