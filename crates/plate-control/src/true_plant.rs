//! A noise-free plant to close a controller around: a [`DiscretePlant`]
//! (a controller file's own model, or one designed from a scenario) run
//! forward from rest on patch powers, with every module's gain scaled to
//! play a plant that differs from the design. The controller tests and the
//! MPC benchmark use it as the "true" plate; it holds no estimator, noise
//! or limits (a caller adds its own disturbance or noise).

use crate::plant::DiscretePlant;
use plate_model::N_PATCHES;

/// The modal plant x' = A x + g B u, y = y_rest + C x, from rest (x = 0).
#[derive(Debug, Clone)]
pub struct TruePlant {
    /// A = diag(decay).
    decay: Vec<f64>,
    /// g B, per kept mode, per W of each patch.
    b: Vec<[f64; N_PATCHES]>,
    /// C, per point, per mode.
    c: Vec<Vec<f64>>,
    y_rest_c: [f64; N_PATCHES],
    x: Vec<f64>,
}

impl TruePlant {
    /// `plant` at rest, each module's power multiplied by `gain_scale`
    /// (1 for the design's own plant).
    pub fn new(plant: &DiscretePlant, gain_scale: f64) -> Self {
        let r = plant.n_states();
        Self {
            decay: plant.decay.clone(),
            b: (0..r).map(|i| std::array::from_fn(|k| plant.b_u[(i, k)] * gain_scale)).collect(),
            c: (0..N_PATCHES).map(|o| (0..r).map(|j| plant.c_points[(o, j)]).collect()).collect(),
            y_rest_c: plant.y_rest_c,
            x: vec![0.0; r],
        }
    }

    /// One sampling period with the patch powers `u_w` (W) held over it.
    pub fn step(&mut self, u_w: &[f64; N_PATCHES]) {
        for i in 0..self.x.len() {
            self.x[i] =
                self.decay[i] * self.x[i] + (0..N_PATCHES).map(|k| self.b[i][k] * u_w[k]).sum::<f64>();
        }
    }

    /// The modal state now (a cell's deviation from rest is its row of the
    /// plant's cell map times it).
    pub fn modes(&self) -> &[f64] {
        &self.x
    }

    /// The 16 measurement points now, deg C.
    pub fn points_c(&self) -> [f64; N_PATCHES] {
        std::array::from_fn(|o| {
            self.y_rest_c[o] + self.c[o].iter().zip(&self.x).map(|(c, x)| c * x).sum::<f64>()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;

    /// Two modes, each point seeing them with its own weights.
    fn plant() -> DiscretePlant {
        DiscretePlant {
            dt_s: 0.1,
            rates_per_s: vec![1.0, 5.0],
            decay: vec![(-0.1f64).exp(), (-0.5f64).exp()],
            b_u: Mat::from_fn(2, N_PATCHES, |i, k| 0.01 * (i + 1) as f64 + 0.001 * k as f64),
            c_points: Mat::from_fn(N_PATCHES, 2, |o, j| 1.0 + 0.1 * o as f64 - 0.3 * j as f64),
            y_rest_c: std::array::from_fn(|o| 25.0 + 0.01 * o as f64),
            q_uniformity: Mat::zeros(2, 2),
            gain_heat_w: [1.0; N_PATCHES],
            gain_cool_w: [1.0; N_PATCHES],
        }
    }

    #[test]
    fn at_rest_it_reads_the_rest_points_and_settles_at_the_dc_gain() {
        let p = plant();
        for scale in [1.0, 0.8] {
            let mut truth = TruePlant::new(&p, scale);
            assert_eq!(truth.points_c(), p.y_rest_c);
            let u: [f64; N_PATCHES] = std::array::from_fn(|k| if k % 3 == 0 { 0.5 } else { -0.2 });
            for _ in 0..2000 {
                truth.step(&u);
            }
            let g = p.dc_gain();
            let y = truth.points_c();
            for o in 0..N_PATCHES {
                let want = p.y_rest_c[o] + scale * (0..N_PATCHES).map(|k| g[(o, k)] * u[k]).sum::<f64>();
                assert!((y[o] - want).abs() < 1e-9, "point {o}, gain x{scale}: {} vs {want}", y[o]);
            }
        }
    }

    #[test]
    fn one_step_is_the_input_matrix_times_the_powers() {
        let p = plant();
        let mut truth = TruePlant::new(&p, 2.0);
        let mut u = [0.0; N_PATCHES];
        u[4] = 1.5;
        truth.step(&u);
        let y = truth.points_c();
        for o in 0..N_PATCHES {
            let want =
                p.y_rest_c[o] + (0..2).map(|j| p.c_points[(o, j)] * 2.0 * p.b_u[(j, 4)] * 1.5).sum::<f64>();
            assert!((y[o] - want).abs() < 1e-12, "point {o}: {} vs {want}", y[o]);
        }
    }
}
