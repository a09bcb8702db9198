//! The constrained MPC: every frame, the Kalman filter's estimate (modes
//! and input disturbance) seeds a QP over a move-blocked horizon
//! ([`crate::mpc_qp`]) solved by a warm-started ADMM ([`crate::mpc_solve`]); the
//! first move is applied. Offset-free through the disturbance model: the
//! targets (x_ss, u_ss) put the points on the setpoint under the
//! estimated disturbance, as in the LQI.
//!
//! Every solve's status is checked. On a frame without a plan (the hard
//! band infeasible, the solver stopped), [`MpcController::step`] returns
//! the typed error; behind the [`Controller`] trait the frame falls back
//! to the file's LQR state feedback (no integrator), clamped to the same
//! limits and rate, and the failure is counted ([`MpcController::stats`]).

use faer::Mat;
use faer::linalg::solvers::DenseSolveCore;
use plate_model::{Controller, N_PATCHES, PWM_FULL_COUNTS, Setpoint, setpoints_at};
use serde::{Deserialize, Serialize};

use crate::ControlError;
use crate::dare::solve_dare;
use crate::kalman::Estimator;
use crate::mpc_band::{PlantScaledBand, mean_offset_k};
use crate::mpc_qp::{BandSpec, MpcQp, QpSpec};
use crate::mpc_solve::{MpcError, QpSolver, SolveInfo};
use crate::plant::DiscretePlant;

/// The MPC's design options (`[mpc.options]` of the controller file; the
/// horizon is `design.horizon`, the weights those of `[design]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MpcOptions {
    /// Frames per prediction step after the first.
    pub block_frames: usize,
    /// Independent moves over the horizon (move blocking: the first holds
    /// over the first frame and block, the steps after them share
    /// `move_blocks - 1` moves); the QP has 16 x this many variables.
    #[serde(default = "default_move_blocks")]
    pub move_blocks: usize,
    /// Largest command change, counts per s (None: only the limits).
    pub rate_limit_counts_per_s: Option<f64>,
    /// Weight on squared moves between blocks (and from the last command),
    /// per W^2. Not 0 by default: when the applied move lasted one frame
    /// in the plan, the QP could plan "cool this frame, heat from the next"
    /// against a binding band and re-plan the same every frame (on rig 3 it
    /// held a module cooling with its point 0.4 K low after a -5 K change:
    /// validation/control/foreign-rig3/README.md); 0.1 per W^2 ended it
    /// there (so did 1 and 10). The plan now holds the applied move over
    /// the first block too ([`crate::mpc_qp`]), which ended it with 0 as
    /// well; 0.1 stays as a second guard. 1 moved a block-fed MPC's points
    /// by 1-4 mK from their setpoints (plate-sim tests/mpc_blocks.rs: 0.5
    /// mK with 0 or 0.1).
    pub r_rate_per_w2: f64,
    /// Band on the plate's max - min over the band cells, K (None: no band);
    /// with `band_fraction`, the least band.
    pub band_k: Option<f64>,
    /// The band as this fraction of the spread the filter's model predicts
    /// for a full-power rise to the setpoints on the plant as it now knows
    /// it, recomputed every frame ([`crate::mpc_band`]); None: `band_k` fixed.
    #[serde(default)]
    pub band_fraction: Option<f64>,
    /// The band judged on a filter of its own with this input-disturbance
    /// drift, W per sqrt(s) (`[mpc] band_filter_gain`): one that learns the
    /// modules' gain errors within the rise, for the band's field and its
    /// scaled level, while the control filter (`design.disturbance_w_per_sqrt_s`)
    /// stays slow and quiet for the tracking. None: the control filter for both.
    #[serde(default)]
    pub band_disturbance_w_per_sqrt_s: Option<f64>,
    /// The band is hard (a frame may have no plan) rather than soft.
    pub band_hard: bool,
    /// Linear penalty on the soft band's slack, per K.
    pub band_penalty_per_k: f64,
    /// Quadratic penalty on the soft band's slack, per K^2.
    pub band_penalty_per_k2: f64,
    /// The band is imposed every this many blocks (and at the last).
    pub band_every_blocks: usize,
    /// Band cells: a regular sub-grid of this many cells per side, edges included
    /// (with `band_cell_set = "sub_grid"`).
    pub band_cells_per_side: usize,
    /// Which cells the band watches.
    #[serde(default)]
    pub band_cell_set: BandCellSet,
    /// The band only on the prediction steps 1..=this (every
    /// `band_every_blocks`, not the last): where the spread peaks, early in
    /// a rise, at few rows. None: the whole horizon and its last step.
    #[serde(default)]
    pub band_until_step: Option<usize>,
}

