//! How the camera sees the plate: the plate-to-pixel mapping, pixel
//! footprints on the grid, the measurement points, and the camera's noise
//! and flat-field parameters, and the bits of a frame's flags. The random
//! parts are drawn by the simulator.

use crate::N_PATCHES;
use crate::geometry::{Grid, PlateGeometry, axis_overlaps};
use crate::rig::default_patch_centres;
use serde::{Deserialize, Serialize};

/// Bits of a camera frame's flags: `/camera/flags` of spec/recording.md
/// and the camera stream of spec/rig-protocol.md (rig-link keeps its own
/// copy, checked against this one by rig-emulator's tests).
pub mod frame_flags {
    /// Bit 0: a flat-field correction is imminent (about 2 s before the shutter closes).
    pub const FFC_IMMINENT: u16 = 1 << 0;
    /// Bit 1: FFC in progress; the pixels repeat the last image before the shutter closed.
    pub const FFC_IN_PROGRESS: u16 = 1 << 1;
    /// Bit 2: an FFC finished since the previous frame.
    pub const FFC_FINISHED: u16 = 1 << 2;
    /// Bit 3: the FFC bits and the FPA temperature come from the camera's
    /// telemetry. Readers must not require it.
    pub const TELEMETRY_VALID: u16 = 1 << 3;
}

/// The mapping between plate and image, as the `/camera` attributes store it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraMapping {
    /// Image width W, pixels.
    pub width: u32,
    /// Image height H, pixels.
    pub height: u32,
    /// Pixel coordinates (col, row) of plate point (0, 0) and of (Lx, Ly).
    /// Pixel (c, r) covers [c, c+1) x [r, r+1); the mapping is affine per
    /// axis and may be mirrored.
    pub plate_corners_px: [[f64; 2]; 2],
    /// (col, row) of the 16 measurement points, continuous pixel coordinates;
    /// a point's pixel is (floor(col), floor(row)). Default: the patch
    /// centres mapped through the corners.
    #[serde(default)]
    pub points_px: Option<Vec<[f64; 2]>>,
}

impl Default for CameraMapping {
    /// An 80 x 60 Lepton looking down with the plate 52 px wide, mirrored in y
    /// (image rows grow downward while plate y grows toward patch 12).
    fn default() -> Self {
        Self { width: 80, height: 60, plate_corners_px: [[14.0, 58.0], [66.0, 6.0]], points_px: None }
    }
}

impl CameraMapping {
    /// Continuous pixel coordinates (col, row) of plate point (x, y), m.
    pub fn plate_to_px(&self, plate: &PlateGeometry, x_m: f64, y_m: f64) -> [f64; 2] {
        let [[c0, r0], [c1, r1]] = self.plate_corners_px;
        [c0 + (c1 - c0) * x_m / plate.length_x_m, r0 + (r1 - r0) * y_m / plate.length_y_m]
    }

    /// Plate point (x, y), m, of continuous pixel coordinates (col, row).
    pub fn px_to_plate(&self, plate: &PlateGeometry, col: f64, row: f64) -> [f64; 2] {
        let [[c0, r0], [c1, r1]] = self.plate_corners_px;
        [(col - c0) / (c1 - c0) * plate.length_x_m, (row - r0) / (r1 - r0) * plate.length_y_m]
    }

    /// The 16 measurement points, continuous pixel coordinates.
    pub fn points(
        &self,
        plate: &PlateGeometry,
        patch_centres_m: &[[f64; 2]; N_PATCHES],
    ) -> [[f64; 2]; N_PATCHES] {
        match &self.points_px {
            Some(p) if p.len() == N_PATCHES => std::array::from_fn(|i| p[i]),
            _ => {
                std::array::from_fn(|i| self.plate_to_px(plate, patch_centres_m[i][0], patch_centres_m[i][1]))
            }
        }
    }

    /// The pixel (col, row) of each measurement point: floor of its coordinates.
    pub fn point_pixels(
        &self,
        plate: &PlateGeometry,
        patch_centres_m: &[[f64; 2]; N_PATCHES],
    ) -> [(usize, usize); N_PATCHES] {
        let pts = self.points(plate, patch_centres_m);
        std::array::from_fn(|i| {
            let c = pts[i][0].floor().clamp(0.0, self.width.saturating_sub(1) as f64);
            let r = pts[i][1].floor().clamp(0.0, self.height.saturating_sub(1) as f64);
            (c as usize, r as usize)
        })
    }

    /// The points of the default layout for `plate`.
    pub fn default_points(&self, plate: &PlateGeometry) -> [[f64; 2]; N_PATCHES] {
        self.points(plate, &default_patch_centres(plate))
    }
}

