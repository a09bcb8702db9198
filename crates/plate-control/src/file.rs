//! The controller file of `twin control design`: what the design was
//! (kind, weights, noise), what it was designed for (grid, camera period
//! and mapping, a digest of the rig parameters) and the designed matrices,
//! so that a run needs no redesign and a file is checked against the
//! scenario it is run in.

use faer::Mat;
use plate_model::{CameraMapping, ControllerKind, N_PATCHES, RigParams, Scenario};
use serde::{Deserialize, Serialize};

use crate::ControlError;
use crate::blocks::{BlockOutputs, PixelBlocks};
use crate::design::DesignOptions;
use crate::kalman::Estimator;
use crate::plant::DiscretePlant;

/// A designed controller, as written to TOML.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerFile {
    /// `lqi` (or `mpc`).
    pub kind: ControllerKind,
    /// What it was designed with.
    pub design: DesignOptions,
    /// The plant it was designed for.
    pub plant: PlantSection,
    /// The Kalman filter's gain.
    pub kalman: KalmanSection,
    /// The LQI's gains (an MPC's fallback on a frame without a plan).
    pub lqi: LqiSection,
    /// The MPC's options and band cells (kind mpc).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mpc: Option<crate::mpc_file::MpcSection>,
}

/// `[plant]`: the sampled reduced model and what it is valid for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSection {
    /// Grid cells along x of the design.
    pub grid_nx: usize,
    /// Grid cells along y of the design.
    pub grid_ny: usize,
    /// Sampling (camera) period, s.
    pub dt_s: f64,
    /// FNV-1a digest of the rig parameters (their TOML).
    pub params_digest: String,
    /// Modal rates of the kept modes, 1/s.
    pub rates_per_s: Vec<f64>,
    /// B, one row per mode, per W.
    pub b_u: Vec<Vec<f64>>,
    /// C, one row per point.
    pub c_points: Vec<Vec<f64>>,
    /// Points at rest, deg C.
    pub y_rest_c: Vec<f64>,
    /// Non-uniformity weight matrix, one row per mode.
    pub q_uniformity: Vec<Vec<f64>>,
    /// Heating gain per module, W.
    pub gain_heat_w: Vec<f64>,
    /// Cooling gain per module, W.
    pub gain_cool_w: Vec<f64>,
    /// The image pixels (col, row) of plate corners (0, 0) and (Lx, Ly) in
    /// the camera mapping designed with. Absent in files written before it
    /// was kept: read as the default mapping, so such a file designed
    /// through another camera (a parameter file's [camera]) is refused
    /// until redesigned, the safe side.
    #[serde(default = "default_plate_corners_px")]
    pub camera_plate_corners_px: [[f64; 2]; 2],
    /// The pixel (col, row) of each of the 16 points in that mapping.
    #[serde(default = "default_point_pixels")]
    pub camera_point_pixels: Vec<[usize; 2]>,
}

/// Half a pixel: a block's footprint on the plate moves by less than half
/// a column of pixels, a point's pixel is checked on its own.
const CORNER_TOLERANCE_PX: f64 = 0.5;

fn default_plate_corners_px() -> [[f64; 2]; 2] {
    CameraMapping::default().plate_corners_px
}

fn default_point_pixels() -> Vec<[usize; 2]> {
    point_pixels(&Scenario::default())
}

/// The pixels `s`'s points are read from, as the file keeps them.
pub(crate) fn point_pixels(s: &Scenario) -> Vec<[usize; 2]> {
    s.point_pixels().iter().map(|&(c, r)| [c, r]).collect()
}

/// `[kalman]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KalmanSection {
    /// Steady-state gain, one row per state (modes, then 16
    /// disturbances), one column per measurement (16 points, or blocks).
    pub gain: Vec<Vec<f64>>,
    /// Each block's mean per unit of each kept mode.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub block_rows: Vec<Vec<f64>>,
    /// The blocks at rest, deg C.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub block_rest_c: Vec<f64>,
    /// The pixel blocks measured (`design.filter_block_px`; absent: the points).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub blocks: Option<PixelBlocks>,
}

/// `[lqi]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LqiSection {
    /// Gain on the modes, one row per patch.
    pub k_x: Vec<Vec<f64>>,
    /// Gain on the integrated errors, one row per patch.
    pub k_i: Vec<Vec<f64>>,
}

/// FNV-1a (64 bit) of the rig parameters' TOML: equal parameters, equal digest.
pub fn params_digest(rig: &RigParams) -> String {
    let text = toml::to_string(rig).unwrap_or_default();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

pub(crate) fn rows(m: &Mat<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows()).map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect()).collect()
}

