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
//!   signatures of [`crate::isolate`]; the raise names the best one.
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
//!   `c` (a step over `max_ffc_step_k` is a camera bias that started under
//!   the shutter, and is raised as one). No usable frame for `dropout_after_s` raises `camera_dropout`,
//!   cleared by the next frame; the twin runs open loop meanwhile.

use std::collections::VecDeque;

use plate_model::{FaultKind, N_PATCHES};
use plate_solver::{N_INPUTS, ReducedState};

use crate::alarm::{Alarm, AlarmEvent};
use crate::isolate::{ActiveFault, Family, Sample, describe, diagnose};
use crate::shadow::ShadowModel;

// Frame flag bits (spec/recording.md, rig-protocol.md).
use plate_model::frame_flags::{FFC_FINISHED as FLAG_FFC_FINISHED, FFC_IN_PROGRESS as FLAG_FFC_IN_PROGRESS};

/// The detector's tuning, with documented defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorConfig {
    /// From the first frame, time during which the offsets converge and no
    /// alarm is raised, s.
    pub warmup_s: f64,
    /// Time constant of the per-point offset filter during warm-up, s.
    pub warmup_time_constant_s: f64,
    /// Time constant of the per-point offset filter afterwards, s.
    pub bias_time_constant_s: f64,
    /// Model-error allowance added in quadrature to the camera noise, K.
    pub model_error_k: f64,
    /// Dynamic model-error allowance: this fraction of how far the twin's
    /// prediction has moved from its own 60-s running mean (a calibrated
    /// model is least accurate in transients), added in quadrature.
    pub dynamic_error_fraction: f64,
    /// Floor of the estimated camera noise, K.
    pub min_noise_k: f64,
    /// CUSUM reference k, in standard deviations.
    pub cusum_drift: f64,
    /// CUSUM threshold h, in standard deviations.
    pub cusum_threshold: f64,
    /// Largest offset step a flat-field correction makes, K; a larger step
    /// across an FFC is a camera bias that started under the shutter.
    pub max_ffc_step_k: f64,
    /// Largest spread across the 16 points of an FFC's step for it to be
    /// read as a camera offset (bias) rather than the plate moving, K.
    pub max_ffc_spread_k: f64,
    /// Smallest common image offset reported as `camera_bias`, K; smaller
    /// ones are absorbed as drift.
    pub min_bias_k: f64,
    /// How long the data must prefer another kind for an adopted module
    /// fault before it is reported as reclassified, s.
    pub reclassify_after_s: f64,
    /// Time from the test firing to the (isolated) raise, s.
    pub isolation_wait_s: f64,
    /// Time after an FFC used only to re-estimate the camera offset, s.
    pub ffc_settle_s: f64,
    /// No usable frame for this long is a camera dropout, s.
    pub dropout_after_s: f64,
    /// History kept for isolation, s.
    pub history_s: f64,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            warmup_s: 60.0,
            warmup_time_constant_s: 5.0,
            bias_time_constant_s: 60.0,
            model_error_k: 0.03,
            dynamic_error_fraction: 0.1,
            min_noise_k: 0.01,
            cusum_drift: 0.5,
            cusum_threshold: Self::threshold_for(1.0 / 100.0, 8.7, 0.5),
            min_bias_k: 0.3,
            max_ffc_step_k: 0.5,
            max_ffc_spread_k: 0.15,
            reclassify_after_s: 10.0,
            isolation_wait_s: 6.0,
            ffc_settle_s: 1.5,
            dropout_after_s: 2.0,
            history_s: 240.0,
        }
    }
}

impl DetectorConfig {
    /// The default tuning with the CUSUM threshold set for
    /// `false_alarms_per_hour` over the 32 statistics at `frame_rate_hz`,
    /// for white residuals (Siegmund's approximation).
    pub fn for_false_alarm_rate(false_alarms_per_hour: f64, frame_rate_hz: f64) -> Self {
        let d = Self::default();
        Self {
            cusum_threshold: Self::threshold_for(false_alarms_per_hour, frame_rate_hz, d.cusum_drift),
            ..d
        }
    }