/// Which grid cells each pixel sees, separable per axis.
///
/// A pixel reads sum_j sum_i wy[r][j] wx[c][i] T[j, i] + (1 - fx fy) T_bg,
/// where wx, wy are the fractions of the pixel's width and height that fall
/// on each cell column and row (fx, fy their sums: the fraction on the
/// plate). This is the area average of the plate under the pixel, mixed by
/// area with the background where the pixel hangs over an edge.
#[derive(Debug, Clone)]
pub struct PixelFootprints {
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// For each pixel column, (cell column, fraction of the pixel width).
    pub col_weights: Vec<Vec<(usize, f64)>>,
    /// For each pixel row, (cell row, fraction of the pixel height).
    pub row_weights: Vec<Vec<(usize, f64)>>,
}

impl PixelFootprints {
    /// Footprints of every pixel of `mapping` on `grid`.
    pub fn new(mapping: &CameraMapping, plate: &PlateGeometry, grid: &Grid) -> Self {
        let [[c0, r0], [c1, r1]] = mapping.plate_corners_px;
        let axis = |n_px: u32, p0: f64, p1: f64, len: f64, h: f64, n: usize| -> Vec<Vec<(usize, f64)>> {
            let m_per_px = len / (p1 - p0); // signed: negative when mirrored
            (0..n_px)
                .map(|k| {
                    let a = (k as f64 - p0) * m_per_px;
                    let b = (k as f64 + 1.0 - p0) * m_per_px;
                    let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
                    let w = hi - lo;
                    axis_overlaps(lo.max(0.0), hi.min(len), h, n)
                        .into_iter()
                        .map(|(i, l)| (i, l / w))
                        .collect()
                })
                .collect()
        };
        Self {
            width: mapping.width as usize,
            height: mapping.height as usize,
            col_weights: axis(mapping.width, c0, c1, plate.length_x_m, grid.dx_m, grid.nx),
            row_weights: axis(mapping.height, r0, r1, plate.length_y_m, grid.dy_m, grid.ny),
        }
    }

    /// The noise-free image of a cell field (deg C), row-major H x W, into `out`.
    pub fn render(&self, grid: &Grid, field_c: &[f64], background_c: f64, out: &mut [f64]) {
        let mut row_mix = vec![0.0; grid.nx];
        for (r, rw) in self.row_weights.iter().enumerate() {
            let fy: f64 = rw.iter().map(|x| x.1).sum();
            row_mix.iter_mut().for_each(|v| *v = 0.0);
            for &(j, wy) in rw {
                let row = &field_c[j * grid.nx..(j + 1) * grid.nx];
                for (m, t) in row_mix.iter_mut().zip(row) {
                    *m += wy * t;
                }
            }
            for (c, cw) in self.col_weights.iter().enumerate() {
                let fx: f64 = cw.iter().map(|x| x.1).sum();
                let plate: f64 = cw.iter().map(|&(i, wx)| wx * row_mix[i]).sum();
                out[r * self.width + c] = plate + (1.0 - fx * fy) * background_c;
            }
        }
    }

    /// The linear functional (cell, weight) of one pixel, and its background fraction.
    pub fn pixel_functional(&self, grid: &Grid, col: usize, row: usize) -> (Vec<(usize, f64)>, f64) {
        let mut w = Vec::new();
        let fx: f64 = self.col_weights[col].iter().map(|x| x.1).sum();
        let mut fy = 0.0;
        for &(j, wy) in &self.row_weights[row] {
            fy += wy;
            for &(i, wx) in &self.col_weights[col] {
                w.push((grid.index(i, j), wx * wy));
            }
        }
        (w, 1.0 - fx * fy)
    }
}

/// The camera's behaviour: frame rate, noise, quantization, flat-field corrections.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraParams {
    /// Synthesize camera frames at all (a run without camera writes no `/camera` frames).
    pub enabled: bool,
    /// Image width W, pixels.
    pub width: u32,
    /// Image height H, pixels.
    pub height: u32,
    /// Pixel coordinates (col, row) of plate point (0, 0) and of (Lx, Ly)
    /// (see [`CameraMapping`]).
    pub plate_corners_px: [[f64; 2]; 2],
    /// The 16 measurement points, (col, row); default: the patch centres mapped.
    pub points_px: Option<Vec<[f64; 2]>>,
    /// New frames per second (FLIR Lepton: about 8.7).
    pub frame_rate_hz: f64,
    /// Standard deviation of the frame-time jitter, s (0: regular frames).
    pub frame_jitter_s: f64,
    /// Sensor noise standard deviation per pixel and frame, K.
    pub noise_std_k: f64,
    /// Constant bias of this session, K (a per-session offset).
    pub bias_k: f64,
    /// Quantization step, K (radiometric counts are 0.01 K).
    pub quantization_k: f64,
    /// Temperature read by pixels off the plate, deg C (default: ambient).
    pub background_c: Option<f64>,
    /// Period of automatic FFCs, s (0: none besides `ffc_times_s`).
    pub ffc_interval_s: f64,
    /// Time of the first automatic FFC, s (default: one period in).
    pub ffc_first_s: Option<f64>,
    /// Extra FFCs at these times, s.
    pub ffc_times_s: Vec<f64>,
    /// How long frames stay frozen during an FFC, s.
    pub ffc_duration_s: f64,
    /// How long before an FFC the 'imminent' flag is raised, s.
    pub ffc_imminent_s: f64,
    /// Standard deviation of the offset step after each FFC, K.
    pub ffc_offset_step_std_k: f64,
    /// Whether frames carry telemetry (flag bit 3).
    pub telemetry: bool,
}

