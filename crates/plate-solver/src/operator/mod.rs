//! Finite-volume assembly of the plate model: C dT/dt = -K T + B w.
//!
//! Cell-centred finite volumes on the model's [`Grid`] (design.md,
//! "Discretization"): the thickness-averaged heat equation integrated over
//! each cell gives one ODE per cell temperature, plus one for the lumped heat
//! sink when there is one.

use std::sync::Arc;

use faer::sparse::linalg::cholesky::SymbolicCholesky;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use plate_model::{Grid, N_PATCHES};

use crate::error::{SolverError, check_len, finite};

mod assemble;

// The input vector's layout is the model's (plate-model, beside its builder).
pub use plate_model::{INPUT_AMBIENT, INPUT_SINK, N_INPUTS};

/// A linear functional of the state, `sum_k weight_k * state[index_k]`, as
/// (state index, weight) pairs: a point probe, a patch mean, a camera pixel.
pub type Functional = Vec<(usize, f64)>;

/// The symmetric stiffness matrix K in compressed-column form (both
/// triangles stored, rows sorted, the diagonal always present).
#[derive(Debug, Clone)]
pub(crate) struct Stiffness {
    pub n: usize,
    pub col_ptr: Vec<usize>,
    pub row_idx: Vec<usize>,
    pub values: Vec<f64>,
    /// Position of the diagonal entry of each column in `values`.
    pub diag_pos: Vec<usize>,
}

impl Stiffness {
    fn symbolic(&self) -> SymbolicSparseColMatRef<'_, usize> {
        SymbolicSparseColMatRef::new_checked(self.n, self.n, &self.col_ptr, None, &self.row_idx)
    }

    /// y = K x (K is symmetric: column j is also row j, so this gathers).
    pub fn apply(&self, x: &[f64], y: &mut [f64]) {
        for (j, yj) in y.iter_mut().enumerate() {
            let (a, b) = (self.col_ptr[j], self.col_ptr[j + 1]);
            let mut acc = 0.0;
            for (&i, &v) in self.row_idx[a..b].iter().zip(&self.values[a..b]) {
                acc += v * x[i];
            }
            *yj = acc;
        }
    }
}

/// The input matrix B (n x 18) in compressed-column form.
#[derive(Debug, Clone)]
struct InputMatrix {
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    values: Vec<f64>,
}

impl InputMatrix {
    fn column(&self, k: usize) -> (&[usize], &[f64]) {
        let (a, b) = (self.col_ptr[k], self.col_ptr[k + 1]);
        (&self.row_idx[a..b], &self.values[a..b])
    }
}

/// The lumped sink node's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
struct SinkNode {
    capacity_j_per_k: f64,
    to_ambient_w_per_k: f64,
    initial_c: Option<f64>,
}

/// Heat flows of a state, W (for energy-balance checks and reports).
///
/// Signs: each flow is positive in the direction its name gives.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HeatFlows {
    /// Heat pumped into the plate by the 16 patches, sum of w[0..16].
    pub patches_to_plate_w: f64,
    /// Plate to ambient through the faces and the edges.
    pub plate_to_ambient_w: f64,
    /// Plate to the sink through the modules.
    pub plate_to_sink_w: f64,
    /// Lumped sink node to ambient (0 with a constant sink).
    pub sink_to_ambient_w: f64,
    /// External heat into the lumped sink node, `w[17]` (0 with a constant sink).
    pub into_sink_node_w: f64,
    /// Whether the sink is a lumped node (part of the system's energy).
    pub lumped_sink: bool,
}

impl HeatFlows {
    /// d/dt of the plate's heat content, W.
    pub fn plate_rate_w(&self) -> f64 {
        self.patches_to_plate_w - self.plate_to_ambient_w - self.plate_to_sink_w
    }

    /// d/dt of [`Operator::total_energy_j`], W: the plate alone with a
    /// constant sink, plate plus sink node with a lumped one.
    pub fn total_rate_w(&self) -> f64 {
        if self.lumped_sink {
            self.patches_to_plate_w + self.into_sink_node_w - self.plate_to_ambient_w - self.sink_to_ambient_w
        } else {
            self.plate_rate_w()
        }
    }
}

