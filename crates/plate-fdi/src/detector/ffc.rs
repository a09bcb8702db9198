//! The FFC tracker: which frames are frozen (flagged, or exact repeats on
//! a noisy camera), the settle window after a flat-field correction, the
//! offset step measured across it, and the rules that say what the step
//! was (an FFC's offset, the end of an adopted bias, a bias that started
//! under the shutter, or not clean enough to tell).

use plate_model::N_PATCHES;

use super::config::DetectorConfig;
use crate::isolate::{ActiveFault, Family};

// Frame flag bits (spec/recording.md, rig-protocol.md).
pub(crate) use plate_model::frame_flags::{
    FFC_FINISHED as FLAG_FFC_FINISHED, FFC_IN_PROGRESS as FLAG_FFC_IN_PROGRESS,
};

/// The camera's offset and the FFC in progress.
#[derive(Debug, Clone)]
pub(crate) struct FfcTracker {
    last_values: Option<[f64; N_PATCHES]>,
    repeats: u32,
    in_ffc: bool,
    /// The fast residual just before the FFC, K.
    pre_ffc_resid: [f64; N_PATCHES],
    settle_until_s: Option<f64>,
    settle_sum: [f64; N_PATCHES],
    settle_n: u32,
    /// Common camera offset, K (re-estimated at every FFC).
    pub(crate) camera_offset_k: f64,
    /// Until then a common offset is taken for a misjudged FFC step, not a bias, s.
    pub(crate) uncertain_until_s: f64,
    /// The session's FFC steps read as the camera's, K.
    steps_k: Vec<f64>,
}

/// The offset step measured across one FFC.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct FfcStep {
    /// Mean over the points of the step in the residual, K.
    pub(crate) step_k: f64,
    /// RMS over the points of each point's step minus the mean, K.
    pub(crate) spread_k: f64,
    /// Settle frames averaged.
    pub(crate) frames: f64,
    /// The settle window's mean residual with the common step removed (the
    /// fast residual to go on from), K.
    pub(crate) fast_resid_k: [f64; N_PATCHES],
}

/// What an FFC's step was.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum FfcVerdict {
    /// Within what an FFC shifts: the camera offset takes it.
    Offset,
    /// The adopted bias with this index ended under the shutter.
    BiasEnded(usize),
    /// A camera bias started under the shutter.
    BiasStarted,
    /// Too large for an FFC but not clean: taken as the FFC's, and common
    /// offsets found soon after are taken for a misjudged step.
    Uncertain,
}

impl FfcTracker {
    /// No FFC seen yet, no camera offset.
    pub(crate) fn new() -> Self {
        Self {
            last_values: None,
            repeats: 0,
            in_ffc: false,
            pre_ffc_resid: [0.0; N_PATCHES],
            settle_until_s: None,
            settle_sum: [0.0; N_PATCHES],
            settle_n: 0,
            camera_offset_k: 0.0,
            uncertain_until_s: f64::NEG_INFINITY,
            steps_k: Vec::new(),
        }
    }

    /// An FFC's step read as the camera's offset step, K.
    pub(crate) fn record_step(&mut self, step_k: f64) {
        self.steps_k.push(step_k);
    }

    /// The largest offset step an FFC of this session is taken to make,
    /// K: `max_ffc_step_k`, or once `ffc_learn_after` steps have been seen,
    /// `ffc_learn_factor` times their RMS if that is larger.
    pub(crate) fn step_bound_k(&self, cfg: &DetectorConfig) -> f64 {
        let n = self.steps_k.len();
        if n == 0 || n < cfg.ffc_learn_after {
            return cfg.max_ffc_step_k;
        }
        let rms = (self.steps_k.iter().map(|s| s * s).sum::<f64>() / n as f64).sqrt();
        cfg.max_ffc_step_k.max(cfg.ffc_learn_factor * rms)
    }

    /// Whether this frame is frozen: flagged "FFC in progress", or (on a
    /// camera `noisy` enough for it to prove a freeze) the same 16 values
    /// as the last frames. Every frame must pass through here.
    pub(crate) fn is_frozen(
        &mut self,
        cfg: &DetectorConfig,
        points_c: &[f64; N_PATCHES],
        flags: u16,
        noisy: bool,
    ) -> bool {
        let same = self.last_values.is_some_and(|v| v == *points_c);
        self.repeats = if same { self.repeats + 1 } else { 0 };
        self.last_values = Some(*points_c);
        flags & FLAG_FFC_IN_PROGRESS != 0 || (noisy && self.repeats >= cfg.frozen_repeats)
    }