/// The cells a band on max - min watches.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BandCellSet {
    /// A regular sub-grid, `band_cells_per_side` per side, edges included.
    #[default]
    SubGrid,
    /// The cells the plant's own responses make extreme: the local maxima
    /// and minima of the field under every module at full power and each
    /// module alone ([`crate::mpc_cells`]).
    Extremes,
}

/// The default of [`MpcOptions::r_rate_per_w2`], per W^2.
pub const DEFAULT_R_RATE_PER_W2: f64 = 0.1;

fn default_move_blocks() -> usize {
    MpcOptions::default().move_blocks
}

impl Default for MpcOptions {
    fn default() -> Self {
        Self {
            block_frames: 9,
            move_blocks: 6,
            rate_limit_counts_per_s: Some(8000.0),
            r_rate_per_w2: DEFAULT_R_RATE_PER_W2,
            band_k: None,
            band_fraction: None,
            band_disturbance_w_per_sqrt_s: None,
            band_hard: false,
            band_penalty_per_k: 1e3,
            band_penalty_per_k2: 1e4,
            band_every_blocks: 3,
            band_cells_per_side: 8,
            band_cell_set: BandCellSet::SubGrid,
            band_until_step: None,
        }
    }
}

/// Largest horizon accepted, blocks (the QP grows linearly with it).
pub const MAX_HORIZON: usize = 200;

impl MpcOptions {
    /// Every option in range (`horizon` from `[design]`).
    pub fn validate(&self, horizon: usize) -> Result<(), ControlError> {
        let bad = |key: &str, found: String, allowed: &str| ControlError::Design {
            key: format!("mpc.options.{key}"),
            message: format!("{found}; allowed: {allowed}"),
        };
        if horizon == 0 || horizon > MAX_HORIZON {
            return Err(ControlError::Design {
                key: "design.horizon".into(),
                message: format!("{horizon}; allowed: 1..={MAX_HORIZON} blocks for an MPC"),
            });
        }
        if self.block_frames == 0 || self.block_frames > 1000 {
            return Err(bad("block_frames", self.block_frames.to_string(), "1..=1000 frames"));
        }
        if self.move_blocks == 0 || self.move_blocks > MAX_HORIZON {
            return Err(bad(
                "move_blocks",
                self.move_blocks.to_string(),
                "1..=200 (more than the horizon means one per step)",
            ));
        }
        if let Some(v) = self.rate_limit_counts_per_s
            && !(v.is_finite() && v > 0.0)
        {
            return Err(bad("rate_limit_counts_per_s", v.to_string(), "a finite rate > 0, or none"));
        }
        if let Some(v) = self.band_k
            && !(v.is_finite() && v >= 0.0)
        {
            return Err(bad("band_k", v.to_string(), "a finite band >= 0 K, or none"));
        }
        if let Some(f) = self.band_fraction {
            if !(f.is_finite() && f > 0.0 && f <= 1.0) {
                return Err(bad("band_fraction", f.to_string(), "a fraction in (0, 1], or none"));
            }
            if self.band_k.is_none() {
                return Err(bad("band_fraction", f.to_string(), "with band_k set (the least band, K)"));
            }
            if self.band_hard {
                return Err(bad(
                    "band_fraction",
                    f.to_string(),
                    "with a soft band (band_hard = false): a band that moves each frame may tighten past what the limits allow",
                ));
            }
        }
        if let Some(v) = self.band_disturbance_w_per_sqrt_s {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(
                    "band_disturbance_w_per_sqrt_s",
                    v.to_string(),
                    "a finite drift > 0 W/sqrt(s), or none",
                ));
            }
            if self.band_k.is_none() {
                return Err(bad(
                    "band_disturbance_w_per_sqrt_s",
                    v.to_string(),
                    "with band_k set (a band to judge)",
                ));
            }
        }
        for (key, v) in [
            ("r_rate_per_w2", self.r_rate_per_w2),
            ("band_penalty_per_k", self.band_penalty_per_k),
            ("band_penalty_per_k2", self.band_penalty_per_k2),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(key, v.to_string(), "a finite weight >= 0"));
            }
        }
        if self.band_every_blocks == 0 {
            return Err(bad("band_every_blocks", "0".into(), "at least 1"));
        }
        if !(2..=64).contains(&self.band_cells_per_side) {
            return Err(bad("band_cells_per_side", self.band_cells_per_side.to_string(), "2..=64"));
        }
        if let Some(k) = self.band_until_step
            && !(1..=horizon).contains(&k)
        {
            return Err(bad(
                "band_until_step",
                k.to_string(),
                &format!("a prediction step 1..={horizon} (design.horizon), or none"),
            ));
        }
        Ok(())
    }

    /// The band cells on an `nx x ny` grid (indices j nx + i).
    pub fn band_cells(&self, nx: usize, ny: usize) -> Vec<usize> {
        let pick = |n: usize| -> Vec<usize> {
            let k = self.band_cells_per_side.min(n).max(1);
            let mut v: Vec<usize> =
                (0..k)
                    .map(|i| {
                        if k == 1 { 0 } else { (i as f64 * (n - 1) as f64 / (k - 1) as f64).round() as usize }
                    })
                    .collect();
            v.dedup();
            v
        };
        let (xs, ys) = (pick(nx), pick(ny));
        ys.iter().flat_map(|&j| xs.iter().map(move |&i| j * nx + i)).collect()
    }
}

