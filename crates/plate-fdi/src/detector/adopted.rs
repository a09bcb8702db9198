//! The adopted-fault state: the faults the twin has raised and taken into
//! its own prediction, what ended faults left in the plate (decaying
//! freely), their exact modal propagation, and the refinement of their
//! parameters (and kinds, for module faults) as data come in.

use plate_model::N_PATCHES;

use super::config::DetectorConfig;
use crate::alarm::{Alarm, AlarmEvent};
use crate::isolate::{ActiveFault, Family, describe};
use crate::shadow::ShadowModel;

/// Per-mode decay and input factors over one step length, cached.
#[derive(Debug, Clone, Default)]
struct StepFactors {
    /// The step length's bits (steps repeat: frames come at a fixed rate).
    dt_bits: u64,
    /// e^{-lambda dt}.
    decay: Vec<f64>,
    /// (1 - e^{-lambda dt}) / lambda, s.
    input: Vec<f64>,
}

/// The faults in the twin's prediction.
#[derive(Debug, Clone, Default)]
pub(crate) struct AdoptedFaults {
    /// Raised and not cleared, in raise order.
    pub(crate) active: Vec<ActiveFault>,
    /// Modal state of what ended faults left in the plate (decaying
    /// freely), beside the healthy state.
    remnant: Vec<f64>,
    factors: StepFactors,
}

/// Point responses of a modal state, K.
pub(crate) fn modal_outputs(shadow: &ShadowModel, q: &[f64]) -> [f64; N_PATCHES] {
    let mut y = [0.0; N_PATCHES];
    for (i, &qi) in q.iter().enumerate() {
        if qi != 0.0 {
            for (yo, c) in y.iter_mut().zip(shadow.model().mode_outputs(i)) {
                *yo += c * qi;
            }
        }
    }
    y
}

impl AdoptedFaults {
    /// Whether there is anything to propagate (a fault, or a remnant once
    /// a change has been taken in).
    pub(crate) fn is_idle(&self) -> bool {
        self.remnant.is_empty() && self.active.is_empty()
    }

    /// From the first change taken in, the remnant is propagated.
    pub(crate) fn start_remnant(&mut self, dim: usize) {
        if self.remnant.is_empty() {
            self.remnant = vec![0.0; dim];
        }
    }

    /// Steps the adopted faults' modal state exactly over `dt_s` with the
    /// module heats `powers_w` now in force; `model_c` is the twin's last
    /// point prediction (a disturbance's loss follows the excess
    /// temperature).
    pub(crate) fn step(
        &mut self,
        shadow: &ShadowModel,
        dt_s: f64,
        powers_w: &[f64; N_PATCHES],
        model_c: &[f64; N_PATCHES],
    ) {
        let lambda = shadow.model().rates_per_s();
        if self.factors.dt_bits != dt_s.to_bits() {
            self.factors = StepFactors {
                dt_bits: dt_s.to_bits(),
                decay: lambda.iter().map(|&l| (-l * dt_s).exp()).collect(),
                input: lambda
                    .iter()
                    .map(|&l| if l * dt_s < 1e-12 { dt_s } else { -(-l * dt_s).exp_m1() / l })
                    .collect(),
            };
        }
        let r = lambda.len();
        if self.remnant.len() != r {
            self.remnant = vec![0.0; r];
        }
        let excess: [f64; N_PATCHES] = std::array::from_fn(|p| model_c[p] - shadow.ambient_c());
        let (d, ph) = (&self.factors.decay, &self.factors.input);
        let mut fu = vec![0.0; r];
        for a in &mut self.active {
            if let Some(m) = &mut a.module {
                let b = shadow.patch_modal(m.patch);
                let heat = powers_w[m.patch];
                for i in 0..r {
                    m.q_g[i] = d[i] * m.q_g[i] + ph[i] * b[i] * heat;
                    m.q_s[i] = d[i] * m.q_s[i] + ph[i] * b[i];
                }
                continue;
            }
            fu.fill(0.0);
            a.add_forcing(shadow, powers_w, &excess, &mut fu);
            for i in 0..r {
                a.q_unit[i] = d[i] * a.q_unit[i] + ph[i] * fu[i];
            }
        }
        for i in 0..r {
            self.remnant[i] *= d[i];
        }
    }

    /// An adopted fault's effect at the points now, per unit parameter, K.
    fn unit_outputs(shadow: &ShadowModel, a: &ActiveFault) -> [f64; N_PATCHES] {
        if a.family == Family::Bias { [1.0; N_PATCHES] } else { modal_outputs(shadow, &a.q_unit) }
    }

