//! The air temperature of one run: `losses.ambient_c` plus the scenario's
//! [`AmbientDrift`], its random wander drawn once from the run's seed.

use plate_model::AmbientDrift;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// ChaCha stream of the wander (streams 0-3 are the camera's), so a
/// scenario without drift draws exactly what it drew before.
const WANDER_STREAM: u64 = 7;

/// The air temperature over a run, deg C.
#[derive(Debug, Clone)]
pub struct AmbientPath {
    base_c: f64,
    drift: AmbientDrift,
    /// The wander sampled every `wander_dt_s` from t = 0, K.
    wander_k: Vec<f64>,
    wander_dt_s: f64,
}

impl AmbientPath {
    /// Draws the wander for `duration_s` (a stationary Ornstein-Uhlenbeck
    /// process, exact on its sample grid, linear in between).
    pub fn new(base_c: f64, drift: &AmbientDrift, duration_s: f64, seed: u64) -> Self {
        // Fine enough that the linear interpolation is smooth on the
        // process's own time scale, coarse enough to stay small for long runs.
        let wander_dt_s = (drift.wander_time_s / 20.0).clamp(0.1, 10.0);
        let mut wander_k = Vec::new();
        if drift.wander_k > 0.0 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(WANDER_STREAM);
            let a = (-wander_dt_s / drift.wander_time_s).exp();
            let kick = drift.wander_k * (1.0 - a * a).sqrt();
            let n = (duration_s.max(0.0) / wander_dt_s).ceil() as usize + 2;
            let mut draw = || -> f64 { StandardNormal.sample(&mut rng) };
            let mut x = drift.wander_k * draw();
            wander_k.reserve(n);
            for _ in 0..n {
                wander_k.push(x);
                x = a * x + kick * draw();
            }
        }
        Self { base_c, drift: *drift, wander_k, wander_dt_s }
    }

    /// True when the air never moves from `losses.ambient_c`.
    pub fn is_constant(&self) -> bool {
        self.drift.is_constant()
    }

    /// The air temperature at `t_s`, deg C (past the drawn span the wander
    /// holds its last value).
    pub fn temperature_c(&self, t_s: f64) -> f64 {
        self.base_c + self.drift.deterministic_offset_k(t_s) + self.wander_at(t_s)
    }

    fn wander_at(&self, t_s: f64) -> f64 {
        let Some(&last) = self.wander_k.last() else { return 0.0 };
        let x = t_s.max(0.0) / self.wander_dt_s;
        let i = x.floor() as usize;
        match (self.wander_k.get(i), self.wander_k.get(i + 1)) {
            (Some(&a), Some(&b)) => a + (b - a) * (x - i as f64),
            _ => last,
        }
    }

    /// Interval of the `/ambient` samples, s (`None`: none are recorded).
    pub fn record_interval_s(&self) -> Option<f64> {
        (!self.is_constant() && self.drift.record_interval_s > 0.0).then_some(self.drift.record_interval_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_drift_is_the_base() {
        let p = AmbientPath::new(22.0, &AmbientDrift::default(), 3600.0, 5);
        assert!(p.is_constant());
        assert_eq!(p.temperature_c(0.0), 22.0);
        assert_eq!(p.temperature_c(1e6), 22.0);
        assert_eq!(p.record_interval_s(), None);
    }

    /// The wander has the standard deviation and correlation asked for:
    /// over 200 correlation times the sample variance is within 25 % of
    /// sigma^2 and the lag-tau autocorrelation near exp(-1).
    #[test]
    fn wander_has_its_statistics() {
        let drift = AmbientDrift { wander_k: 0.5, wander_time_s: 100.0, ..Default::default() };
        let p = AmbientPath::new(0.0, &drift, 20_000.0, 11);
        let xs: Vec<f64> = (0..20_000).map(|k| p.temperature_c(k as f64)).collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
        assert!((var / 0.25 - 1.0).abs() < 0.25, "variance {var}");
        let lag = 100;
        let cov = (0..xs.len() - lag).map(|k| (xs[k] - mean) * (xs[k + lag] - mean)).sum::<f64>()
            / (xs.len() - lag) as f64;
        let rho = cov / var;
        assert!((rho - (-1.0f64).exp()).abs() < 0.12, "lag-tau autocorrelation {rho}");
    }

    #[test]
    fn same_seed_same_path_other_seed_other_path() {
        let drift = AmbientDrift { wander_k: 0.3, ..Default::default() };
        let a = AmbientPath::new(25.0, &drift, 600.0, 1);
        let b = AmbientPath::new(25.0, &drift, 600.0, 1);
        let c = AmbientPath::new(25.0, &drift, 600.0, 2);
        assert_eq!(a.temperature_c(123.4), b.temperature_c(123.4));
        assert_ne!(a.temperature_c(123.4), c.temperature_c(123.4));
        assert_eq!(a.record_interval_s(), Some(10.0));
    }
}