    /// h such that 32 CUSUMs with reference `k` at `rate_hz` give
    /// `per_hour` false alarms an hour on white unit residuals.
    pub fn threshold_for(per_hour: f64, rate_hz: f64, k: f64) -> f64 {
        let frames_per_hour = 3600.0 * rate_hz;
        let arl0 = (2.0 * N_PATCHES as f64) * frames_per_hour / per_hour.max(1e-12);
        let arl = |h: f64| {
            let b = 2.0 * k * (h + 1.166);
            (b.exp() - b - 1.0) / (2.0 * k * k)
        };
        // arl is increasing in h: bisect.
        let (mut lo, mut hi) = (0.0_f64, 200.0_f64);
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if arl(mid) < arl0 { lo = mid } else { hi = mid }
        }
        hi
    }
}

#[derive(Debug, Clone)]
enum Phase {
    Warmup,
    Monitor,
    Confirm { trigger_s: f64, onset_s: f64, score: f64 },
}

/// What the detector is doing, for status lines.
#[derive(Debug, Clone, PartialEq)]
pub struct Status {
    /// "warmup", "monitor", "confirm" or "alarm".
    pub phase: &'static str,
    /// Time of the last frame, s.
    pub t_s: f64,
    /// Frames processed (usable ones).
    pub frames: u64,
    /// Largest whitened |running mean residual| now.
    pub max_whitened: f64,
    /// Largest CUSUM statistic now, standard deviations.
    pub max_cusum: f64,
    /// Camera noise estimate, mean over the points, K.
    pub noise_k: f64,
    /// Whether a camera dropout is active.
    pub camera_dropout: bool,
}

/// The shadow detector (one per rig).
pub struct Detector {
    shadow: ShadowModel,
    cfg: DetectorConfig,
    z: Option<ReducedState>,
    w: [f64; N_INPUTS],
    powers_w: [f64; N_PATCHES],
    t_model_s: f64,
    segments: Vec<(f64, [f64; N_PATCHES])>,
    t_first_s: Option<f64>,
    t_last_frame_s: Option<f64>,
    last_values: Option<[f64; N_PATCHES]>,
    repeats: u32,
    prev_resid: Option<[f64; N_PATCHES]>,
    noise_var: [f64; N_PATCHES],
    bias_k: [f64; N_PATCHES],
    camera_offset_k: f64,
    fast_resid: [f64; N_PATCHES],
    in_ffc: bool,
    pre_ffc_resid: [f64; N_PATCHES],
    settle_until_s: Option<f64>,
    settle_sum: [f64; N_PATCHES],
    settle_n: u32,
    /// Until then a common offset is taken for a misjudged FFC step, not a bias, s.
    ffc_uncertain_until_s: f64,
    cusum_pos: [f64; N_PATCHES],
    cusum_neg: [f64; N_PATCHES],
    cusum_start_pos: [f64; N_PATCHES],
    cusum_start_neg: [f64; N_PATCHES],
    running_mean: [f64; N_PATCHES],
    slow_prediction_c: Option<[f64; N_PATCHES]>,
    phase: Phase,
    active: Vec<ActiveFault>,
    /// Modal state of what ended faults left in the plate (decaying freely),
    /// beside the healthy state `z`.
    q_remnant: Vec<f64>,
    fault_decay: (u64, Vec<f64>, Vec<f64>),
    dropout: bool,
    history: VecDeque<Sample>,
    frames: u64,
    last_predicted: [f64; N_PATCHES],
    last_residual: [f64; N_PATCHES],
    last_model_c: [f64; N_PATCHES],
}