    /// The faults' and the remnant's effect added to the healthy point
    /// temperatures `healthy_c`, deg C.
    pub(crate) fn outputs_c(&self, shadow: &ShadowModel, healthy_c: &[f64; N_PATCHES]) -> [f64; N_PATCHES] {
        let mut q = self.remnant.clone();
        q.resize(shadow.dim(), 0.0);
        for a in &self.active {
            a.add_modal_effect(&mut q);
        }
        let dy = modal_outputs(shadow, &q);
        let off: f64 = self.active.iter().map(ActiveFault::output_offset_k).sum();
        std::array::from_fn(|i| healthy_c[i] + dy[i] + off)
    }

    /// Removes fault `j` (it ended): what it did stays in the plate and
    /// decays, with `modal_state` (the fitted end's own effect) added.
    pub(crate) fn end(&mut self, j: usize, modal_state: &[f64]) -> ActiveFault {
        let ended = self.active.remove(j);
        ended.add_modal_effect(&mut self.remnant);
        for (q, s) in self.remnant.iter_mut().zip(modal_state) {
            *q += s;
        }
        ended
    }

    /// Refines the non-module faults' parameters with one frame's residual
    /// `resid` (K): least squares over every usable frame since each onset.
    pub(crate) fn refine_params(
        &mut self,
        shadow: &ShadowModel,
        resid: &[f64; N_PATCHES],
        inv_var: &[f64; N_PATCHES],
    ) {
        let units: Vec<[f64; N_PATCHES]> =
            self.active.iter().map(|a| Self::unit_outputs(shadow, a)).collect();
        for (a, u) in self.active.iter_mut().zip(&units) {
            if a.module.is_some() {
                continue;
            }
            for i in 0..N_PATCHES {
                a.ls_num += (resid[i] + a.param * u[i]) * u[i] * inv_var[i];
                a.ls_den += u[i] * u[i] * inv_var[i];
            }
            if a.ls_den > 0.0 {
                a.param = a.ls_num / a.ls_den;
            }
        }
    }

