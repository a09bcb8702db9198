//! What a fired test or an FFC's offset step means, acted on: a change
//! explained by the fault signatures and adopted (a fault raised, or an
//! adopted one cleared), a flat-field step taken as the camera's or as a
//! camera bias.

use super::ffc::{self, FfcStep, FfcVerdict};
use super::{Detector, Phase};
use crate::alarm::{Alarm, AlarmEvent};
use crate::isolate::{ActiveFault, Family, Sample, diagnose};
use plate_model::{FaultKind, N_PATCHES};

impl Detector {
    /// The settle window after an FFC is over: what its offset step was
    /// (the FFC step rules of [`ffc::classify`]), acted on.
    pub(super) fn after_ffc(&mut self, t_s: f64, step: &FfcStep) -> Option<Alarm> {
        self.whitener.fast_resid = step.fast_resid_k;
        let monitoring = matches!(self.phase, Phase::Monitor);
        let s = step.step_k;
        let bound_k = self.ffc.step_bound_k(&self.cfg);
        match ffc::classify(&self.cfg, step, bound_k, monitoring, &self.adopted.active) {
            FfcVerdict::Offset => {
                self.ffc.camera_offset_k += s;
                self.ffc.record_step(s);
                None
            }
            FfcVerdict::BiasEnded(j) => {
                // An adopted bias ended under the shutter.
                let ended = self.adopted.active.remove(j);
                self.ffc.camera_offset_k += s + ended.param;
                self.cusums.reset();
                Some(Alarm {
                    t: t_s,
                    event: AlarmEvent::Clear,
                    kind: ended.kind,
                    channel: ended.channel,
                    score: s.abs() / bound_k,
                    message: format!(
                        "the image offset went back by {s:+.2} K across a flat-field correction"
                    ),
                })
            }
            // Far more than a flat-field correction shifts: a camera bias
            // that started under the shutter.
            FfcVerdict::BiasStarted => Some(self.raise_bias_at_ffc(t_s, s, step.frames, bound_k)),
            FfcVerdict::Uncertain => {
                // Not a clean step: take it as the FFC's, and take common
                // offsets found soon after for a misjudged step.
                self.ffc.camera_offset_k += s;
                self.ffc.uncertain_until_s = t_s + self.cfg.ffc_uncertain_s;
                None
            }
        }
    }

    /// Explains the change since `onset_s` and adopts it: a new fault is
    /// raised and becomes part of the twin; the end of an adopted fault
    /// clears it. Either way the residual history is re-referenced to the
    /// new twin and monitoring resumes.
    pub(super) fn decide(
        &mut self,
        t_s: f64,
        onset_s: f64,
        score: f64,
        sd: &[f64; N_PATCHES],
    ) -> Option<Alarm> {
        let inv_var: [f64; N_PATCHES] = std::array::from_fn(|i| 1.0 / (sd[i] * sd[i]));
        let history: Vec<Sample> = self.history.iter().cloned().collect();
        self.phase = Phase::Monitor;
        self.cusums.reset();
        let d = diagnose(&self.shadow, &history, onset_s, &self.adopted.active, &inv_var)?;
        // A common offset too small to be a camera fault (the spec's biases
        // are a kelvin or more) is drift: the offsets take it, no alarm.
        let minor_bias = d.family == Family::Bias
            && (d.param.abs() < self.cfg.min_bias_k || t_s < self.ffc.uncertain_until_s);
        // The twin takes the change in: state, offsets, and the residuals
        // since the onset (so the next diagnosis starts from a clean slate).
        self.adopted.start_remnant(self.shadow.dim());
        for (s, f) in self.history.iter_mut().skip(d.onset_index).zip(&d.fitted_k) {
            for i in 0..N_PATCHES {
                s.residual_k[i] -= f[i];
            }
        }
        for i in 0..N_PATCHES {
            self.whitener.fast_resid[i] -= d.fitted_k.last().map_or(0.0, |f| f[i]);
        }
        self.whitener.running_mean = [0.0; N_PATCHES];
        let message = format!("{} (onset about t = {:.1} s)", d.message, d.onset_s);
        if minor_bias {
            self.ffc.camera_offset_k += d.param;
            return None;
        }
        match d.family {
            Family::End(j) => {
                // What the fault did until it ended stays in the plate and
                // decays; its offset (a bias) leaves the prediction with it.
                let ended = self.adopted.end(j, &d.modal_state);
                Some(Alarm {
                    t: t_s,
                    event: AlarmEvent::Clear,
                    kind: ended.kind,
                    channel: ended.channel,
                    score,
                    message,
                })
            }
            _ => {
                self.adopted.active.push(d.adopt(t_s));
                Some(Alarm {
                    t: t_s,
                    event: AlarmEvent::Raise,
                    kind: d.kind,
                    channel: d.channel,
                    score,
                    message,
                })
            }
        }
    }

    /// Adopts a common offset `step_k` found across an FFC as a camera
    /// bias, from `n` settle frames' evidence, and raises it (`bound_k`:
    /// the largest step an FFC is taken to make).
    fn raise_bias_at_ffc(&mut self, t_s: f64, step_k: f64, n: f64, bound_k: f64) -> Alarm {
        let r = self.shadow.dim();
        let w: f64 = self.whitener.noise_var().iter().map(|v| 1.0 / v.max(1e-12)).sum();
        self.adopted.active.push(ActiveFault {
            kind: FaultKind::CameraBias,
            channel: -1,
            family: Family::Bias,
            param: step_k,
            raised_s: t_s,
            q_unit: vec![0.0; r],
            ls_num: step_k * w * n,
            ls_den: w * n,
            module: None,
        });
        self.cusums.reset();
        Alarm {
            t: t_s,
            event: AlarmEvent::Raise,
            kind: FaultKind::CameraBias,
            channel: -1,
            score: step_k.abs() / bound_k,
            message: format!(
                "the whole image reads {step_k:+.2} K off across a flat-field correction (more than the {bound_k:.2} K an FFC shifts)"
            ),
        }
    }
}