    /// A frozen frame: on the first one, remembers the residual before.
    pub(crate) fn freeze(&mut self, fast_resid: &[f64; N_PATCHES]) {
        if !self.in_ffc {
            self.in_ffc = true;
            self.pre_ffc_resid = *fast_resid;
        }
    }

    /// A usable frame at `t_s`: when it ends an FFC (frozen frames before,
    /// or flagged "FFC finished"), starts the settle window and returns
    /// true (frame differences across the FFC are not noise).
    pub(crate) fn thaw(
        &mut self,
        cfg: &DetectorConfig,
        t_s: f64,
        flags: u16,
        fast_resid: &[f64; N_PATCHES],
    ) -> bool {
        if !(self.in_ffc || flags & FLAG_FFC_FINISHED != 0) {
            return false;
        }
        if !self.in_ffc {
            self.pre_ffc_resid = *fast_resid;
        }
        self.in_ffc = false;
        self.settle_until_s = Some(t_s + cfg.ffc_settle_s);
        self.settle_sum = [0.0; N_PATCHES];
        self.settle_n = 0;
        true
    }

    /// Whether the frame is in the settle window after an FFC.
    pub(crate) fn settling(&self) -> bool {
        self.settle_until_s.is_some()
    }

    /// Adds a settle frame's residual; at the window's end, the step
    /// measured across the FFC.
    pub(crate) fn settle(&mut self, t_s: f64, resid: &[f64; N_PATCHES]) -> Option<FfcStep> {
        let until = self.settle_until_s?;
        for i in 0..N_PATCHES {
            self.settle_sum[i] += resid[i];
        }
        self.settle_n += 1;
        if t_s < until {
            return None;
        }
        self.settle_until_s = None;
        let n = self.settle_n as f64;
        let step = (0..N_PATCHES).map(|i| self.settle_sum[i] / n - self.pre_ffc_resid[i]).sum::<f64>() / 16.0;
        // A true offset step moves every point alike; a plate that was
        // changing under the shutter (a fault just ended, say) moves them
        // unevenly.
        let spread = ((0..N_PATCHES)
            .map(|i| (self.settle_sum[i] / n - self.pre_ffc_resid[i] - step).powi(2))
            .sum::<f64>()
            / N_PATCHES as f64)
            .sqrt();
        Some(FfcStep {
            step_k: step,
            spread_k: spread,
            frames: n,
            fast_resid_k: std::array::from_fn(|i| self.settle_sum[i] / n - step),
        })
    }
}