impl Detector {
    /// A detector for `shadow` with tuning `cfg`. Commands start at 0.
    pub fn new(shadow: ShadowModel, cfg: DetectorConfig) -> Self {
        let w = shadow.inputs(&[0; N_PATCHES]);
        let var0 = (0.05_f64).powi(2);
        Self {
            shadow,
            cfg,
            z: None,
            w,
            powers_w: [0.0; N_PATCHES],
            t_model_s: 0.0,
            segments: Vec::new(),
            t_first_s: None,
            t_last_frame_s: None,
            last_values: None,
            repeats: 0,
            prev_resid: None,
            noise_var: [var0; N_PATCHES],
            bias_k: [0.0; N_PATCHES],
            camera_offset_k: 0.0,
            fast_resid: [0.0; N_PATCHES],
            in_ffc: false,
            pre_ffc_resid: [0.0; N_PATCHES],
            settle_until_s: None,
            settle_sum: [0.0; N_PATCHES],
            settle_n: 0,
            ffc_uncertain_until_s: f64::NEG_INFINITY,
            cusum_pos: [0.0; N_PATCHES],
            cusum_neg: [0.0; N_PATCHES],
            cusum_start_pos: [0.0; N_PATCHES],
            cusum_start_neg: [0.0; N_PATCHES],
            running_mean: [0.0; N_PATCHES],
            slow_prediction_c: None,
            phase: Phase::Warmup,
            active: Vec::new(),
            q_remnant: Vec::new(),
            fault_decay: (0, Vec::new(), Vec::new()),
            dropout: false,
            history: VecDeque::new(),
            frames: 0,
            last_predicted: [f64::NAN; N_PATCHES],
            last_residual: [f64::NAN; N_PATCHES],
            last_model_c: [f64::NAN; N_PATCHES],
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

    fn advance_model(&mut self, t_s: f64) {
        if let Some(z) = &mut self.z {
            let dt = t_s - self.t_model_s;
            if dt > 0.0 {
                self.shadow.step(z, dt, &self.w);
                self.segments.push((dt, self.powers_w));
                if !self.q_remnant.is_empty() || !self.active.is_empty() {
                    self.step_faults(dt);
                }
            }
        }
        self.t_model_s = self.t_model_s.max(t_s);
    }

    /// Steps the adopted faults' modal state exactly over `dt_s` with the
    /// module heats now in force.
    fn step_faults(&mut self, dt_s: f64) {
        let lambda = self.shadow.model().rates_per_s();
        if self.fault_decay.0 != dt_s.to_bits() {
            self.fault_decay = (
                dt_s.to_bits(),
                lambda.iter().map(|&l| (-l * dt_s).exp()).collect(),
                lambda
                    .iter()
                    .map(|&l| if l * dt_s < 1e-12 { dt_s } else { -(-l * dt_s).exp_m1() / l })
                    .collect(),
            );
        }
        let r = lambda.len();
        if self.q_remnant.len() != r {
            self.q_remnant = vec![0.0; r];
        }
        let excess: [f64; N_PATCHES] =
            std::array::from_fn(|p| self.last_model_c[p] - self.shadow.ambient_c());
        let (_, d, ph) = &self.fault_decay;
        let mut fu = vec![0.0; r];
        for a in &mut self.active {
            if let Some(m) = &mut a.module {
                let b = self.shadow.patch_modal(m.patch);
                let heat = self.powers_w[m.patch];
                for i in 0..r {
                    m.q_g[i] = d[i] * m.q_g[i] + ph[i] * b[i] * heat;
                    m.q_s[i] = d[i] * m.q_s[i] + ph[i] * b[i];
                }
                continue;
            }
            fu.fill(0.0);
            a.add_forcing(&self.shadow, &self.powers_w, &excess, &mut fu);
            for i in 0..r {
                a.q_unit[i] = d[i] * a.q_unit[i] + ph[i] * fu[i];
            }
        }
        for i in 0..r {
            self.q_remnant[i] *= d[i];
        }
    }

    /// Point responses of a modal state, K.
    fn modal_outputs(&self, q: &[f64]) -> [f64; N_PATCHES] {
        let mut y = [0.0; N_PATCHES];
        for (i, &qi) in q.iter().enumerate() {
            if qi != 0.0 {
                for (yo, c) in y.iter_mut().zip(self.shadow.model().mode_outputs(i)) {
                    *yo += c * qi;
                }
            }
        }
        y
    }

    /// An adopted fault's effect at the points now, per unit parameter, K.
    fn unit_outputs(&self, a: &ActiveFault) -> [f64; N_PATCHES] {
        if a.family == Family::Bias { [1.0; N_PATCHES] } else { self.modal_outputs(&a.q_unit) }
    }

    /// The twin's point temperatures now: healthy state plus adopted faults, deg C.
    fn model_outputs(&self) -> [f64; N_PATCHES] {
        let Some(z) = &self.z else { return [f64::NAN; N_PATCHES] };
        let y = self.shadow.outputs_c(z);
        let mut q = self.q_remnant.clone();
        q.resize(self.shadow.dim(), 0.0);
        for a in &self.active {
            a.add_modal_effect(&mut q);
        }
        let dy = self.modal_outputs(&q);
        let off: f64 = self.active.iter().map(ActiveFault::output_offset_k).sum();
        std::array::from_fn(|i| y[i] + dy[i] + off)
    }

    /// The applied commands changed at `t_s` (times never go backwards;
    /// a command older than the last frame takes effect now).
    pub fn command(&mut self, t_s: f64, counts: &[i16; N_PATCHES]) {
        self.advance_model(t_s);
        self.w = self.shadow.inputs(counts);
        self.powers_w = self.shadow.powers_w(counts);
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
        if self.z.is_none() {
            // Joining a running rig: start from the steady plate that reads
            // these 16 values, not a uniform one (less to forget).
            self.z = Some(self.shadow.steady_state_for(points_c).0);
            self.t_model_s = t_s;
            self.t_first_s = Some(t_s);
            let z = self.z.as_ref().expect("just set");
            let y0 = self.shadow.outputs_c(z);
            self.bias_k = std::array::from_fn(|i| points_c[i] - y0[i]);
        }
        self.advance_model(t_s);
        let dt_frame = self.t_last_frame_s.map_or(1.0 / 8.7, |t| (t_s - t).clamp(0.01, 1.0));
        self.t_last_frame_s = Some(t_s);
        let segments = std::mem::take(&mut self.segments);
        let yhat = self.model_outputs();
        self.last_model_c = yhat;

        // Frozen frames: flagged, or the same 16 values as the last frame.
        let same = self.last_values.is_some_and(|v| v == *points_c);
        self.repeats = if same { self.repeats + 1 } else { 0 };
        self.last_values = Some(*points_c);
        // (Exact repeats prove a freeze only when the camera is noisy.)
        let noisy = self.noise_var.iter().sum::<f64>() / 16.0 > 0.02 * 0.02;
        let frozen = flags & FLAG_FFC_IN_PROGRESS != 0 || (noisy && self.repeats >= 2);
        if frozen {
            if !self.in_ffc {
                self.in_ffc = true;
                self.pre_ffc_resid = self.fast_resid;
            }
            self.push_history(t_s, false, [0.0; N_PATCHES], yhat, segments);
            self.last_residual = [f64::NAN; N_PATCHES];
            return out;
        }
        if self.in_ffc || flags & FLAG_FFC_FINISHED != 0 {
            if !self.in_ffc {
                self.pre_ffc_resid = self.fast_resid;
            }
            self.in_ffc = false;
            self.settle_until_s = Some(t_s + self.cfg.ffc_settle_s);
            self.settle_sum = [0.0; N_PATCHES];
            self.settle_n = 0;
            self.prev_resid = None;
        }
        let offset: [f64; N_PATCHES] = std::array::from_fn(|i| self.bias_k[i] + self.camera_offset_k);
        let resid: [f64; N_PATCHES] = std::array::from_fn(|i| points_c[i] - yhat[i] - offset[i]);
        self.last_predicted = std::array::from_fn(|i| yhat[i] + offset[i]);
        self.last_residual = resid;

        if let Some(until) = self.settle_until_s {
            for i in 0..N_PATCHES {
                self.settle_sum[i] += resid[i];
            }
            self.settle_n += 1;
            if t_s >= until {
                let n = self.settle_n as f64;
                let step =
                    (0..N_PATCHES).map(|i| self.settle_sum[i] / n - self.pre_ffc_resid[i]).sum::<f64>()
                        / 16.0;
                self.fast_resid = std::array::from_fn(|i| self.settle_sum[i] / n - step);
                self.settle_until_s = None;
                let ending = self
                    .active
                    .iter()
                    .position(|a| a.family == Family::Bias && (step + a.param).abs() < 0.5 * a.param.abs());
                // A true offset step moves every point alike; a plate that
                // was changing under the shutter (a fault just ended, say)
                // moves them unevenly.
                let spread = ((0..N_PATCHES)
                    .map(|i| (self.settle_sum[i] / n - self.pre_ffc_resid[i] - step).powi(2))
                    .sum::<f64>()
                    / N_PATCHES as f64)
                    .sqrt();
                let clean = spread <= self.cfg.max_ffc_spread_k && matches!(self.phase, Phase::Monitor);
                if step.abs() <= self.cfg.max_ffc_step_k {
                    self.camera_offset_k += step;
                } else if let (true, Some(j)) = (clean, ending) {
                    // An adopted bias ended under the shutter.
                    let ended = self.active.remove(j);
                    self.camera_offset_k += step + ended.param;
                    self.reset_cusums();
                    out.push(Alarm {
                        t: t_s,
                        event: AlarmEvent::Clear,
                        kind: ended.kind,
                        channel: ended.channel,
                        score: step.abs() / self.cfg.max_ffc_step_k,
                        message: format!(
                            "the image offset went back by {step:+.2} K across a flat-field correction"
                        ),
                    });
                } else if clean && self.active.is_empty() {
                    // Far more than a flat-field correction shifts: a camera
                    // bias that started under the shutter.
                    out.push(self.raise_bias_at_ffc(t_s, step, n));
                } else {
                    // Not a clean step: take it as the FFC's, and take common
                    // offsets found in the next minute for a misjudged step.
                    self.camera_offset_k += step;
                    self.ffc_uncertain_until_s = t_s + 60.0;
                }
            }
            self.push_history(t_s, false, resid, yhat, segments);
            return out;
        }

        // Noise from frame-to-frame differences (white noise: var(diff) = 2 sigma^2).
        if let Some(prev) = self.prev_resid {
            let a = 1.0 - (-dt_frame / 60.0_f64).exp();
            for i in 0..N_PATCHES {
                let d = resid[i] - prev[i];
                self.noise_var[i] += a * (0.5 * d * d - self.noise_var[i]);
            }
        }
        self.prev_resid = Some(resid);
        let a_fast = 1.0 - (-dt_frame / 1.0_f64).exp();
        let a_mean = 1.0 - (-dt_frame / 3.0_f64).exp();
        let a_slow = 1.0 - (-dt_frame / 60.0_f64).exp();
        let slow = self.slow_prediction_c.get_or_insert(yhat);
        for i in 0..N_PATCHES {
            slow[i] += a_slow * (yhat[i] - slow[i]);
        }
        let slow = *slow;
        let sd: [f64; N_PATCHES] = std::array::from_fn(|i| {
            let noise = self.noise_var[i].sqrt().max(self.cfg.min_noise_k);
            let dynamic = self.cfg.dynamic_error_fraction * (yhat[i] - slow[i]);
            (noise * noise + self.cfg.model_error_k * self.cfg.model_error_k + dynamic * dynamic).sqrt()
        });
        for i in 0..N_PATCHES {
            self.fast_resid[i] += a_fast * (resid[i] - self.fast_resid[i]);
            self.running_mean[i] += a_mean * (resid[i] / sd[i] - self.running_mean[i]);
        }
        self.frames += 1;
        self.push_history(t_s, true, resid, yhat, segments);

        let t0 = self.t_first_s.unwrap_or(t_s);
        let k = self.cfg.cusum_drift;
        match self.phase.clone() {
            Phase::Warmup => {
                self.adapt_bias(&resid, self.cfg.warmup_time_constant_s, dt_frame);
                if t_s - t0 >= self.cfg.warmup_s {
                    self.phase = Phase::Monitor;
                    self.reset_cusums();
                }
            }
            Phase::Monitor => {
                // Refine the adopted faults' parameters: least squares over
                // every usable frame since each onset.
                let inv_var: [f64; N_PATCHES] = std::array::from_fn(|i| 1.0 / (sd[i] * sd[i]));
                out.extend(self.refine_module_faults(t_s, &resid, &inv_var));
                let units: Vec<[f64; N_PATCHES]> = self.active.iter().map(|a| self.unit_outputs(a)).collect();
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
                let mut fired: Option<(f64, f64)> = None; // (onset, score)
                for i in 0..N_PATCHES {
                    let e = resid[i] / sd[i];
                    if self.cusum_pos[i] == 0.0 {
                        self.cusum_start_pos[i] = t_s;
                    }
                    if self.cusum_neg[i] == 0.0 {
                        self.cusum_start_neg[i] = t_s;
                    }
                    self.cusum_pos[i] = (self.cusum_pos[i] + e - k).max(0.0);
                    self.cusum_neg[i] = (self.cusum_neg[i] - e - k).max(0.0);
                    for (s, start) in [
                        (self.cusum_pos[i], self.cusum_start_pos[i]),
                        (self.cusum_neg[i], self.cusum_start_neg[i]),
                    ] {
                        if s > self.cfg.cusum_threshold && fired.is_none_or(|f| s > f.1) {
                            fired = Some((start, s));
                        }
                    }
                }
                match fired {
                    Some((onset, score)) => {
                        // Undo what the offsets learnt since the onset.
                        if let Some(s) = self.history.iter().find(|s| s.t_s >= onset) {
                            self.bias_k = s.bias_k;
                        }
                        self.phase = Phase::Confirm { trigger_s: t_s, onset_s: onset, score };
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

    /// Explains the change since `onset_s` and adopts it: a new fault is
    /// raised and becomes part of the twin; the end of an adopted fault
    /// clears it. Either way the residual history is re-referenced to the
    /// new twin and monitoring resumes.
    fn decide(&mut self, t_s: f64, onset_s: f64, score: f64, sd: &[f64; N_PATCHES]) -> Option<Alarm> {
        let inv_var: [f64; N_PATCHES] = std::array::from_fn(|i| 1.0 / (sd[i] * sd[i]));
        let history: Vec<Sample> = self.history.iter().cloned().collect();
        self.phase = Phase::Monitor;
        self.reset_cusums();
        let d = diagnose(&self.shadow, &history, onset_s, &self.active, &inv_var)?;
        // A common offset too small to be a camera fault (the spec's biases
        // are a kelvin or more) is drift: the offsets take it, no alarm.
        let minor_bias = d.family == Family::Bias
            && (d.param.abs() < self.cfg.min_bias_k || t_s < self.ffc_uncertain_until_s);
        // The twin takes the change in: state, offsets, and the residuals
        // since the onset (so the next diagnosis starts from a clean slate).
        if self.q_remnant.is_empty() {
            self.q_remnant = vec![0.0; self.shadow.dim()];
        }
        for (s, f) in self.history.iter_mut().skip(d.onset_index).zip(&d.fitted_k) {
            for i in 0..N_PATCHES {
                s.residual_k[i] -= f[i];
            }
        }
        for i in 0..N_PATCHES {
            self.fast_resid[i] -= d.fitted_k.last().map_or(0.0, |f| f[i]);
        }
        self.running_mean = [0.0; N_PATCHES];
        let message = format!("{} (onset about t = {:.1} s)", d.message, d.onset_s);
        if minor_bias {
            self.camera_offset_k += d.param;
            return None;
        }
        match d.family {
            Family::End(j) => {
                // What the fault did until it ended stays in the plate and
                // decays; its offset (a bias) leaves the prediction with it.
                let ended = self.active.remove(j);
                ended.add_modal_effect(&mut self.q_remnant);
                for (q, s) in self.q_remnant.iter_mut().zip(&d.modal_state) {
                    *q += s;
                }
                Some(Alarm {
                    t: t_s,
                    event: AlarmEvent::Clear,
                    kind: ended.kind,
                    channel: ended.channel,
                    score,
                    message,
                })
            }
            family => {
                debug_assert_eq!(family, d.family);
                self.active.push(d.adopt(t_s));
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

    /// Refines each adopted module fault with the new frame and, when the
    /// data have come to prefer another explanation of the same module
    /// (stuck rather than degraded, open rather than degraded...) for
    /// `reclassify_after_s`, reports it: a clear of the old kind and a
    /// raise of the new one.
    fn refine_module_faults(
        &mut self,
        t_s: f64,
        resid: &[f64; N_PATCHES],
        inv_var: &[f64; N_PATCHES],
    ) -> Vec<Alarm> {
        let mut out = Vec::new();
        let wait = self.cfg.reclassify_after_s;
        for idx in 0..self.active.len() {
            let Some(m) = &self.active[idx].module else { continue };
            let g = self.modal_outputs(&m.q_g);
            let s_out = self.modal_outputs(&m.q_s);
            let a = &mut self.active[idx];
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
                (Family::Gain(_), Some((_, rg)), Some((sa, rs))) if rs < rg - 0.02 * rr => {
                    (Family::Stuck(p), sa)
                }
                (Family::Gain(_), None, Some((sa, _))) => (Family::Stuck(p), sa),
                (Family::Gain(_), Some((th, _)), _) => (Family::Gain(p), th),
                (Family::Stuck(_), Some((th, rg)), Some((_, rs))) if rg < rs - 0.02 * rr => {
                    (Family::Gain(p), th)
                }
                (Family::Stuck(_), _, Some((sa, _))) => (Family::Stuck(p), sa),
                (f, _, _) => (f, a.param),
            };
            a.family = family;
            a.param = param;
            let (kind, channel, _, message) = describe(&self.shadow, family, param, &[]);
            let m = a.module.as_mut().expect("module fault");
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

    /// Adopts a common offset `step_k` found across an FFC as a camera
    /// bias, from `n` settle frames' evidence, and raises it.
    fn raise_bias_at_ffc(&mut self, t_s: f64, step_k: f64, n: f64) -> Alarm {
        let r = self.shadow.dim();
        let w: f64 = self.noise_var.iter().map(|v| 1.0 / v.max(1e-12)).sum();
        self.active.push(ActiveFault {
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
        self.reset_cusums();
        Alarm {
            t: t_s,
            event: AlarmEvent::Raise,
            kind: FaultKind::CameraBias,
            channel: -1,
            score: step_k.abs() / self.cfg.max_ffc_step_k,
            message: format!(
                "the whole image reads {step_k:+.2} K off across a flat-field correction (more than the {:.2} K an FFC shifts)",
                self.cfg.max_ffc_step_k
            ),
        }
    }

    fn adapt_bias(&mut self, resid: &[f64; N_PATCHES], tau_s: f64, dt_s: f64) {
        let a = 1.0 - (-dt_s / tau_s).exp();
        for i in 0..N_PATCHES {
            self.bias_k[i] += a * resid[i];
        }
    }

    fn reset_cusums(&mut self) {
        self.cusum_pos = [0.0; N_PATCHES];
        self.cusum_neg = [0.0; N_PATCHES];
    }

    fn max_abs_running_mean(&self) -> f64 {
        self.running_mean.iter().fold(0.0_f64, |m, v| m.max(v.abs()))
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
            Phase::Warmup => "warmup",
            Phase::Monitor if self.active.is_empty() => "monitor",
            Phase::Monitor => "alarm",
            Phase::Confirm { .. } => "confirm",
        };
        let max_cusum = self.cusum_pos.iter().chain(&self.cusum_neg).fold(0.0_f64, |m, v| m.max(*v));
        let noise_k = self.noise_var.iter().map(|v| v.sqrt()).sum::<f64>() / N_PATCHES as f64;
        Status {
            phase,
            t_s: self.t_last_frame_s.unwrap_or(0.0),
            frames: self.frames,
            max_whitened: self.max_abs_running_mean(),
            max_cusum,
            noise_k,
            camera_dropout: self.dropout,
        }
    }
}
