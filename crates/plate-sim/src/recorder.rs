//! What a run hands out: the [`Recorder`] trait, called in time order with
//! frames, commands, field snapshots and the air, and a recorder that keeps
//! nothing.

use crate::camera::Frame;
use plate_model::N_PATCHES;
use std::ops::ControlFlow;

/// An error a recorder returns; the run stops and hands it back.
pub type RecorderError = Box<dyn std::error::Error + Send + Sync>;

/// Receives what a run produces, in time order.
pub trait Recorder {
    /// A camera frame (not called during a dropout).
    fn frame(&mut self, _frame: &Frame) -> Result<(), RecorderError> {
        Ok(())
    }
    /// The host commands changed at `t_s` (always called at t = 0).
    fn command(&mut self, _t_s: f64, _counts: &[i16; N_PATCHES]) -> Result<(), RecorderError> {
        Ok(())
    }
    /// A snapshot of the plate (cells, deg C) at `t_s`.
    fn field(&mut self, _t_s: f64, _field_c: &[f64]) -> Result<(), RecorderError> {
        Ok(())
    }
    /// The air temperature, deg C, at `t_s` (only when the scenario's
    /// `[ambient]` drifts, every `ambient.record_interval_s`).
    fn ambient(&mut self, _t_s: f64, _temp_c: f64) -> Result<(), RecorderError> {
        Ok(())
    }
    /// Called after every frame (or event); `Break` stops the run cleanly.
    fn progress(&mut self, _t_s: f64) -> ControlFlow<()> {
        ControlFlow::Continue(())
    }
    /// Whether [`Self::truth`] should be called (it costs one more render of
    /// the image per frame): a view of the emulated rig's own state.
    fn wants_truth(&self) -> bool {
        false
    }
    /// The noise-free view at a frame's time, just before [`Self::frame`]
    /// (only when [`Self::wants_truth`]): the camera's image as its optics
    /// see the plate (deg C per pixel, row-major; no bias, FFC offset,
    /// freeze, noise or quantization) and the 16 points read from it.
    fn truth(
        &mut self,
        _t_s: f64,
        _points_c: &[f64; N_PATCHES],
        _image_c: &[f64],
    ) -> Result<(), RecorderError> {
        Ok(())
    }
}

/// A recorder that keeps nothing.
pub struct NullRecorder;
impl Recorder for NullRecorder {}
