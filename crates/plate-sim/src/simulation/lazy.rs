//! Frames synthesized lazily: the noise-free values at the 16 measurement
//! pixels only, the image built on demand (see
//! [`Simulation::set_lazy_frames`]).

use super::{Integrator, LazyFrames, Simulation};
use crate::camera::{CameraSim, Frame};
use plate_model::N_PATCHES;

impl Simulation {
    /// Synthesizes camera frames lazily from now on (call before the first
    /// [`Self::advance_to`]; no effect without a camera): each frame's
    /// noise-free values are taken at the 16 measurement pixels only (the
    /// reduced model's outputs, no reconstruction of the field) and only
    /// their noise is drawn (by position: camera/noise.rs), so the points
    /// are what a whole frame gives, and the recorder gets frames with no
    /// pixels. [`Self::last_frame_pixels`] builds the last frame's image on
    /// demand, [`Self::last_frame_points_c`] has its points. For a caller
    /// that reads points every frame and images seldom (`plate_twin.Twin`).
    /// No effect either when the scenario's controller reads whole images
    /// (a filter fed by pixel blocks): it needs every frame's.
    pub fn set_lazy_frames(&mut self) {
        if self.controller.as_ref().is_some_and(|c| c.reads_image()) {
            return;
        }
        let (Some(cam), Some(pts)) = (&self.camera, self.point_pixels) else { return };
        let width = cam.size().0;
        let pixels = pts.iter().map(|&(c, r)| r * width + c).collect();
        self.lazy = Some(LazyFrames { pixels, state: Vec::new(), background_c: 0.0, rendered: false });
    }

    /// The 16 points of the last frame, deg C, in lazy mode (None before a frame).
    pub fn last_frame_points_c(&self) -> Option<[f64; N_PATCHES]> {
        let counts = self.camera.as_ref()?.point_counts();
        (counts.len() == N_PATCHES)
            .then(|| std::array::from_fn(|p| counts[p] as f64 / 100.0 - plate_model::KELVIN_OFFSET))
    }

    /// The image of the last frame in lazy mode (row-major counts; the
    /// frozen frames of an FFC repeat the last rendered one), built now;
    /// None before a frame or when not lazy.
    pub fn last_frame_pixels(&self) -> Option<Vec<u16>> {
        let (lazy, cam) = (self.lazy.as_ref()?, self.camera.as_ref()?);
        if !lazy.rendered {
            return None;
        }
        let mut state = vec![0.0; self.op.n_states()];
        match &self.integ {
            // Cannot fail: the lengths are the model's.
            Integrator::Reduced { model, .. } => model.reconstruct_coords(&lazy.state, &mut state).ok()?,
            Integrator::Full { .. } => state.copy_from_slice(&lazy.state),
        }
        let (w, h) = cam.size();
        let mut clean = vec![0.0; w * h];
        cam.footprints().render(&self.grid, &state[..self.grid.n_cells()], lazy.background_c, &mut clean);
        cam.lazy_image(&clean, &lazy.pixels)
    }

    /// Noise-free values at the measurement pixels now, without
    /// reconstructing the reduced model's field when it is stale.
    pub(super) fn points_fast_c(&mut self) -> [f64; N_PATCHES] {
        match &self.integ {
            Integrator::Reduced { model, z } if !self.state_fresh => {
                let mut out = [0.0; N_PATCHES];
                model.outputs(z, &mut out);
                let bg = self.camera.as_ref().map_or(0.0, CameraSim::background_c);
                std::array::from_fn(|p| out[p] + self.point_background[p] * bg)
            }
            _ => self.points_c(),
        }
    }

    /// The lazy frame due now (see [`Self::set_lazy_frames`]).
    pub(super) fn capture_lazy(&mut self) -> Option<Frame> {
        let clean = self.points_fast_c();
        let (lazy, cam) = (self.lazy.as_mut()?, self.camera.as_mut()?);
        let frame = cam.capture_points(&lazy.pixels, &clean)?;
        if frame.flags & plate_model::frame_flags::FFC_IN_PROGRESS == 0 {
            lazy.state.clear();
            match &self.integ {
                Integrator::Reduced { z, .. } => lazy.state.extend_from_slice(z.coords()),
                Integrator::Full { .. } => lazy.state.extend_from_slice(&self.state),
            }
            lazy.background_c = cam.background_c();
            lazy.rendered = true;
        }
        Some(frame)
    }
}
