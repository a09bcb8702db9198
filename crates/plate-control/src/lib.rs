//! Model-based control of the plate, designed from the twin: a
//! discrete-time model of the whole plate from the reduced model
//! ([`plant`]), a steady-state Kalman filter on the 16 points or on the
//! camera's plate pixels in blocks ([`blocks`]) that handles FFCs and
//! dropouts ([`kalman`]), LQI with a weight on the plate's
//! non-uniformity and anti-windup ([`lqi`]), the Riccati solver they
//! share ([`dare`]), and the controller file of `twin control design`
//! ([`file`], [`design`]), and the constrained MPC ([`mpc`], its QP
//! [`mpc_qp`], solver [`mpc_solve`] on the ADMM of [`mpc_admm`], band cells [`mpc_cells`], a band scaled to the plant [`mpc_band`] and file section
//! [`mpc_file`]), and a noise-free plant to close them around in tests and
//! benchmarks ([`true_plant`]). [`build_controller`] turns a scenario's
//! `[controller]` into the [`plate_model::Controller`] the simulator, the
//! emulator and the live runner run.
//!
//! No I/O: the controller file's text comes in the scenario (plate-io reads it).

pub mod blocks;
pub mod dare;
pub mod design;
pub mod file;
pub mod kalman;
pub mod lqi;
pub mod metrics;
pub mod mpc;
pub mod mpc_admm;
pub mod mpc_band;
pub mod mpc_cells;
pub mod mpc_dense_ipm;
pub mod mpc_file;
pub mod mpc_ipm;
pub mod mpc_qp;
pub mod mpc_solve;
pub mod plant;
pub mod true_plant;

pub use design::{DesignOptions, design};
pub use file::ControllerFile;
pub use kalman::{Estimator, KalmanNoise};
pub use lqi::{LqiController, LqiGains, LqiWeights};
pub use mpc::{BandCellSet, MpcController, MpcOptions, MpcStats};
pub use mpc_file::{design_mpc, mpc_from_file, scaled_band};
pub use mpc_solve::MpcError;
pub use plant::{DiscretePlant, PlantOptions};
pub use true_plant::TruePlant;

use plate_model::{Controller, ControllerKind, N_PATCHES, PiController, Scenario};

/// Why a controller could not be designed or built.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// A design option is out of range.
    #[error("controller design: `{key}` = {message}")]
    Design {
        /// The option.
        key: String,
        /// What was found and what is allowed.
        message: String,
    },
    /// The controller file does not fit (the scenario, or its own schema).
    #[error("controller file: `{key}`: found {found}; allowed: {allowed}")]
    File {
        /// The key.
        key: String,
        /// What was found.
        found: String,
        /// What is allowed.
        allowed: String,
    },
    /// The controller file is not valid TOML for the schema.
    #[error("controller file: {0}")]
    Parse(String),
    /// The Riccati equation has no stabilizing solution (or did not converge).
    #[error("Riccati equation: {0}")]
    Riccati(String),
    /// A model-based design needs the linear actuator model.
    #[error(
        "a model-based controller needs patches.actuator = linear (the thermoelectric model is nonlinear)"
    )]
    NotLinear,
    /// This kind is not built (yet).
    #[error("controller kind `{0}` is not available: use kind = \"pi\", \"lqi\" or \"mpc\"")]
    Unsupported(ControllerKind),
    /// The solver failed building the reduced model.
    #[error(transparent)]
    Solver(#[from] plate_solver::SolverError),
}

/// The controller of `scenario`'s `[controller]` section (None without one).
pub fn build_controller(scenario: &Scenario) -> Result<Option<Box<dyn Controller>>, ControlError> {
    let Some(spec) = &scenario.controller else {
        return Ok(None);
    };
    match spec.kind {
        ControllerKind::Pi => Ok(Some(Box::new(PiController::new(spec.clone())))),
        ControllerKind::Lqi | ControllerKind::Mpc => {
            let text = spec.file_text.as_deref().ok_or_else(|| ControlError::File {
                key: "controller.file".into(),
                found: "no file text".into(),
                allowed: "a controller file, read by the scenario loader".into(),
            })?;
            let file = ControllerFile::parse(text)?;
            if file.kind != spec.kind {
                return Err(ControlError::File {
                    key: "kind".into(),
                    found: format!("\"{}\"", file.kind),
                    allowed: format!("\"{}\", the scenario's controller.kind", spec.kind),
                });
            }
            file.check_against(scenario, spec.allow_other_params)?;
            if spec.kind == ControllerKind::Mpc {
                return Ok(Some(Box::new(mpc_from_file(&file, spec.setpoints.clone(), spec.limit_percent)?)));
            }
            Ok(Some(Box::new(lqi_from_file(&file, spec.setpoints.clone(), spec.limit_percent)?)))
        }
    }
}

/// The LQI controller a file holds, on a setpoint schedule.
pub fn lqi_from_file(
    file: &ControllerFile,
    setpoints: Vec<plate_model::Setpoint>,
    limit_percent: f64,
) -> Result<LqiController, ControlError> {
    let est = file.estimator("kalman.gain", &file.kalman.gain)?;
    let r = est.plant().n_states();
    let gains = LqiGains {
        k_x: file::matrix("lqi.k_x", &file.lqi.k_x, N_PATCHES, r)?,
        k_i: file::matrix("lqi.k_i", &file.lqi.k_i, N_PATCHES, N_PATCHES)?,
    };
    LqiController::new(est, gains, setpoints, limit_percent)
}
