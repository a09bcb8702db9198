//! The detector's tuning: every constant the detector uses, with its
//! default and the reason for it.

use plate_model::N_PATCHES;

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
    /// prediction has moved from its own running mean over
    /// `dynamic_error_window_s` (a calibrated model is least accurate in
    /// transients), added in quadrature.
    pub dynamic_error_fraction: f64,
    /// Time constant of the prediction's running mean the dynamic
    /// allowance is measured from, s.
    pub dynamic_error_window_s: f64,
    /// Floor of the estimated camera noise, K.
    pub min_noise_k: f64,
    /// Camera noise assumed before the first frame differences, K (the
    /// spec's 0.05 K; the estimate replaces it within a minute).
    pub initial_noise_k: f64,
    /// Time constant of the online noise estimate (frame-to-frame
    /// differences), s.
    pub noise_time_constant_s: f64,
    /// Time constant of the fast residual filter whose value before and
    /// after an FFC gives the FFC's offset step, s.
    pub fast_residual_time_constant_s: f64,
    /// Time constant of the whitened running mean shown in the status, s.
    pub running_mean_time_constant_s: f64,
    /// Frame rate assumed for the interval before the first frame, Hz (the
    /// Lepton's 8.7 Hz).
    pub nominal_frame_rate_hz: f64,
    /// Shortest frame interval the filters use, s (two frames with the same
    /// time would otherwise stall them).
    pub min_frame_interval_s: f64,
    /// Longest frame interval the filters use, s (after a gap the filters
    /// restart from where they were rather than jump).
    pub max_frame_interval_s: f64,
    /// CUSUM reference k, in standard deviations.
    pub cusum_drift: f64,
    /// CUSUM threshold h, in standard deviations.
    pub cusum_threshold: f64,
    /// Largest offset step a flat-field correction makes, K. A Lepton's
    /// FFC moves the offset typically by a few tenths of a kelvin, at times
    /// by most of a kelvin (docs/design.md): 1 K. A larger step across an
    /// FFC is a camera bias that started under the shutter; a bias that
    /// starts under the shutter within the bound is taken for the FFC's
    /// step (the two cannot be told apart). The session's learned bound
    /// can widen it, never narrow it.
    pub max_ffc_step_k: f64,
    /// What the measured step across an FFC can be off by, K, added to the
    /// bound: the settle window's noise and the fast residual's before
    /// (0.05 K of noise: about 0.01 K on the 16 points' mean) and the model
    /// error over the FFC's second.
    pub ffc_step_error_k: f64,
    /// FFC steps the session must have shown before its own spread is
    /// used for the bound.
    pub ffc_learn_after: usize,
    /// The learned bound: this many times the RMS of the session's FFC
    /// steps so far, when that exceeds `max_ffc_step_k` (a camera whose
    /// FFCs step more than the default in everyday use).
    pub ffc_learn_factor: f64,
    /// Largest spread across the 16 points of an FFC's step for it to be
    /// read as a camera offset (bias) rather than the plate moving, K.
    pub max_ffc_spread_k: f64,
    /// After an FFC whose step was not clean (uneven across the points),
    /// time during which a common offset found is taken for a misjudged
    /// FFC step rather than a camera bias, s.
    pub ffc_uncertain_s: f64,
    /// An adopted bias has ended under the shutter when the FFC's step
    /// undoes it to within this fraction of its size.
    pub bias_end_fraction: f64,
    /// Exact repeats of the 16 point values that make a frame frozen (for
    /// cameras without FFC flags).
    pub frozen_repeats: u32,
    /// Exact repeats prove a freeze only on a camera this noisy, K (a
    /// quantised, noise-free camera repeats values legitimately).
    pub frozen_min_noise_k: f64,
    /// Smallest common image offset reported as `camera_bias`, K; smaller
    /// ones are absorbed as drift.
    pub min_bias_k: f64,
    /// How long the data must prefer another kind for an adopted module
    /// fault before it is reported as reclassified, s.
    pub reclassify_after_s: f64,
    /// How much better (fraction of the residual sum of squares without
    /// the fault) the other explanation of an adopted module fault (gain
    /// or stuck) must fit before the twin switches to it.
    pub reclassify_margin: f64,
    /// Time from the test firing to the (isolated) raise, s.
    pub isolation_wait_s: f64,
    /// Time after an FFC used only to re-estimate the camera offset, s.
    pub ffc_settle_s: f64,
    /// No usable frame for this long is a camera dropout, s.
    pub dropout_after_s: f64,
    /// History kept for isolation, s.
    pub history_s: f64,
}

/// False alarms an hour the default threshold is set for.
const DEFAULT_FALSE_ALARMS_PER_HOUR: f64 = 1.0 / 100.0;

