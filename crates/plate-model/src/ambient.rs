//! `[ambient]`: how the air around the rig drifts during a run.
//!
//! A lab's air is not constant: the HVAC cycles it by some tenths of a
//! kelvin over tens of minutes, the day warms it by a kelvin or two, and
//! doors and people add a slow random wander. The air temperature is
//! `losses.ambient_c` plus the sum of three terms, each off by default:
//! a linear ramp, a sine, and an Ornstein-Uhlenbeck wander (stationary,
//! with the given standard deviation and correlation time) drawn from the
//! run's seed. It drives the plate's loss to ambient, a lumped sink's
//! conductance to ambient, the camera's off-plate background and a
//! disturbance's extra loss; setpoints stay relative to `losses.ambient_c`
//! (a rig's setpoints are fixed temperatures, not ones that follow the air).

use serde::{Deserialize, Serialize};

/// `[ambient]`: the drift of the air temperature over a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AmbientDrift {
    /// Linear trend, K per hour.
    pub ramp_k_per_h: f64,
    /// Amplitude of the sine (HVAC cycling), K.
    pub sine_amplitude_k: f64,
    /// Period of the sine, s.
    pub sine_period_s: f64,
    /// Phase of the sine at t = 0, rad.
    pub sine_phase_rad: f64,
    /// Standard deviation of the random wander, K (0: none).
    pub wander_k: f64,
    /// Correlation time of the random wander, s.
    pub wander_time_s: f64,
    /// Interval of the `/ambient` samples a recording gets, s (0: none).
    pub record_interval_s: f64,
}

impl Default for AmbientDrift {
    fn default() -> Self {
        Self {
            ramp_k_per_h: 0.0,
            sine_amplitude_k: 0.0,
            sine_period_s: 1800.0,
            sine_phase_rad: 0.0,
            wander_k: 0.0,
            wander_time_s: 600.0,
            record_interval_s: 10.0,
        }
    }
}

/// Largest drift term the scenario accepts, K (or K per hour for the ramp):
/// beyond it the linear loss model, not the drift, is what is wrong.
pub const MAX_DRIFT_K: f64 = 20.0;

impl AmbientDrift {
    /// True when the air stays at `losses.ambient_c` (no term is on).
    pub fn is_constant(&self) -> bool {
        self.ramp_k_per_h == 0.0 && self.sine_amplitude_k == 0.0 && self.wander_k == 0.0
    }

    /// The deterministic part (ramp and sine) of the offset from
    /// `losses.ambient_c` at `t_s`, K; the wander is drawn by the simulator.
    pub fn deterministic_offset_k(&self, t_s: f64) -> f64 {
        let mut dk = self.ramp_k_per_h * t_s / 3600.0;
        if self.sine_amplitude_k != 0.0 {
            dk += self.sine_amplitude_k
                * (std::f64::consts::TAU * t_s / self.sine_period_s + self.sine_phase_rad).sin();
        }
        dk
    }

    /// Each value outside what is allowed: (key below `ambient.`, found, allowed).
    pub fn problems(&self) -> Vec<(&'static str, f64, &'static str)> {
        let mut out = Vec::new();
        let mut check = |key, v: f64, ok: bool, allowed| {
            if !(v.is_finite() && ok) {
                out.push((key, v, allowed));
            }
        };
        check(
            "ramp_k_per_h",
            self.ramp_k_per_h,
            self.ramp_k_per_h.abs() <= MAX_DRIFT_K,
            "-20..20 K per hour",
        );
        check(
            "sine_amplitude_k",
            self.sine_amplitude_k,
            (0.0..=MAX_DRIFT_K).contains(&self.sine_amplitude_k),
            "0..20 K",
        );
        check("sine_period_s", self.sine_period_s, self.sine_period_s > 0.0, "a period > 0 s");
        check("sine_phase_rad", self.sine_phase_rad, true, "a finite phase, rad");
        check("wander_k", self.wander_k, (0.0..=MAX_DRIFT_K).contains(&self.wander_k), "0..20 K");
        check("wander_time_s", self.wander_time_s, self.wander_time_s > 0.0, "a correlation time > 0 s");
        check(
            "record_interval_s",
            self.record_interval_s,
            self.record_interval_s >= 0.0,
            "an interval >= 0 s (0: none)",
        );
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_constant_and_valid() {
        let d = AmbientDrift::default();
        assert!(d.is_constant());
        assert!(d.problems().is_empty());
        assert_eq!(d.deterministic_offset_k(1234.0), 0.0);
    }

    #[test]
    fn ramp_and_sine_add() {
        let d = AmbientDrift {
            ramp_k_per_h: 1.0,
            sine_amplitude_k: 0.5,
            sine_period_s: 1200.0,
            ..Default::default()
        };
        assert!(!d.is_constant());
        // A quarter period: the sine at its crest; 300 s of a 1 K/h ramp.
        assert!((d.deterministic_offset_k(300.0) - (0.5 + 300.0 / 3600.0)).abs() < 1e-12);
        assert!((d.deterministic_offset_k(1200.0) - 1200.0 / 3600.0).abs() < 1e-12);
    }

    #[test]
    fn bad_values_are_named() {
        let d =
            AmbientDrift { sine_period_s: 0.0, wander_k: -1.0, ramp_k_per_h: f64::NAN, ..Default::default() };
        let keys: Vec<_> = d.problems().iter().map(|p| p.0).collect();
        assert_eq!(keys, ["ramp_k_per_h", "sine_period_s", "wander_k"]);
    }
}
