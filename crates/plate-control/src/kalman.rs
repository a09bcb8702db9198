//! A steady-state Kalman filter on the [`DiscretePlant`], fed by the 16
//! points or by the camera's plate pixels in blocks ([`crate::blocks`]),
//! estimating the modal field and a per-patch input disturbance (W, a
//! random walk): what the model gets wrong at steady state (a gain, a
//! local loss, a warming sink under the patches) shows up there, which
//! makes the estimate offset-free.
//!
//! The camera's flat-field corrections are handled from the frame flags:
//! while an FFC is in progress the frame repeats an old image, so the
//! filter only predicts; on the first frame after it (flag FFC_FINISHED,
//! or the first live frame after a freeze) the common offset step of the
//! image is taken as the mean innovation over the measurements and removed
//! from every later one, so the step never reaches the field estimate. A
//! dropout (no frame; for a block filter, no image of the camera's size)
//! is a prediction without an update.

use faer::Mat;
use faer::prelude::*;
use plate_model::{N_PATCHES, frame_flags};

use crate::ControlError;
use crate::blocks::{BlockOutputs, block_noise_k};
use crate::dare::solve_dare;
use crate::plant::DiscretePlant;

/// Noise levels the gain is designed for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KalmanNoise {
    /// Measurement noise of each point, K (standard deviation).
    pub measurement_k: f64,
    /// Unmodelled input noise on each patch, W (standard deviation per sample).
    pub input_w: f64,
    /// Drift rate of the input disturbance, W per sqrt(s).
    pub disturbance_w_per_sqrt_s: f64,
}

/// The steady-state gain L, (r + 16) x 16: z+ = z- + L (y - C z-), for the
/// state z = [dx; d] (modes, input disturbance), measuring the 16 points.
pub fn design_gain(plant: &DiscretePlant, noise: &KalmanNoise) -> Result<Mat<f64>, ControlError> {
    gain_for(plant, &plant.c_points, &[noise.measurement_k; N_PATCHES], noise)
}

/// The steady-state gain, (r + 16) x blocks, measuring the means of
/// `outputs`' pixel blocks (each block's noise from `noise.measurement_k`
/// per pixel, [`block_noise_k`] with `floor_k`).
pub fn design_block_gain(
    plant: &DiscretePlant,
    outputs: &BlockOutputs,
    noise: &KalmanNoise,
    floor_k: f64,
) -> Result<Mat<f64>, ControlError> {
    let sigma = block_noise_k(&outputs.blocks, noise.measurement_k, floor_k);
    gain_for(plant, &outputs.rows, &sigma, noise)
}

/// The gain for measurements `c_meas` (m x r) with noise `sigma_k` each.
fn gain_for(
    plant: &DiscretePlant,
    c_meas: &Mat<f64>,
    sigma_k: &[f64],
    noise: &KalmanNoise,
) -> Result<Mat<f64>, ControlError> {
    let r = plant.n_states();
    let n = r + N_PATCHES;
    let m = c_meas.nrows();
    let a = augmented_a(plant);
    let c = Mat::from_fn(m, n, |o, j| if j < r { c_meas[(o, j)] } else { 0.0 });
    let su2 = noise.input_w * noise.input_w;
    let sd2 = noise.disturbance_w_per_sqrt_s.powi(2) * plant.dt_s;
    let bbt = &plant.b_u * plant.b_u.transpose();
    let q = Mat::from_fn(n, n, |i, j| match (i < r, j < r) {
        (true, true) => su2 * bbt[(i, j)] + if i == j { 1e-12 } else { 0.0 },
        (false, false) if i == j => sd2,
        _ => 0.0,
    });
    let rm = Mat::from_fn(m, m, |i, j| if i == j { sigma_k[i].powi(2) } else { 0.0 });
    // The filter's Riccati equation is the dual (A', C') of the regulator's.
    let sol = solve_dare(&a.transpose().to_owned(), &c.transpose().to_owned(), &q, &rm)?;
    let p = sol.x;
    let s = &c * &p * c.transpose() + &rm;
    // L = P C' S^-1 = (S^-1 C P)' (S, P symmetric).
    Ok(s.partial_piv_lu().solve(&c * &p).transpose().to_owned())
}