impl Default for DetectorConfig {
    fn default() -> Self {
        let nominal_frame_rate_hz = 8.7;
        let cusum_drift = 0.5;
        Self {
            warmup_s: 60.0,
            warmup_time_constant_s: 5.0,
            bias_time_constant_s: 60.0,
            model_error_k: 0.03,
            dynamic_error_fraction: 0.1,
            dynamic_error_window_s: 60.0,
            min_noise_k: 0.01,
            initial_noise_k: 0.05,
            noise_time_constant_s: 60.0,
            fast_residual_time_constant_s: 1.0,
            running_mean_time_constant_s: 3.0,
            nominal_frame_rate_hz,
            min_frame_interval_s: 0.01,
            max_frame_interval_s: 1.0,
            cusum_drift,
            cusum_threshold: Self::threshold_for(
                DEFAULT_FALSE_ALARMS_PER_HOUR,
                nominal_frame_rate_hz,
                cusum_drift,
            ),
            min_bias_k: 0.3,
            max_ffc_step_k: 1.0,
            ffc_step_error_k: 0.1,
            ffc_learn_after: 5,
            ffc_learn_factor: 3.0,
            max_ffc_spread_k: 0.15,
            ffc_uncertain_s: 60.0,
            bias_end_fraction: 0.5,
            frozen_repeats: 2,
            frozen_min_noise_k: 0.02,
            reclassify_after_s: 10.0,
            reclassify_margin: 0.02,
            isolation_wait_s: 6.0,
            ffc_settle_s: 1.5,
            dropout_after_s: 2.0,
            history_s: 240.0,
        }
    }
}

/// A tuning value outside what the detector can work with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("detector setting `{field}` is {found}; allowed: {allowed}")]
pub struct InvalidConfig {
    /// The `DetectorConfig` field.
    pub field: &'static str,
    /// The value found.
    pub found: String,
    /// What is allowed.
    pub allowed: &'static str,
}

impl DetectorConfig {
    /// Checks every value: time constants and intervals positive, errors
    /// and bounds non-negative, fractions in 0..1, the frame intervals in
    /// order; the first value outside is named. The filters divide by the
    /// time constants and compare with the bounds: a zero, negative or
    /// NaN one would make every residual NaN or every frame an alarm.
    pub fn validate(&self) -> Result<(), InvalidConfig> {
        const POSITIVE: &str = "a finite number > 0";
        const NON_NEGATIVE: &str = "a finite number >= 0";
        const FRACTION: &str = "a number in 0..1";
        let checks: [(&'static str, f64, &'static str, bool); 30] = [
            ("warmup_s", self.warmup_s, NON_NEGATIVE, self.warmup_s >= 0.0),
            (
                "warmup_time_constant_s",
                self.warmup_time_constant_s,
                POSITIVE,
                self.warmup_time_constant_s > 0.0,
            ),
            ("bias_time_constant_s", self.bias_time_constant_s, POSITIVE, self.bias_time_constant_s > 0.0),
            ("model_error_k", self.model_error_k, NON_NEGATIVE, self.model_error_k >= 0.0),
            (
                "dynamic_error_fraction",
                self.dynamic_error_fraction,
                NON_NEGATIVE,
                self.dynamic_error_fraction >= 0.0,
            ),
            (
                "dynamic_error_window_s",
                self.dynamic_error_window_s,
                POSITIVE,
                self.dynamic_error_window_s > 0.0,
            ),
            ("min_noise_k", self.min_noise_k, POSITIVE, self.min_noise_k > 0.0),
            ("initial_noise_k", self.initial_noise_k, POSITIVE, self.initial_noise_k > 0.0),
            ("noise_time_constant_s", self.noise_time_constant_s, POSITIVE, self.noise_time_constant_s > 0.0),
            (
                "fast_residual_time_constant_s",
                self.fast_residual_time_constant_s,
                POSITIVE,
                self.fast_residual_time_constant_s > 0.0,
            ),
            (
                "running_mean_time_constant_s",
                self.running_mean_time_constant_s,
                POSITIVE,
                self.running_mean_time_constant_s > 0.0,
            ),
            ("nominal_frame_rate_hz", self.nominal_frame_rate_hz, POSITIVE, self.nominal_frame_rate_hz > 0.0),
            ("min_frame_interval_s", self.min_frame_interval_s, POSITIVE, self.min_frame_interval_s > 0.0),
            (
                "max_frame_interval_s",
                self.max_frame_interval_s,
                "a finite number >= min_frame_interval_s",
                self.max_frame_interval_s >= self.min_frame_interval_s,
            ),
            ("cusum_drift", self.cusum_drift, NON_NEGATIVE, self.cusum_drift >= 0.0),
            ("cusum_threshold", self.cusum_threshold, POSITIVE, self.cusum_threshold > 0.0),
            ("max_ffc_step_k", self.max_ffc_step_k, NON_NEGATIVE, self.max_ffc_step_k >= 0.0),
            ("ffc_step_error_k", self.ffc_step_error_k, NON_NEGATIVE, self.ffc_step_error_k >= 0.0),
            ("ffc_learn_factor", self.ffc_learn_factor, NON_NEGATIVE, self.ffc_learn_factor >= 0.0),
            ("max_ffc_spread_k", self.max_ffc_spread_k, NON_NEGATIVE, self.max_ffc_spread_k >= 0.0),
            ("ffc_uncertain_s", self.ffc_uncertain_s, NON_NEGATIVE, self.ffc_uncertain_s >= 0.0),
            (
                "bias_end_fraction",
                self.bias_end_fraction,
                FRACTION,
                (0.0..=1.0).contains(&self.bias_end_fraction),
            ),
            ("frozen_min_noise_k", self.frozen_min_noise_k, NON_NEGATIVE, self.frozen_min_noise_k >= 0.0),
            ("min_bias_k", self.min_bias_k, NON_NEGATIVE, self.min_bias_k >= 0.0),
            ("reclassify_after_s", self.reclassify_after_s, NON_NEGATIVE, self.reclassify_after_s >= 0.0),
            (
                "reclassify_margin",
                self.reclassify_margin,
                FRACTION,
                (0.0..=1.0).contains(&self.reclassify_margin),
            ),
            ("isolation_wait_s", self.isolation_wait_s, NON_NEGATIVE, self.isolation_wait_s >= 0.0),
            ("ffc_settle_s", self.ffc_settle_s, NON_NEGATIVE, self.ffc_settle_s >= 0.0),
            ("dropout_after_s", self.dropout_after_s, POSITIVE, self.dropout_after_s > 0.0),
            ("history_s", self.history_s, POSITIVE, self.history_s > 0.0),
        ];
        for (field, v, allowed, ok) in checks {
            if !(v.is_finite() && ok) {
                return Err(InvalidConfig { field, found: v.to_string(), allowed });
            }
        }
        Ok(())
    }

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
        // siegmund_arl0 is increasing in h: bisect.
        let (mut lo, mut hi) = (0.0_f64, 200.0_f64);
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if siegmund_arl0(mid, k) < arl0 { lo = mid } else { hi = mid }
        }
        hi
    }
}