/// The semi-discrete plate model  C dT/dt = -K T + B w.
///
/// States are the nx*ny cell temperatures (deg C, cell (i, j) at index
/// `j*nx + i` as in [`Grid`]) followed, with [`Sink::Lumped`](plate_model::Sink::Lumped), by the sink
/// node's temperature. C is diagonal (J/K), K symmetric positive
/// semi-definite (W/K), and B (n x 18) maps the input vector
/// w = [P_0..P_15 (W into the plate), T_amb (deg C), sink input] to heat
/// sources (W), where the sink input is the sink temperature (deg C) with
/// a constant sink and the heat into the sink node (W) with a lumped one.
///
/// Assembly (design.md):
/// - C_i = rho c d dx dy; the sink node's C is its capacity.
/// - Conduction: 5-point stencil, face conductance k_f d L_face / h with
///   the harmonic mean k_f = 2 k_a k_b / (k_a + k_b) of the two cells.
///   A cell's k is the material's, mixed in series (1/k = (1-f)/k + f/k_r)
///   with each conductivity region by covered fraction f, regions applied
///   in order so that later ones win where they overlap.
/// - Face loss h dx dy to ambient.
/// - Edge (Robin) loss on boundary cells: h_e d L_edge in series with the
///   half-cell conduction resistance (h/2)/(k d L_edge), the second-order
///   cell-centred Robin condition (it equals h_e d L_edge to within
///   h_e h / 2k, 1e-4 for the rig).
/// - Plate-sink conductance g_p * area(cell ∩ patch p) (the Peltier
///   actuator model replaces g_p A_p by its module conductance K_m),
///   to a fixed-temperature sink or to the sink node.
/// - Patch p injects `w[p]` distributed by area(cell ∩ patch)/A_p with A_p
///   the patch's area on the plate, so each patch injects exactly its
///   power on any grid.
///
/// The operator holds the symbolic Cholesky factorization of K + a C
/// (computed once; every stepper shares it).
#[derive(Debug, Clone)]
pub struct Operator {
    grid: Grid,
    thickness_m: f64,
    n_cells: usize,
    n_states: usize,
    capacity: Arc<Vec<f64>>,
    stiffness: Arc<Stiffness>,
    input: InputMatrix,
    /// Overlap (cell, area m^2) of each patch with the plate.
    patch_cells: Vec<Vec<(usize, f64)>>,
    /// Area of each patch on the plate, m^2.
    patch_area_m2: [f64; N_PATCHES],
    /// Conductance of each cell to ambient (faces + edges), W/K.
    ambient_g: Vec<f64>,
    /// Conductance of each cell to the sink, W/K.
    sink_g: Vec<f64>,
    sink_node: Option<SinkNode>,
    ambient_c: f64,
    constant_sink_c: f64,
    /// Upper bound on the spectral radius of C^-1 K (Gershgorin), 1/s.
    gershgorin_bound: f64,
    symbolic: Arc<SymbolicCholesky<usize>>,
}

impl Operator {
    /// The grid the operator was assembled on.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// Plate thickness, m.
    pub fn thickness_m(&self) -> f64 {
        self.thickness_m
    }

    /// Number of states: cells, plus one for a lumped sink node.
    pub fn n_states(&self) -> usize {
        self.n_states
    }

    /// Number of cells, nx*ny.
    pub fn n_cells(&self) -> usize {
        self.n_cells
    }

    /// Index of the sink node's state (the last one), if the sink is lumped.
    pub fn sink_index(&self) -> Option<usize> {
        self.sink_node.map(|_| self.n_cells)
    }

    /// The diagonal of C, J/K per state.
    pub fn capacity_j_per_k(&self) -> &[f64] {
        &self.capacity
    }