    /// Refines each adopted module fault with the new frame and, when the
    /// data have come to prefer another explanation of the same module
    /// (stuck rather than degraded, open rather than degraded...) for
    /// `reclassify_after_s`, reports it: a clear of the old kind and a
    /// raise of the new one.
    pub(crate) fn refine_modules(
        &mut self,
        shadow: &ShadowModel,
        cfg: &DetectorConfig,
        t_s: f64,
        resid: &[f64; N_PATCHES],
        inv_var: &[f64; N_PATCHES],
    ) -> Vec<Alarm> {
        let mut out = Vec::new();
        let wait = cfg.reclassify_after_s;
        let margin = cfg.reclassify_margin;
        for a in &mut self.active {
            let Some(m) = &a.module else { continue };
            let g = modal_outputs(shadow, &m.q_g);
            let s_out = modal_outputs(shadow, &m.q_s);
            let contribution: [f64; N_PATCHES] = match a.family {
                Family::Stuck(_) => std::array::from_fn(|i| a.param * s_out[i] - g[i]),
                _ => std::array::from_fn(|i| a.param * g[i]),
            };
            let r0: [f64; N_PATCHES] = std::array::from_fn(|i| resid[i] + contribution[i]);
            let Some(m) = a.module.as_mut() else { continue };
            m.add(&r0, &g, &s_out, inv_var);
            let rr = m.sums[0].max(f64::MIN_POSITIVE);
            let gain = m.gain();
            let stuck = m.stuck();
            let p = m.patch;
            // Keep the current family unless the other is clearly better.
            let (family, param) = match (a.family, gain, stuck) {
                (Family::Gain(_), Some((_, rg)), Some((sa, rs))) if rs < rg - margin * rr => {
                    (Family::Stuck(p), sa)
                }
                (Family::Gain(_), None, Some((sa, _))) => (Family::Stuck(p), sa),
                (Family::Gain(_), Some((th, _)), _) => (Family::Gain(p), th),
                (Family::Stuck(_), Some((th, rg)), Some((_, rs))) if rg < rs - margin * rr => {
                    (Family::Gain(p), th)
                }
                (Family::Stuck(_), _, Some((sa, _))) => (Family::Stuck(p), sa),
                (f, _, _) => (f, a.param),
            };
            a.family = family;
            a.param = param;
            let (kind, channel, _, message) = describe(shadow, family, param, &[]);
            let Some(m) = a.module.as_mut() else { continue };
            if kind == a.kind {
                m.pending = None;
                continue;
            }
            let since = match m.pending {
                Some((k, since)) if k == kind => since,
                _ => {
                    m.pending = Some((kind, t_s));
                    t_s
                }
            };
            if t_s - since >= wait {
                let old = a.kind;
                out.push(Alarm {
                    t: t_s,
                    event: AlarmEvent::Clear,
                    kind: old,
                    channel: a.channel,
                    score: 0.0,
                    message: format!("reclassified as {}", kind.as_str()),
                });
                out.push(Alarm {
                    t: t_s,
                    event: AlarmEvent::Raise,
                    kind,
                    channel,
                    score: 0.0,
                    message: format!("{message} (reclassified from {} with more data)", old.as_str()),
                });
                a.kind = kind;
                a.channel = channel;
                m.pending = None;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::isolate::ModuleFit;
    use plate_model::{CameraMapping, FaultKind, RigParams};

    fn shadow() -> ShadowModel {
        ShadowModel::new(&RigParams::default(), &CameraMapping::default(), 12, 12).expect("shadow model")
    }

    fn stuck(r: usize, p: usize, param_w: f64) -> ActiveFault {
        ActiveFault {
            kind: FaultKind::PeltierStuck,
            channel: p as i32,
            family: Family::Stuck(p),
            param: param_w,
            raised_s: 0.0,
            q_unit: vec![0.0; r],
            ls_num: 0.0,
            ls_den: 0.0,
            module: Some(ModuleFit {
                patch: p,
                q_g: vec![0.0; r],
                q_s: vec![0.0; r],
                sums: [0.0; 6],
                pending: None,
            }),
        }
    }

    fn bias(param_k: f64) -> ActiveFault {
        ActiveFault {
            kind: FaultKind::CameraBias,
            channel: -1,
            family: Family::Bias,
            param: param_k,
            raised_s: 0.0,
            q_unit: Vec::new(),
            ls_num: 0.0,
            ls_den: 0.0,
            module: None,
        }
    }

    /// The modal propagation is exact for a held command: two steps of dt
    /// land where one step of 2 dt does.
    #[test]
    fn module_fault_steps_are_exact_under_a_held_command() {
        let sh = shadow();
        let r = sh.dim();
        let powers = [0.8; N_PATCHES];
        let model_c = [sh.ambient_c(); N_PATCHES];
        let mut a = AdoptedFaults::default();
        a.active.push(stuck(r, 5, 0.3));
        let mut b = a.clone();
        a.step(&sh, 7.0, &powers, &model_c);
        a.step(&sh, 7.0, &powers, &model_c);
        b.step(&sh, 14.0, &powers, &model_c);
        let ma = a.active[0].module.as_ref().expect("a module fault");
        let mb = b.active[0].module.as_ref().expect("a module fault");
        let scale = mb.q_g.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        assert!(scale > 0.0);
        for i in 0..r {
            assert!((ma.q_g[i] - mb.q_g[i]).abs() <= 1e-9 * scale, "mode {i}");
            assert!((ma.q_s[i] - mb.q_s[i]).abs() <= 1e-9 * scale / 0.8, "mode {i}");
        }
    }

    /// A bias adds its offset to every point; a fault that ends leaves its
    /// effect in the plate (no jump), which then decays.
    #[test]
    fn bias_offsets_and_an_ended_fault_decays() {
        let sh = shadow();
        let r = sh.dim();
        let healthy = [30.0; N_PATCHES];
        let mut a = AdoptedFaults::default();
        a.active.push(bias(0.7));
        assert!(a.outputs_c(&sh, &healthy).iter().all(|y| (y - 30.7).abs() < 1e-12));
        a.active.clear();
        a.active.push(stuck(r, 2, 0.0));
        let model_c = [sh.ambient_c(); N_PATCHES];
        for _ in 0..100 {
            a.step(&sh, 1.0, &[1.0; N_PATCHES], &model_c);
        }
        let before = a.outputs_c(&sh, &healthy);
        // Stuck at 0 W against 1 W commanded: the module's point is cooler.
        assert!(before[2] < 30.0 - 0.01, "{}", before[2]);
        let ended = a.end(0, &vec![0.0; r]);
        assert_eq!(ended.family, Family::Stuck(2));
        let after = a.outputs_c(&sh, &healthy);
        for i in 0..N_PATCHES {
            assert!((after[i] - before[i]).abs() < 1e-9, "point {i}: {} -> {}", before[i], after[i]);
        }
        for _ in 0..3600 {
            a.step(&sh, 1.0, &[1.0; N_PATCHES], &model_c);
        }
        let late = a.outputs_c(&sh, &healthy);
        assert!((late[2] - 30.0).abs() < 0.01 * (30.0 - before[2]), "{}", late[2]);
    }

    /// The least-squares refinement of an adopted bias takes up the part
    /// of a 1.2 K offset its first estimate (1 K) missed.
    #[test]
    fn refinement_tracks_a_bias_parameter() {
        let sh = shadow();
        let mut a = AdoptedFaults::default();
        a.active.push(bias(1.0));
        for _ in 0..50 {
            // The residual is what the adopted bias does not explain yet.
            let resid = [1.2 - a.active[0].param; N_PATCHES];
            a.refine_params(&sh, &resid, &[4.0; N_PATCHES]);
        }
        assert!((a.active[0].param - 1.2).abs() < 1e-12, "{}", a.active[0].param);
    }
}
