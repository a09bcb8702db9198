//! The shadow detector: keeps the twin in step with the rig, turns each
//! frame into a whitened residual, runs sequential tests on it, and raises
//! and clears alarms.
//!
//! # Design (the observer and the tests, stated)
//!
//! - **Prediction.** The twin's state is propagated open loop from the
//!   applied commands (zero-order hold, exact exponential integration of
//!   the reduced model, [`ShadowModel`]). The plate is strongly damped
//!   (every mode decays through the sink conductances and the losses), so
//!   an open-loop twin forgets its initial error within minutes and never
//!   absorbs a fault into its state.
//! - **Correction.** What the physics does not explain (model error, slow
//!   ambient drift, the camera's offset) is carried by an output offset per
//!   point, `b_i`, a first-order filter of the residual with time constant
//!   `bias_time_constant_s` (fast during the warm-up), plus a common camera
//!   offset `c` re-estimated after every flat-field correction from the
//!   step in the mean residual across it. `b` is frozen while a change is
//!   being confirmed or an alarm is raised (and rolled back to its value at
//!   the estimated onset), so a fault is never learnt as offset.
//! - **Whitening.** Residual `r_i = y_i - yhat_i - b_i - c` over its
//!   predicted standard deviation `s_i = sqrt(sigma_i^2 + m^2 + (e d_i)^2)`:
//!   `sigma_i` the camera noise estimated online from frame-to-frame
//!   differences (floored at `min_noise_k`), `m` the stated static
//!   model-error allowance, and `e d_i` the dynamic one: a fraction `e` of
//!   how far the prediction has moved from its 60-s running mean (a
//!   calibrated model errs in proportion to the transient it predicts).
//! - **Detection.** Two one-sided CUSUMs per point on the whitened residual
//!   (reference `cusum_drift`, threshold `cusum_threshold`). For white unit
//!   residuals Siegmund's approximation gives the mean run length between
//!   false alarms of one CUSUM, `ARL0 = (e^{2 k b} - 2 k b - 1) / (2 k^2)`
//!   with `b = h + 1.166`; [`DetectorConfig::for_false_alarm_rate`] solves
//!   it for `h` given the rate over all 32 statistics at the frame rate.
//! - **Isolation.** `isolation_wait_s` after the test fires, the residual
//!   since the CUSUM's onset estimate is matched against the fault
//!   signatures of `crate::isolate`; the raise names the best one.
//! - **Adoption and clearing.** A raised fault becomes part of the twin
//!   (its fitted effect is added to the state, and its forcing acts from
//!   then on), so the residual is white again and the same tests watch for
//!   the next change. The end of an adopted fault is one of the candidate
//!   explanations of a change: when it wins, the fault is cleared and its
//!   forcing removed (what it left in the plate decays in the twin as in
//!   the rig). A plate that takes minutes to forget a fault is thus
//!   cleared, and a second fault isolated, within seconds.
//! - **Camera.** Frames flagged "FFC in progress" (or repeating the previous
//!   frame exactly at all 16 points, as frozen frames do when the flags are
//!   missing) are skipped; the `ffc_settle_s` after an FFC only re-estimate
//!   `c`. A step over the bound (`max_ffc_step_k`, 1 K: a Lepton's FFC
//!   moves the offset by a few tenths of a kelvin, at times most of one;
//!   widened to `ffc_learn_factor` times the RMS of the session's steps
//!   once `ffc_learn_after` have passed, if that is larger; the measured
//!   step may exceed it by `ffc_step_error_k`) is a camera bias
//!   that started under the shutter, and is raised as one; a bias that
//!   starts under the shutter within the bound is read as the FFC's step,
//!   as nothing in the data tells the two apart. No usable frame for
//!   `dropout_after_s` raises `camera_dropout`, cleared by the next frame;
//!   the twin runs open loop meanwhile.
//! - **Unknown commands.** Told the commands are unknown (an outage of the
//!   actuator link, during which the rig's watchdog may zero them), the
//!   detector tests no frame until the next command, then re-joins the
//!   plate as a new session does and warms up again (`unknown`).
//!
//! # Parts
//!
//! [`DetectorConfig`] (`config`) holds every tuning constant; the
//! `whiten` module the online noise and allowances, `cusum` the 32
//! statistics, `ffc` the frozen-frame rules and the offset step across an
//! FFC, `adopted` the faults the twin has taken in, `unknown` the stretches
//! without known commands, `decide` what a fired test or an FFC step means
//! (the alarm raised or cleared), `status` what status lines show. This
//! module runs them frame by frame.