    /// K as a faer sparse matrix (both triangles stored), W/K.
    pub fn stiffness(&self) -> SparseColMatRef<'_, usize, f64> {
        SparseColMatRef::new(self.stiffness.symbolic(), &self.stiffness.values)
    }

    /// y = K x. Both slices must have `n_states()` entries.
    pub fn apply_stiffness(&self, x: &[f64], y: &mut [f64]) -> Result<(), SolverError> {
        check_len("apply_stiffness x", self.n_states, x.len())?;
        check_len("apply_stiffness y", self.n_states, y.len())?;
        self.stiffness.apply(x, y);
        Ok(())
    }

    /// An upper bound on the largest eigenvalue of C^-1 K (Gershgorin's
    /// row-sum bound), 1/s: explicit Euler is stable for dt < 2 / bound.
    pub fn spectral_bound_per_s(&self) -> f64 {
        self.gershgorin_bound
    }

    /// The states' temperatures at rest with the rig's parameter-file
    /// values: every cell at ambient, the sink node at its initial
    /// temperature (default ambient).
    pub fn initial_state(&self) -> Vec<f64> {
        let mut s = vec![self.ambient_c; self.n_states];
        if let Some(node) = self.sink_node {
            s[self.n_cells] = node.initial_c.unwrap_or(self.ambient_c);
        }
        s
    }

    /// The input vector with all patches off and the parameter file's
    /// ambient and (constant) sink temperature; 0 W into a lumped sink.
    pub fn rest_inputs(&self) -> [f64; N_INPUTS] {
        let mut w = [0.0; N_INPUTS];
        w[INPUT_AMBIENT] = self.ambient_c;
        w[INPUT_SINK] = if self.sink_node.is_some() { 0.0 } else { self.constant_sink_c };
        w
    }

    /// Column `k` of B as (state index, value) slices.
    pub fn input_column(&self, k: usize) -> Option<(&[usize], &[f64])> {
        (k < N_INPUTS).then(|| self.input.column(k))
    }

    /// out = B w, W per state. `out` must have `n_states()` entries.
    pub fn source_into(&self, w: &[f64; N_INPUTS], out: &mut [f64]) -> Result<(), SolverError> {
        check_len("source_into out", self.n_states, out.len())?;
        self.source_into_unchecked(w, out);
        Ok(())
    }

    pub(crate) fn source_into_unchecked(&self, w: &[f64; N_INPUTS], out: &mut [f64]) {
        out.fill(0.0);
        for (k, &wk) in w.iter().enumerate() {
            if wk != 0.0 {
                let (rows, vals) = self.input.column(k);
                for (&r, &v) in rows.iter().zip(vals) {
                    out[r] += v * wk;
                }
            }
        }
    }

    /// The cells patch `p` covers, with the area of each overlap, m^2.
    pub fn patch_cells(&self, p: usize) -> Option<&[(usize, f64)]> {
        self.patch_cells.get(p).map(|v| v.as_slice())
    }

    /// Area-weighted mean temperature of the cells under patch `p`, deg C
    /// (NaN for p >= 16 or a state of the wrong length).
    pub fn patch_mean(&self, state: &[f64], p: usize) -> f64 {
        match self.patch_cells.get(p) {
            Some(cells) if state.len() == self.n_states => {
                cells.iter().map(|&(c, a)| a * state[c]).sum::<f64>() / self.patch_area_m2[p]
            }
            _ => f64::NAN,
        }
    }

    /// [`Operator::patch_mean`] as a functional.
    pub fn patch_mean_functional(&self, p: usize) -> Option<Functional> {
        self.patch_cells
            .get(p)
            .map(|cells| cells.iter().map(|&(c, a)| (c, a / self.patch_area_m2[p])).collect())
    }

    /// Bilinear interpolation of the cell values at (x, y), m, as a
    /// functional: the same weights as [`Grid::interpolate`].
    pub fn point_functional(&self, x_m: f64, y_m: f64) -> Functional {
        self.grid.interpolation_weights(x_m, y_m)
    }

    /// The temperature of the sink, deg C: `w[17]` with a constant sink, the
    /// node's state with a lumped one.
    pub fn sink_temperature(&self, state: &[f64], w: &[f64; N_INPUTS]) -> f64 {
        match self.sink_node {
            Some(_) => state.get(self.n_cells).copied().unwrap_or(f64::NAN),
            None => w[INPUT_SINK],
        }
    }

    /// Heat content sum_i C_i T_i, J (relative to 0 deg C), including the
    /// sink node when it is lumped.
    pub fn total_energy_j(&self, state: &[f64]) -> f64 {
        self.capacity.iter().zip(state).map(|(c, t)| c * t).sum()
    }

    /// The heat flows of `state` under inputs `w`, W.
    pub fn heat_flows(&self, state: &[f64], w: &[f64; N_INPUTS]) -> HeatFlows {
        let t_amb = w[INPUT_AMBIENT];
        let t_sink = self.sink_temperature(state, w);
        let mut f = HeatFlows {
            patches_to_plate_w: w[..N_PATCHES].iter().sum(),
            lumped_sink: self.sink_node.is_some(),
            ..HeatFlows::default()
        };
        for c in 0..self.n_cells.min(state.len()) {
            f.plate_to_ambient_w += self.ambient_g[c] * (state[c] - t_amb);
            f.plate_to_sink_w += self.sink_g[c] * (state[c] - t_sink);
        }
        if let Some(node) = self.sink_node {
            f.sink_to_ambient_w = node.to_ambient_w_per_k * (t_sink - t_amb);
            f.into_sink_node_w = w[INPUT_SINK];
        }
        f
    }

    /// Checks output functionals against the number of states.
    pub fn check_functionals(&self, outputs: &[Functional]) -> Result<(), SolverError> {
        for (o, f) in outputs.iter().enumerate() {
            for &(s, wt) in f {
                if s >= self.n_states {
                    return Err(SolverError::OutputOutOfRange {
                        output: o,
                        state: s,
                        n_states: self.n_states,
                    });
                }
                finite(format!("outputs[{o}] weight"), wt)?;
            }
        }
        Ok(())
    }

    pub(crate) fn capacity_arc(&self) -> Arc<Vec<f64>> {
        self.capacity.clone()
    }

    pub(crate) fn stiffness_arc(&self) -> Arc<Stiffness> {
        self.stiffness.clone()
    }

    pub(crate) fn symbolic_arc(&self) -> Arc<SymbolicCholesky<usize>> {
        self.symbolic.clone()
    }

    /// B as a dense column-major n x 18 matrix.
    pub(crate) fn input_dense(&self) -> faer::Mat<f64> {
        let mut b = faer::Mat::<f64>::zeros(self.n_states, N_INPUTS);
        for k in 0..N_INPUTS {
            let (rows, vals) = self.input.column(k);
            for (&r, &v) in rows.iter().zip(vals) {
                b[(r, k)] += v;
            }
        }
        b
    }
}

