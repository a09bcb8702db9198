//! What the controller tests share: a plate16-like rig, a step setpoint,
//! and the true plant the controllers are closed around.

#![allow(dead_code)] // each test file uses its own part

pub mod qp;

use plate_control::{ControllerFile, TruePlant};
use plate_model::{PerPatch, Scenario, Setpoint};

/// A plate16-like rig (1 W modules, 200 W/(m^2 K) to a 25 deg C sink) on a
/// coarse grid, so that a design takes well under a second.
pub fn scenario() -> Scenario {
    let mut s = Scenario::default();
    s.grid.nx = 20;
    s.grid.ny = 20;
    s.patches.gain_w = PerPatch::All(1.0);
    s.patches.sink_conductance_w_per_m2_k = PerPatch::All(200.0);
    s.losses.loss_w_per_m2_k = 10.0;
    s
}

pub fn step_to(offset_k: f64) -> Vec<Setpoint> {
    vec![Setpoint { t_s: 0.0, value_c: None, offset_k: Some(offset_k), channels: None }]
}

/// The true plant: the file's own model (or one with scaled input gains)
/// driven by powers (a test adds its hidden input disturbance to them).
pub fn true_plant(file: &ControllerFile, gain_scale: f64) -> TruePlant {
    TruePlant::new(&file.plant().expect("plant"), gain_scale)
}

/// Deterministic standard-normal-ish noise (sum of 12 uniforms - 6).
pub struct Noise(pub u64);
impl Noise {
    pub fn next(&mut self) -> f64 {
        (0..12)
            .map(|_| {
                self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (self.0 >> 11) as f64 / (1u64 << 53) as f64
            })
            .sum::<f64>()
            - 6.0
    }
}