mod adopted;
mod config;
mod cusum;
mod decide;
mod ffc;
mod status;
mod unknown;
mod whiten;

use std::collections::VecDeque;

use plate_model::{FaultKind, INPUT_AMBIENT, N_PATCHES};
use plate_solver::{N_INPUTS, ReducedState};

pub use config::{DetectorConfig, InvalidConfig, siegmund_arl0};
pub use status::{DetectorPhase, Status};

use crate::alarm::{Alarm, AlarmEvent};
use crate::isolate::Sample;
use crate::shadow::ShadowModel;
use adopted::AdoptedFaults;
use cusum::CusumBank;
use ffc::FfcTracker;
use unknown::Inputs;
use whiten::Whitener;

/// What the detector does with the next usable frame.
#[derive(Debug, Clone)]
enum Phase {
    Warmup,
    Monitor,
    Confirm { trigger_s: f64, onset_s: f64, score: f64 },
}

/// The shadow detector (one per rig).
pub struct Detector {
    shadow: ShadowModel,
    cfg: DetectorConfig,
    /// The twin's healthy state (None until the first frame).
    z: Option<ReducedState>,
    /// Inputs and module heats of the commands in force.
    w: [f64; N_INPUTS],
    powers_w: [f64; N_PATCHES],
    t_model_s: f64,
    /// Command segments since the last frame: (duration s, module heat W).
    segments: Vec<(f64, [f64; N_PATCHES])>,
    t_first_s: Option<f64>,
    t_last_frame_s: Option<f64>,
    /// Slow per-point output offsets, K.
    bias_k: [f64; N_PATCHES],
    whitener: Whitener,
    ffc: FfcTracker,
    cusums: CusumBank,
    phase: Phase,
    adopted: AdoptedFaults,
    dropout: bool,
    history: VecDeque<Sample>,
    frames: u64,
    last_predicted: [f64; N_PATCHES],
    last_residual: [f64; N_PATCHES],
    last_model_c: [f64; N_PATCHES],
    /// Whether the commands in force are known (`unknown`).
    inputs: Inputs,
}

impl Detector {
    /// A detector for `shadow` with tuning `cfg`. Commands start at 0.
    pub fn new(shadow: ShadowModel, cfg: DetectorConfig) -> Self {
        let w = shadow.inputs(&[0; N_PATCHES]);
        Self {
            shadow,
            whitener: Whitener::new(&cfg),
            cfg,
            z: None,
            w,
            powers_w: [0.0; N_PATCHES],
            t_model_s: 0.0,
            segments: Vec::new(),
            t_first_s: None,
            t_last_frame_s: None,
            bias_k: [0.0; N_PATCHES],
            ffc: FfcTracker::new(),
            cusums: CusumBank::default(),
            phase: Phase::Warmup,
            adopted: AdoptedFaults::default(),
            dropout: false,
            history: VecDeque::new(),
            frames: 0,
            last_predicted: [f64::NAN; N_PATCHES],
            last_residual: [f64::NAN; N_PATCHES],
            last_model_c: [f64::NAN; N_PATCHES],
            inputs: Inputs::Known,
        }
    }

    /// The shadow model.
    pub fn shadow(&self) -> &ShadowModel {
        &self.shadow
    }

    /// The tuning.
    pub fn config(&self) -> &DetectorConfig {
        &self.cfg
    }

    /// The twin's prediction at the 16 points at the last frame,
    /// offsets included, deg C.
    pub fn predicted_c(&self) -> [f64; N_PATCHES] {
        self.last_predicted
    }

    /// Measured minus predicted at the last frame, K (NaN for a skipped frame).
    pub fn residual_k(&self) -> [f64; N_PATCHES] {
        self.last_residual
    }

    /// Each point's CUSUM statistic now (the larger of its two one-sided
    /// ones), standard deviations; compare with `config().cusum_threshold`.
    pub fn cusum_by_point(&self) -> [f64; N_PATCHES] {
        self.cusums.by_point()
    }

    /// The modal coordinates of the twin's healthy state at the model's
    /// time (None before the first frame): with [`crate::FramePredictor`],
    /// the twin's whole camera frame.
    pub fn twin_coords(&self) -> Option<&[f64]> {
        self.z.as_ref().map(|z| z.coords())
    }

