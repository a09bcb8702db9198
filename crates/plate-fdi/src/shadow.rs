//! The twin as the detector runs it: a reduced modal model of the plate
//! whose 16 outputs are the camera's measurement pixels, driven by the
//! applied commands through the healthy (linear) actuator model.

use plate_model::{ActuatorModel, CameraMapping, Grid, N_PATCHES, PixelFootprints, Rect, RigParams, Sink};
use plate_sim::actuators::module_heat;
use plate_solver::{N_INPUTS, Operator, ReducedModel, ReducedParams, ReducedState, SolverError};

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
    /// Per patch, the modal input of the disturbance footprint (a square
    /// twice the patch size around its centre, as the simulator applies
    /// it), per W/(m^2 K) of extra loss and per K above ambient; negative
    /// (it removes heat).
    disturbance_modal: Vec<Vec<f64>>,
    /// Background fraction of each measurement pixel.
    background: [f64; N_PATCHES],
    /// Camera pixel (col, row) of each measurement point.
    point_pixels: [(usize, usize); N_PATCHES],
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
        for c in &centres {
            source.fill(0.0);
            let sq = Rect::centred(*c, [2.0 * rig.patches.size_m[0], 2.0 * rig.patches.size_m[1]]);
            for (i, area_m2) in grid.overlap_cells(&sq) {
                source[i] = -area_m2;
            }
            disturbance_modal.push(model.project_source(&source)?);
        }
        Ok(Self { rig: rig.clone(), model, disturbance_modal, background, point_pixels })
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

    /// Ambient temperature of the parameters, deg C.
    pub fn ambient_c(&self) -> f64 {
        self.rig.losses.ambient_c
    }

    /// Heat each healthy module puts into the plate under `counts`, W.
    pub fn powers_w(&self, counts: &[i16; N_PATCHES]) -> [f64; N_PATCHES] {
        std::array::from_fn(|p| self.rig.patches.linear_power_w(p, counts[p] as f64))
    }

    /// The solver's 18 inputs under `counts` for healthy modules.
    pub fn inputs(&self, counts: &[i16; N_PATCHES]) -> [f64; N_INPUTS] {
        let u = counts.map(|c| c as f64);
        let heat = module_heat(&self.rig, &u, &[1.0; N_PATCHES], &[0.0; N_PATCHES], 0.0);
        let mut w = [0.0; N_INPUTS];
        w[..N_PATCHES].copy_from_slice(&heat.plate_w);
        w[N_PATCHES] = self.rig.losses.ambient_c;
        w[N_PATCHES + 1] = match self.rig.sink {
            Sink::Constant { temperature_c } => temperature_c,
            Sink::Lumped { .. } => heat.sink_w.iter().sum(),
        };
        w
    }

    /// A state with every cell (and a lumped sink) at `temp_c`.
    pub fn uniform_state(&self, temp_c: f64) -> ReducedState {
        let n = self.model.n_states();
        // Cannot fail: the vector has the model's length.
        self.model.init(&vec![temp_c; n]).expect("state of the model's own length")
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
            y[p] += self.background[p] * self.rig.losses.ambient_c;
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
