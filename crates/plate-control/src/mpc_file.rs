//! The MPC's part of the controller file (`[mpc]`): its options and the
//! band cells as the kept modes see them (they need the full reduced
//! model, so the design stores them), and the controller a file holds.

use plate_model::{ControllerKind, N_PATCHES, Scenario, Setpoint};
use serde::{Deserialize, Serialize};

use crate::ControlError;
use crate::design::{DEFAULT_POINT_BIAS_TIME_S, DesignOptions, design};
use crate::file::{ControllerFile, matrix, rows};
use crate::kalman::KalmanNoise;
use crate::mpc::{BandCellSet, MpcController, MpcOptions, MpcWeights};
use crate::mpc_band::PlantScaledBand;
use crate::mpc_cells::extreme_cells;
use crate::mpc_qp::{band_steps, step_end_frame};
use crate::plant::{CellRows, DiscretePlant, PlantOptions};
use faer::Mat;

/// `[mpc]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MpcSection {
    /// Grid indices (j nx + i) of the band cells.
    pub cells: Vec<usize>,
    /// Each band cell's temperature per unit of each kept mode.
    pub cell_rows: Vec<Vec<f64>>,
    /// The band cells at rest, deg C.
    pub cell_rest_c: Vec<f64>,
    /// The options.
    pub options: MpcOptions,
    /// The band's own Kalman gain, (r + 16) x 16, when
    /// `options.band_disturbance_w_per_sqrt_s` is set (else empty).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub band_filter_gain: Vec<Vec<f64>>,
}

/// Designs an MPC: the LQI's design (filter, and the fallback gain) plus `[mpc]`.
pub fn design_mpc(
    scenario: &Scenario,
    opts: &DesignOptions,
    mpc: &MpcOptions,
) -> Result<ControllerFile, ControlError> {
    mpc.validate(opts.horizon)?;
    let mut file = design(scenario, ControllerKind::Lqi, opts)?;
    let (nx, ny) = (scenario.grid.nx, scenario.grid.ny);
    let plant_opts = PlantOptions { n_modes: opts.n_modes };
    let (cells, cr) = match mpc.band_cell_set {
        BandCellSet::SubGrid => {
            let cells = mpc.band_cells(nx, ny);
            let (_, cr) = DiscretePlant::from_scenario_with_cells(scenario, &plant_opts, &cells)?;
            (cells, cr)
        }
        BandCellSet::Extremes => {
            let all: Vec<usize> = (0..nx * ny).collect();
            let (plant, all_rows) = DiscretePlant::from_scenario_with_cells(scenario, &plant_opts, &all)?;
            let frames: Vec<usize> = band_steps(opts.horizon, mpc.band_every_blocks, mpc.band_until_step)
                .into_iter()
                .map(|k| step_end_frame(k, mpc.block_frames))
                .collect();
            let cells = extreme_cells(&plant, &all_rows.rows, nx, ny, &frames);
            let rows = Mat::from_fn(cells.len(), plant.n_states(), |k, j| all_rows.rows[(cells[k], j)]);
            let rest_c = cells.iter().map(|&c| all_rows.rest_c[c]).collect();
            (cells, CellRows { rows, rest_c })
        }
    };
    let band_filter_gain = match mpc.band_disturbance_w_per_sqrt_s {
        Some(drift) => {
            // The plant the design just made (the file holds it), not built again.
            let plant = file.plant()?;
            let noise = KalmanNoise {
                measurement_k: opts.measurement_noise_k,
                input_w: opts.input_noise_w,
                disturbance_w_per_sqrt_s: drift,
            };
            // The same measurements as the control filter's.
            let blocks = file.filter_blocks(plant.n_states())?;
            rows(&crate::design::filter_gain_on(&plant, blocks.as_ref(), opts, &noise)?)
        }
        None => Vec::new(),
    };
    file.kind = ControllerKind::Mpc;
    file.mpc = Some(MpcSection {
        cells,
        cell_rows: rows(&cr.rows),
        cell_rest_c: cr.rest_c,
        options: mpc.clone(),
        band_filter_gain,
    });
    Ok(file)
}