    fn advance_model(&mut self, t_s: f64) {
        if let Some(z) = &mut self.z {
            let dt = t_s - self.t_model_s;
            if dt > 0.0 {
                self.shadow.step(z, dt, &self.w);
                self.segments.push((dt, self.powers_w));
                if !self.adopted.is_idle() {
                    self.adopted.step(&self.shadow, dt, &self.powers_w, &self.last_model_c);
                }
            }
        }
        self.t_model_s = self.t_model_s.max(t_s);
    }

    /// The twin's point temperatures now: healthy state plus adopted faults, deg C.
    fn model_outputs(&self) -> [f64; N_PATCHES] {
        let Some(z) = &self.z else { return [f64::NAN; N_PATCHES] };
        let y = self.shadow.outputs_c(z);
        self.adopted.outputs_c(&self.shadow, &y)
    }

    /// The applied commands changed at `t_s` (times never go backwards;
    /// a command older than the last frame takes effect now).
    pub fn command(&mut self, t_s: f64, counts: &[i16; N_PATCHES]) {
        self.advance_model(t_s);
        self.w = self.shadow.inputs(counts);
        self.powers_w = self.shadow.powers_w(counts);
        self.commands_known_again();
    }

    /// The air near the rig measured `air_c` at `t_s` (a recording's
    /// `/ambient`; held until the next sample): from then on the twin's
    /// plate loses heat to that air and its measurement pixels see it, so a
    /// lab's air swing is not left in the residual. Not finite: ignored.
    pub fn air(&mut self, t_s: f64, air_c: f64) {
        if !air_c.is_finite() {
            return;
        }
        self.advance_model(t_s);
        self.shadow.set_air_c(air_c);
        self.w[INPUT_AMBIENT] = air_c;
    }

    /// Time passes without a frame (live mode's timer): raises a camera
    /// dropout when no frame has come for `dropout_after_s`.
    pub fn tick(&mut self, t_s: f64) -> Vec<Alarm> {
        let mut out = Vec::new();
        if let Some(last) = self.t_last_frame_s {
            let due = last + self.cfg.dropout_after_s;
            if !self.dropout && t_s >= due {
                self.dropout = true;
                out.push(Alarm {
                    t: due,
                    event: AlarmEvent::Raise,
                    kind: FaultKind::CameraDropout,
                    channel: -1,
                    score: (t_s - last) / self.cfg.dropout_after_s,
                    message: format!("no camera frame since t = {last:.2} s"),
                });
            }
        }
        out
    }

