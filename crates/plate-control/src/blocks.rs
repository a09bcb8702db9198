//! The camera's plate pixels in blocks, as a filter's measurements
//! (`design.filter_block_px`).
//!
//! Why: 16 points tell the filter the plate at 16 places; where a module's
//! gain or its sink path is off, the field between them (where the MPC's
//! band cells are) is the model's guess. The camera sees every pixel: the
//! means of square blocks of the pixels wholly on the plate give the
//! filter the whole field, each with the noise of one pixel divided by
//! the root of the block's pixel count, down to a floor for what does not
//! average out over a block (a Lepton's fixed-pattern residue after an
//! FFC, the twin's own grid error).

use faer::Mat;
use plate_model::{Grid, KELVIN_OFFSET, PixelFootprints, Scenario};
use serde::{Deserialize, Serialize};

use crate::ControlError;
use crate::plant::{DiscretePlant, PlantOptions};

/// Rectangles of camera pixels whose means the filter measures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PixelBlocks {
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Each block as [first column, first row, columns, rows].
    pub rects: Vec<[usize; 4]>,
}

impl PixelBlocks {
    /// Checks every rectangle lies within the image and is not empty.
    pub fn validate(&self, key: &str) -> Result<(), ControlError> {
        for (k, &[c0, r0, nc, nr]) in self.rects.iter().enumerate() {
            if nc == 0 || nr == 0 || c0 + nc > self.width || r0 + nr > self.height {
                return Err(ControlError::File {
                    key: format!("{key}.rects[{k}]"),
                    found: format!("[{c0}, {r0}, {nc}, {nr}]"),
                    allowed: format!(
                        "a non-empty rectangle [column, row, columns, rows] within the {} x {} image",
                        self.width, self.height
                    ),
                });
            }
        }
        Ok(())
    }

    /// The blocks' mean temperatures of `image` (row-major TLinear
    /// centikelvin), deg C; None when the image is not width x height.
    pub fn means_c(&self, image: &[u16]) -> Option<Vec<f64>> {
        if image.len() != self.width * self.height {
            return None;
        }
        let means = self
            .rects
            .iter()
            .map(|&[c0, r0, nc, nr]| {
                let sum: u64 = (r0..r0 + nr)
                    .map(|r| {
                        image[r * self.width + c0..r * self.width + c0 + nc]
                            .iter()
                            .map(|&v| v as u64)
                            .sum::<u64>()
                    })
                    .sum();
                sum as f64 / (nc * nr) as f64 / 100.0 - KELVIN_OFFSET
            })
            .collect();
        Some(means)
    }

    /// Pixels in block `k`.
    pub fn pixels(&self, k: usize) -> usize {
        self.rects[k][2] * self.rects[k][3]
    }
}

/// The blocks a filter measures, as the kept modes see them.
#[derive(Debug, Clone, PartialEq)]
pub struct BlockOutputs {
    /// Where the blocks are.
    pub blocks: PixelBlocks,
    /// Block mean per unit of each kept mode, blocks x r.
    pub rows: Mat<f64>,
    /// The blocks at rest (all modes), deg C.
    pub rest_c: Vec<f64>,
}

impl BlockOutputs {
    /// Number of blocks.
    pub fn rect_count(&self) -> usize {
        self.blocks.rects.len()
    }

    /// The blocks' means for the modes `x` (deviation from rest), deg C.
    pub fn values_c(&self, x: &[f64]) -> Vec<f64> {
        (0..self.rows.nrows())
            .map(|k| self.rest_c[k] + x.iter().enumerate().map(|(j, v)| self.rows[(k, j)] * v).sum::<f64>())
            .collect()
    }
}

