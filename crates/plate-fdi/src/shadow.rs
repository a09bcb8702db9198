//! The twin as the detector runs it: a reduced modal model of the plate
//! whose 16 outputs are the camera's measurement pixels, driven by the
//! applied commands through the healthy (linear) actuator model.

use plate_model::{
    ActuatorModel, CameraMapping, Grid, INPUT_AMBIENT, N_INPUTS, N_PATCHES, PixelFootprints, RigParams,
    disturbance_footprint, disturbance_heat_w, module_heat,
};
use plate_solver::{Operator, ReducedModel, ReducedParams, ReducedState, SolverError};

/// Why a shadow model could not be built.
#[derive(Debug, thiserror::Error)]
pub enum ShadowError {
    /// The solver refused the parameters or the grid.
    #[error(transparent)]
    Solver(#[from] SolverError),
    /// The parameters are outside what the shadow model handles.
    #[error("{0}")]
    Unsupported(String),
}

/// The healthy twin of one rig, seen through one camera mapping.
#[derive(Debug, Clone)]
pub struct ShadowModel {
    rig: RigParams,
    model: ReducedModel,
    /// Per patch, the modal input of the disturbance footprint
    /// ([`disturbance_footprint`], as the simulator applies it), per W/(m^2 K) of extra loss and per K above ambient; negative
    /// (it removes heat).
    disturbance_modal: Vec<Vec<f64>>,
    /// Background fraction of each measurement pixel.
    background: [f64; N_PATCHES],
    /// Camera pixel (col, row) of each measurement point.
    point_pixels: [(usize, usize); N_PATCHES],
    /// The air the model assumes now, deg C: the parameters' ambient until
    /// a measured one is given ([`ShadowModel::set_air_c`]).
    air_c: f64,
}

impl ShadowModel {
    /// Builds the shadow of `rig` on an `nx` x `ny` grid, with outputs at
    /// the 16 measurement pixels of `mapping`.
    pub fn new(rig: &RigParams, mapping: &CameraMapping, nx: usize, ny: usize) -> Result<Self, ShadowError> {
        if matches!(rig.patches.actuator, ActuatorModel::Peltier(_)) {
            return Err(ShadowError::Unsupported(
                "the shadow model is linear: use the linear actuator model (the parameter file calibration writes)"
                    .into(),
            ));
        }
        if nx == 0 || ny == 0 {
            return Err(ShadowError::Unsupported(format!("grid {nx}x{ny}: both sizes must be at least 1")));
        }
        let grid = Grid::new(&rig.plate, nx, ny);
        let op = Operator::new(rig, &grid)?;
        let centres = rig.patches.centres(&rig.plate);
        let point_pixels = mapping.point_pixels(&rig.plate, &centres);
        let fp = PixelFootprints::new(mapping, &rig.plate, &grid);
        let mut background = [0.0; N_PATCHES];
        let mut outputs = Vec::with_capacity(N_PATCHES);
        for (p, &(c, r)) in point_pixels.iter().enumerate() {
            if c as u32 >= mapping.width || r as u32 >= mapping.height {
                return Err(ShadowError::Unsupported(format!(
                    "measurement point {p} at pixel ({c}, {r}) is outside the {}x{} image",
                    mapping.width, mapping.height
                )));
            }
            let (f, b) = fp.pixel_functional(&grid, c, r);
            outputs.push(f);
            background[p] = b;
        }
        let (model, _info) = ReducedModel::build(&op, &outputs, &ReducedParams::default())?;
        let mut disturbance_modal = Vec::with_capacity(N_PATCHES);
        let mut source = vec![0.0; op.n_states()];
        for p in 0..N_PATCHES as i32 {
            source.fill(0.0);
            for (i, area_m2) in grid.overlap_cells(&disturbance_footprint(rig, p)) {
                source[i] = disturbance_heat_w(1.0, area_m2, 1.0);
            }
            disturbance_modal.push(model.project_source(&source)?);
        }
        Ok(Self {
            rig: rig.clone(),
            model,
            disturbance_modal,
            background,
            point_pixels,
            air_c: rig.losses.ambient_c,
        })
    }

    /// The parameters it was built from.
    pub fn rig(&self) -> &RigParams {
        &self.rig
    }

    /// The reduced model (16 outputs, the measurement pixels without their
    /// background part).
    pub fn model(&self) -> &ReducedModel {
        &self.model
    }

    /// Camera pixel (col, row) of each measurement point.
    pub fn point_pixels(&self) -> [(usize, usize); N_PATCHES] {
        self.point_pixels
    }

    /// The air temperature the model assumes now, deg C: the parameters'
    /// ambient, or the last measured air given to [`ShadowModel::set_air_c`].
    pub fn ambient_c(&self) -> f64 {
        self.air_c
    }

    /// The air near the rig is now `air_c` (a measured one, e.g. a
    /// recording's `/ambient`): it drives the plate's losses and the
    /// background part of the measurement pixels from here on. Not finite:
    /// ignored (the last good value holds).
    pub fn set_air_c(&mut self, air_c: f64) {
        if air_c.is_finite() {
            self.air_c = air_c;
        }
    }

    /// Heat each healthy module puts into the plate under `counts`, W.
    pub fn powers_w(&self, counts: &[i16; N_PATCHES]) -> [f64; N_PATCHES] {
        std::array::from_fn(|p| self.rig.patches.linear_power_w(p, counts[p] as f64))
    }