impl Default for CameraParams {
    fn default() -> Self {
        Self {
            enabled: true,
            width: 80,
            height: 60,
            plate_corners_px: CameraMapping::default().plate_corners_px,
            points_px: None,
            frame_rate_hz: 8.7,
            frame_jitter_s: 0.0,
            noise_std_k: 0.05,
            bias_k: 0.0,
            quantization_k: 0.01,
            background_c: None,
            ffc_interval_s: 180.0,
            ffc_first_s: None,
            ffc_times_s: Vec::new(),
            ffc_duration_s: 0.5,
            ffc_imminent_s: 2.0,
            ffc_offset_step_std_k: 0.05,
            telemetry: true,
        }
    }
}

impl CameraParams {
    /// How the camera sees the plate.
    pub fn mapping(&self) -> CameraMapping {
        CameraMapping {
            width: self.width,
            height: self.height,
            plate_corners_px: self.plate_corners_px,
            points_px: self.points_px.clone(),
        }
    }

    /// Sets the mapping (from a parameter file or a recording).
    pub fn set_mapping(&mut self, m: &CameraMapping) {
        self.width = m.width;
        self.height = m.height;
        self.plate_corners_px = m.plate_corners_px;
        self.points_px = m.points_px.clone();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_plate_renders_uniform_and_background_mixes_by_area() {
        let plate = PlateGeometry::default();
        let grid = Grid::new(&plate, 13, 17);
        // Corners on fractional pixels so that edge pixels are partly on the plate.
        let m = CameraMapping {
            width: 20,
            height: 10,
            plate_corners_px: [[2.5, 8.25], [17.5, 1.25]],
            points_px: None,
        };
        let fp = PixelFootprints::new(&m, &plate, &grid);
        let field = vec![30.0; grid.n_cells()];
        let mut img = vec![0.0; 200];
        fp.render(&grid, &field, 20.0, &mut img);
        // Pixel (2, 5): half of it (in x) is on the plate.
        assert!((img[5 * 20 + 2] - 25.0).abs() < 1e-12, "{}", img[5 * 20 + 2]);
        // Pixel (10, 1): a quarter of its height (rows 1.25..2) is on the plate.
        assert!((img[20 + 10] - (0.75 * 30.0 + 0.25 * 20.0)).abs() < 1e-12);
        assert!((img[4 * 20 + 10] - 30.0).abs() < 1e-12);
        assert!((img[0] - 20.0).abs() < 1e-12);
    }

    #[test]
    fn mirrored_mapping_round_trips_and_points_follow_the_floor_rule() {
        let plate = PlateGeometry::default();
        let m = CameraMapping::default();
        let p = m.plate_to_px(&plate, 0.0125, 0.0125);
        assert_eq!(p, [20.5, 51.5]);
        let back = m.px_to_plate(&plate, p[0], p[1]);
        assert!((back[0] - 0.0125).abs() < 1e-15 && (back[1] - 0.0125).abs() < 1e-15);
        let pix = m.point_pixels(&plate, &default_patch_centres(&plate));
        assert_eq!(pix[0], (20, 51));
        assert_eq!(pix[15], (59, 12));
    }

    #[test]
    fn pixel_reads_the_area_average_of_a_linear_field() {
        let plate = PlateGeometry::default();
        let grid = Grid::new(&plate, 104, 104); // two cells per pixel: the average is exact
        let m = CameraMapping::default();
        let fp = PixelFootprints::new(&m, &plate, &grid);
        let mut field = vec![0.0; grid.n_cells()];
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                field[grid.index(i, j)] = 1000.0 * grid.cell_centre_m(i, j)[0];
            }
        }
        let mut img = vec![0.0; 80 * 60];
        fp.render(&grid, &field, 0.0, &mut img);
        // Pixel column 40 spans x in [(40-14)/52, (41-14)/52] * 0.1 m.
        let centre_x = (40.5 - 14.0) / 52.0 * 0.1;
        assert!((img[30 * 80 + 40] - 1000.0 * centre_x).abs() < 1e-9);
    }
}