    /// One camera frame at `t_s` (the recording's clock): the 16 point
    /// temperatures, deg C, and the frame's flags. Returns the alarms it
    /// decides.
    pub fn frame(&mut self, t_s: f64, points_c: &[f64; N_PATCHES], flags: u16) -> Vec<Alarm> {
        let mut out = self.tick(t_s);
        if self.dropout {
            self.dropout = false;
            out.push(Alarm {
                t: t_s,
                event: AlarmEvent::Clear,
                kind: FaultKind::CameraDropout,
                channel: -1,
                score: 0.0,
                message: "camera frames again".into(),
            });
        }
        if points_c.iter().any(|v| !v.is_finite()) {
            return out;
        }
        match self.inputs {
            Inputs::Unknown { .. } => {
                // Not tested: the twin does not know what the modules do.
                self.t_last_frame_s = Some(t_s);
                self.last_residual = [f64::NAN; N_PATCHES];
                return out;
            }
            Inputs::Rejoin => self.rejoin(t_s, points_c),
            Inputs::Known => {}
        }
        if self.z.is_none() {
            self.join(t_s, points_c);
        }
        self.advance_model(t_s);
        let dt_frame = self.t_last_frame_s.map_or(1.0 / self.cfg.nominal_frame_rate_hz, |t| {
            (t_s - t).clamp(self.cfg.min_frame_interval_s, self.cfg.max_frame_interval_s)
        });
        self.t_last_frame_s = Some(t_s);
        let segments = std::mem::take(&mut self.segments);
        let yhat = self.model_outputs();
        self.last_model_c = yhat;

        let noisy = self.whitener.noisy(&self.cfg);
        if self.ffc.is_frozen(&self.cfg, points_c, flags, noisy) {
            self.ffc.freeze(&self.whitener.fast_resid);
            self.push_history(t_s, false, [0.0; N_PATCHES], yhat, segments);
            self.last_residual = [f64::NAN; N_PATCHES];
            return out;
        }
        if self.ffc.thaw(&self.cfg, t_s, flags, &self.whitener.fast_resid) {
            self.whitener.break_differences();
        }
        let offset: [f64; N_PATCHES] = std::array::from_fn(|i| self.bias_k[i] + self.ffc.camera_offset_k);
        let resid: [f64; N_PATCHES] = std::array::from_fn(|i| points_c[i] - yhat[i] - offset[i]);
        self.last_predicted = std::array::from_fn(|i| yhat[i] + offset[i]);
        self.last_residual = resid;

        if self.ffc.settling() {
            if let Some(step) = self.ffc.settle(t_s, &resid) {
                out.extend(self.after_ffc(t_s, &step));
            }
            self.push_history(t_s, false, resid, yhat, segments);
            return out;
        }

        let sd = self.whitener.update(&self.cfg, &resid, &yhat, dt_frame);
        self.frames += 1;
        self.push_history(t_s, true, resid, yhat, segments);

        let t0 = self.t_first_s.unwrap_or(t_s);
        match self.phase.clone() {
            Phase::Warmup => {
                self.adapt_bias(&resid, self.cfg.warmup_time_constant_s, dt_frame);
                if t_s - t0 >= self.cfg.warmup_s {
                    self.phase = Phase::Monitor;
                    self.cusums.reset();
                }
            }
            Phase::Monitor => {
                // Refine the adopted faults' parameters: least squares over
                // every usable frame since each onset.
                let inv_var: [f64; N_PATCHES] = std::array::from_fn(|i| 1.0 / (sd[i] * sd[i]));
                out.extend(self.adopted.refine_modules(&self.shadow, &self.cfg, t_s, &resid, &inv_var));
                self.adopted.refine_params(&self.shadow, &resid, &inv_var);
                let e: [f64; N_PATCHES] = std::array::from_fn(|i| resid[i] / sd[i]);
                match self.cusums.update(t_s, &e, self.cfg.cusum_drift, self.cfg.cusum_threshold) {
                    Some(fired) => {
                        // Undo what the offsets learnt since the onset.
                        if let Some(s) = self.history.iter().find(|s| s.t_s >= fired.onset_s) {
                            self.bias_k = s.bias_k;
                        }
                        self.phase =
                            Phase::Confirm { trigger_s: t_s, onset_s: fired.onset_s, score: fired.score };
                    }
                    None => self.adapt_bias(&resid, self.cfg.bias_time_constant_s, dt_frame),
                }
            }
            Phase::Confirm { trigger_s, onset_s, score } => {
                if t_s - trigger_s >= self.cfg.isolation_wait_s {
                    out.extend(self.decide(t_s, onset_s, score, &sd));
                }
            }
        }
        out
    }

    /// Joining a running rig: start from the steady plate that reads these
    /// 16 values, not a uniform one (less to forget).
    fn join(&mut self, t_s: f64, points_c: &[f64; N_PATCHES]) {
        let z = self.shadow.steady_state_for(points_c).0;
        let y0 = self.shadow.outputs_c(&z);
        self.bias_k = std::array::from_fn(|i| points_c[i] - y0[i]);
        self.z = Some(z);
        self.t_model_s = t_s;
        self.t_first_s = Some(t_s);
    }

    fn adapt_bias(&mut self, resid: &[f64; N_PATCHES], tau_s: f64, dt_s: f64) {
        let a = 1.0 - (-dt_s / tau_s).exp();
        for i in 0..N_PATCHES {
            self.bias_k[i] += a * resid[i];
        }
    }

    fn push_history(
        &mut self,
        t_s: f64,
        valid: bool,
        resid: [f64; N_PATCHES],
        yhat: [f64; N_PATCHES],
        segments: Vec<(f64, [f64; N_PATCHES])>,
    ) {
        self.history.push_back(Sample {
            t_s,
            valid,
            residual_k: resid,
            predicted_c: yhat,
            bias_k: self.bias_k,
            segments,
        });
        while self.history.front().is_some_and(|s| t_s - s.t_s > self.cfg.history_s) {
            self.history.pop_front();
        }
    }

    /// What the detector is doing now.
    pub fn status(&self) -> Status {
        let phase = match self.phase {
            Phase::Warmup => DetectorPhase::Warmup,
            Phase::Monitor if self.adopted.active.is_empty() => DetectorPhase::Monitor,
            Phase::Monitor => DetectorPhase::Alarm,
            Phase::Confirm { .. } => DetectorPhase::Confirm,
        };
        Status {
            phase,
            t_s: self.t_last_frame_s.unwrap_or(0.0),
            frames: self.frames,
            max_whitened: self.whitener.max_abs_running_mean(),
            max_cusum: self.cusums.max(),
            noise_k: self.whitener.mean_noise_k(),
            camera_dropout: self.dropout,
        }
    }
}
