//! LQI: LQR with integral action on the 16 point errors and a weight on
//! the plate's non-uniformity, on the Kalman filter's estimate.
//!
//! Design on s = [x~; i], x~ = dx - dx_ss the modes' distance from the
//! setpoint's steady state, i+ = i + dt (y - r):
//!   min sum x~' (q_p C'C + q_u Q_u) x~ + q_i |i|^2 + r_w |u~|^2,
//! Q_u the mean square of the field's deviation from its plate mean.
//! Law: u = u_ss - K_x x~ - K_i i, with u_ss, dx_ss the steady state that
//! puts the points on the setpoint under the estimated input disturbance.
//! Anti-windup: a channel's integrator holds while its command is at a
//! limit and its error pushes further into it (conditional integration,
//! as the PI does); the filter is fed the command actually applied.

use faer::Mat;
use faer::linalg::solvers::DenseSolveCore;
use plate_model::{Controller, N_PATCHES, Setpoint, setpoints_at};

use crate::ControlError;
use crate::dare::solve_dare;
use crate::kalman::Estimator;
use crate::plant::DiscretePlant;

/// The LQI's weights.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LqiWeights {
    /// On the squared point errors, per K^2.
    pub q_points_per_k2: f64,
    /// On the mean square non-uniformity of the field, per K^2.
    pub q_uniformity_per_k2: f64,
    /// On the squared integrated point errors, per (K s)^2.
    pub q_integral_per_k2_s2: f64,
    /// On the squared patch powers, per W^2.
    pub r_per_w2: f64,
}

/// The gains: K_x (16 x r) and K_i (16 x 16).
#[derive(Debug, Clone)]
pub struct LqiGains {
    /// On the modes.
    pub k_x: Mat<f64>,
    /// On the integrated errors.
    pub k_i: Mat<f64>,
}

/// Solves the LQI's Riccati equation.
pub fn design_lqi(plant: &DiscretePlant, w: &LqiWeights) -> Result<LqiGains, ControlError> {
    let r = plant.n_states();
    let n = r + N_PATCHES;
    let c = &plant.c_points;
    let ctc = c.transpose() * c;
    let a = Mat::from_fn(n, n, |i, j| match (i < r, j < r) {
        (true, true) if i == j => plant.decay[i],
        (false, true) => plant.dt_s * c[(i - r, j)],
        (false, false) if i == j => 1.0,
        _ => 0.0,
    });
    let b = Mat::from_fn(n, N_PATCHES, |i, p| if i < r { plant.b_u[(i, p)] } else { 0.0 });
    let q = Mat::from_fn(n, n, |i, j| match (i < r, j < r) {
        (true, true) => w.q_points_per_k2 * ctc[(i, j)] + w.q_uniformity_per_k2 * plant.q_uniformity[(i, j)],
        (false, false) if i == j => w.q_integral_per_k2_s2,
        _ => 0.0,
    });
    let rm = Mat::from_fn(N_PATCHES, N_PATCHES, |i, j| if i == j { w.r_per_w2 } else { 0.0 });
    let sol = solve_dare(&a, &b, &q, &rm)?;
    Ok(LqiGains {
        k_x: Mat::from_fn(N_PATCHES, r, |p, j| sol.k[(p, j)]),
        k_i: Mat::from_fn(N_PATCHES, N_PATCHES, |p, j| sol.k[(p, r + j)]),
    })
}

/// The running LQI controller.
#[derive(Debug, Clone)]
pub struct LqiController {
    est: Estimator,
    gains: LqiGains,
    /// (C (I - A)^-1 B)^-1: point offsets to steady patch powers.
    dc_inverse: Mat<f64>,
    /// (I - A)^-1 B (C (I - A)^-1 B)^-1: point offsets to steady modes.
    modes_per_offset: Mat<f64>,
    setpoints: Vec<Setpoint>,
    limit_fraction: f64,
    integral_k_s: [f64; N_PATCHES],
    applied_w: [f64; N_PATCHES],
    last_t_s: Option<f64>,
}

