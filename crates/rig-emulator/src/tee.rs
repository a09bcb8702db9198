//! The recorder the emulator runs the simulation with: everything goes on
//! to the caller's recorder, and the frames and command changes are kept
//! for the emulator to serve.

use plate_model::N_PATCHES;
use plate_sim::camera::Frame;
use plate_sim::{Recorder, RecorderError};
use std::ops::ControlFlow;

/// Passes everything on to the caller's recorder and keeps what the
/// emulator must serve: the frames and the command changes.
pub(crate) struct Tee<'a> {
    pub(crate) inner: &'a mut dyn Recorder,
    pub(crate) frames: Vec<Frame>,
    pub(crate) commands: Vec<(f64, [i16; N_PATCHES])>,
    pub(crate) stopped: bool,
}

impl Recorder for Tee<'_> {
    fn frame(&mut self, frame: &Frame) -> Result<(), RecorderError> {
        self.inner.frame(frame)?;
        self.frames.push(frame.clone());
        Ok(())
    }

    fn command(&mut self, t_s: f64, counts: &[i16; N_PATCHES]) -> Result<(), RecorderError> {
        self.inner.command(t_s, counts)?;
        self.commands.push((t_s, *counts));
        Ok(())
    }

    fn field(&mut self, t_s: f64, field_c: &[f64]) -> Result<(), RecorderError> {
        self.inner.field(t_s, field_c)
    }

    fn ambient(&mut self, t_s: f64, temp_c: f64) -> Result<(), RecorderError> {
        self.inner.ambient(t_s, temp_c)
    }

    fn wants_truth(&self) -> bool {
        self.inner.wants_truth()
    }

    fn truth(&mut self, t_s: f64, points_c: &[f64; N_PATCHES], image_c: &[f64]) -> Result<(), RecorderError> {
        self.inner.truth(t_s, points_c, image_c)
    }

    fn progress(&mut self, t_s: f64) -> ControlFlow<()> {
        let flow = self.inner.progress(t_s);
        self.stopped |= flow.is_break();
        flow
    }
}