/// Evaluates a functional on a state.
pub fn apply_functional(f: &[(usize, f64)], state: &[f64]) -> f64 {
    f.iter().map(|&(i, w)| w * state.get(i).copied().unwrap_or(f64::NAN)).sum()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use plate_model::{ConductivityRegion, PlateGeometry, RigParams, Sink};

    fn op(rig: &RigParams, nx: usize, ny: usize) -> Operator {
        Operator::new(rig, &Grid::new(&rig.plate, nx, ny)).unwrap()
    }

    #[test]
    fn a_per_patch_list_of_the_wrong_length_is_refused_by_name() {
        let mut rig = RigParams::default();
        rig.patches.gain_w = plate_model::PerPatch::Each(vec![1.0; 15]);
        let grid = Grid::new(&rig.plate, 8, 8);
        let Err(e) = Operator::new(&rig, &grid) else { panic!("15 gains were accepted") };
        assert_eq!(
            e.to_string(),
            "`patches.gain_w` has 15 entries; allowed: one number, or a list of 16 in patch order"
        );
        rig.patches.gain_w = plate_model::PerPatch::Each(vec![1.0; 16]);
        assert!(Operator::new(&rig, &grid).is_ok());
    }

    #[test]
    fn stiffness_is_symmetric_and_its_row_sums_are_the_loss_conductances() {
        // K 1 = (ambient + constant-sink conductances) = B[:,16] + B[:,17]:
        // a uniform field at the ambient and sink temperature stays put.
        let mut rig = RigParams::default();
        rig.losses.edge_loss_w_per_m2_k = 7.0;
        let o = op(&rig, 9, 6);
        let k = o.stiffness();
        let n = o.n_states();
        let mut dense = vec![0.0; n * n];
        for j in 0..n {
            for (i, v) in k.row_idx_of_col(j).zip(k.val_of_col(j)) {
                dense[i * n + j] = *v;
            }
        }
        for i in 0..n {
            for j in 0..n {
                assert!((dense[i * n + j] - dense[j * n + i]).abs() < 1e-15);
            }
        }
        let mut k1 = vec![0.0; n];
        o.apply_stiffness(&vec![1.0; n], &mut k1).unwrap();
        let mut w = [0.0; N_INPUTS];
        w[INPUT_AMBIENT] = 1.0;
        w[INPUT_SINK] = 1.0;
        let mut b = vec![0.0; n];
        o.source_into(&w, &mut b).unwrap();
        for i in 0..n {
            assert!((k1[i] - b[i]).abs() < 1e-12 * b[i].abs().max(1e-6), "row {i}: {} vs {}", k1[i], b[i]);
        }
    }

    #[test]
    fn a_lumped_sink_is_the_last_state_and_conserves_heat_with_the_plate() {
        let rig = RigParams {
            sink: Sink::Lumped {
                capacity_j_per_k: 50.0,
                conductance_to_ambient_w_per_k: 0.0,
                initial_c: None,
            },
            losses: Losses { loss_w_per_m2_k: 0.0, ..Losses::default() },
            ..RigParams::default()
        };
        let o = op(&rig, 8, 8);
        assert_eq!(o.sink_index(), Some(64));
        assert_eq!(o.capacity_j_per_k()[64], 50.0);
        // No path to ambient: K is singular with the uniform null vector.
        let mut k1 = vec![0.0; 65];
        o.apply_stiffness(&[1.0; 65], &mut k1).unwrap();
        assert!(k1.iter().all(|v| v.abs() < 1e-14));
        // The sink row couples to exactly the cells under the patches.
        let (rows, vals) = o.input_column(INPUT_SINK).unwrap();
        assert_eq!((rows, vals), (&[64usize][..], &[1.0][..]));
    }

    #[test]
    fn point_functional_matches_grid_interpolation() {
        let rig = RigParams::default();
        let o = op(&rig, 13, 7);
        let field: Vec<f64> = (0..91).map(|i| ((i * 17) % 23) as f64 * 0.1).collect();
        for (x, y) in [(0.0125, 0.0375), (0.0, 0.0), (0.1, 0.1), (0.05, 0.0001), (0.0999, 0.043)] {
            let f = o.point_functional(x, y);
            let a = apply_functional(&f, &field);
            let b = o.grid().interpolate(&field, x, y);
            assert!((a - b).abs() < 1e-12, "({x}, {y}): {a} vs {b}");
            assert!((f.iter().map(|e| e.1).sum::<f64>() - 1.0).abs() < 1e-14);
        }
    }

    use plate_model::Losses;

    #[test]
    fn region_mixes_conductivity_in_series_by_covered_fraction() {
        // One row of 2 cells; a region covering half of cell 1 with k1:
        // k_cell1 = 1 / (0.5/k0 + 0.5/k1), face conductance the harmonic
        // mean of k0 and k_cell1 times d dy / dx.
        let mut rig = RigParams {
            plate: PlateGeometry { length_x_m: 0.02, length_y_m: 0.01, thickness_m: 0.002 },
            losses: Losses { loss_w_per_m2_k: 0.0, edge_loss_w_per_m2_k: 0.0, ambient_c: 25.0 },
            ..RigParams::default()
        };
        rig.patches.size_m = [0.001, 0.001];
        rig.patches.centres_m = Some(vec![[0.005, 0.005]; 16]);
        rig.patches.sink_conductance_w_per_m2_k = plate_model::PerPatch::All(0.0);
        rig.material.regions.push(ConductivityRegion {
            x_min_m: 0.015,
            x_max_m: 0.02,
            y_min_m: 0.0,
            y_max_m: 0.01,
            conductivity_w_per_m_k: 10.0,
        });
        let o = op(&rig, 2, 1);
        let k0 = rig.material.conductivity_w_per_m_k;
        let k1 = 1.0 / (0.5 / k0 + 0.5 / 10.0);
        let face = 2.0 * k0 * k1 / (k0 + k1) * 0.002 * 0.01 / 0.01;
        let k = o.stiffness();
        let off: f64 = k.val_of_col(0)[k.row_idx_of_col(0).position(|i| i == 1).unwrap()];
        assert!((off + face).abs() < 1e-14 * face, "{off} vs -{face}");
    }

    #[test]
    fn bad_parameters_are_typed_errors() {
        let mut rig = RigParams::default();
        rig.material.conductivity_w_per_m_k = -1.0;
        let g = Grid::new(&rig.plate, 4, 4);
        assert!(matches!(Operator::new(&rig, &g), Err(SolverError::InvalidParameter { .. })));
        let rig = RigParams::default();
        let wrong = Grid { nx: 4, ny: 4, dx_m: 0.01, dy_m: 0.025 };
        assert!(matches!(Operator::new(&rig, &wrong), Err(SolverError::GridMismatch { .. })));
        let mut rig = RigParams::default();
        let mut c = plate_model::rig::default_patch_centres(&rig.plate).to_vec();
        c[7] = [0.5, 0.5];
        rig.patches.centres_m = Some(c);
        assert_eq!(Operator::new(&rig, &g).err(), Some(SolverError::PatchOffPlate { patch: 7 }));
        let o = op(&RigParams::default(), 4, 4);
        let mut out = vec![0.0; 3];
        assert!(matches!(
            o.source_into(&[0.0; N_INPUTS], &mut out),
            Err(SolverError::DimensionMismatch { .. })
        ));
        assert!(o.check_functionals(&[vec![(16, 1.0)]]).is_err());
    }
}
