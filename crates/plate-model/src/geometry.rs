//! Plate geometry, the cell-centred grid and exact rectangle overlaps.

use serde::{Deserialize, Serialize};

/// The plate: a rectangle [0, Lx] x [0, Ly] of uniform thickness.
///
/// The origin is the corner nearest patch 0; x grows toward patch 3 and y
/// toward patch 12 (spec/recording.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlateGeometry {
    /// Length along x, m.
    pub length_x_m: f64,
    /// Length along y, m.
    pub length_y_m: f64,
    /// Thickness, m.
    pub thickness_m: f64,
}

impl Default for PlateGeometry {
    /// The PHELP plate: 100 x 100 x 3 mm.
    fn default() -> Self {
        Self { length_x_m: 0.1, length_y_m: 0.1, thickness_m: 0.003 }
    }
}

impl PlateGeometry {
    /// Top-face area, m^2.
    pub fn area_m2(&self) -> f64 {
        self.length_x_m * self.length_y_m
    }
}

/// An axis-aligned rectangle in plate coordinates, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rect {
    /// Lower x edge, m.
    pub x_min_m: f64,
    /// Upper x edge, m.
    pub x_max_m: f64,
    /// Lower y edge, m.
    pub y_min_m: f64,
    /// Upper y edge, m.
    pub y_max_m: f64,
}

impl Rect {
    /// The rectangle of size (w, h) centred at (x, y).
    pub fn centred(centre_m: [f64; 2], size_m: [f64; 2]) -> Self {
        Self {
            x_min_m: centre_m[0] - 0.5 * size_m[0],
            x_max_m: centre_m[0] + 0.5 * size_m[0],
            y_min_m: centre_m[1] - 0.5 * size_m[1],
            y_max_m: centre_m[1] + 0.5 * size_m[1],
        }
    }

    /// Area, m^2.
    pub fn area_m2(&self) -> f64 {
        (self.x_max_m - self.x_min_m) * (self.y_max_m - self.y_min_m)
    }
}

/// Length of the overlap of the intervals [a0, a1] and [b0, b1] (0 if disjoint).
pub fn overlap_1d(a0: f64, a1: f64, b0: f64, b1: f64) -> f64 {
    (a1.min(b1) - a0.max(b0)).max(0.0)
}

/// A uniform cell-centred grid of nx x ny cells over the plate.
///
/// Cell (i, j) (column i along x, row j along y) has index `j * nx + i` and is
/// centred at x = (i + 0.5) dx, y = (j + 0.5) dy: the `/field` layout of
/// spec/recording.md.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
    /// Cell width, m.
    pub dx_m: f64,
    /// Cell height, m.
    pub dy_m: f64,
}

impl Grid {
    /// The nx x ny grid over `plate`. Both counts must be at least 1
    /// (checked by scenario validation; here a 0 is raised to 1).
    pub fn new(plate: &PlateGeometry, nx: usize, ny: usize) -> Self {
        let (nx, ny) = (nx.max(1), ny.max(1));
        Self { nx, ny, dx_m: plate.length_x_m / nx as f64, dy_m: plate.length_y_m / ny as f64 }
    }

    /// Number of cells.
    pub fn n_cells(&self) -> usize {
        self.nx * self.ny
    }

    /// Area of one cell, m^2.
    pub fn cell_area_m2(&self) -> f64 {
        self.dx_m * self.dy_m
    }

    /// Linear index of cell (i, j).
    pub fn index(&self, i: usize, j: usize) -> usize {
        j * self.nx + i
    }

    /// Centre of cell (i, j), m.
    pub fn cell_centre_m(&self, i: usize, j: usize) -> [f64; 2] {
        [(i as f64 + 0.5) * self.dx_m, (j as f64 + 0.5) * self.dy_m]
    }

    /// The cells a rectangle overlaps, with the exact overlap area of each, m^2.
    ///
    /// Summed, the areas equal the part of the rectangle that lies on the
    /// plate, on any grid: this is what makes every patch inject exactly its
    /// power whatever the resolution.
    pub fn overlap_cells(&self, rect: &Rect) -> Vec<(usize, f64)> {
        let cols = axis_overlaps(rect.x_min_m, rect.x_max_m, self.dx_m, self.nx);
        let rows = axis_overlaps(rect.y_min_m, rect.y_max_m, self.dy_m, self.ny);
        let mut out = Vec::with_capacity(cols.len() * rows.len());
        for &(j, wy) in &rows {
            for &(i, wx) in &cols {
                out.push((self.index(i, j), wx * wy));
            }
        }
        out
    }

