//! The MPC's quadratic program, in the sparse (non-condensed) form: the
//! predicted modes are variables tied by equality rows, so the KKT matrix
//! stays sparse (A is diagonal) and its pattern is fixed; each frame only
//! the linear cost q and the right-hand side b change.
//!
//! Move blocking: block 0 is one frame (the move actually applied), blocks
//! 1..N-1 hold `block_frames` frames each, so a 30-block horizon sees
//! 1 + 29 m frames ahead (the plate's slow modes need tens of seconds)
//! at the cost of 30 moves. Variables, in order:
//! u_0..u_{N-1} (16 each, W), x_1..x_N (r each, modes from rest), then per
//! band step the cells' max and min (K) and the band's slack (K).
//!
//! Cost (over x~ = x - x_ss, u~ = u - u_ss, both from the setpoint's
//! steady state under the estimated disturbance), each stage weighted by
//! its length in blocks: x~'(q_p C'C + q_u Q_u)x~ + r_w |u~|^2 +
//! r_rate |u_k - u_{k-1}|^2, and x~_N' P x~_N with P the LQR's Riccati
//! solution of the blocked model (the infinite tail).
//!
//! Rows (A z + s = b): the dynamics (s = 0); then s >= 0 for the limits,
//! the rate limit (per frame for u_0 against the last applied command,
//! per block after), and the band: cells <= max, cells >= min,
//! max - min - slack <= band (no slack when the band is hard).

use std::collections::BTreeMap;

use clarabel::algebra::CscMatrix;
use clarabel::solver::SupportedConeT;
use faer::Mat;
use plate_model::N_PATCHES;

use crate::plant::DiscretePlant;

/// Everything the QP is assembled from.
#[derive(Debug, Clone)]
pub struct QpSpec {
    /// Blocks in the horizon (N).
    pub horizon: usize,
    /// Frames per block after the first.
    pub block_frames: usize,
    /// Weight on squared point errors, per K^2.
    pub q_points_per_k2: f64,
    /// Weight on the mean square non-uniformity, per K^2.
    pub q_uniformity_per_k2: f64,
    /// Weight on squared powers off their steady value, per W^2.
    pub r_per_w2: f64,
    /// Weight on squared moves between blocks, per W^2.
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
    /// Constrain every this many blocks (and the last).
    pub every_blocks: usize,
    /// Cell temperatures per mode, cells x r.
    pub rows: Mat<f64>,
    /// The cells at rest, deg C.
    pub rest_c: Vec<f64>,
}

/// The assembled QP: fixed P, A and cones; q and b filled per frame.
#[derive(Debug)]
pub struct MpcQp {
    /// Hessian, upper triangle (cost 1/2 z'Pz + q'z).
    pub p: CscMatrix<f64>,
    /// Constraint matrix.
    pub a: CscMatrix<f64>,
    /// Cones of the rows of A, in order.
    pub cones: Vec<SupportedConeT<f64>>,
    spec: QpSpec,
    r: usize,
    /// Per block: decay^len and the input gain factor (1 - decay^len)/(1 - decay).
    a_blk: Vec<Vec<f64>>,
    b_blk: Vec<Mat<f64>>,
    /// Stage weight of u_k and of x_{k+1} (block lengths in blocks).
    w_stage: Vec<f64>,
    q_x: Mat<f64>,
    band_steps: Vec<usize>,
    n_rows: usize,
}

impl MpcQp {
    /// Assembles the QP for `plant` (spec.horizon >= 1, block_frames >= 1).
    pub fn new(plant: &DiscretePlant, spec: QpSpec) -> Self {
        let r = plant.n_states();
        let n = spec.horizon;
        let lens: Vec<usize> = (0..n).map(|k| if k == 0 { 1 } else { spec.block_frames }).collect();
        let a_blk: Vec<Vec<f64>> =
            lens.iter().map(|&l| plant.decay.iter().map(|d| d.powi(l as i32)).collect()).collect();
        let b_blk: Vec<Mat<f64>> = lens
            .iter()
            .map(|&l| {
                Mat::from_fn(r, N_PATCHES, |i, p| {
                    let d = plant.decay[i];
                    let g =
                        if (1.0 - d).abs() < 1e-15 { l as f64 } else { (1.0 - d.powi(l as i32)) / (1.0 - d) };
                    g * plant.b_u[(i, p)]
                })
            })
            .collect();
        let w_stage: Vec<f64> = lens.iter().map(|&l| l as f64 / spec.block_frames as f64).collect();
        let ctc = plant.c_points.transpose() * &plant.c_points;
        let q_x = Mat::from_fn(r, r, |i, j| {
            spec.q_points_per_k2 * ctc[(i, j)] + spec.q_uniformity_per_k2 * plant.q_uniformity[(i, j)]
        });
        let band_steps: Vec<usize> = match &spec.band {
            Some(bs) => {
                let every = bs.every_blocks.max(1);
                let mut v: Vec<usize> = (1..=n).filter(|k| (k - 1) % every == 0).collect();
                if v.last() != Some(&n) {
                    v.push(n);
                }
                v
            }
            None => Vec::new(),
        };
        let mut qp = Self {
            p: CscMatrix::zeros((0, 0)),
            a: CscMatrix::zeros((0, 0)),
            cones: Vec::new(),
            spec,
            r,
            a_blk,
            b_blk,
            w_stage,
            q_x,
            band_steps,
            n_rows: 0,
        };
        qp.assemble();
        qp
    }

