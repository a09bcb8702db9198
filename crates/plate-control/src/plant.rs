//! The plant as a controller sees it: the reduced model of plate-solver,
//! truncated to its most important modes and sampled at the camera period
//! with a zero-order hold. Exact for the kept modes (they are decoupled:
//! A is diagonal, e^{-lambda dt}, and B = (1 - e^{-lambda dt}) / lambda b).
//!
//! Coordinates: modal deviations dx from the rest state (every command 0,
//! the scenario's ambient and sink), so x = 0 is the plate at rest, and
//! y = y_rest + C dx with y_rest from all modes (the truncated ones
//! included). Inputs are the 16 patch powers in W; with a lumped sink the
//! heat they pump out of the sink node (minus the power, Joule heat
//! neglected) is folded into their columns.
//!
//! Mode selection ranks each mode by its steady-state contribution to the
//! points and to the non-uniformity, |b_i| (|c_i| + |d_i|) / lambda_i.

use faer::Mat;
use plate_model::{ActuatorModel, Grid, N_PATCHES, PWM_FULL_COUNTS, PixelFootprints, Scenario, Sink};
use plate_solver::{Functional, INPUT_AMBIENT, INPUT_SINK, N_INPUTS, Operator, ReducedModel, ReducedParams};

use crate::ControlError;

/// A discrete-time LTI model of the plate at the camera period.
#[derive(Debug, Clone)]
pub struct DiscretePlant {
    /// Sampling period, s.
    pub dt_s: f64,
    /// Modal rates of the kept modes, 1/s.
    pub rates_per_s: Vec<f64>,
    /// A = diag(decay), r entries.
    pub decay: Vec<f64>,
    /// B, r x 16, per W of patch power.
    pub b_u: Mat<f64>,
    /// The 16 measurement points, 16 x r.
    pub c_points: Mat<f64>,
    /// The points at rest, deg C (all modes, and the background pixels).
    pub y_rest_c: [f64; N_PATCHES],
    /// dx' Q dx is the mean over the plate cells of the squared deviation of
    /// the field from its plate mean, K^2; r x r.
    pub q_uniformity: Mat<f64>,
    /// Heating gain of each module at full duty, W.
    pub gain_heat_w: [f64; N_PATCHES],
    /// Cooling gain of each module at full duty, W.
    pub gain_cool_w: [f64; N_PATCHES],
}

/// Options of [`DiscretePlant::from_scenario`].
#[derive(Debug, Clone, PartialEq)]
pub struct PlantOptions {
    /// Modes kept (default 24).
    pub n_modes: usize,
}

impl Default for PlantOptions {
    fn default() -> Self {
        Self { n_modes: 24 }
    }
}

/// Chosen plate cells as the kept modes see them (the MPC's band on max - min).
#[derive(Debug, Clone)]
pub struct CellRows {
    /// Cell temperature per unit of each kept mode, cells x r.
    pub rows: Mat<f64>,
    /// The cells at rest (all modes), deg C.
    pub rest_c: Vec<f64>,
}

impl DiscretePlant {
    /// The plant of `scenario`'s rig, grid and camera.
    pub fn from_scenario(scenario: &Scenario, opts: &PlantOptions) -> Result<Self, ControlError> {
        Ok(Self::from_scenario_with_cells(scenario, opts, &[])?.0)
    }