/// A matrix from `rows`, checked to be `nr x nc` with finite entries.
pub(crate) fn matrix(key: &str, rows: &[Vec<f64>], nr: usize, nc: usize) -> Result<Mat<f64>, ControlError> {
    let bad = |found: String| ControlError::File {
        key: key.into(),
        found,
        allowed: format!("{nr} x {nc} finite numbers"),
    };
    if rows.len() != nr {
        return Err(bad(format!("{} rows", rows.len())));
    }
    if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != nc) {
        return Err(bad(format!("row {i} of {} entries", r.len())));
    }
    if let Some(v) = rows.iter().flatten().find(|v| !v.is_finite()) {
        return Err(bad(format!("the entry {v}")));
    }
    Ok(Mat::from_fn(nr, nc, |i, j| rows[i][j]))
}

fn array16(key: &str, v: &[f64]) -> Result<[f64; N_PATCHES], ControlError> {
    if v.len() != N_PATCHES || v.iter().any(|x| !x.is_finite()) {
        return Err(ControlError::File {
            key: key.into(),
            found: format!("{} entries", v.len()),
            allowed: "16 finite numbers".into(),
        });
    }
    Ok(std::array::from_fn(|p| v[p]))
}

impl ControllerFile {
    /// Parses a controller file's text (`what` names it in errors).
    pub fn parse(text: &str) -> Result<Self, ControlError> {
        let f: Self = toml::from_str(text).map_err(|e| ControlError::Parse(e.to_string()))?;
        f.design.validate()?;
        if f.kind == ControllerKind::Mpc {
            crate::mpc_file::check(&f)?;
        }
        Ok(f)
    }

    /// The file as TOML.
    pub fn to_toml(&self) -> Result<String, ControlError> {
        toml::to_string(self).map_err(|e| ControlError::Parse(e.to_string()))
    }

    /// Checks the file against the scenario it is to run in: the camera
    /// period and mapping, the pixel blocks and (unless
    /// `allow_other_params`) the grid and the rig parameters.
    pub fn check_against(&self, scenario: &Scenario, allow_other_params: bool) -> Result<(), ControlError> {
        let p = &self.plant;
        // The controller sees the plate only through the camera, so it runs
        // on any grid; another grid is still another model of the rig than
        // the one designed on, allowed only as other parameters are (a
        // robustness study's finer truth).
        if !allow_other_params && (p.grid_nx, p.grid_ny) != (scenario.grid.nx, scenario.grid.ny) {
            return Err(ControlError::File {
                key: "plant.grid_nx".into(),
                found: format!("a design for a {} x {} grid", p.grid_nx, p.grid_ny),
                allowed: format!(
                    "the scenario's grid, {} x {}; redesign for it, or set controller.allow_other_params = true",
                    scenario.grid.nx, scenario.grid.ny
                ),
            });
        }
        let dt = 1.0 / scenario.camera.frame_rate_hz;
        if (p.dt_s - dt).abs() > 1e-9 * dt {
            return Err(ControlError::File {
                key: "plant.dt_s".into(),
                found: format!("{} s", p.dt_s),
                allowed: format!("the scenario's camera period, {dt} s"),
            });
        }
        if scenario.camera.enabled {
            self.check_camera_mapping(scenario)?;
        }
        if let Some(b) = &self.kalman.blocks {
            let (w, h) = (scenario.camera.width as usize, scenario.camera.height as usize);
            if !scenario.camera.enabled || (b.width, b.height) != (w, h) {
                return Err(ControlError::File {
                    key: "kalman.blocks".into(),
                    found: format!("a filter on pixel blocks of a {} x {} image", b.width, b.height),
                    allowed: if scenario.camera.enabled {
                        format!("the scenario's camera, {w} x {h}")
                    } else {
                        "a scenario with a camera (this one has none); or a design on the points".into()
                    },
                });
            }
        }
        let digest = params_digest(&scenario.rig());
        if !allow_other_params && p.params_digest != digest {
            return Err(ControlError::File {
                key: "plant.params_digest".into(),
                found: format!("{} (a design for other rig parameters)", p.params_digest),
                allowed: format!(
                    "the scenario's parameters, digest {digest}; redesign for them, or set controller.allow_other_params = true"
                ),
            });
        }
        Ok(())
    }

