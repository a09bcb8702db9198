//! The MPC's quadratic program in CONDENSED form: the decision variables
//! are the blocked moves only (16 per move), the predicted modes are
//! eliminated through the (diagonal) dynamics, so the Hessian and the
//! constraint matrix are fixed, built once here, and each frame only the
//! linear cost q and the right-hand side b change (cheap maps of the
//! estimate). The solver ([`crate::mpc_admm`]) then works on a small dense
//! system (16 x moves variables) instead of one over every predicted mode:
//! the sparse form (modes as variables, 30 x (24 + 16) unknowns) took ~70
//! ms a frame in Clarabel, most of it in QDLDL's factorization (perf,
//! benches/results.md).
//!
//! Prediction steps: step 0 is one frame, steps 1..N-1 hold `block_frames`
//! frames each (30 steps of 9 frames see 1 + 29 x 9 frames, 30 s). Moves:
//! the first move (the one applied) holds over steps 0 and 1, a frame and
//! a block; steps 2..N-1 share `move_blocks - 1` further moves, split
//! evenly (move blocking). Not step 0 alone: a one-frame move weighs a
//! ninth of a block, so against a binding band the plan could "cool this
//! frame, heat from the next", apply only the first, and plan the same
//! the next frame (on rig 3 that held a module cooling with its point 0.4
//! K low after a -5 K change: validation/control/foreign-rig3/README.md).
//! Held over a block, the applied move is weighed as what it is, the
//! command until the plan is renewed.
//! Variables, in order: the moves u_0..u_{M-1} (W), then per band step the
//! cells' max and min (K above the band cells' mean rest temperature, so
//! that they are near 0 like the moves: an ADMM's iterates travel slowly to
//! a far optimum of a variable without cost) and the band's slack (K) when
//! the band is soft.
//!
//! Cost (over x~ = x - x_ss, u~ = u - u_ss, from the setpoint's steady
//! state under the estimated input disturbance d), each step weighted by
//! its length in blocks: x~'(q_p C'C + q_u Q_u)x~ + r_w |u~|^2, the
//! terminal x~_N' P x~_N with P the blocked model's Riccati solution, and
//! r_rate |u_i - u_{i-1}|^2 between moves (u_{-1} the last command).
//!
//! Rows (A z <= b): the limits; the rate (u_0 against the last
//! applied command per frame, later moves per step); the band: cells <=
//! max, cells >= min, max - min - slack <= band (no slack when hard).

use faer::Mat;
use plate_model::N_PATCHES;

use crate::mpc_admm::RowMatrix;
use crate::plant::DiscretePlant;

/// Everything the QP is assembled from.
#[derive(Debug, Clone)]
pub struct QpSpec {
    /// Prediction steps in the horizon (N).
    pub horizon: usize,
    /// Frames per step after the first.
    pub block_frames: usize,
    /// Independent moves over the horizon (1..=N; move blocking).
    pub move_blocks: usize,
    /// Weight on squared point errors, per K^2.
    pub q_points_per_k2: f64,
    /// Weight on the mean square non-uniformity, per K^2.
    pub q_uniformity_per_k2: f64,
    /// Weight on squared powers off their steady value, per W^2.
    pub r_per_w2: f64,
    /// Weight on squared changes between moves, per W^2.
    pub r_rate_per_w2: f64,
    /// Terminal cost on the modes, r x r.
    pub terminal: Mat<f64>,
    /// Power limits per patch, W (low, high).
    pub limits_w: [(f64, f64); N_PATCHES],
    /// Largest change per frame per patch, W (None: no rate limit).
    pub rate_w_per_frame: Option<[f64; N_PATCHES]>,
    /// The band on max - min over chosen cells, if any.
    pub band: Option<BandSpec>,
}

/// A band on the cells' max - min.
#[derive(Debug, Clone)]
pub struct BandSpec {
    /// The band, K.
    pub band_k: f64,
    /// Hard (no slack: the QP may be infeasible) or soft.
    pub hard: bool,
    /// Linear penalty on the slack, per K (exact when large enough).
    pub penalty_per_k: f64,
    /// Quadratic penalty on the slack, per K^2.
    pub penalty_per_k2: f64,
    /// Constrain every this many steps (and the last).
    pub every_blocks: usize,
    /// Constrain only steps 1..=this (not the last); None: the whole horizon.
    pub until_step: Option<usize>,
    /// Cell temperatures per mode, cells x r.
    pub rows: Mat<f64>,
    /// The cells at rest, deg C.
    pub rest_c: Vec<f64>,
}