/// [A B; 0 I]: the modes driven by command plus disturbance.
pub(crate) fn augmented_a(plant: &DiscretePlant) -> Mat<f64> {
    let r = plant.n_states();
    Mat::from_fn(r + N_PATCHES, r + N_PATCHES, |i, j| match (i < r, j < r) {
        (true, true) if i == j => plant.decay[i],
        (true, false) => plant.b_u[(i, j - r)],
        (false, false) if i == j => 1.0,
        _ => 0.0,
    })
}

/// The running filter.
#[derive(Debug, Clone)]
pub struct Estimator {
    plant: DiscretePlant,
    gain: Mat<f64>,
    /// [dx; d].
    z: Vec<f64>,
    /// Common offset of the image since the first frame (FFC steps), K.
    offset_k: f64,
    /// A frozen (FFC) frame was seen and no live one since.
    after_freeze: bool,
    /// The pixel blocks it measures instead of the points (None: the points).
    blocks: Option<BlockOutputs>,
    /// Frames whose image was missing or of another size (block filter).
    images_unusable: u64,
    /// The measured points' mean residual from the estimate, K (block filter).
    point_bias_k: [f64; N_PATCHES],
    /// That mean's time constant, s (0: not kept).
    point_bias_time_s: f64,
}

impl Estimator {
    /// A filter on the 16 points at the plant's rest state.
    pub fn new(plant: DiscretePlant, gain: Mat<f64>) -> Result<Self, ControlError> {
        Self::with_outputs(plant, gain, None)
    }

    /// A filter on `blocks` (None: the 16 points) at the plant's rest state.
    pub fn with_outputs(
        plant: DiscretePlant,
        gain: Mat<f64>,
        blocks: Option<BlockOutputs>,
    ) -> Result<Self, ControlError> {
        let n = plant.n_states() + N_PATCHES;
        let (m, what) = match &blocks {
            Some(b) => (b.rows.nrows(), "pixel blocks"),
            None => (N_PATCHES, "16 points"),
        };
        if gain.nrows() != n || gain.ncols() != m {
            return Err(ControlError::File {
                key: "kalman.gain".into(),
                found: format!("{} x {}", gain.nrows(), gain.ncols()),
                allowed: format!("{n} x {m} (modes + 16 disturbances, by {m} {what})"),
            });
        }
        if let Some(b) = &blocks
            && (b.rows.ncols() != plant.n_states() || b.rest_c.len() != m)
        {
            return Err(ControlError::File {
                key: "kalman.block_rows".into(),
                found: format!("{} x {} rows, {} rest values", m, b.rows.ncols(), b.rest_c.len()),
                allowed: format!("{m} x {} (blocks by modes) and {m} rest values", plant.n_states()),
            });
        }
        Ok(Self {
            plant,
            gain,
            z: vec![0.0; n],
            offset_k: 0.0,
            after_freeze: false,
            blocks,
            images_unusable: 0,
            point_bias_k: [0.0; N_PATCHES],
            point_bias_time_s: 0.0,
        })
    }

    /// Whether it measures pixel blocks (and so needs every frame's image).
    pub fn reads_image(&self) -> bool {
        self.blocks.is_some()
    }

    /// Frames a block filter could not use: no image, or not the camera's size.
    pub fn images_unusable(&self) -> u64 {
        self.images_unusable
    }

    /// Back to rest.
    pub fn reset(&mut self) {
        self.z.fill(0.0);
        self.offset_k = 0.0;
        self.after_freeze = false;
        self.point_bias_k = [0.0; N_PATCHES];
    }

    /// The plant it runs on.
    pub fn plant(&self) -> &DiscretePlant {
        &self.plant
    }

    /// One sample ahead with patch powers `u_w` held.
    pub fn predict(&mut self, u_w: &[f64; N_PATCHES]) {
        let r = self.plant.n_states();
        let (dx, d) = self.z.split_at_mut(r);
        for (i, x) in dx.iter_mut().enumerate() {
            let drive: f64 = (0..N_PATCHES).map(|p| self.plant.b_u[(i, p)] * (u_w[p] + d[p])).sum();
            *x = self.plant.decay[i] * *x + drive;
        }
    }

    /// Predicts over the samples from the last update at `from_s` (None:
    /// this is the first) to `to_s` with `u_w` held: one normally, more
    /// after a gap in the frames (at most 100,000).
    pub fn predict_since(&mut self, from_s: Option<f64>, to_s: f64, u_w: &[f64; N_PATCHES]) {
        let Some(t0) = from_s else { return };
        let steps = ((to_s - t0) / self.plant.dt_s).round().max(0.0) as usize;
        for _ in 0..steps.min(100_000) {
            self.predict(u_w);
        }
    }