    /// [`Self::from_scenario`], and the rows of `cells` (grid indices) on the kept modes.
    pub fn from_scenario_with_cells(
        scenario: &Scenario,
        opts: &PlantOptions,
        cells: &[usize],
    ) -> Result<(Self, CellRows), ControlError> {
        let rig = scenario.rig();
        if matches!(rig.patches.actuator, ActuatorModel::Peltier(_)) {
            return Err(ControlError::NotLinear);
        }
        if opts.n_modes == 0 {
            return Err(ControlError::Design { key: "n_modes".into(), message: "0; at least 1 mode".into() });
        }
        let grid = Grid::new(&rig.plate, scenario.grid.nx, scenario.grid.ny);
        let op = Operator::new(&rig, &grid)?;
        let (points, bg_weight) = point_functionals(scenario, &grid);
        let n_cells = grid.n_cells();
        let mut outputs = points.clone();
        outputs.extend((0..n_cells).map(|c| vec![(c, 1.0)]));
        let (model, _) = ReducedModel::build(&op, &outputs, &ReducedParams::default())?;
        let r_all = model.dim();
        let lambda = model.rates_per_s();
        let sink_col = model.modal_input(INPUT_SINK);
        let lumped = matches!(rig.sink, Sink::Lumped { .. });
        // Per-W input columns (a lumped sink loses what the module pumps).
        let b_col = |p: usize, i: usize| {
            let b = model.modal_input(p)[i];
            if lumped { b - sink_col[i] } else { b }
        };
        // The rest state: every command 0, ambient and sink held.
        let mut w_rest = [0.0; N_INPUTS];
        w_rest[INPUT_AMBIENT] = rig.losses.ambient_c;
        w_rest[INPUT_SINK] = match rig.sink {
            Sink::Constant { temperature_c } => temperature_c,
            Sink::Lumped { .. } => 0.0,
        };
        let q_rest: Vec<f64> = (0..r_all)
            .map(|i| (0..N_INPUTS).map(|k| model.modal_input(k)[i] * w_rest[k]).sum::<f64>() / lambda[i])
            .collect();
        let background_c = scenario.camera.background_c.unwrap_or(rig.losses.ambient_c);
        let y_rest_c: [f64; N_PATCHES] = std::array::from_fn(|p| {
            (0..r_all).map(|i| model.mode_outputs(i)[p] * q_rest[i]).sum::<f64>()
                + bg_weight[p] * background_c
        });
        // Non-uniformity output of each mode: its cells minus their mean.
        let dev = |i: usize| -> Vec<f64> {
            let cells = &model.mode_outputs(i)[N_PATCHES..];
            let mean = cells.iter().sum::<f64>() / n_cells as f64;
            cells.iter().map(|v| v - mean).collect()
        };
        let mut score: Vec<(f64, usize)> = (0..r_all)
            .map(|i| {
                let b = (0..N_PATCHES).map(|p| b_col(p, i).powi(2)).sum::<f64>().sqrt();
                let c = model.mode_outputs(i)[..N_PATCHES].iter().map(|v| v * v).sum::<f64>().sqrt();
                let d = (dev(i).iter().map(|v| v * v).sum::<f64>() / n_cells as f64).sqrt();
                (b * (c + d) / lambda[i], i)
            })
            .collect();
        score.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut kept: Vec<usize> = score.iter().take(opts.n_modes).map(|s| s.1).collect();
        kept.sort_unstable();
        let r = kept.len();
        let dt_s = 1.0 / scenario.camera.frame_rate_hz;
        let rates_per_s: Vec<f64> = kept.iter().map(|&i| lambda[i]).collect();
        let decay: Vec<f64> = rates_per_s.iter().map(|l| (-l * dt_s).exp()).collect();
        let b_u = Mat::from_fn(r, N_PATCHES, |j, p| (1.0 - decay[j]) / rates_per_s[j] * b_col(p, kept[j]));
        let c_points = Mat::from_fn(N_PATCHES, r, |p, j| model.mode_outputs(kept[j])[p]);
        let devs: Vec<Vec<f64>> = kept.iter().map(|&i| dev(i)).collect();
        let q_uniformity = Mat::from_fn(r, r, |a, b| {
            devs[a].iter().zip(&devs[b]).map(|(x, y)| x * y).sum::<f64>() / n_cells as f64
        });
        let gain_heat_w = rig.patches.gain_w.values();
        let gain_cool_w = rig.patches.gain_cooling_w.as_ref().unwrap_or(&rig.patches.gain_w).values();
        let cells: Vec<usize> = cells.iter().copied().filter(|&c| c < n_cells).collect();
        let cell_rows = CellRows {
            rows: Mat::from_fn(cells.len(), r, |k, j| model.mode_outputs(kept[j])[N_PATCHES + cells[k]]),
            rest_c: cells
                .iter()
                .map(|&c| (0..r_all).map(|i| model.mode_outputs(i)[N_PATCHES + c] * q_rest[i]).sum())
                .collect(),
        };
        let plant = Self {
            dt_s,
            rates_per_s,
            decay,
            b_u,
            c_points,
            y_rest_c,
            q_uniformity,
            gain_heat_w,
            gain_cool_w,
        };
        Ok((plant, cell_rows))
    }

    /// Number of states (kept modes).
    pub fn n_states(&self) -> usize {
        self.decay.len()
    }

