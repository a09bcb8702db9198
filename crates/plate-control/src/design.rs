//! `twin control design`: from a scenario's rig, grid and camera to a
//! [`ControllerFile`], with the design options checked first.

use plate_model::{ControllerKind, Scenario};
use serde::{Deserialize, Serialize};

use crate::ControlError;
use crate::blocks::{BlockOutputs, block_outputs};
use crate::file::{ControllerFile, KalmanSection, LqiSection, PlantSection, params_digest, rows};
use crate::kalman::{KalmanNoise, design_block_gain, design_gain};
use crate::lqi::{LqiWeights, design_lqi};
use crate::plant::{DiscretePlant, PlantOptions};

/// What a design is made with (`[design]` of the controller file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DesignOptions {
    /// Modes of the reduced model kept.
    pub n_modes: usize,
    /// Weight on the squared point errors, per K^2.
    pub q_points_per_k2: f64,
    /// Weight on the mean square non-uniformity of the plate, per K^2.
    pub q_uniformity_per_k2: f64,
    /// Weight on the squared integrated point errors, per (K s)^2.
    pub q_integral_per_k2_s2: f64,
    /// Weight on the squared patch powers, per W^2.
    pub r_per_w2: f64,
    /// Measurement noise the filter assumes, K.
    pub measurement_noise_k: f64,
    /// Input noise the filter assumes, W.
    pub input_noise_w: f64,
    /// Drift of the input disturbance the filter assumes, W per sqrt(s).
    pub disturbance_w_per_sqrt_s: f64,
    /// Prediction horizon, samples (the MPC's; 0 for the LQI).
    #[serde(default)]
    pub horizon: usize,
    /// The filter measures the means of the camera's plate pixels in
    /// blocks about this many pixels on a side (None: the 16 points).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub filter_block_px: Option<usize>,
    /// The part of a block's noise that does not average out over its
    /// pixels, K (None: [`DEFAULT_BLOCK_FLOOR_K`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub filter_block_floor_k: Option<f64>,
    /// With blocks: the time constant, s, of the mean residual of the
    /// measured points from the filter's estimate, which the MPC takes out
    /// of its targets (None: [`DEFAULT_POINT_BIAS_TIME_S`]; 0: not kept).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub filter_point_bias_s: Option<f64>,
}

/// A block's noise floor, K: a Lepton's residual fixed-pattern noise after
/// a flat-field correction is some tens of mK (its NETD, per pixel and
/// frame, is under 50 mK), and the twin's grid error over a block is of
/// the order of 0.01 K; neither averages out over a block's pixels.
pub const DEFAULT_BLOCK_FLOOR_K: f64 = 0.02;

/// The points' residual mean's time constant, s. Why it is kept at all: a
/// block filter has 16 disturbances for its ~36 blocks, so it fits the
/// blocks in the least-squares sense and, where the model's field shape
/// is not the plate's (gains, conductances), leaves the points some mK
/// off for good; over 20 minutes such an offset is most of the ITAE after
/// the rise. A minute averages the points' 0.05 K noise to ~1.5 mK (520
/// frames) and is short next to that time, long next to the rise's end.
pub const DEFAULT_POINT_BIAS_TIME_S: f64 = 60.0;

impl Default for DesignOptions {
    fn default() -> Self {
        Self {
            n_modes: 24,
            q_points_per_k2: 1.0,
            q_uniformity_per_k2: 20.0,
            q_integral_per_k2_s2: 1e-4,
            r_per_w2: 0.02,
            measurement_noise_k: 0.05,
            input_noise_w: 0.02,
            disturbance_w_per_sqrt_s: 0.002,
            horizon: 0,
            filter_block_px: None,
            filter_block_floor_k: None,
            filter_point_bias_s: None,
        }
    }
}

impl DesignOptions {
    /// Every weight finite and non-negative, the power weight and the
    /// noise levels positive, at least one mode.
    pub fn validate(&self) -> Result<(), ControlError> {
        let bad = |key: &str, v: f64, allowed: &str| ControlError::Design {
            key: format!("design.{key}"),
            message: format!("{v}; allowed: {allowed}"),
        };
        for (key, v) in [
            ("q_points_per_k2", self.q_points_per_k2),
            ("q_uniformity_per_k2", self.q_uniformity_per_k2),
            ("q_integral_per_k2_s2", self.q_integral_per_k2_s2),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(key, v, "a finite weight >= 0"));
            }
        }
        for (key, v) in [
            ("r_per_w2", self.r_per_w2),
            ("measurement_noise_k", self.measurement_noise_k),
            ("input_noise_w", self.input_noise_w),
            ("disturbance_w_per_sqrt_s", self.disturbance_w_per_sqrt_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(key, v, "a finite value > 0"));
            }
        }
        if self.q_points_per_k2 == 0.0 && self.q_integral_per_k2_s2 == 0.0 {
            return Err(ControlError::Design {
                key: "design.q_points_per_k2".into(),
                message: "0 with q_integral_per_k2_s2 = 0 too: nothing would be tracked".into(),
            });
        }
        if self.filter_block_px == Some(0) {
            return Err(bad("filter_block_px", 0.0, "a block side of at least 1 pixel"));
        }
        if let Some(v) = self.filter_block_floor_k
            && !(v.is_finite() && v >= 0.0)
        {
            return Err(bad("filter_block_floor_k", v, "a finite value >= 0, K"));
        }
        if let Some(v) = self.filter_point_bias_s
            && !(v.is_finite() && v >= 0.0)
        {
            return Err(bad("filter_point_bias_s", v, "a finite time constant >= 0, s (0: not kept)"));
        }
        if self.n_modes == 0 {
            return Err(ControlError::Design {
                key: "design.n_modes".into(),
                message: "0; allowed: at least 1".into(),
            });
        }
        Ok(())
    }
}