    /// The measurement update with a frame's points (None: a dropout) and
    /// flags. Returns whether the frame was used.
    pub fn correct(&mut self, measured_c: &[Option<f64>; N_PATCHES], flags: u16) -> bool {
        self.correct_frame(measured_c, None, flags)
    }

    /// The measurement update with a frame's points, its image (what a
    /// block filter measures; row-major centikelvin) and flags. Returns
    /// whether the frame was used.
    pub fn correct_frame(
        &mut self,
        measured_c: &[Option<f64>; N_PATCHES],
        image: Option<&[u16]>,
        flags: u16,
    ) -> bool {
        if flags & frame_flags::FFC_IN_PROGRESS != 0 {
            self.after_freeze = true;
            return false;
        }
        let (y, pred) = match &self.blocks {
            None => {
                let Some(y) = measured_c.iter().copied().collect::<Option<Vec<f64>>>() else {
                    return false;
                };
                (y, self.points_c().to_vec())
            }
            Some(b) => {
                let has_frame = measured_c.iter().all(Option::is_some);
                let Some(y) = image.filter(|_| has_frame).and_then(|im| b.blocks.means_c(im)) else {
                    // A frame without a usable image: a dropout for this filter.
                    self.images_unusable += has_frame as u64;
                    return false;
                };
                (y, b.values_c(&self.z[..self.plant.n_states()]))
            }
        };
        let m = y.len();
        let mut innov: Vec<f64> = (0..m).map(|o| y[o] - self.offset_k - pred[o]).collect();
        if flags & frame_flags::FFC_FINISHED != 0 || self.after_freeze {
            let step = innov.iter().sum::<f64>() / m as f64;
            self.offset_k += step;
            innov.iter_mut().for_each(|v| *v -= step);
            self.after_freeze = false;
        }
        for (i, zi) in self.z.iter_mut().enumerate() {
            *zi += (0..m).map(|o| self.gain[(i, o)] * innov[o]).sum::<f64>();
        }
        if self.blocks.is_some() && self.point_bias_time_s > 0.0 {
            let a = -(-self.plant.dt_s / self.point_bias_time_s).exp_m1();
            let est = self.points_c();
            for p in 0..N_PATCHES {
                if let Some(y) = measured_c[p] {
                    self.point_bias_k[p] += a * (y - self.offset_k - est[p] - self.point_bias_k[p]);
                }
            }
        }
        true
    }

    /// Keeps the mean of the measured points' residual from the estimate
    /// over this time constant, s (0, the default: not kept). Only a block
    /// filter keeps one: a filter on the points is offset-free at them.
    pub fn set_point_bias_time_s(&mut self, time_s: f64) {
        self.point_bias_time_s = time_s;
    }

    /// The measured points' mean residual from the estimate, K: what a
    /// block filter's field misses at the points (0 for a points filter).
    pub fn point_bias_k(&self) -> [f64; N_PATCHES] {
        self.point_bias_k
    }

    /// The estimated points (noise-free, without the image offset), deg C.
    pub fn points_c(&self) -> [f64; N_PATCHES] {
        let r = self.plant.n_states();
        std::array::from_fn(|p| {
            self.plant.y_rest_c[p] + (0..r).map(|j| self.plant.c_points[(p, j)] * self.z[j]).sum::<f64>()
        })
    }

    /// The modal state (deviation from rest).
    pub fn modes(&self) -> &[f64] {
        &self.z[..self.plant.n_states()]
    }

    /// The estimated input disturbance per patch, W.
    pub fn disturbance_w(&self) -> [f64; N_PATCHES] {
        let r = self.plant.n_states();
        std::array::from_fn(|p| self.z[r + p])
    }

    /// The image offset taken out so far (FFC steps), K.
    pub fn offset_k(&self) -> f64 {
        self.offset_k
    }

    /// A point measurement with the image offset removed, deg C.
    pub fn corrected(&self, measured_c: f64) -> f64 {
        measured_c - self.offset_k
    }

    /// Mean square non-uniformity of the estimated field, K^2.
    pub fn nonuniformity_k2(&self) -> f64 {
        let x = self.modes();
        let q = &self.plant.q_uniformity;
        (0..x.len()).map(|i| (0..x.len()).map(|j| x[i] * q[(i, j)] * x[j]).sum::<f64>()).sum()
    }
}