impl LqiController {
    /// A controller at rest; `limit_percent` of full duty bounds the commands.
    pub fn new(
        est: Estimator,
        gains: LqiGains,
        setpoints: Vec<Setpoint>,
        limit_percent: f64,
    ) -> Result<Self, ControlError> {
        let plant = est.plant();
        let g = plant.dc_gain();
        let dc_inverse = g.partial_piv_lu().inverse();
        if !dc_inverse.norm_max().is_finite() {
            return Err(ControlError::Design {
                key: "plant".into(),
                message: "the steady-state gain from the 16 patches to the 16 points is singular".into(),
            });
        }
        let r = plant.n_states();
        let inv_ia_b = Mat::from_fn(r, N_PATCHES, |j, p| plant.b_u[(j, p)] / (1.0 - plant.decay[j]));
        let modes_per_offset = &inv_ia_b * &dc_inverse;
        Ok(Self {
            est,
            gains,
            dc_inverse,
            modes_per_offset,
            setpoints,
            limit_fraction: limit_percent / 100.0,
            integral_k_s: [0.0; N_PATCHES],
            applied_w: [0.0; N_PATCHES],
            last_t_s: None,
        })
    }

    /// The estimator (for inspection and tests).
    pub fn estimator(&self) -> &Estimator {
        &self.est
    }

    /// The patch powers applied last, W.
    pub fn applied_w(&self) -> [f64; N_PATCHES] {
        self.applied_w
    }

    fn limits_w(&self, p: usize) -> (f64, f64) {
        let pl = self.est.plant();
        (-pl.gain_cool_w[p] * self.limit_fraction, pl.gain_heat_w[p] * self.limit_fraction)
    }
}

impl Controller for LqiController {
    fn reads_image(&self) -> bool {
        self.est.reads_image()
    }

    fn update_with_image(
        &mut self,
        t_s: f64,
        measured_c: &[Option<f64>; N_PATCHES],
        image: Option<&[u16]>,
        flags: u16,
        ambient_c: f64,
    ) -> [f64; N_PATCHES] {
        let dt = self.est.plant().dt_s;
        self.est.predict_since(self.last_t_s, t_s, &self.applied_w);
        self.last_t_s = Some(t_s);
        let used = self.est.correct_frame(measured_c, image, flags);
        let sp = setpoints_at(&self.setpoints, t_s, ambient_c);
        if sp.iter().all(Option::is_none) {
            self.applied_w = [0.0; N_PATCHES];
            return [0.0; N_PATCHES];
        }
        let plant = self.est.plant();
        // A channel without a setpoint yet is held at its rest value.
        let target: [f64; N_PATCHES] = std::array::from_fn(|p| sp[p].unwrap_or(plant.y_rest_c[p]));
        let offset: Vec<f64> = (0..N_PATCHES).map(|p| target[p] - plant.y_rest_c[p]).collect();
        let d = self.est.disturbance_w();
        let r = plant.n_states();
        let x = self.est.modes();
        let x_dev: Vec<f64> = (0..r)
            .map(|j| x[j] - (0..N_PATCHES).map(|o| self.modes_per_offset[(j, o)] * offset[o]).sum::<f64>())
            .collect();
        let mut u_unsat = [0.0; N_PATCHES];
        for p in 0..N_PATCHES {
            let u_ss = (0..N_PATCHES).map(|o| self.dc_inverse[(p, o)] * offset[o]).sum::<f64>() - d[p];
            let fb = (0..r).map(|j| self.gains.k_x[(p, j)] * x_dev[j]).sum::<f64>()
                + (0..N_PATCHES).map(|o| self.gains.k_i[(p, o)] * self.integral_k_s[o]).sum::<f64>();
            u_unsat[p] = u_ss - fb;
        }
        let mut u = [0.0; N_PATCHES];
        for p in 0..N_PATCHES {
            let (lo, hi) = self.limits_w(p);
            u[p] = u_unsat[p].clamp(lo, hi);
            if used && let Some(y) = measured_c[p] {
                let e = self.est.corrected(y) - target[p];
                let winding = (u_unsat[p] > hi && e < 0.0) || (u_unsat[p] < lo && e > 0.0);
                if !winding && sp[p].is_some() {
                    self.integral_k_s[p] += dt * e;
                }
            }
        }
        self.applied_w = u;
        self.est.plant().counts_for_w(&u)
    }

    fn setpoints_c(&self, t_s: f64, ambient_c: f64) -> [Option<f64>; N_PATCHES] {
        setpoints_at(&self.setpoints, t_s, ambient_c)
    }

    fn restart(&mut self) {
        self.est.reset();
        self.integral_k_s = [0.0; N_PATCHES];
        self.applied_w = [0.0; N_PATCHES];
        self.last_t_s = None;
    }
}