/// What the running MPC has done.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MpcStats {
    /// QPs solved to a plan.
    pub solves: usize,
    /// Frames without a plan (the fallback ran).
    pub failures: usize,
    /// The last frame's error, if it had one.
    pub last_error: Option<MpcError>,
    /// The last successful solve.
    pub last_solve: Option<SolveInfo>,
    /// Solver iterations over the solved frames, and the most in one.
    pub iterations_total: u64,
    /// See `iterations_total`.
    pub iterations_max: u32,
    /// Frames the ADMM solved by polishing.
    pub polished_solves: usize,
    /// Frames the ADMM did not finish, planned by the dense interior point.
    pub dense_interior_point_solves: usize,
    /// Frames neither finished, planned by Clarabel.
    pub interior_point_solves: usize,
    /// The band of the last frame and the least and largest so far, K
    /// (with `band_fraction`).
    pub band_k_last: Option<f64>,
    /// See `band_k_last`.
    pub band_k_range: Option<(f64, f64)>,
}

/// The running MPC.
#[derive(Debug)]
pub struct MpcController {
    est: Estimator,
    qp: MpcQp,
    solver: QpSolver,
    fallback_k_x: Mat<f64>,
    dc_inverse: Mat<f64>,
    modes_per_offset: Mat<f64>,
    setpoints: Vec<Setpoint>,
    limits_w: [(f64, f64); N_PATCHES],
    rate_w_per_frame: Option<[f64; N_PATCHES]>,
    applied_w: [f64; N_PATCHES],
    last_t_s: Option<f64>,
    stats: MpcStats,
    scaled_band: Option<PlantScaledBand>,
    /// The band's own filter, if any (`band_disturbance_w_per_sqrt_s`).
    band_est: Option<Estimator>,
}

/// The weights of `[design]` the MPC uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MpcWeights {
    /// On squared point errors, per K^2.
    pub q_points_per_k2: f64,
    /// On the mean square non-uniformity, per K^2.
    pub q_uniformity_per_k2: f64,
    /// On squared powers off their steady value, per W^2.
    pub r_per_w2: f64,
}

