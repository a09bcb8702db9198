//! The twin's whole camera frame, for viewers: the shadow model predicts
//! only the 16 measurement pixels; this maps its modal state to every pixel.
//!
//! A pixel's prediction is the healthy twin's field under it (the field on
//! the grid cells from the modal basis, a cells x r matrix built once, then
//! the camera's pixel footprints, [`PixelFootprints::render`]) plus a
//! correction spread from the 16 points: at each point the detector's own
//! prediction (offsets and adopted faults included) minus the healthy
//! field there, interpolated over the image by inverse squared distance to
//! the points. At the 16 points the frame therefore equals the detector's
//! prediction exactly. Built and run off the detector's thread. Why cells
//! first: the footprints are linear, so this is the same frame as a
//! pixels x r map, at a fraction of the work and memory (on the 12 x 12
//! shadow grid with its 93 modes, 107 KB against 3.6 MB: the page's frame
//! no longer streams megabytes through the cache the detector shares).

use crate::shadow::{ShadowError, ShadowModel};
use plate_model::{CameraMapping, Grid, N_PATCHES, PixelFootprints};

/// Maps the twin's modal coordinates to a whole predicted camera frame.
#[derive(Debug, Clone)]
pub struct FramePredictor {
    dim: usize,
    grid: Grid,
    footprints: PixelFootprints,
    /// Row-major per cell: `dim` modal weights.
    cell_weights: Vec<f64>,
    /// Background fraction of each pixel (reads ambient).
    background: Vec<f64>,
    /// Per pixel, the 16 interpolation weights of the point corrections (sum 1).
    spread: Vec<[f32; N_PATCHES]>,
    point_index: [usize; N_PATCHES],
    ambient_c: f64,
}

impl FramePredictor {
    /// The predictor for `shadow` (built on an `nx` x `ny` grid) seen through `mapping`.
    pub fn new(
        shadow: &ShadowModel,
        mapping: &CameraMapping,
        nx: usize,
        ny: usize,
    ) -> Result<Self, ShadowError> {
        let rig = shadow.rig();
        let grid = Grid::new(&rig.plate, nx, ny);
        let model = shadow.model();
        let cells = grid.nx * grid.ny;
        if model.n_states() < cells {
            return Err(ShadowError::Unsupported(format!(
                "grid {nx}x{ny} has {cells} cells, the shadow model {} states: not the grid it was built on",
                model.n_states()
            )));
        }
        let footprints = PixelFootprints::new(mapping, &rig.plate, &grid);
        let (w, h) = (footprints.width, footprints.height);
        let dim = model.dim();
        let mut cell_weights = vec![0.0; cells * dim];
        for i in 0..dim {
            for (c, v) in model.mode_field(i)[..cells].iter().enumerate() {
                cell_weights[c * dim + i] = *v;
            }
        }
        let mut background = vec![0.0; w * h];
        footprints.render(&grid, &vec![0.0; cells], 1.0, &mut background);
        let pts = shadow.point_pixels();
        let point_index = pts.map(|(c, r)| r * w + c);
        let spread = (0..w * h)
            .map(|p| {
                let (c, r) = ((p % w) as f64, (p / w) as f64);
                let d2: [f64; N_PATCHES] =
                    std::array::from_fn(|k| (c - pts[k].0 as f64).powi(2) + (r - pts[k].1 as f64).powi(2));
                match d2.iter().position(|d| *d == 0.0) {
                    Some(k) => std::array::from_fn(|j| if j == k { 1.0 } else { 0.0 }),
                    None => {
                        let inv: [f64; N_PATCHES] = std::array::from_fn(|k| 1.0 / d2[k]);
                        let s: f64 = inv.iter().sum();
                        std::array::from_fn(|k| (inv[k] / s) as f32)
                    }
                }
            })
            .collect();
        Ok(Self {
            dim,
            grid,
            footprints,
            cell_weights,
            background,
            spread,
            point_index,
            ambient_c: shadow.ambient_c(),
        })
    }

    /// Image size (width, height), pixels.
    pub fn size(&self) -> (usize, usize) {
        (self.footprints.width, self.footprints.height)
    }

    /// Fraction of each pixel that sees the background (0 on the plate).
    pub fn background(&self) -> &[f64] {
        &self.background
    }

    /// The predicted frame, deg C, row-major, into `out` (width * height
    /// values): healthy field of `coords` plus the spread corrections that
    /// make the 16 points read `predicted_c`. Returns false (and leaves
    /// `out` alone) when `coords` is not of the model's dimension or `out`
    /// not of the image's size.
    pub fn predict(&self, coords: &[f64], predicted_c: &[f64; N_PATCHES], out: &mut [f64]) -> bool {
        if coords.len() != self.dim || out.len() != self.footprints.width * self.footprints.height {
            return false;
        }
        let field: Vec<f64> = self
            .cell_weights
            .chunks_exact(self.dim)
            .map(|w| w.iter().zip(coords).map(|(a, b)| a * b).sum())
            .collect();
        self.footprints.render(&self.grid, &field, self.ambient_c, out);
        let corr: [f64; N_PATCHES] = std::array::from_fn(|k| {
            let c = predicted_c[k] - out[self.point_index[k]];
            if c.is_finite() { c } else { 0.0 }
        });
        for (o, s) in out.iter_mut().zip(&self.spread) {
            *o += (0..N_PATCHES).map(|k| f64::from(s[k]) * corr[k]).sum::<f64>();
        }
        true
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use plate_model::RigParams;

    /// At the measurement pixels the frame is the detector's prediction; a
    /// uniform plate at T reads T on the plate and ambient far off it.
    #[test]
    fn points_read_the_prediction_and_a_uniform_plate_reads_uniform() {
        let rig = RigParams { ..RigParams::default() };
        let mapping = CameraMapping::default();
        let shadow = ShadowModel::new(&rig, &mapping, 12, 12).unwrap();
        let fp = FramePredictor::new(&shadow, &mapping, 12, 12).unwrap();
        let z = shadow.uniform_state(35.0);
        let healthy = shadow.outputs_c(&z);
        let mut out = vec![0.0; 80 * 60];
        assert!(fp.predict(z.coords(), &healthy, &mut out));
        for (k, &(c, r)) in shadow.point_pixels().iter().enumerate() {
            assert!((out[r * 80 + c] - healthy[k]).abs() < 1e-9, "point {k}");
        }
        // Plate centre: 35 (to the basis' accuracy); a corner pixel off the plate: ambient.
        assert!((out[32 * 80 + 40] - 35.0).abs() < 0.05, "{}", out[32 * 80 + 40]);
        assert!((out[0] - rig.losses.ambient_c).abs() < 1e-9, "{}", out[0]);
        // A correction of +1 K at every point lifts the plate by 1 K.
        let lifted = healthy.map(|v| v + 1.0);
        let mut out2 = vec![0.0; 80 * 60];
        fp.predict(z.coords(), &lifted, &mut out2);
        assert!((out2[32 * 80 + 40] - out[32 * 80 + 40] - 1.0).abs() < 1e-6);
        assert!(!fp.predict(&[1.0], &healthy, &mut out2), "wrong dimension accepted");
    }
}