/// The checks of an MPC file beyond the LQI's: an `[mpc]` section with
/// options in range and cells on the design's grid.
pub fn check(file: &ControllerFile) -> Result<(), ControlError> {
    let Some(m) = &file.mpc else {
        return Err(ControlError::File {
            key: "mpc".into(),
            found: "no [mpc] section".into(),
            allowed: "an [mpc] section, as `twin control design --kind mpc` writes".into(),
        });
    };
    m.options.validate(file.design.horizon)?;
    let n_cells = file.plant.grid_nx * file.plant.grid_ny;
    if let Some(c) = m.cells.iter().find(|&&c| c >= n_cells) {
        return Err(ControlError::File {
            key: "mpc.cells".into(),
            found: format!("cell {c}"),
            allowed: format!(
                "indices below {n_cells} ({} x {} grid)",
                file.plant.grid_nx, file.plant.grid_ny
            ),
        });
    }
    if m.cell_rest_c.len() != m.cells.len() {
        return Err(ControlError::File {
            key: "mpc.cell_rest_c".into(),
            found: format!("{} values", m.cell_rest_c.len()),
            allowed: format!("one per cell ({})", m.cells.len()),
        });
    }
    Ok(())
}

/// The MPC a file holds, on a setpoint schedule.
pub fn mpc_from_file(
    file: &ControllerFile,
    setpoints: Vec<Setpoint>,
    limit_percent: f64,
) -> Result<MpcController, ControlError> {
    check(file)?;
    let m = file.mpc.as_ref().ok_or_else(|| ControlError::Parse("no [mpc] section".into()))?;
    let mut est = file.estimator("kalman.gain", &file.kalman.gain)?;
    // The control filter's points' residual, for the targets (a block
    // filter keeps it; the band's filter and the LQI do not need it).
    est.set_point_bias_time_s(file.design.filter_point_bias_s.unwrap_or(DEFAULT_POINT_BIAS_TIME_S));
    let r = est.plant().n_states();
    let k_x = matrix("lqi.k_x", &file.lqi.k_x, N_PATCHES, r)?;
    let cells = if m.options.band_k.is_some() {
        let rows = matrix("mpc.cell_rows", &m.cell_rows, m.cells.len(), r)?;
        if let Some(v) = m.cell_rest_c.iter().find(|v| !v.is_finite()) {
            return Err(ControlError::File {
                key: "mpc.cell_rest_c".into(),
                found: format!("the entry {v}"),
                allowed: "finite temperatures".into(),
            });
        }
        Some((rows, m.cell_rest_c.clone()))
    } else {
        None
    };
    let d = &file.design;
    let weights = MpcWeights {
        q_points_per_k2: d.q_points_per_k2,
        q_uniformity_per_k2: d.q_uniformity_per_k2,
        r_per_w2: d.r_per_w2,
    };
    let band_est = match m.options.band_disturbance_w_per_sqrt_s {
        Some(_) => Some(file.estimator("mpc.band_filter_gain", &m.band_filter_gain)?),
        None => None,
    };
    MpcController::new(est, band_est, d.horizon, weights, &m.options, cells, k_x, setpoints, limit_percent)
}

/// The file's band scaled to the plant (`mpc.options.band_fraction`) as
/// the running MPC builds it at full duty, for a design's report; None
/// without one (and for a file that is not an MPC's).
pub fn scaled_band(file: &ControllerFile) -> Result<Option<PlantScaledBand>, ControlError> {
    let Some(m) = file.mpc.as_ref() else { return Ok(None) };
    check(file)?;
    let (Some(fraction), Some(floor_k)) = (m.options.band_fraction, m.options.band_k) else {
        return Ok(None);
    };
    let plant = file.plant()?;
    let rows = matrix("mpc.cell_rows", &m.cell_rows, m.cells.len(), plant.n_states())?;
    let limits = std::array::from_fn(|p| (-plant.gain_cool_w[p], plant.gain_heat_w[p]));
    Ok(Some(PlantScaledBand::new(&plant, fraction, floor_k, rows, m.cell_rest_c.clone(), limits)))
}