impl MpcController {
    /// A controller at rest. `cells` are the band cells' rows and rest
    /// values (used when `opts.band_k` is set) and `band_est` the band's own
    /// filter (None: `est` for the band too); `fallback_k_x` the LQR gain
    /// of a frame without a plan; `limit_percent` of full duty bounds the commands.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        est: Estimator,
        band_est: Option<Estimator>,
        horizon: usize,
        weights: MpcWeights,
        opts: &MpcOptions,
        cells: Option<(Mat<f64>, Vec<f64>)>,
        fallback_k_x: Mat<f64>,
        setpoints: Vec<Setpoint>,
        limit_percent: f64,
    ) -> Result<Self, ControlError> {
        opts.validate(horizon)?;
        let plant = est.plant().clone();
        let r = plant.n_states();
        let dc_inverse = plant.dc_gain().partial_piv_lu().inverse();
        if !dc_inverse.norm_max().is_finite() {
            return Err(ControlError::Design {
                key: "plant".into(),
                message: "the steady-state gain from the 16 patches to the 16 points is singular".into(),
            });
        }
        let inv_ia_b = Mat::from_fn(r, N_PATCHES, |j, p| plant.b_u[(j, p)] / (1.0 - plant.decay[j]));
        let modes_per_offset = &inv_ia_b * &dc_inverse;
        let frac = limit_percent / 100.0;
        let limits_w: [(f64, f64); N_PATCHES] =
            std::array::from_fn(|p| (-plant.gain_cool_w[p] * frac, plant.gain_heat_w[p] * frac));
        let rate_w_per_frame = opts.rate_limit_counts_per_s.map(|c| {
            std::array::from_fn(|p| {
                c * plant.dt_s / PWM_FULL_COUNTS as f64 * plant.gain_heat_w[p].min(plant.gain_cool_w[p])
            })
        });
        let mut scaled_band = None;
        let band = match (opts.band_k, cells) {
            (Some(band_k), Some((rows, rest_c))) if rows.ncols() == r && rows.nrows() == rest_c.len() => {
                scaled_band = opts
                    .band_fraction
                    .map(|f| PlantScaledBand::new(&plant, f, band_k, rows.clone(), rest_c.clone(), limits_w));
                Some(BandSpec {
                    band_k,
                    hard: opts.band_hard,
                    penalty_per_k: opts.band_penalty_per_k,
                    penalty_per_k2: opts.band_penalty_per_k2,
                    every_blocks: opts.band_every_blocks,
                    until_step: opts.band_until_step,
                    rows,
                    rest_c,
                })
            }
            (Some(_), _) => {
                return Err(ControlError::File {
                    key: "mpc.cell_rows".into(),
                    found: "no band cells matching the plant's modes".into(),
                    allowed: format!("cells x {r} rows and one rest value per cell"),
                });
            }
            (None, _) => None,
        };
        let terminal = terminal_cost(&plant, &weights, opts.block_frames)?;
        let spec = QpSpec {
            horizon,
            block_frames: opts.block_frames,
            move_blocks: opts.move_blocks,
            q_points_per_k2: weights.q_points_per_k2,
            q_uniformity_per_k2: weights.q_uniformity_per_k2,
            r_per_w2: weights.r_per_w2,
            r_rate_per_w2: opts.r_rate_per_w2,
            terminal,
            limits_w,
            rate_w_per_frame,
            band,
        };
        let qp = MpcQp::new(&plant, spec);
        let solver = QpSolver::new(&qp)
            .map_err(|e| ControlError::Design { key: "mpc".into(), message: e.to_string() })?;
        Ok(Self {
            est,
            qp,
            solver,
            fallback_k_x,
            dc_inverse,
            modes_per_offset,
            setpoints,
            limits_w,
            rate_w_per_frame,
            applied_w: [0.0; N_PATCHES],
            last_t_s: None,
            stats: MpcStats::default(),
            scaled_band,
            band_est,
        })
    }

    /// The estimator (for inspection and tests).
    pub fn estimator(&self) -> &Estimator {
        &self.est
    }

    /// The band's own filter, if it has one (for inspection and tests).
    pub fn band_estimator(&self) -> Option<&Estimator> {
        self.band_est.as_ref()
    }

    /// What it has done so far.
    pub fn stats(&self) -> &MpcStats {
        &self.stats
    }

    /// The patch powers applied last, W.
    pub fn applied_w(&self) -> [f64; N_PATCHES] {
        self.applied_w
    }

    /// The power limits per patch, W.
    pub fn limits_w(&self) -> [(f64, f64); N_PATCHES] {
        self.limits_w
    }

    /// Predicts over the frames since the last one and takes in this frame.
    fn observe(
        &mut self,
        t_s: f64,
        measured_c: &[Option<f64>; N_PATCHES],
        image: Option<&[u16]>,
        flags: u16,
    ) {
        let t0 = self.last_t_s.replace(t_s);
        for est in std::iter::once(&mut self.est).chain(self.band_est.as_mut()) {
            est.predict_since(t0, t_s, &self.applied_w);
            est.correct_frame(measured_c, image, flags);
        }
    }

    /// The steady targets (modes, powers) at `t_s`; None before any setpoint.
    fn targets(&self, t_s: f64, ambient_c: f64) -> Option<(Vec<f64>, [f64; N_PATCHES])> {
        let sp = setpoints_at(&self.setpoints, t_s, ambient_c);
        if sp.iter().all(Option::is_none) {
            return None;
        }
        let plant = self.est.plant();
        let bias = self.est.point_bias_k();
        let offset: [f64; N_PATCHES] =
            std::array::from_fn(|p| sp[p].map_or(0.0, |v| v - plant.y_rest_c[p] - bias[p]));
        let d = self.est.disturbance_w();
        let x_ss = (0..plant.n_states())
            .map(|j| (0..N_PATCHES).map(|o| self.modes_per_offset[(j, o)] * offset[o]).sum())
            .collect();
        let u_ss = std::array::from_fn(|p| {
            (0..N_PATCHES).map(|o| self.dc_inverse[(p, o)] * offset[o]).sum::<f64>() - d[p]
        });
        Some((x_ss, u_ss))
    }

    /// Within the limits and the rate from the last applied command.
    fn clamp(&self, u: [f64; N_PATCHES]) -> [f64; N_PATCHES] {
        std::array::from_fn(|p| {
            let (lo, hi) = self.limits_w[p];
            let v = match &self.rate_w_per_frame {
                Some(rate) => u[p].clamp(self.applied_w[p] - rate[p], self.applied_w[p] + rate[p]),
                None => u[p],
            };
            v.clamp(lo, hi)
        })
    }

    /// The plan's first move for this frame, W (already observed).
    fn plan(&mut self, t_s: f64, ambient_c: f64) -> Result<[f64; N_PATCHES], MpcError> {
        let Some((x_ss, u_ss)) = self.targets(t_s, ambient_c) else {
            return Ok([0.0; N_PATCHES]);
        };
        let (x0, d) = (self.est.modes(), self.est.disturbance_w());
        // The band's cells and level from its own filter when it has one.
        let band_est = self.band_est.as_ref().unwrap_or(&self.est);
        let (band_x0, band_d) = (band_est.modes(), band_est.disturbance_w());
        if let Some(sb) = &self.scaled_band {
            let sp = setpoints_at(&self.setpoints, t_s, ambient_c);
            let offset_k = mean_offset_k(&sp, &self.est.plant().y_rest_c).unwrap_or(0.0);
            let band_k = sb.band_k(&band_d, offset_k);
            self.qp.set_band_k(band_k);
            self.stats.band_k_last = Some(band_k);
            let (lo, hi) = self.stats.band_k_range.unwrap_or((band_k, band_k));
            self.stats.band_k_range = Some((lo.min(band_k), hi.max(band_k)));
        }
        let q = self.qp.linear_cost(x0, &d, &x_ss, &u_ss, &self.applied_w);
        let b = self.qp.rhs(band_x0, &band_d, &self.applied_w);
        let (z, info) = self.solver.solve(&q, &b)?;
        let u0 = self.qp.first_move(&z);
        self.stats.solves += 1;
        self.stats.iterations_total += u64::from(info.iterations);
        self.stats.iterations_max = self.stats.iterations_max.max(info.iterations);
        self.stats.polished_solves += usize::from(info.polished);
        self.stats.dense_interior_point_solves += usize::from(info.dense_interior_point);
        self.stats.interior_point_solves += usize::from(info.interior_point);
        self.stats.last_solve = Some(info);
        // The solver's tolerance may leave u0 a hair outside a limit.
        Ok(self.clamp(u0))
    }

    /// One frame: the commands in counts, or why this frame has no plan
    /// (then nothing is applied and the caller decides).
    pub fn step(
        &mut self,
        t_s: f64,
        measured_c: &[Option<f64>; N_PATCHES],
        flags: u16,
        ambient_c: f64,
    ) -> Result<[f64; N_PATCHES], MpcError> {
        self.observe(t_s, measured_c, None, flags);
        let u = self.plan(t_s, ambient_c)?;
        self.applied_w = u;
        Ok(self.est.plant().counts_for_w(&u))
    }

    /// The LQR state feedback of a frame without a plan, W.
    fn fallback(&self, t_s: f64, ambient_c: f64) -> [f64; N_PATCHES] {
        let Some((x_ss, u_ss)) = self.targets(t_s, ambient_c) else {
            return [0.0; N_PATCHES];
        };
        let x = self.est.modes();
        let u = std::array::from_fn(|p| {
            u_ss[p] - (0..x.len()).map(|j| self.fallback_k_x[(p, j)] * (x[j] - x_ss[j])).sum::<f64>()
        });
        self.clamp(u)
    }
}

