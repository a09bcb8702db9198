//! Assembly of the [`Operator`] from the rig's parameters on a grid: the
//! capacities, the conductance stencil, losses, sink coupling and input
//! matrix described on [`Operator`].

use std::sync::Arc;

use faer::Side;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, SymmetricOrdering, factorize_symbolic_cholesky,
};
use plate_model::{ActuatorModel, Grid, N_PATCHES, Rect, RigParams, Sink};

use super::{InputMatrix, Operator, SinkNode, Stiffness};
use crate::error::{SolverError, finite, non_negative, positive};

fn check_rect(name: &str, r: &Rect) -> Result<(), SolverError> {
    finite(format!("{name}.x_min_m"), r.x_min_m)?;
    finite(format!("{name}.x_max_m"), r.x_max_m)?;
    finite(format!("{name}.y_min_m"), r.y_min_m)?;
    finite(format!("{name}.y_max_m"), r.y_max_m)?;
    Ok(())
}

impl Operator {
    /// Assembles the operator for `params` on `grid`.
    ///
    /// Fails with a typed error on non-physical parameters (non-positive
    /// conductivity, density, specific heat, thickness or sink capacity,
    /// negative losses or conductances, non-finite values), on a grid that
    /// does not span the plate, and on a patch that misses the plate.
    ///
    /// ```
    /// use plate_model::{Grid, RigParams};
    /// use plate_solver::Operator;
    /// let rig = RigParams::default();
    /// let op = Operator::new(&rig, &Grid::new(&rig.plate, 40, 40)).unwrap();
    /// assert_eq!(op.n_states(), 1600);
    /// ```
    pub fn new(params: &RigParams, grid: &Grid) -> Result<Self, SolverError> {
        let plate = &params.plate;
        let lx = positive("plate.length_x_m", plate.length_x_m)?;
        let ly = positive("plate.length_y_m", plate.length_y_m)?;
        let d = positive("plate.thickness_m", plate.thickness_m)?;
        let (nx, ny) = (grid.nx, grid.ny);
        let (dx, dy) = (grid.dx_m, grid.dy_m);
        let spans = |n: usize, h: f64, l: f64| n > 0 && h > 0.0 && ((n as f64 * h) - l).abs() <= 1e-9 * l;
        if !spans(nx, dx, lx) || !spans(ny, dy, ly) {
            return Err(SolverError::GridMismatch {
                nx,
                ny,
                dx_m: dx,
                dy_m: dy,
                length_x_m: lx,
                length_y_m: ly,
            });
        }
        // A short list would repeat its last entry (PerPatch::get): refuse it
        // here too, for rigs that did not come through scenario validation.
        let p = &params.patches;
        let lists = [
            ("patches.gain_w", Some(&p.gain_w)),
            ("patches.gain_cooling_w", p.gain_cooling_w.as_ref()),
            ("patches.sink_conductance_w_per_m2_k", Some(&p.sink_conductance_w_per_m2_k)),
            ("patches.joule_w_at_full_duty", Some(&p.joule_w_at_full_duty)),
        ];
        for (name, list) in lists {
            if let Some(found) = list.and_then(|l| l.len_given()).filter(|&n| n != N_PATCHES) {
                return Err(SolverError::PerPatchLength { name, found });
            }
        }
        let mat = &params.material;
        let k0 = positive("material.conductivity_w_per_m_k", mat.conductivity_w_per_m_k)?;
        let rho = positive("material.density_kg_per_m3", mat.density_kg_per_m3)?;
        let cp = positive("material.specific_heat_j_per_kg_k", mat.specific_heat_j_per_kg_k)?;
        let h_face = non_negative("losses.loss_w_per_m2_k", params.losses.loss_w_per_m2_k)?;
        let h_edge = non_negative("losses.edge_loss_w_per_m2_k", params.losses.edge_loss_w_per_m2_k)?;
        let ambient_c = finite("losses.ambient_c", params.losses.ambient_c)?;
        let (sink_node, constant_sink_c) = match params.sink {
            Sink::Constant { temperature_c } => (None, finite("sink.temperature_c", temperature_c)?),
            Sink::Lumped { capacity_j_per_k, conductance_to_ambient_w_per_k, initial_c } => {
                if let Some(t) = initial_c {
                    finite("sink.initial_c", t)?;
                }
                let node = SinkNode {
                    capacity_j_per_k: positive("sink.capacity_j_per_k", capacity_j_per_k)?,
                    to_ambient_w_per_k: non_negative(
                        "sink.conductance_to_ambient_w_per_k",
                        conductance_to_ambient_w_per_k,
                    )?,
                    initial_c,
                };
                (Some(node), ambient_c)
            }
        };

        let n_cells = nx * ny;
        let n_states = n_cells + usize::from(sink_node.is_some());
        let cell_area = dx * dy;

        // Cell conductivity: series mix with each region by covered fraction.
        let mut k_cell = vec![k0; n_cells];
        for (r, region) in mat.regions.iter().enumerate() {
            let kr = positive(
                format!("material.regions[{r}].conductivity_w_per_m_k"),
                region.conductivity_w_per_m_k,
            )?;
            let rect = region.rect();
            check_rect(&format!("material.regions[{r}]"), &rect)?;
            for (c, a) in grid.overlap_cells(&rect) {
                let f = (a / cell_area).clamp(0.0, 1.0);
                k_cell[c] = 1.0 / ((1.0 - f) / k_cell[c] + f / kr);
            }
        }

        // Patches: overlaps, injection weights, sink conductances.
        let patches = &params.patches;
        let size = patches.size_m;
        positive("patches.size_m[0]", size[0])?;
        positive("patches.size_m[1]", size[1])?;
        let rects = patches.rects(plate);
        let mut patch_cells = Vec::with_capacity(N_PATCHES);
        let mut patch_area_m2 = [0.0; N_PATCHES];
        let mut sink_g = vec![0.0; n_cells];
        for (p, rect) in rects.iter().enumerate() {
            check_rect(&format!("patches.centres_m[{p}]"), rect)?;
            let cells = grid.overlap_cells(rect);
            let area: f64 = cells.iter().map(|c| c.1).sum();
            if cells.is_empty() || area <= 0.0 {
                return Err(SolverError::PatchOffPlate { patch: p });
            }
            let g_total_w_per_k = match patches.actuator {
                ActuatorModel::Linear => {
                    let g = non_negative(
                        format!("patches.sink_conductance_w_per_m2_k[{p}]"),
                        patches.sink_conductance_w_per_m2_k.get(p),
                    )?;
                    g * rect.area_m2()
                }
                ActuatorModel::Peltier(pp) => {
                    non_negative("patches.actuator.conductance_w_per_k", pp.conductance_w_per_k)?
                }
            };
            // Per footprint area, so a patch hanging off the plate conducts
            // only through the part that touches it.
            let g_per_m2 = g_total_w_per_k / rect.area_m2();
            for &(c, a) in &cells {
                sink_g[c] += g_per_m2 * a;
            }
            patch_area_m2[p] = area;
            patch_cells.push(cells);
        }

        // Losses to ambient: faces, and edges through the half cell.
        let mut ambient_g = vec![h_face * cell_area; n_cells];
        if h_edge > 0.0 {
            let robin = |len: f64, half: f64, k: f64| 1.0 / (1.0 / (h_edge * d * len) + half / (k * d * len));
            for j in 0..ny {
                for i in 0..nx {
                    let c = grid.index(i, j);
                    let k = k_cell[c];
                    if i == 0 {
                        ambient_g[c] += robin(dy, 0.5 * dx, k);
                    }
                    if i == nx - 1 {
                        ambient_g[c] += robin(dy, 0.5 * dx, k);
                    }
                    if j == 0 {
                        ambient_g[c] += robin(dx, 0.5 * dy, k);
                    }
                    if j == ny - 1 {
                        ambient_g[c] += robin(dx, 0.5 * dy, k);
                    }
                }
            }
        }

        // Stiffness, column by column (symmetric, both triangles).
        let face = |ka: f64, kb: f64, len: f64, dist: f64| 2.0 * d * len / (dist * (1.0 / ka + 1.0 / kb));
        let mut cols: Vec<Vec<(usize, f64)>> = vec![Vec::with_capacity(6); n_states];
        let sink_idx = n_cells;
        for j in 0..ny {
            for i in 0..nx {
                let c = grid.index(i, j);
                let mut diag = ambient_g[c] + sink_g[c];
                let push = |other: usize, g: f64, col: &mut Vec<(usize, f64)>| {
                    col.push((other, -g));
                    g
                };
                let col = &mut cols[c];
                if j > 0 {
                    let o = grid.index(i, j - 1);
                    diag += push(o, face(k_cell[c], k_cell[o], dx, dy), col);
                }
                if i > 0 {
                    let o = grid.index(i - 1, j);
                    diag += push(o, face(k_cell[c], k_cell[o], dy, dx), col);
                }
                col.push((c, 0.0)); // diagonal placeholder, filled below
                if i + 1 < nx {
                    let o = grid.index(i + 1, j);
                    diag += push(o, face(k_cell[c], k_cell[o], dy, dx), col);
                }
                if j + 1 < ny {
                    let o = grid.index(i, j + 1);
                    diag += push(o, face(k_cell[c], k_cell[o], dx, dy), col);
                }
                if sink_node.is_some() && sink_g[c] > 0.0 {
                    col.push((sink_idx, -sink_g[c]));
                }
                if let Some(e) = col.iter_mut().find(|e| e.0 == c) {
                    e.1 = diag;
                }
            }
        }
        if let Some(node) = sink_node {
            let col = &mut cols[sink_idx];
            let mut diag = node.to_ambient_w_per_k;
            for (c, &g) in sink_g.iter().enumerate() {
                if g > 0.0 {
                    col.push((c, -g));
                    diag += g;
                }
            }
            col.push((sink_idx, diag));
        }
        let mut col_ptr = Vec::with_capacity(n_states + 1);
        let mut row_idx = Vec::new();
        let mut values = Vec::new();
        let mut diag_pos = Vec::with_capacity(n_states);
        col_ptr.push(0);
        for (j, col) in cols.iter().enumerate() {
            for &(i, v) in col {
                if i == j {
                    diag_pos.push(row_idx.len());
                }
                row_idx.push(i);
                values.push(v);
            }
            col_ptr.push(row_idx.len());
        }
        let stiffness = Stiffness { n: n_states, col_ptr, row_idx, values, diag_pos };

        let rho_c_d = rho * cp * d;
        let mut capacity = vec![rho_c_d * cell_area; n_states];
        if let Some(node) = sink_node {
            capacity[sink_idx] = node.capacity_j_per_k;
        }

        // Input matrix B.
        let mut b_col_ptr = vec![0usize];
        let mut b_rows = Vec::new();
        let mut b_vals = Vec::new();
        for (p, cells) in patch_cells.iter().enumerate() {
            for &(c, a) in cells {
                b_rows.push(c);
                b_vals.push(a / patch_area_m2[p]);
            }
            b_col_ptr.push(b_rows.len());
        }
        for (c, &g) in ambient_g.iter().enumerate() {
            if g > 0.0 {
                b_rows.push(c);
                b_vals.push(g);
            }
        }
        if let Some(node) = sink_node {
            if node.to_ambient_w_per_k > 0.0 {
                b_rows.push(sink_idx);
                b_vals.push(node.to_ambient_w_per_k);
            }
            b_col_ptr.push(b_rows.len());
            b_rows.push(sink_idx);
            b_vals.push(1.0);
        } else {
            b_col_ptr.push(b_rows.len());
            for (c, &g) in sink_g.iter().enumerate() {
                if g > 0.0 {
                    b_rows.push(c);
                    b_vals.push(g);
                }
            }
        }
        b_col_ptr.push(b_rows.len());
        let input = InputMatrix { col_ptr: b_col_ptr, row_idx: b_rows, values: b_vals };

        let mut gershgorin_bound = 0.0f64;
        for j in 0..n_states {
            let (a, b) = (stiffness.col_ptr[j], stiffness.col_ptr[j + 1]);
            let row_abs: f64 = stiffness.values[a..b].iter().map(|v| v.abs()).sum();
            gershgorin_bound = gershgorin_bound.max(row_abs / capacity[j]);
        }

        let symbolic = factorize_symbolic_cholesky(
            stiffness.symbolic(),
            Side::Lower,
            SymmetricOrdering::Amd,
            CholeskySymbolicParams::default(),
        )
        .map_err(|e| SolverError::LinearAlgebra(format!("symbolic Cholesky: {e:?}")))?;

        Ok(Self {
            grid: *grid,
            thickness_m: d,
            n_cells,
            n_states,
            capacity: Arc::new(capacity),
            stiffness: Arc::new(stiffness),
            input,
            patch_cells,
            patch_area_m2,
            ambient_g,
            sink_g,
            sink_node,
            ambient_c,
            constant_sink_c,
            gershgorin_bound,
            symbolic: Arc::new(symbolic),
        })
    }
}