    /// Bilinear interpolation of a cell-centred field at (x, y), m. Outside
    /// the outermost centres the nearest centre value is held (the field is
    /// flat there to second order under insulated edges).
    pub fn interpolate(&self, field: &[f64], x_m: f64, y_m: f64) -> f64 {
        self.interpolation_weights(x_m, y_m).iter().map(|&(i, w)| w * field[i]).sum()
    }

    /// The bilinear interpolation at (x, y) as (cell, weight) pairs, the
    /// weights summing to 1 (a cell appears once even where the stencil
    /// collapses at the edges).
    pub fn interpolation_weights(&self, x_m: f64, y_m: f64) -> Vec<(usize, f64)> {
        let (i0, i1, tx) = axis_interp(x_m, self.dx_m, self.nx);
        let (j0, j1, ty) = axis_interp(y_m, self.dy_m, self.ny);
        let mut out: Vec<(usize, f64)> = Vec::with_capacity(4);
        for (i, j, w) in [
            (i0, j0, (1.0 - tx) * (1.0 - ty)),
            (i1, j0, tx * (1.0 - ty)),
            (i0, j1, (1.0 - tx) * ty),
            (i1, j1, tx * ty),
        ] {
            let idx = self.index(i, j);
            match out.iter_mut().find(|e| e.0 == idx) {
                Some(e) => e.1 += w,
                None => out.push((idx, w)),
            }
        }
        out
    }
}

/// Overlap lengths of [lo, hi] with the n cells of width h along one axis.
pub fn axis_overlaps(lo: f64, hi: f64, h: f64, n: usize) -> Vec<(usize, f64)> {
    if hi <= lo || n == 0 {
        return Vec::new();
    }
    let first = ((lo / h).floor().max(0.0) as usize).min(n - 1);
    let last = (((hi / h).ceil().max(1.0) as usize) - 1).min(n - 1);
    (first..=last)
        .filter_map(|i| {
            let w = overlap_1d(lo, hi, i as f64 * h, (i + 1) as f64 * h);
            (w > 0.0).then_some((i, w))
        })
        .collect()
}

fn axis_interp(x: f64, h: f64, n: usize) -> (usize, usize, f64) {
    let s = x / h - 0.5;
    if n == 1 || s.is_nan() || s <= 0.0 {
        return (0, 0, 0.0);
    }
    let i0 = s.floor() as usize;
    if i0 >= n - 1 {
        return (n - 1, n - 1, 0.0);
    }
    (i0, i0 + 1, s - i0 as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patch_overlap_areas_sum_to_patch_area_on_any_grid() {
        let plate = PlateGeometry::default();
        let rect = Rect::centred([0.0125, 0.0375], [0.015, 0.015]);
        for n in [1, 3, 7, 13, 40, 80, 97] {
            let g = Grid::new(&plate, n, n + 3);
            let total: f64 = g.overlap_cells(&rect).iter().map(|c| c.1).sum();
            assert!((total - rect.area_m2()).abs() < 1e-15, "grid {n}: {total}");
        }
    }

    #[test]
    fn overlap_clips_to_the_plate() {
        let plate = PlateGeometry::default();
        let g = Grid::new(&plate, 10, 10);
        let rect = Rect::centred([0.0, 0.0], [0.02, 0.02]);
        let total: f64 = g.overlap_cells(&rect).iter().map(|c| c.1).sum();
        assert!((total - 1e-4).abs() < 1e-15);
    }

    #[test]
    fn interpolation_reproduces_linear_fields() {
        let plate = PlateGeometry::default();
        let g = Grid::new(&plate, 8, 5);
        let mut f = vec![0.0; g.n_cells()];
        for j in 0..g.ny {
            for i in 0..g.nx {
                let [x, y] = g.cell_centre_m(i, j);
                f[g.index(i, j)] = 3.0 * x - 2.0 * y + 1.0;
            }
        }
        let v = g.interpolate(&f, 0.0437, 0.0611);
        assert!((v - (3.0 * 0.0437 - 2.0 * 0.0611 + 1.0)).abs() < 1e-12);
    }
}