/// The LQR's Riccati solution on the blocked model: the horizon's tail.
fn terminal_cost(
    plant: &DiscretePlant,
    w: &MpcWeights,
    block_frames: usize,
) -> Result<Mat<f64>, ControlError> {
    let r = plant.n_states();
    let ad: Vec<f64> = plant.decay.iter().map(|d| d.powi(block_frames as i32)).collect();
    let a = Mat::from_fn(r, r, |i, j| if i == j { ad[i] } else { 0.0 });
    let b = Mat::from_fn(r, N_PATCHES, |i, p| (1.0 - ad[i]) / (1.0 - plant.decay[i]) * plant.b_u[(i, p)]);
    let ctc = plant.c_points.transpose() * &plant.c_points;
    let q = Mat::from_fn(r, r, |i, j| {
        w.q_points_per_k2 * ctc[(i, j)] + w.q_uniformity_per_k2 * plant.q_uniformity[(i, j)]
    });
    let rm = Mat::from_fn(N_PATCHES, N_PATCHES, |i, j| if i == j { w.r_per_w2 } else { 0.0 });
    Ok(solve_dare(&a, &b, &q, &rm)?.x)
}

impl Controller for MpcController {
    fn reads_image(&self) -> bool {
        self.est.reads_image()
    }

    fn update_with_image(
        &mut self,
        t_s: f64,
        measured_c: &[Option<f64>; N_PATCHES],
        image: Option<&[u16]>,
        flags: u16,
        ambient_c: f64,
    ) -> [f64; N_PATCHES] {
        self.observe(t_s, measured_c, image, flags);
        let u = match self.plan(t_s, ambient_c) {
            Ok(u) => {
                self.stats.last_error = None;
                u
            }
            Err(e) => {
                self.stats.failures += 1;
                self.stats.last_error = Some(e);
                self.fallback(t_s, ambient_c)
            }
        };
        self.applied_w = u;
        self.est.plant().counts_for_w(&u)
    }

    fn setpoints_c(&self, t_s: f64, ambient_c: f64) -> [Option<f64>; N_PATCHES] {
        setpoints_at(&self.setpoints, t_s, ambient_c)
    }

    fn restart(&mut self) {
        self.est.reset();
        if let Some(be) = &mut self.band_est {
            be.reset();
        }
        self.applied_w = [0.0; N_PATCHES];
        self.last_t_s = None;
    }
}
