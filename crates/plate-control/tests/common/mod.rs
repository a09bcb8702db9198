//! What the controller tests share: a plate16-like rig, a step setpoint,
//! and the true plant the controllers are closed around.

#![allow(dead_code)] // each test file uses its own part

use plate_control::ControllerFile;
use plate_model::{N_PATCHES, PerPatch, Scenario, Setpoint};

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
pub struct Truth {
    decay: Vec<f64>,
    b: Vec<[f64; N_PATCHES]>,
    c: Vec<Vec<f64>>,
    y_rest: [f64; N_PATCHES],
    x: Vec<f64>,
}
impl Truth {
    pub fn new(file: &ControllerFile, gain_scale: f64) -> Self {
        let p = file.plant().expect("plant");
        let r = p.n_states();
        Self {
            decay: p.decay.clone(),
            b: (0..r).map(|i| std::array::from_fn(|k| p.b_u[(i, k)] * gain_scale)).collect(),
            c: (0..N_PATCHES).map(|o| (0..r).map(|j| p.c_points[(o, j)]).collect()).collect(),
            y_rest: p.y_rest_c,
            x: vec![0.0; r],
        }
    }
    pub fn step(&mut self, u_w: &[f64; N_PATCHES]) {
        for i in 0..self.x.len() {
            self.x[i] =
                self.decay[i] * self.x[i] + (0..N_PATCHES).map(|k| self.b[i][k] * u_w[k]).sum::<f64>();
        }
    }
    /// The modal state (the cells' deviations are rows times it).
    pub fn modes(&self) -> &[f64] {
        &self.x
    }
    pub fn points(&self) -> [f64; N_PATCHES] {
        std::array::from_fn(|o| {
            self.y_rest[o] + self.c[o].iter().zip(&self.x).map(|(c, x)| c * x).sum::<f64>()
        })
    }
}