    /// Number of variables.
    pub fn n_vars(&self) -> usize {
        let nb = self.band_steps.len();
        let band_vars = if self.spec.band.as_ref().is_some_and(|b| !b.hard) { 3 * nb } else { 2 * nb };
        N_PATCHES * self.spec.horizon + self.r * self.spec.horizon + band_vars
    }

    fn u(&self, k: usize) -> usize {
        N_PATCHES * k
    }
    fn x(&self, k: usize) -> usize {
        // x_k, k = 1..=N
        N_PATCHES * self.spec.horizon + self.r * (k - 1)
    }
    fn band_var(&self, j: usize, which: usize) -> usize {
        let per = if self.spec.band.as_ref().is_some_and(|b| !b.hard) { 3 } else { 2 };
        N_PATCHES * self.spec.horizon + self.r * self.spec.horizon + per * j + which
    }

    fn x_weight(&self, k: usize) -> (&Mat<f64>, f64) {
        if k == self.spec.horizon { (&self.spec.terminal, 1.0) } else { (&self.q_x, self.w_stage[k]) }
    }

    fn assemble(&mut self) {
        let n = self.spec.horizon;
        let r = self.r;
        let nv = self.n_vars();
        // Hessian (upper triangle; repeated entries add up).
        let mut h: BTreeMap<(usize, usize), f64> = BTreeMap::new();
        let mut add = |i: usize, j: usize, v: f64| *h.entry((i.min(j), i.max(j))).or_insert(0.0) += v;
        let rr = self.spec.r_rate_per_w2;
        for k in 0..n {
            for p in 0..N_PATCHES {
                let i = self.u(k) + p;
                add(i, i, 2.0 * self.spec.r_per_w2 * self.w_stage[k] + 2.0 * rr);
                if k > 0 {
                    add(i - N_PATCHES, i - N_PATCHES, 2.0 * rr);
                    add(i - N_PATCHES, i, -2.0 * rr);
                }
            }
        }
        for k in 1..=n {
            let (w, s) = self.x_weight(k);
            for i in 0..r {
                for j in i..r {
                    add(self.x(k) + i, self.x(k) + j, 2.0 * s * w[(i, j)]);
                }
            }
        }
        if let Some(b) = self.spec.band.as_ref().filter(|b| !b.hard) {
            for j in 0..self.band_steps.len() {
                let s = self.band_var(j, 2);
                add(s, s, 2.0 * b.penalty_per_k2);
            }
        }
        let (mut hi, mut hj, mut hv) = (Vec::new(), Vec::new(), Vec::new());
        for ((i, j), v) in h {
            hi.push(i);
            hj.push(j);
            hv.push(v);
        }
        self.p = CscMatrix::new_from_triplets(nv, nv, hi, hj, hv);
        // Constraint rows.
        let (mut ai, mut aj, mut av) = (Vec::new(), Vec::new(), Vec::new());
        let mut row = 0;
        let mut put = |i: usize, j: usize, v: f64| {
            ai.push(i);
            aj.push(j);
            av.push(v);
        };
        for k in 0..n {
            for i in 0..r {
                put(row + i, self.x(k + 1) + i, 1.0);
                if k > 0 {
                    put(row + i, self.x(k) + i, -self.a_blk[k][i]);
                }
                for p in 0..N_PATCHES {
                    put(row + i, self.u(k) + p, -self.b_blk[k][(i, p)]);
                }
            }
            row += r;
        }
        self.cones = vec![SupportedConeT::ZeroConeT(row)];
        let ineq_start = row;
        for k in 0..n {
            for p in 0..N_PATCHES {
                put(row, self.u(k) + p, 1.0);
                put(row + 1, self.u(k) + p, -1.0);
                row += 2;
            }
        }
        if self.spec.rate_w_per_frame.is_some() {
            for k in 0..n {
                for p in 0..N_PATCHES {
                    put(row, self.u(k) + p, 1.0);
                    put(row + 1, self.u(k) + p, -1.0);
                    if k > 0 {
                        put(row, self.u(k - 1) + p, -1.0);
                        put(row + 1, self.u(k - 1) + p, 1.0);
                    }
                    row += 2;
                }
            }
        }
        if let Some(b) = &self.spec.band {
            let nc = b.rows.nrows();
            for (j, &k) in self.band_steps.iter().enumerate() {
                let (vmax, vmin) = (self.band_var(j, 0), self.band_var(j, 1));
                for c in 0..nc {
                    for m in 0..r {
                        put(row + c, self.x(k) + m, b.rows[(c, m)]);
                        put(row + nc + c, self.x(k) + m, -b.rows[(c, m)]);
                    }
                    put(row + c, vmax, -1.0);
                    put(row + nc + c, vmin, 1.0);
                }
                row += 2 * nc;
                put(row, vmax, 1.0);
                put(row, vmin, -1.0);
                if !b.hard {
                    put(row, self.band_var(j, 2), -1.0);
                    put(row + 1, self.band_var(j, 2), -1.0);
                    row += 1;
                }
                row += 1;
            }
        }
        self.cones.push(SupportedConeT::NonnegativeConeT(row - ineq_start));
        self.n_rows = row;
        self.a = CscMatrix::new_from_triplets(row, nv, ai, aj, av);
    }

