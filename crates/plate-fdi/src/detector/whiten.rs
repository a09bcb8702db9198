//! The whitener: the residual's predicted standard deviation from the
//! camera noise (estimated online from frame-to-frame differences) and the
//! static and dynamic model-error allowances, and the filtered residuals
//! the FFC tracker and the status read.

use plate_model::N_PATCHES;

use super::config::DetectorConfig;

/// Online noise and model-error allowance per point.
#[derive(Debug, Clone)]
pub(crate) struct Whitener {
    /// Camera noise variance estimate per point, K^2.
    noise_var: [f64; N_PATCHES],
    /// The previous usable frame's residual (None after an FFC: the
    /// difference across it is the FFC's step, not noise).
    prev_resid: Option<[f64; N_PATCHES]>,
    /// Running mean of the prediction the dynamic allowance is measured
    /// from, deg C.
    slow_prediction_c: Option<[f64; N_PATCHES]>,
    /// Fast-filtered residual, K.
    pub(crate) fast_resid: [f64; N_PATCHES],
    /// Running mean of the whitened residual.
    pub(crate) running_mean: [f64; N_PATCHES],
}

impl Whitener {
    /// Starts from the configured initial noise.
    pub(crate) fn new(cfg: &DetectorConfig) -> Self {
        let var0 = cfg.initial_noise_k.powi(2);
        Self {
            noise_var: [var0; N_PATCHES],
            prev_resid: None,
            slow_prediction_c: None,
            fast_resid: [0.0; N_PATCHES],
            running_mean: [0.0; N_PATCHES],
        }
    }

    /// The next frame difference is not noise (an FFC came between).
    pub(crate) fn break_differences(&mut self) {
        self.prev_resid = None;
    }

    /// Takes one usable frame's residual `resid` (K) with the prediction
    /// `yhat_c`, `dt_s` after the previous frame, and returns each point's
    /// predicted standard deviation, K.
    pub(crate) fn update(
        &mut self,
        cfg: &DetectorConfig,
        resid: &[f64; N_PATCHES],
        yhat_c: &[f64; N_PATCHES],
        dt_s: f64,
    ) -> [f64; N_PATCHES] {
        // White noise: var(diff) = 2 sigma^2.
        if let Some(prev) = self.prev_resid {
            let a = 1.0 - (-dt_s / cfg.noise_time_constant_s).exp();
            for i in 0..N_PATCHES {
                let d = resid[i] - prev[i];
                self.noise_var[i] += a * (0.5 * d * d - self.noise_var[i]);
            }
        }
        self.prev_resid = Some(*resid);
        let a_fast = 1.0 - (-dt_s / cfg.fast_residual_time_constant_s).exp();
        let a_mean = 1.0 - (-dt_s / cfg.running_mean_time_constant_s).exp();
        let a_slow = 1.0 - (-dt_s / cfg.dynamic_error_window_s).exp();
        let slow = self.slow_prediction_c.get_or_insert(*yhat_c);
        for i in 0..N_PATCHES {
            slow[i] += a_slow * (yhat_c[i] - slow[i]);
        }
        let slow = *slow;
        let sd: [f64; N_PATCHES] = std::array::from_fn(|i| {
            let noise = self.noise_var[i].sqrt().max(cfg.min_noise_k);
            let dynamic = cfg.dynamic_error_fraction * (yhat_c[i] - slow[i]);
            (noise * noise + cfg.model_error_k * cfg.model_error_k + dynamic * dynamic).sqrt()
        });
        for i in 0..N_PATCHES {
            self.fast_resid[i] += a_fast * (resid[i] - self.fast_resid[i]);
            self.running_mean[i] += a_mean * (resid[i] / sd[i] - self.running_mean[i]);
        }
        sd
    }

    /// Camera noise variance estimate per point, K^2.
    pub(crate) fn noise_var(&self) -> &[f64; N_PATCHES] {
        &self.noise_var
    }

    /// Whether the camera is noisy enough for exact repeats to prove a
    /// frozen frame.
    pub(crate) fn noisy(&self, cfg: &DetectorConfig) -> bool {
        self.noise_var.iter().sum::<f64>() / 16.0 > cfg.frozen_min_noise_k * cfg.frozen_min_noise_k
    }

    /// Mean camera noise estimate over the points, K.
    pub(crate) fn mean_noise_k(&self) -> f64 {
        self.noise_var.iter().map(|v| v.sqrt()).sum::<f64>() / N_PATCHES as f64
    }

    /// Largest whitened |running mean residual|.
    pub(crate) fn max_abs_running_mean(&self) -> f64 {
        self.running_mean.iter().fold(0.0_f64, |m, v| m.max(v.abs()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detector::cusum::tests::Normal;

    /// Whitening known white noise with no model-error allowance gives
    /// unit variance once the noise estimate has converged.
    #[test]
    fn white_noise_is_whitened_to_unit_variance() {
        let cfg = DetectorConfig { model_error_k: 0.0, dynamic_error_fraction: 0.0, ..Default::default() };
        let sigma_k = 0.08;
        let mut w = Whitener::new(&cfg);
        let mut rng = Normal::new(11);
        let dt = 1.0 / 8.7;
        let yhat = [30.0; N_PATCHES];
        let (mut n, mut sum2) = (0usize, 0.0);
        for frame in 0..20_000 {
            let r: [f64; N_PATCHES] = std::array::from_fn(|_| sigma_k * rng.sample());
            let sd = w.update(&cfg, &r, &yhat, dt);
            // After 5 noise time constants the initial 0.05 K is forgotten.
            if frame as f64 * dt > 5.0 * cfg.noise_time_constant_s {
                for i in 0..N_PATCHES {
                    sum2 += (r[i] / sd[i]).powi(2);
                    n += 1;
                }
            }
        }
        let var = sum2 / n as f64;
        assert!((var - 1.0).abs() < 0.03, "whitened variance {var}");
        assert!((w.mean_noise_k() / sigma_k - 1.0).abs() < 0.05, "noise {}", w.mean_noise_k());
        assert!(w.noisy(&cfg));
    }

    /// The allowances add in quadrature: a static one, and a dynamic one
    /// that grows while the prediction moves away from its running mean.
    #[test]
    fn allowances_add_in_quadrature() {
        let cfg = DetectorConfig { min_noise_k: 0.01, initial_noise_k: 0.0, ..Default::default() };
        let mut w = Whitener::new(&cfg);
        let r = [0.0; N_PATCHES];
        let sd0 = w.update(&cfg, &r, &[25.0; N_PATCHES], 0.1);
        let expected = (0.01_f64.powi(2) + cfg.model_error_k.powi(2)).sqrt();
        assert!((sd0[0] - expected).abs() < 1e-12, "{} vs {expected}", sd0[0]);
        // The prediction steps by 2 K: the running mean lags, the allowance
        // is about 0.1 x 2 K on top.
        let sd1 = w.update(&cfg, &r, &[27.0; N_PATCHES], 0.1);
        let lag = 2.0 * (-0.1 / cfg.dynamic_error_window_s).exp();
        let expected = (expected.powi(2) + (cfg.dynamic_error_fraction * lag).powi(2)).sqrt();
        assert!((sd1[5] - expected).abs() < 1e-12, "{} vs {expected}", sd1[5]);
    }
}