/// Tiles the pixels wholly on the plate with blocks of about `block_px` x
/// `block_px` (the span split into equal parts, none smaller than that),
/// and gives their rows on `scenario`'s kept modes.
pub fn block_outputs(
    scenario: &Scenario,
    opts: &PlantOptions,
    block_px: usize,
) -> Result<BlockOutputs, ControlError> {
    let bad = |message: String| ControlError::Design { key: "design.filter_block_px".into(), message };
    if block_px == 0 {
        return Err(bad("0; allowed: a block side of at least 1 pixel".into()));
    }
    if !scenario.camera.enabled {
        return Err(bad(format!(
            "{block_px} with no camera in the scenario; the filter can only read the points"
        )));
    }
    let rig = scenario.rig();
    let grid = Grid::new(&rig.plate, scenario.grid.nx, scenario.grid.ny);
    let fp = PixelFootprints::new(&scenario.camera.mapping(), &rig.plate, &grid);
    // Pixel columns (rows) whose footprint lies wholly on the plate.
    let whole = |w: &[Vec<(usize, f64)>]| -> Vec<usize> {
        (0..w.len()).filter(|&k| (w[k].iter().map(|x| x.1).sum::<f64>() - 1.0).abs() < 1e-9).collect()
    };
    let (cols, rows) = (whole(&fp.col_weights), whole(&fp.row_weights));
    let span = |v: &[usize]| v.first().map_or(0, |&a| v[v.len() - 1] + 1 - a);
    let (nc, nr) = (span(&cols), span(&rows));
    if nc < block_px || nr < block_px || cols.len() != nc || rows.len() != nr {
        return Err(bad(format!(
            "{block_px}; the plate covers {nc} x {nr} whole pixels, fewer than one block (or not one rectangle)"
        )));
    }
    let cuts = |first: usize, n: usize| -> Vec<(usize, usize)> {
        let parts = n / block_px;
        (0..parts).map(|k| (first + k * n / parts, (k + 1) * n / parts - k * n / parts)).collect()
    };
    let mut rects = Vec::new();
    for &(r0, h) in &cuts(rows[0], nr) {
        for &(c0, w) in &cuts(cols[0], nc) {
            rects.push([c0, r0, w, h]);
        }
    }
    let blocks = PixelBlocks { width: fp.width, height: fp.height, rects };
    // Each block's weights on the grid cells: separable, the mean of its
    // pixels' column and row footprints.
    let cells: Vec<usize> = (0..grid.n_cells()).collect();
    let (plant, all) = DiscretePlant::from_scenario_with_cells(scenario, opts, &cells)?;
    let r = plant.n_states();
    let mut rows_m = Mat::zeros(blocks.rects.len(), r);
    let mut rest_c = vec![0.0; blocks.rects.len()];
    for (b, &[c0, r0, w, h]) in blocks.rects.iter().enumerate() {
        let mut wx = vec![0.0; grid.nx];
        let mut wy = vec![0.0; grid.ny];
        for c in c0..c0 + w {
            fp.col_weights[c].iter().for_each(|&(i, f)| wx[i] += f / w as f64);
        }
        for rr in r0..r0 + h {
            fp.row_weights[rr].iter().for_each(|&(j, f)| wy[j] += f / h as f64);
        }
        for j in (0..grid.ny).filter(|&j| wy[j] > 0.0) {
            for i in (0..grid.nx).filter(|&i| wx[i] > 0.0) {
                let (cell, f) = (grid.index(i, j), wx[i] * wy[j]);
                rest_c[b] += f * all.rest_c[cell];
                for k in 0..r {
                    rows_m[(b, k)] += f * all.rows[(cell, k)];
                }
            }
        }
    }
    Ok(BlockOutputs { blocks, rows: rows_m, rest_c })
}

/// Measurement noise of each block, K: one pixel's `pixel_noise_k` over
/// the root of its pixel count, with `floor_k` added in quadrature.
pub fn block_noise_k(blocks: &PixelBlocks, pixel_noise_k: f64, floor_k: f64) -> Vec<f64> {
    (0..blocks.rects.len())
        .map(|k| (pixel_noise_k.powi(2) / blocks.pixels(k) as f64 + floor_k.powi(2)).sqrt())
        .collect()
}