/// A dense row-major matrix (the condensed maps).
#[derive(Debug, Clone)]
struct Dense {
    cols: usize,
    v: Vec<f64>,
}

impl Dense {
    fn zeros(rows: usize, cols: usize) -> Self {
        Self { cols, v: vec![0.0; rows * cols] }
    }
    fn at(&self, i: usize, j: usize) -> f64 {
        self.v[i * self.cols + j]
    }
    fn add(&mut self, i: usize, j: usize, x: f64) {
        self.v[i * self.cols + j] += x;
    }
    /// y += M x.
    fn mul_add(&self, x: &[f64], y: &mut [f64]) {
        for (yi, row) in y.iter_mut().zip(self.v.chunks_exact(self.cols)) {
            *yi += row.iter().zip(x).map(|(a, b)| a * b).sum::<f64>();
        }
    }
}

/// The assembled QP: fixed P and A; q and b filled per frame.
#[derive(Debug)]
pub struct MpcQp {
    /// Hessian, dense and symmetric (cost 1/2 z'Pz + q'z).
    pub p: Mat<f64>,
    /// Constraint rows: A z <= b.
    pub a: RowMatrix,
    spec: QpSpec,
    n_moves: usize,
    /// q = f_x x0 + f_d d - f_ss x_ss + (u_ss, u_prev terms).
    f_x: Dense,
    f_d: Dense,
    f_ss: Dense,
    /// Per move: twice the input weight summed over its steps.
    r_move: Vec<f64>,
    /// Per band step: the modes' free response to x0 (decay products) and
    /// to d (r x 16), and the band cells' rows on the moves (cells x n).
    band_free_x: Vec<Vec<f64>>,
    band_free_d: Vec<Dense>,
    /// Per band step, its row max - min (- slack) <= band.
    band_rows: Vec<usize>,
    n_rows: usize,
}