    /// The solver's 18 inputs under `counts` for healthy modules.
    pub fn inputs(&self, counts: &[i16; N_PATCHES]) -> [f64; N_INPUTS] {
        let u = counts.map(|c| c as f64);
        let mut w = module_heat(&self.rig, &u, &[1.0; N_PATCHES], &[0.0; N_PATCHES], 0.0).inputs(&self.rig);
        w[INPUT_AMBIENT] = self.air_c;
        w
    }

    /// A state with every cell (and a lumped sink) at `temp_c`.
    pub fn uniform_state(&self, temp_c: f64) -> ReducedState {
        let n = self.model.n_states();
        // Cannot fail: the vector has the model's length.
        self.model.init(&vec![temp_c; n]).expect("state of the model's own length")
    }

    /// The steady state whose 16 point temperatures are `points_c`: the
    /// plate at rest under the constant module heats that produce them
    /// (ambient and sink as the parameters say). A better start than a
    /// uniform plate when the twin joins a rig that is already running; the
    /// heats are returned too, W. Falls back to a uniform plate at the
    /// points' mean if the 16 x 16 steady-gain matrix is singular.
    pub fn steady_state_for(&self, points_c: &[f64; N_PATCHES]) -> (ReducedState, [f64; N_PATCHES]) {
        // Long enough for every mode to settle (the slowest decays in minutes).
        const FOREVER_S: f64 = 1.0e6;
        let rest = self.inputs(&[0; N_PATCHES]);
        let at_rest = |w: &[f64; N_INPUTS]| {
            let mut z = self.uniform_state(self.air_c);
            self.step(&mut z, FOREVER_S, w);
            z
        };
        let y0 = self.outputs_c(&at_rest(&rest));
        // Column p: the points' steady rise per watt on module p.
        let mut g = [[0.0; N_PATCHES]; N_PATCHES];
        for p in 0..N_PATCHES {
            let mut w = rest;
            w[p] += 1.0;
            let y = self.outputs_c(&at_rest(&w));
            for i in 0..N_PATCHES {
                g[i][p] = y[i] - y0[i];
            }
        }
        let rhs: [f64; N_PATCHES] = std::array::from_fn(|i| points_c[i] - y0[i]);
        match solve16(g, rhs) {
            Some(heat) => {
                let mut w = rest;
                for p in 0..N_PATCHES {
                    w[p] += heat[p];
                }
                (at_rest(&w), heat)
            }
            None => {
                let mean = points_c.iter().sum::<f64>() / N_PATCHES as f64;
                (self.uniform_state(mean), [0.0; N_PATCHES])
            }
        }
    }

    /// Advances `z` by `dt_s` under inputs `w` (exact for constant `w`).
    pub fn step(&self, z: &mut ReducedState, dt_s: f64, w: &[f64; N_INPUTS]) {
        if dt_s > 0.0 {
            // Cannot fail: positive dt, a state of this model.
            let _ = self.model.step(z, dt_s, w);
        }
    }

    /// What the 16 measurement pixels read for state `z`, deg C (background
    /// parts at ambient).
    pub fn outputs_c(&self, z: &ReducedState) -> [f64; N_PATCHES] {
        let mut y = [0.0; N_PATCHES];
        self.model.outputs(z, &mut y);
        for p in 0..N_PATCHES {
            y[p] += self.background[p] * self.air_c;
        }
        y
    }

    /// Modal input of patch `p`'s module per watt.
    pub fn patch_modal(&self, p: usize) -> &[f64] {
        self.model.modal_input(p)
    }

    /// Modal input of a disturbance at patch `p` per W/(m^2 K) and per K
    /// of plate temperature above ambient.
    pub fn disturbance_modal(&self, p: usize) -> &[f64] {
        &self.disturbance_modal[p]
    }

    /// Number of modes.
    pub fn dim(&self) -> usize {
        self.model.dim()
    }
}

/// Solves the 16 x 16 system `a x = b` by Gaussian elimination with partial
/// pivoting; None if it is (numerically) singular.
fn solve16(mut a: [[f64; N_PATCHES]; N_PATCHES], mut b: [f64; N_PATCHES]) -> Option<[f64; N_PATCHES]> {
    let scale = a.iter().flatten().fold(0.0_f64, |m, v| m.max(v.abs()));
    if scale == 0.0 || !scale.is_finite() {
        return None;
    }
    for col in 0..N_PATCHES {
        let piv = (col..N_PATCHES).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[piv][col].abs() <= 1e-12 * scale {
            return None;
        }
        a.swap(col, piv);
        b.swap(col, piv);
        for row in col + 1..N_PATCHES {
            let f = a[row][col] / a[col][col];
            for k in col..N_PATCHES {
                a[row][k] -= f * a[col][k];
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; N_PATCHES];
    for row in (0..N_PATCHES).rev() {
        let s: f64 = (row + 1..N_PATCHES).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - s) / a[row][row];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The steady state fitted to 16 point temperatures reproduces them
    /// (to the solver's rounding), for a plate held well above ambient
    /// unevenly.
    #[test]
    fn steady_state_reproduces_the_points_it_was_fitted_to() {
        let rig = RigParams::default();
        let shadow = ShadowModel::new(&rig, &CameraMapping::default(), 16, 16).expect("shadow");
        let target: [f64; N_PATCHES] = std::array::from_fn(|i| 30.0 + 0.02 * i as f64);
        let (z, heat) = shadow.steady_state_for(&target);
        let y = shadow.outputs_c(&z);
        for i in 0..N_PATCHES {
            assert!((y[i] - target[i]).abs() < 1e-6, "point {i}: {} vs {}", y[i], target[i]);
        }
        assert!(heat.iter().all(|h| *h > 0.0), "heating everywhere: {heat:?}");
    }
}
