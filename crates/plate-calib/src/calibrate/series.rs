//! What given parameters predict on a recording, frame by frame and pixel
//! by pixel: the series behind [`super::evaluate`] and the figures of
//! `twin calibrate --plot`.

use std::path::Path;

use faer::Par;
use plate_model::{N_PATCHES, RigParams};

use super::data::{Data, FrameSet};
use super::engine::{Layout, Problem, predict_with_offsets};
use super::model::Gains;
use super::{CalibError, CalibrateOptions, FitParam, base_rig, load};

/// Measured and predicted temperatures at the 16 measurement points on one
/// window, the camera offset of each FFC interval fitted as in the
/// calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowSeries {
    /// The window, s (clipped to the frames).
    pub window_s: [f64; 2],
    /// Time of each usable frame (FFC frames left out), s.
    pub time_s: Vec<f64>,
    /// Measured temperature per frame and point, deg C.
    pub measured_c: Vec<[f64; N_PATCHES]>,
    /// Predicted temperature per frame and point (with the offsets), deg C.
    pub predicted_c: Vec<[f64; N_PATCHES]>,
    /// Start of each FFC interval of the window, s.
    pub interval_starts_s: Vec<f64>,
}

/// The residual (measured - predicted) over the plate: one value per camera
/// pixel that lies wholly on the plate, NaN elsewhere.
#[derive(Debug, Clone, PartialEq)]
pub struct ResidualMap {
    /// Camera width and height, pixels.
    pub width: usize,
    /// Camera height, pixels.
    pub height: usize,
    /// RMS residual over the frames used, K, row-major (`row * width + column`).
    pub rms_k: Vec<f64>,
    /// Mean residual over the frames used, K, row-major: the model's
    /// systematic error pattern.
    pub mean_k: Vec<f64>,
    /// Frames used (every n-th of the fit window).
    pub frames: usize,
    /// The window, s.
    pub window_s: [f64; 2],
}

/// [`fitted_series`]' result.
#[derive(Debug, Clone, PartialEq)]
pub struct FittedSeries {
    /// The fit window.
    pub fit: WindowSeries,
    /// The validation window, when the options give one.
    pub validation: Option<WindowSeries>,
    /// The residual over the plate on the fit window.
    pub residual_map: ResidualMap,
}

/// Calls `f` with the problem of predicting `o`'s frames of the recording
/// with every parameter given by `params` (nothing fitted but the offsets),
/// its modal model and the gains.
fn with_given<R>(
    path: &Path,
    params: &RigParams,
    o: &CalibrateOptions,
    f: impl FnOnce(&Problem<'_>, &dyn Fn(&FrameSet) -> (Vec<f64>, Vec<f64>)) -> R,
) -> Result<R, CalibError> {
    let mut o = o.clone();
    // A lumped sink comes from `params` itself, never from the fit list.
    o.fit.retain(|p| *p != FitParam::SinkDynamics);
    o.base = Some(params.clone());
    let data = load(path, &o)?;
    let base = base_rig(&o, &data);
    let gains = Gains::of(&base);
    let pb = Problem {
        data: &data,
        base,
        grid: data.grid,
        reduced: o.reduced.clone(),
        layout: Layout { nl: Vec::new(), cols: Vec::new(), fixed: gains },
        par: Par::Seq,
        parallel: o.parallel,
        fd_step: o.fd_step,
        cancel: o.cancel.clone(),
    };
    let (modal, prop) = pb.modal(&[])?;
    let predict = |fs: &FrameSet| predict_with_offsets(&pb, &modal, &prop, fs, &gains);
    Ok(f(&pb, &predict))
}

/// The FIT % and RMSE of `params` on the options' windows (see [`super::evaluate`]).
pub(super) fn evaluate_given(
    path: &Path,
    params: &RigParams,
    o: &CalibrateOptions,
) -> Result<super::Evaluation, CalibError> {
    with_given(path, params, o, |pb, predict| {
        let one = |fs: &FrameSet| {
            let (yhat, off) = predict(fs);
            super::stats(pb.data, fs, &yhat, off)
        };
        super::Evaluation { fit: one(&pb.data.fit), validation: pb.data.validate.as_ref().map(one) }
    })
}

fn window_series(data: &Data, fs: &FrameSet, yhat: &[f64]) -> WindowSeries {
    let n_out = data.n_out();
    let points = |v: &[f64]| -> Vec<[f64; N_PATCHES]> {
        v.chunks_exact(n_out).map(|row| std::array::from_fn(|p| row[p])).collect()
    };
    WindowSeries {
        window_s: fs.window,
        time_s: fs.events.iter().map(|&e| data.timeline.t[e]).collect(),
        measured_c: points(&fs.y),
        predicted_c: points(yhat),
        interval_starts_s: fs
            .global_interval
            .iter()
            .map(|&g| data.interval_starts_s[g].max(fs.window[0]))
            .collect(),
    }
}

/// What `params` predict on the recording at `path`: the 16 points'
/// series on the options' fit and validation windows, and the residual
/// over every plate pixel on at most `map_frames` frames of the fit window
/// (every n-th), each pixel its own output. The camera offsets are fitted
/// per FFC interval as in [`super::calibrate`] (for the map, one offset per
/// interval shared by all plate pixels, so the map shows the model's
/// spatial error). Options as in [`super::evaluate`].
pub fn fitted_series(
    path: impl AsRef<Path>,
    params: &RigParams,
    options: &CalibrateOptions,
    map_frames: usize,
) -> Result<FittedSeries, CalibError> {
    let path = path.as_ref();
    let mut o = options.clone();
    o.pixels_all = false;
    let (fit, validation) = with_given(path, params, &o, |pb, predict| {
        let fit = window_series(pb.data, &pb.data.fit, &predict(&pb.data.fit).0);
        let val = pb.data.validate.as_ref().map(|fs| window_series(pb.data, fs, &predict(fs).0));
        (fit, val)
    })?;

    let mut m = options.clone();
    m.pixels_all = true;
    m.pixel_bin = 1;
    m.validate_s = None;
    m.frame_stride = fit.time_s.len().div_ceil(map_frames.max(1)).max(1) * options.frame_stride.max(1);
    let residual_map = with_given(path, params, &m, |pb, predict| {
        let data = pb.data;
        let fs = &data.fit;
        let (yhat, _) = predict(fs);
        let (width, height) = (data.mapping.width as usize, data.mapping.height as usize);
        let (mut rms_k, mut mean_k) = (vec![f64::NAN; width * height], vec![f64::NAN; width * height]);
        let (n_out, nf) = (data.n_out(), fs.n_frames());
        // Outputs past the 16 points are single plate pixels (bin 1).
        for (o, members) in data.outputs.iter().enumerate().skip(N_PATCHES) {
            let (c, r) = data.pixels[members[0]];
            let (mut s, mut s2) = (0.0, 0.0);
            for f in 0..nf {
                let e = fs.y[f * n_out + o] - yhat[f * n_out + o];
                s += e;
                s2 += e * e;
            }
            mean_k[r * width + c] = s / nf as f64;
            rms_k[r * width + c] = (s2 / nf as f64).sqrt();
        }
        ResidualMap { width, height, rms_k, mean_k, frames: nf, window_s: fs.window }
    })?;
    Ok(FittedSeries { fit, validation, residual_map })
}