impl MpcQp {
    /// Assembles the QP for `plant` (spec.horizon >= 1, block_frames >= 1).
    pub fn new(plant: &DiscretePlant, spec: QpSpec) -> Self {
        let r = plant.n_states();
        let n_steps = spec.horizon.max(1);
        let n_moves = spec.move_blocks.clamp(1, n_steps.saturating_sub(1).max(1));
        let step_frames: Vec<usize> =
            (0..n_steps).map(|k| if k == 0 { 1 } else { spec.block_frames }).collect();
        let move_of = |k: usize| move_of_step(k, n_steps, n_moves);
        let nv = N_PATCHES * n_moves;
        let ctc = plant.c_points.transpose() * &plant.c_points;
        let q_x = Mat::from_fn(r, r, |i, j| {
            spec.q_points_per_k2 * ctc[(i, j)] + spec.q_uniformity_per_k2 * plant.q_uniformity[(i, j)]
        });
        let w_step: Vec<f64> = step_frames.iter().map(|&l| l as f64 / spec.block_frames as f64).collect();
        let band_steps: Vec<usize> = match &spec.band {
            Some(bs) => band_steps(n_steps, bs.every_blocks, bs.until_step),
            None => Vec::new(),
        };
        // Walk the prediction: x_{k+1} = a_k x_k + b_k (u_{m(k)} + d);
        // s holds d x_{k+1} / d U (r x nv), t the decay products (d/d x0).
        let mut s = Dense::zeros(r, nv);
        let mut t = vec![1.0; r];
        let mut h = Dense::zeros(nv, nv);
        let (mut f_x, mut f_ss) = (Dense::zeros(nv, r), Dense::zeros(nv, r));
        let mut band_s: Vec<Dense> = Vec::new();
        let (mut band_free_x, mut band_free_d) = (Vec::new(), Vec::new());
        let mut qs = Dense::zeros(r, nv);
        for (k, &len) in step_frames.iter().enumerate() {
            let mv = move_of(k);
            for i in 0..r {
                let d = plant.decay[i];
                let a = d.powi(len as i32);
                let g = if (1.0 - d).abs() < 1e-15 { len as f64 } else { (1.0 - a) / (1.0 - d) };
                for j in 0..nv {
                    s.v[i * nv + j] *= a;
                }
                for p in 0..N_PATCHES {
                    s.add(i, N_PATCHES * mv + p, g * plant.b_u[(i, p)]);
                }
                t[i] *= a;
            }
            // The weight on x_{k+1}: the stage's, or the terminal one.
            let (w, wt) = if k + 1 == n_steps { (&spec.terminal, 1.0) } else { (&q_x, w_step[k + 1]) };
            // qs = W s (r x nv); H += 2 wt s' qs; F_x += 2 wt qs' t; F_ss += 2 wt qs'.
            for i in 0..r {
                for j in 0..nv {
                    qs.v[i * nv + j] = (0..r).map(|l| w[(i, l)] * s.at(l, j)).sum();
                }
            }
            for a in 0..nv {
                for b in a..nv {
                    let v: f64 = (0..r).map(|l| s.at(l, a) * qs.at(l, b)).sum();
                    h.add(a, b, 2.0 * wt * v);
                }
                for l in 0..r {
                    f_x.add(a, l, 2.0 * wt * qs.at(l, a) * t[l]);
                    f_ss.add(a, l, 2.0 * wt * qs.at(l, a));
                }
            }
            if let Some(bs) = &spec.band
                && band_steps.contains(&(k + 1))
            {
                let nc = bs.rows.nrows();
                let mut rs = Dense::zeros(nc, nv);
                for c in 0..nc {
                    for j in 0..nv {
                        rs.v[c * nv + j] = (0..r).map(|l| bs.rows[(c, l)] * s.at(l, j)).sum();
                    }
                }
                band_free_x.push(t.clone());
                band_free_d.push(tile_sum(&s, r));
                band_s.push(rs);
            }
        }
        // d enters like a move on every step: its map is H tiled.
        let f_d = {
            let mut m = Dense::zeros(nv, N_PATCHES);
            for a in 0..nv {
                for b in 0..nv {
                    let v = if a <= b { h.at(a, b) } else { h.at(b, a) };
                    m.add(a, b % N_PATCHES, v);
                }
            }
            m
        };
        let mut r_move = vec![0.0; n_moves];
        for (k, w) in w_step.iter().enumerate() {
            r_move[move_of(k)] += 2.0 * spec.r_per_w2 * w;
        }
        let rr = spec.r_rate_per_w2;
        for (mv, rm) in r_move.iter().enumerate() {
            for p in 0..N_PATCHES {
                let i = N_PATCHES * mv + p;
                h.add(i, i, rm + 2.0 * rr);
                if mv > 0 {
                    h.add(i - N_PATCHES, i - N_PATCHES, 2.0 * rr);
                    h.add(i - N_PATCHES, i, -2.0 * rr);
                }
            }
        }
        let band_vars = if spec.band.as_ref().is_some_and(|b| !b.hard) { 3 } else { 2 } * band_steps.len();
        let n_all = nv + band_vars;
        let mut p = Mat::from_fn(n_all, n_all, |a, b| {
            if a < nv && b < nv { if a <= b { h.at(a, b) } else { h.at(b, a) } } else { 0.0 }
        });
        if let Some(b) = spec.band.as_ref().filter(|b| !b.hard) {
            for j in 0..band_steps.len() {
                let v = nv + 3 * j + 2;
                p[(v, v)] = 2.0 * b.penalty_per_k2;
            }
        }
        // Constraint rows.
        let mut entries: Vec<(usize, usize, f64)> = Vec::new();
        let mut row = 0;
        let mut put = |i: usize, j: usize, v: f64| entries.push((i, j, v));
        for j in 0..nv {
            put(row, j, 1.0);
            put(row + 1, j, -1.0);
            row += 2;
        }
        if spec.rate_w_per_frame.is_some() {
            for mv in 0..n_moves {
                for p in 0..N_PATCHES {
                    let j = N_PATCHES * mv + p;
                    put(row, j, 1.0);
                    put(row + 1, j, -1.0);
                    if mv > 0 {
                        put(row, j - N_PATCHES, -1.0);
                        put(row + 1, j - N_PATCHES, 1.0);
                    }
                    row += 2;
                }
            }
        }
        let per = if spec.band.as_ref().is_some_and(|b| !b.hard) { 3 } else { 2 };
        let mut band_rows = Vec::new();
        if let Some(b) = &spec.band {
            for (j, rs) in band_s.iter().enumerate() {
                let nc = b.rows.nrows();
                let (vmax, vmin) = (nv + per * j, nv + per * j + 1);
                for c in 0..nc {
                    for m in 0..nv {
                        let x = rs.at(c, m);
                        if x != 0.0 {
                            put(row + c, m, x);
                            put(row + nc + c, m, -x);
                        }
                    }
                    put(row + c, vmax, -1.0);
                    put(row + nc + c, vmin, 1.0);
                }
                row += 2 * nc;
                band_rows.push(row);
                put(row, vmax, 1.0);
                put(row, vmin, -1.0);
                if !b.hard {
                    put(row, nv + per * j + 2, -1.0);
                    put(row + 1, nv + per * j + 2, -1.0);
                    row += 1;
                }
                row += 1;
            }
        }
        let a = RowMatrix::from_triplets(row, n_all, &entries);
        Self { p, a, spec, n_moves, f_x, f_d, f_ss, r_move, band_free_x, band_free_d, band_rows, n_rows: row }
    }

