//! A band on max - min that scales with the plant (`mpc.options.band_fraction`).
//!
//! Why: the paper's PI holds every module at full power through most of
//! the rise, so its spread is the plant's own: the strong modules' areas
//! run ahead of the weak ones'. On plates whose module gains and sink
//! conductances differ by +-20 % that spread runs from 0.35 to 1.16 K
//! (validation/control/robust/), and a fixed band either holds back the
//! plates where it is large (their ITAE) or leaves those where it is small
//! above half. So the band is a fraction of the spread the filter's model
//! predicts for that full-power rise, on the plant as the filter now knows
//! it (its per-patch input disturbance added to every module's full
//! power), recomputed every frame.

use faer::Mat;
use plate_model::N_PATCHES;

use crate::plant::DiscretePlant;

/// The full-power rise's spread of the filter's model, and the band from it.
#[derive(Debug, Clone)]
pub struct PlantScaledBand {
    /// The band as this fraction of the predicted spread.
    pub fraction: f64,
    /// The least band, K.
    pub floor_k: f64,
    rates_per_s: Vec<f64>,
    /// Steady mode amplitude per W of each patch's power: B / (1 - decay), r x 16.
    steady_per_w: Mat<f64>,
    /// The mean of the 16 points per unit of each mode.
    point_mean: Vec<f64>,
    rows: Mat<f64>,
    rest_c: Vec<f64>,
    limits_w: [(f64, f64); N_PATCHES],
}

impl PlantScaledBand {
    /// `rows`, `rest_c`: the band cells (cells x modes, deg C at rest).
    pub fn new(
        plant: &DiscretePlant,
        fraction: f64,
        floor_k: f64,
        rows: Mat<f64>,
        rest_c: Vec<f64>,
        limits_w: [(f64, f64); N_PATCHES],
    ) -> Self {
        let r = plant.n_states();
        let steady_per_w = Mat::from_fn(r, N_PATCHES, |j, p| plant.b_u[(j, p)] / (1.0 - plant.decay[j]));
        let point_mean = (0..r)
            .map(|j| (0..N_PATCHES).map(|p| plant.c_points[(p, j)]).sum::<f64>() / N_PATCHES as f64)
            .collect();
        Self {
            fraction,
            floor_k,
            rates_per_s: plant.rates_per_s.clone(),
            steady_per_w,
            point_mean,
            rows,
            rest_c,
            limits_w,
        }
    }

    /// The band, K: `fraction` of [`Self::full_power_spread_k`], at least `floor_k`.
    pub fn band_k(&self, disturbance_w: &[f64; N_PATCHES], mean_offset_k: f64) -> f64 {
        let s = self.full_power_spread_k(disturbance_w, mean_offset_k);
        (self.fraction * s).max(self.floor_k)
    }

    /// The band cells' max - min, K, when the points' mean has risen (or
    /// fallen) by `mean_offset_k` from rest with every module at full heat
    /// (full cooling for a negative offset) plus `disturbance_w`; at the
    /// steady state if full power never gets there. 0 for no offset.
    pub fn full_power_spread_k(&self, disturbance_w: &[f64; N_PATCHES], mean_offset_k: f64) -> f64 {
        if !mean_offset_k.is_finite() || mean_offset_k == 0.0 {
            return 0.0;
        }
        let heat = mean_offset_k > 0.0;
        let w: [f64; N_PATCHES] = std::array::from_fn(|p| {
            let (lo, hi) = self.limits_w[p];
            (if heat { hi } else { lo }) + disturbance_w[p]
        });
        let r = self.rates_per_s.len();
        let steady: Vec<f64> =
            (0..r).map(|j| (0..N_PATCHES).map(|p| self.steady_per_w[(j, p)] * w[p]).sum()).collect();
        let modes_at = |t_s: f64| -> Vec<f64> {
            (0..r).map(|j| steady[j] * -(-self.rates_per_s[j] * t_s).exp_m1()).collect()
        };
        let mean_at = |x: &[f64]| x.iter().zip(&self.point_mean).map(|(a, b)| a * b).sum::<f64>();
        // The rise is monotone from rest for a constant drive of one sign
        // (the plate is a cooperative system): bisect for the time the mean
        // reaches the offset, within ten of the slowest mode's time constants.
        let slowest = self.rates_per_s.iter().copied().filter(|v| *v > 0.0).fold(f64::INFINITY, f64::min);
        let t_max = if slowest.is_finite() { 10.0 / slowest } else { 1e6 };
        let reached = |t: f64| (mean_at(&modes_at(t)) - mean_offset_k) * mean_offset_k.signum() >= 0.0;
        let t = if !reached(t_max) {
            t_max
        } else {
            let (mut lo, mut hi) = (0.0, t_max);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if reached(mid) { hi = mid } else { lo = mid }
            }
            hi
        };
        let x = modes_at(t);
        let (mut min, mut max) = (f64::INFINITY, f64::NEG_INFINITY);
        for c in 0..self.rows.nrows() {
            let v = self.rest_c[c] + (0..r).map(|j| self.rows[(c, j)] * x[j]).sum::<f64>();
            min = min.min(v);
            max = max.max(v);
        }
        if max >= min { max - min } else { 0.0 }
    }
}

/// The setpoints' mean offset from the points at rest, K, over the points
/// that have one (None before any): the rise the band is scaled for.
pub fn mean_offset_k(setpoints_c: &[Option<f64>; N_PATCHES], rest_c: &[f64; N_PATCHES]) -> Option<f64> {
    let offsets: Vec<f64> = setpoints_c.iter().zip(rest_c).filter_map(|(s, r)| s.map(|v| v - r)).collect();
    (!offsets.is_empty()).then(|| offsets.iter().sum::<f64>() / offsets.len() as f64)
}