    /// The linear cost for steady targets `x_ss` (modes), `u_ss` (W) and
    /// the command applied last, `u_prev`.
    pub fn linear_cost(&self, x_ss: &[f64], u_ss: &[f64; N_PATCHES], u_prev: &[f64; N_PATCHES]) -> Vec<f64> {
        let mut q = vec![0.0; self.n_vars()];
        for k in 0..self.spec.horizon {
            for p in 0..N_PATCHES {
                q[self.u(k) + p] = -2.0 * self.spec.r_per_w2 * self.w_stage[k] * u_ss[p];
            }
        }
        for p in 0..N_PATCHES {
            q[self.u(0) + p] -= 2.0 * self.spec.r_rate_per_w2 * u_prev[p];
        }
        for k in 1..=self.spec.horizon {
            let (w, s) = self.x_weight(k);
            for i in 0..self.r {
                q[self.x(k) + i] = -2.0 * s * (0..self.r).map(|j| w[(i, j)] * x_ss[j]).sum::<f64>();
            }
        }
        if let Some(b) = self.spec.band.as_ref().filter(|b| !b.hard) {
            for j in 0..self.band_steps.len() {
                q[self.band_var(j, 2)] = b.penalty_per_k;
            }
        }
        q
    }

    /// The right-hand side for the modes now `x0`, the estimated input
    /// disturbance `d` (W) and the command applied last.
    pub fn rhs(&self, x0: &[f64], d: &[f64; N_PATCHES], u_prev: &[f64; N_PATCHES]) -> Vec<f64> {
        let r = self.r;
        let mut b = Vec::with_capacity(self.n_rows);
        for k in 0..self.spec.horizon {
            for i in 0..r {
                let drive: f64 = (0..N_PATCHES).map(|p| self.b_blk[k][(i, p)] * d[p]).sum();
                b.push(drive + if k == 0 { self.a_blk[0][i] * x0[i] } else { 0.0 });
            }
        }
        for _ in 0..self.spec.horizon {
            for &(lo, hi) in &self.spec.limits_w {
                b.extend([hi, -lo]);
            }
        }
        if let Some(rate) = &self.spec.rate_w_per_frame {
            for k in 0..self.spec.horizon {
                let frames = if k == 0 { 1.0 } else { self.spec.block_frames as f64 };
                for p in 0..N_PATCHES {
                    let delta = rate[p] * frames;
                    let prev = if k == 0 { u_prev[p] } else { 0.0 };
                    b.extend([delta + prev, delta - prev]);
                }
            }
        }
        if let Some(bs) = &self.spec.band {
            for _ in &self.band_steps {
                b.extend(bs.rest_c.iter().map(|v| -v));
                b.extend(bs.rest_c.iter().copied());
                b.push(bs.band_k);
                if !bs.hard {
                    b.push(0.0);
                }
            }
        }
        b
    }

    /// The first move u_0 of a solution, W.
    pub fn first_move(&self, z: &[f64]) -> [f64; N_PATCHES] {
        std::array::from_fn(|p| z[self.u(0) + p])
    }

    /// The predicted cells' max - min at each band step of a solution, K.
    pub fn band_spreads_k(&self, z: &[f64]) -> Vec<f64> {
        (0..self.band_steps.len()).map(|j| z[self.band_var(j, 0)] - z[self.band_var(j, 1)]).collect()
    }

    /// The spec it was built from.
    pub fn spec(&self) -> &QpSpec {
        &self.spec
    }
}