    /// Number of variables.
    pub fn n_vars(&self) -> usize {
        self.p.nrows()
    }

    /// Number of constraint rows.
    pub fn n_rows(&self) -> usize {
        self.n_rows
    }

    /// Number of independent moves.
    pub fn n_moves(&self) -> usize {
        self.n_moves
    }

    /// The linear cost for the modes now `x0`, the estimated input
    /// disturbance `d` (W), the steady targets `x_ss` (modes) and `u_ss`
    /// (W), and the command applied last, `u_prev`.
    pub fn linear_cost(
        &self,
        x0: &[f64],
        d: &[f64; N_PATCHES],
        x_ss: &[f64],
        u_ss: &[f64; N_PATCHES],
        u_prev: &[f64; N_PATCHES],
    ) -> Vec<f64> {
        let nv = N_PATCHES * self.n_moves;
        let mut q = vec![0.0; self.n_vars()];
        self.f_x.mul_add(x0, &mut q[..nv]);
        self.f_d.mul_add(d, &mut q[..nv]);
        let neg_ss: Vec<f64> = x_ss.iter().map(|v| -v).collect();
        self.f_ss.mul_add(&neg_ss, &mut q[..nv]);
        for (mv, rm) in self.r_move.iter().enumerate() {
            for p in 0..N_PATCHES {
                q[N_PATCHES * mv + p] -= rm * u_ss[p];
            }
        }
        for p in 0..N_PATCHES {
            q[p] -= 2.0 * self.spec.r_rate_per_w2 * u_prev[p];
        }
        if let Some(b) = self.spec.band.as_ref().filter(|b| !b.hard) {
            for j in 0..self.band_free_x.len() {
                q[nv + 3 * j + 2] = b.penalty_per_k;
            }
        }
        q
    }