    /// The steady-state gain from patch powers to points, 16 x 16, K/W:
    /// C (I - A)^-1 B.
    pub fn dc_gain(&self) -> Mat<f64> {
        let r = self.n_states();
        Mat::from_fn(N_PATCHES, N_PATCHES, |o, p| {
            (0..r).map(|j| self.c_points[(o, j)] * self.b_u[(j, p)] / (1.0 - self.decay[j])).sum()
        })
    }

    /// A as a dense matrix.
    pub fn a_dense(&self) -> Mat<f64> {
        let r = self.n_states();
        Mat::from_fn(r, r, |i, j| if i == j { self.decay[i] } else { 0.0 })
    }

    /// The PWM counts (unrounded) that make the patch powers `u_w`, W:
    /// heating and cooling each at its module's full-duty gain; 0 for a
    /// module without that gain.
    pub fn counts_for_w(&self, u_w: &[f64; N_PATCHES]) -> [f64; N_PATCHES] {
        std::array::from_fn(|p| {
            let g = if u_w[p] >= 0.0 { self.gain_heat_w[p] } else { self.gain_cool_w[p] };
            if g > 0.0 { u_w[p] / g * PWM_FULL_COUNTS as f64 } else { 0.0 }
        })
    }

    /// The patch powers, W, that PWM `counts` make (what the plant receives;
    /// the inverse of [`Self::counts_for_w`]).
    pub fn powers_w(&self, counts: &[f64; N_PATCHES]) -> [f64; N_PATCHES] {
        std::array::from_fn(|p| {
            let g = if counts[p] >= 0.0 { self.gain_heat_w[p] } else { self.gain_cool_w[p] };
            counts[p] / PWM_FULL_COUNTS as f64 * g
        })
    }
}

/// The 16 measurement points as the simulator sees them: the camera pixel
/// over each patch centre (its footprint on the grid and its background
/// weight), or the grid value at the centre without a camera.
fn point_functionals(scenario: &Scenario, grid: &Grid) -> (Vec<Functional>, [f64; N_PATCHES]) {
    let rig = scenario.rig();
    let centres = rig.patches.centres(&rig.plate);
    if scenario.camera.enabled {
        let mapping = scenario.camera.mapping();
        let fp = PixelFootprints::new(&mapping, &rig.plate, grid);
        let px = scenario.point_pixels();
        let mut bg = [0.0; N_PATCHES];
        let f = px
            .iter()
            .enumerate()
            .map(|(p, &(c, r))| {
                let (f, b) = fp.pixel_functional(grid, c, r);
                bg[p] = b;
                f
            })
            .collect();
        (f, bg)
    } else {
        (centres.iter().map(|c| grid.interpolation_weights(c[0], c[1])).collect(), [0.0; N_PATCHES])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_and_powers_use_the_heating_and_cooling_gains_and_invert_each_other() {
        let plant = DiscretePlant {
            dt_s: 0.1,
            rates_per_s: vec![1.0],
            decay: vec![(-0.1f64).exp()],
            b_u: Mat::zeros(1, N_PATCHES),
            c_points: Mat::zeros(N_PATCHES, 1),
            y_rest_c: [25.0; N_PATCHES],
            q_uniformity: Mat::zeros(1, 1),
            gain_heat_w: std::array::from_fn(|p| 1.0 + 0.1 * p as f64),
            gain_cool_w: std::array::from_fn(|p| if p == 3 { 0.0 } else { 0.5 }),
        };
        let counts: [f64; N_PATCHES] = std::array::from_fn(|p| if p % 2 == 0 { 2000.0 } else { -1000.0 });
        let w = plant.powers_w(&counts);
        // Full duty (4000 counts) gives the module's gain.
        assert!((w[0] - 0.5).abs() < 1e-12, "{}", w[0]);
        assert!((w[2] - 0.6).abs() < 1e-12, "{}", w[2]);
        assert!((w[1] + 0.125).abs() < 1e-12, "{}", w[1]);
        // A module that cannot cool gives no power for a negative command.
        assert_eq!(w[3], 0.0);
        let back = plant.counts_for_w(&w);
        for p in (0..N_PATCHES).filter(|&p| p != 3) {
            assert!((back[p] - counts[p]).abs() < 1e-9, "patch {p}: {} vs {}", back[p], counts[p]);
        }
        // No gain in that direction: no counts either (not a division by 0).
        assert_eq!(plant.counts_for_w(&[-0.2; N_PATCHES])[3], 0.0);
    }
}