/// Siegmund's approximation of the in-control mean run length of one
/// one-sided CUSUM with reference `k` and threshold `h` on white unit
/// Gaussian residuals, frames: `(e^{2kb} - 2kb - 1) / (2k^2)`, `b = h + 1.166`.
pub fn siegmund_arl0(h: f64, k: f64) -> f64 {
    let b = 2.0 * k * (h + 1.166);
    (b.exp() - b - 1.0) / (2.0 * k * k)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_valid_and_a_bad_value_is_named() {
        assert_eq!(DetectorConfig::default().validate(), Ok(()));
        let bad = DetectorConfig { bias_time_constant_s: 0.0, ..Default::default() };
        let e = bad.validate().expect_err("a zero time constant");
        assert_eq!(e.field, "bias_time_constant_s");
        assert!(e.to_string().contains("is 0; allowed: a finite number > 0"), "{e}");
        let bad = DetectorConfig { max_frame_interval_s: 0.001, ..Default::default() };
        assert_eq!(bad.validate().expect_err("intervals out of order").field, "max_frame_interval_s");
        let bad = DetectorConfig { max_ffc_step_k: f64::NAN, ..Default::default() };
        assert_eq!(bad.validate().expect_err("NaN").field, "max_ffc_step_k");
    }

    /// Montgomery's table of the two-sided tabular CUSUM (k = 1/2): ARL0
    /// 168 for h = 4 and 465 for h = 5; a two-sided pair runs half as long
    /// as one one-sided CUSUM.
    #[test]
    fn siegmund_matches_the_tabulated_run_lengths() {
        for (h, two_sided) in [(4.0, 168.0), (5.0, 465.0)] {
            let one_sided = siegmund_arl0(h, 0.5);
            let got = one_sided / 2.0;
            assert!((got / two_sided - 1.0).abs() < 0.01, "h {h}: two-sided ARL0 {got}, table {two_sided}");
        }
    }

    #[test]
    fn threshold_inverts_the_run_length_formula() {
        let (per_hour, rate_hz, k) = (0.01, 8.7, 0.5);
        let h = DetectorConfig::threshold_for(per_hour, rate_hz, k);
        let target = 32.0 * 3600.0 * rate_hz / per_hour;
        assert!((siegmund_arl0(h, k) / target - 1.0).abs() < 1e-9, "h {h}");
        // A rarer false alarm needs a higher threshold.
        assert!(DetectorConfig::threshold_for(0.001, rate_hz, k) > h);
        assert_eq!(DetectorConfig::default().cusum_threshold, h);
    }
}