/// Designs a controller of `kind` for `scenario`'s rig, grid and camera.
pub fn design(
    scenario: &Scenario,
    kind: ControllerKind,
    opts: &DesignOptions,
) -> Result<ControllerFile, ControlError> {
    opts.validate()?;
    match kind {
        ControllerKind::Lqi => {}
        ControllerKind::Mpc if opts.horizon == 0 => {
            return Err(ControlError::Design {
                key: "design.horizon".into(),
                message: "0; allowed: at least 1 sample for an MPC".into(),
            });
        }
        ControllerKind::Mpc => {
            return crate::mpc_file::design_mpc(scenario, opts, &crate::mpc::MpcOptions::default());
        }
        k => return Err(ControlError::Unsupported(k)),
    }
    let plant = DiscretePlant::from_scenario(scenario, &PlantOptions { n_modes: opts.n_modes })?;
    let noise = KalmanNoise {
        measurement_k: opts.measurement_noise_k,
        input_w: opts.input_noise_w,
        disturbance_w_per_sqrt_s: opts.disturbance_w_per_sqrt_s,
    };
    let (kalman, blocks) = filter_gain(scenario, &plant, opts, &noise)?;
    let weights = LqiWeights {
        q_points_per_k2: opts.q_points_per_k2,
        q_uniformity_per_k2: opts.q_uniformity_per_k2,
        q_integral_per_k2_s2: opts.q_integral_per_k2_s2,
        r_per_w2: opts.r_per_w2,
    };
    let gains = design_lqi(&plant, &weights)?;
    Ok(ControllerFile {
        kind,
        design: opts.clone(),
        plant: PlantSection {
            grid_nx: scenario.grid.nx,
            grid_ny: scenario.grid.ny,
            dt_s: plant.dt_s,
            params_digest: params_digest(&scenario.rig()),
            rates_per_s: plant.rates_per_s.clone(),
            b_u: rows(&plant.b_u),
            c_points: rows(&plant.c_points),
            y_rest_c: plant.y_rest_c.to_vec(),
            q_uniformity: rows(&plant.q_uniformity),
            gain_heat_w: plant.gain_heat_w.to_vec(),
            gain_cool_w: plant.gain_cool_w.to_vec(),
            camera_plate_corners_px: scenario.camera.plate_corners_px,
            camera_point_pixels: crate::file::point_pixels(scenario),
        },
        kalman: KalmanSection {
            gain: rows(&kalman),
            block_rows: blocks.as_ref().map_or_else(Vec::new, |b| rows(&b.rows)),
            block_rest_c: blocks.as_ref().map_or_else(Vec::new, |b| b.rest_c.clone()),
            blocks: blocks.map(|b| b.blocks),
        },
        lqi: LqiSection { k_x: rows(&gains.k_x), k_i: rows(&gains.k_i) },
        mpc: None,
    })
}

/// The filter's gain for `noise` on what `opts` has it measure: the 16
/// points, or the camera's pixel blocks (returned with the gain).
fn filter_gain(
    scenario: &Scenario,
    plant: &DiscretePlant,
    opts: &DesignOptions,
    noise: &KalmanNoise,
) -> Result<(faer::Mat<f64>, Option<BlockOutputs>), ControlError> {
    let blocks = match opts.filter_block_px {
        None => None,
        Some(px) => Some(block_outputs(scenario, &PlantOptions { n_modes: opts.n_modes }, px)?),
    };
    Ok((filter_gain_on(plant, blocks.as_ref(), opts, noise)?, blocks))
}

/// The filter's gain for `noise` measuring `blocks` (None: the 16 points).
pub(crate) fn filter_gain_on(
    plant: &DiscretePlant,
    blocks: Option<&BlockOutputs>,
    opts: &DesignOptions,
    noise: &KalmanNoise,
) -> Result<faer::Mat<f64>, ControlError> {
    match blocks {
        None => design_gain(plant, noise),
        Some(b) => {
            design_block_gain(plant, b, noise, opts.filter_block_floor_k.unwrap_or(DEFAULT_BLOCK_FLOOR_K))
        }
    }
}