    /// The controller reads the plate through the camera, so its model's
    /// points (and blocks) are where the design's mapping put them: another
    /// mapping (another rig's camera mount) is another plant, whatever the
    /// parameters.
    fn check_camera_mapping(&self, scenario: &Scenario) -> Result<(), ControlError> {
        let p = &self.plant;
        let corners = scenario.camera.plate_corners_px;
        let fmt = |c: &[[f64; 2]; 2]| format!("({}, {}) .. ({}, {}) px", c[0][0], c[0][1], c[1][0], c[1][1]);
        let redesign =
            "redesign with the rig's camera mapping (a parameter file's [camera], or the scenario's)";
        let off = corners
            .iter()
            .flatten()
            .zip(p.camera_plate_corners_px.iter().flatten())
            .map(|(a, b)| (a - b).abs());
        if off.fold(0.0, f64::max) > CORNER_TOLERANCE_PX {
            return Err(ControlError::File {
                key: "plant.camera_plate_corners_px".into(),
                found: format!("a design for plate corners {}", fmt(&p.camera_plate_corners_px)),
                allowed: format!(
                    "the scenario camera's, {}, within {CORNER_TOLERANCE_PX} px; {redesign}",
                    fmt(&corners)
                ),
            });
        }
        let pixels = point_pixels(scenario);
        if let Some(i) = (0..N_PATCHES).find(|&i| p.camera_point_pixels.get(i) != Some(&pixels[i])) {
            let found = p.camera_point_pixels.get(i).map_or("no pixel".into(), |q| format!("pixel {q:?}"));
            return Err(ControlError::File {
                key: format!("plant.camera_point_pixels[{i}]"),
                found: format!("{found} for point {i}"),
                allowed: format!("the scenario camera's, {:?}; {redesign}", pixels[i]),
            });
        }
        Ok(())
    }

    /// The plant the file holds.
    pub fn plant(&self) -> Result<DiscretePlant, ControlError> {
        let p = &self.plant;
        let r = p.rates_per_s.len();
        if r == 0
            || p.rates_per_s.iter().any(|l| !l.is_finite() || *l <= 0.0)
            || !p.dt_s.is_finite()
            || p.dt_s <= 0.0
        {
            return Err(ControlError::File {
                key: "plant.rates_per_s".into(),
                found: format!("{r} rates, dt {}", p.dt_s),
                allowed: "at least one positive finite rate and a positive dt_s".into(),
            });
        }
        Ok(DiscretePlant {
            dt_s: p.dt_s,
            rates_per_s: p.rates_per_s.clone(),
            decay: p.rates_per_s.iter().map(|l| (-l * p.dt_s).exp()).collect(),
            b_u: matrix("plant.b_u", &p.b_u, r, N_PATCHES)?,
            c_points: matrix("plant.c_points", &p.c_points, N_PATCHES, r)?,
            y_rest_c: array16("plant.y_rest_c", &p.y_rest_c)?,
            q_uniformity: matrix("plant.q_uniformity", &p.q_uniformity, r, r)?,
            gain_heat_w: array16("plant.gain_heat_w", &p.gain_heat_w)?,
            gain_cool_w: array16("plant.gain_cool_w", &p.gain_cool_w)?,
        })
    }
}

impl ControllerFile {
    /// The pixel blocks the filter measures, with their rows on the
    /// plant's `r` modes (None: the 16 points), checked.
    pub fn filter_blocks(&self, r: usize) -> Result<Option<BlockOutputs>, ControlError> {
        let k = &self.kalman;
        let Some(blocks) = &k.blocks else { return Ok(None) };
        blocks.validate("kalman.blocks")?;
        let m = blocks.rects.len();
        let rows = matrix("kalman.block_rows", &k.block_rows, m, r)?;
        if k.block_rest_c.len() != m || k.block_rest_c.iter().any(|v| !v.is_finite()) {
            return Err(ControlError::File {
                key: "kalman.block_rest_c".into(),
                found: format!("{} values", k.block_rest_c.len()),
                allowed: format!("one finite temperature per block ({m})"),
            });
        }
        Ok(Some(BlockOutputs { blocks: blocks.clone(), rows, rest_c: k.block_rest_c.clone() }))
    }

    /// A filter on the file's plant and measurements with the gain
    /// `gain_rows` (`key` names it in errors).
    pub fn estimator(&self, key: &str, gain_rows: &[Vec<f64>]) -> Result<Estimator, ControlError> {
        let plant = self.plant()?;
        let r = plant.n_states();
        let blocks = self.filter_blocks(r)?;
        let m = blocks.as_ref().map_or(N_PATCHES, |b| b.rect_count());
        let gain = matrix(key, gain_rows, r + N_PATCHES, m)?;
        Estimator::with_outputs(plant, gain, blocks)
    }
}