/// The FFC step rules: what `step` was, given the largest step an FFC
/// makes `bound_k` ([`FfcTracker::step_bound_k`]; the measured step may
/// exceed it by `ffc_step_error_k`), whether the detector is
/// `monitoring` (not warming up or confirming a change) and the faults
/// the twin has adopted.
pub(crate) fn classify(
    cfg: &DetectorConfig,
    step: &FfcStep,
    bound_k: f64,
    monitoring: bool,
    active: &[ActiveFault],
) -> FfcVerdict {
    let s = step.step_k;
    if s.abs() <= bound_k + cfg.ffc_step_error_k {
        return FfcVerdict::Offset;
    }
    let clean = step.spread_k <= cfg.max_ffc_spread_k && monitoring;
    let ending = active.iter().position(|a| {
        a.family == Family::Bias && (s + a.param).abs() < cfg.bias_end_fraction * a.param.abs()
    });
    match (clean, ending) {
        (true, Some(j)) => FfcVerdict::BiasEnded(j),
        (true, None) if active.is_empty() => FfcVerdict::BiasStarted,
        _ => FfcVerdict::Uncertain,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plate_model::FaultKind;

    fn bias(param: f64) -> ActiveFault {
        ActiveFault {
            kind: FaultKind::CameraBias,
            channel: -1,
            family: Family::Bias,
            param,
            raised_s: 0.0,
            q_unit: Vec::new(),
            ls_num: 0.0,
            ls_den: 0.0,
            module: None,
        }
    }

    fn step(step_k: f64, spread_k: f64) -> FfcStep {
        FfcStep { step_k, spread_k, frames: 13.0, fast_resid_k: [0.0; N_PATCHES] }
    }

    #[test]
    fn step_rules() {
        let cfg = DetectorConfig::default();
        let max = cfg.max_ffc_step_k;
        // Within the FFC range (and the step's error): the camera offset,
        // whatever else holds.
        assert_eq!(classify(&cfg, &step(max, 1.0), max, false, &[bias(1.0)]), FfcVerdict::Offset);
        let measured = max + 0.9 * cfg.ffc_step_error_k;
        assert_eq!(classify(&cfg, &step(-measured, 0.0), max, true, &[]), FfcVerdict::Offset);
        assert_eq!(classify(&cfg, &step(-0.9 * max, 0.0), max, true, &[]), FfcVerdict::Offset);
        // Larger and clean, nothing adopted: a bias started under the shutter.
        assert_eq!(classify(&cfg, &step(1.5 * max, 0.0), max, true, &[]), FfcVerdict::BiasStarted);
        // ... unless the points moved unevenly or a change is being confirmed.
        let uneven = 2.0 * cfg.max_ffc_spread_k;
        assert_eq!(classify(&cfg, &step(1.5 * max, uneven), max, true, &[]), FfcVerdict::Uncertain);
        assert_eq!(classify(&cfg, &step(1.5 * max, 0.0), max, false, &[]), FfcVerdict::Uncertain);
        // Undoing an adopted bias: it ended; a step that does not undo it is
        // not clear enough to read with a fault adopted.
        let adopted = [bias(1.0)];
        assert_eq!(classify(&cfg, &step(-1.3, 0.0), max, true, &adopted), FfcVerdict::BiasEnded(0));
        assert_eq!(classify(&cfg, &step(1.3, 0.0), max, true, &adopted), FfcVerdict::Uncertain);
    }

    #[test]
    fn flagged_and_repeated_frames_are_frozen_and_the_step_is_measured_across() {
        let cfg = DetectorConfig::default();
        let mut f = FfcTracker::new();
        let a = [1.0; N_PATCHES];
        let b: [f64; N_PATCHES] = std::array::from_fn(|i| i as f64);
        assert!(!f.is_frozen(&cfg, &a, 0, true));
        assert!(f.is_frozen(&cfg, &b, FLAG_FFC_IN_PROGRESS, true));
        // Repeats prove a freeze on a noisy camera only, from the 2nd repeat.
        assert!(!f.is_frozen(&cfg, &b, 0, true));
        assert!(f.is_frozen(&cfg, &b, 0, true));
        assert!(!f.is_frozen(&cfg, &b, 0, false));
        // The FFC: the residual was 0.1 K before; 0.4 K on every point after.
        f.freeze(&[0.1; N_PATCHES]);
        f.freeze(&[9.0; N_PATCHES]); // only the first frozen frame counts
        assert!(f.thaw(&cfg, 10.0, 0, &[9.0; N_PATCHES]));
        assert!(f.settling());
        assert_eq!(f.settle(10.0, &[0.4; N_PATCHES]), None);
        let s = f.settle(10.0 + cfg.ffc_settle_s, &[0.4; N_PATCHES]).expect("window over");
        assert!((s.step_k - 0.3).abs() < 1e-12 && s.spread_k < 1e-12 && s.frames == 2.0, "{s:?}");
        assert!(!f.settling());
        // No FFC, no settle.
        assert!(!f.thaw(&cfg, 20.0, 0, &[0.0; N_PATCHES]));
        assert!(f.thaw(&cfg, 21.0, FLAG_FFC_FINISHED, &[0.0; N_PATCHES]));
    }

    /// The bound is the configured 1 K until enough FFCs have passed, then
    /// widens to the session's spread when that is larger, never narrows.
    #[test]
    fn the_step_bound_learns_the_sessions_spread() {
        let cfg = DetectorConfig::default();
        assert_eq!(cfg.max_ffc_step_k, 1.0);
        let mut small = FfcTracker::new();
        let mut large = FfcTracker::new();
        for i in 0..cfg.ffc_learn_after {
            assert_eq!(large.step_bound_k(&cfg), 1.0, "after {i} steps");
            small.record_step(if i % 2 == 0 { 0.1 } else { -0.1 });
            large.record_step(if i % 2 == 0 { 0.9 } else { -0.9 });
        }
        assert_eq!(small.step_bound_k(&cfg), 1.0);
        assert!((large.step_bound_k(&cfg) - 3.0 * 0.9).abs() < 1e-12, "{}", large.step_bound_k(&cfg));
        // Under a learned bound of 2.7 K a 2.5 K step is the FFC's.
        let b = large.step_bound_k(&cfg);
        assert_eq!(classify(&cfg, &step(2.5, 0.0), b, true, &[]), FfcVerdict::Offset);
        assert_eq!(classify(&cfg, &step(3.0, 0.0), b, true, &[]), FfcVerdict::BiasStarted);
    }
}