    /// The right-hand side for the modes now `x0`, the estimated input
    /// disturbance `d` (W) and the command applied last; `x0` and `d`
    /// enter only the band's rows (the cells' free response).
    pub fn rhs(&self, x0: &[f64], d: &[f64; N_PATCHES], u_prev: &[f64; N_PATCHES]) -> Vec<f64> {
        let mut b = Vec::with_capacity(self.n_rows);
        for _ in 0..self.n_moves {
            for &(lo, hi) in &self.spec.limits_w {
                b.extend([hi, -lo]);
            }
        }
        if let Some(rate) = &self.spec.rate_w_per_frame {
            // A move's change may take the frames of the step before it.
            let mut frames_before = vec![1.0; self.n_moves];
            for mv in 1..self.n_moves {
                frames_before[mv] = self.spec.block_frames as f64;
            }
            for (mv, frames) in frames_before.iter().enumerate() {
                for p in 0..N_PATCHES {
                    let delta = rate[p] * frames;
                    let prev = if mv == 0 { u_prev[p] } else { 0.0 };
                    b.extend([delta + prev, delta - prev]);
                }
            }
        }
        if let Some(bs) = &self.spec.band {
            let r = x0.len();
            let rest_mean_c = bs.rest_c.iter().sum::<f64>() / bs.rest_c.len().max(1) as f64;
            for (tx, gd) in self.band_free_x.iter().zip(&self.band_free_d) {
                // The modes' free response at this step: decay x0 + G d.
                let mut free: Vec<f64> = (0..r).map(|i| tx[i] * x0[i]).collect();
                gd.mul_add(d, &mut free);
                let cells: Vec<f64> = (0..bs.rows.nrows())
                    .map(|c| {
                        bs.rest_c[c] - rest_mean_c + (0..r).map(|l| bs.rows[(c, l)] * free[l]).sum::<f64>()
                    })
                    .collect();
                b.extend(cells.iter().map(|v| -v));
                b.extend(cells.iter().copied());
                b.push(bs.band_k);
                if !bs.hard {
                    b.push(0.0);
                }
            }
        }
        b
    }

    /// Sets the band's level for the frames to come (`rhs` reads it), K;
    /// nothing without a band.
    pub fn set_band_k(&mut self, band_k: f64) {
        if let Some(b) = self.spec.band.as_mut() {
            b.band_k = band_k;
        }
    }

    /// The first move u_0 of a solution, W.
    pub fn first_move(&self, z: &[f64]) -> [f64; N_PATCHES] {
        std::array::from_fn(|p| z[p])
    }

    /// The predicted cells' max - min at each band step of a solution, K.
    pub fn band_spreads_k(&self, z: &[f64]) -> Vec<f64> {
        let nv = N_PATCHES * self.n_moves;
        let per = if self.spec.band.as_ref().is_some_and(|b| !b.hard) { 3 } else { 2 };
        (0..self.band_free_x.len()).map(|j| z[nv + per * j] - z[nv + per * j + 1]).collect()
    }

    /// Per band step, the index of its row max - min (- slack) <= band
    /// (empty without a band).
    pub fn band_rows(&self) -> &[usize] {
        &self.band_rows
    }

    /// The spec it was built from.
    pub fn spec(&self) -> &QpSpec {
        &self.spec
    }
}

/// The prediction steps (1..=n_steps: x_k after step k-1) a band
/// constrains: every `every` steps from step 1 up to `until` (not the
/// last), or over the whole horizon and its last step when `until` is None.
pub fn band_steps(n_steps: usize, every: usize, until: Option<usize>) -> Vec<usize> {
    let n_steps = n_steps.max(1);
    let last = until.unwrap_or(n_steps).clamp(1, n_steps);
    let mut v: Vec<usize> = (1..=last).filter(|k| (k - 1) % every.max(1) == 0).collect();
    if until.is_none() && v.last() != Some(&n_steps) {
        v.push(n_steps);
    }
    v
}

/// The move prediction step `k` applies (of `n_moves`, over `n_steps`):
/// the first over steps 0 and 1, the others over steps 2.. split evenly.
pub fn move_of_step(k: usize, n_steps: usize, n_moves: usize) -> usize {
    if k <= 1 || n_moves == 1 { 0 } else { 1 + (k - 2) * (n_moves - 1) / (n_steps - 2) }
}

/// The frame at which prediction step k (1..) ends: step 0 is one frame,
/// the others `block_frames` each.
pub fn step_end_frame(k: usize, block_frames: usize) -> usize {
    if k == 0 { 0 } else { 1 + (k - 1) * block_frames }
}

/// The sum of a (r x 16 M) map's move blocks: the response to one input
/// held over every move (r x 16).
fn tile_sum(s: &Dense, r: usize) -> Dense {
    let mut m = Dense::zeros(r, N_PATCHES);
    for i in 0..r {
        for j in 0..s.cols {
            m.add(i, j % N_PATCHES, s.at(i, j));
        }
    }
    m
}
