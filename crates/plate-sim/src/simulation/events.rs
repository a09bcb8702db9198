//! The event loop: from event to event (camera frames, command changes,
//! fault boundaries, field snapshots, the air's samples), what is due at
//! each handed to the recorder, the controller run on each frame.

use super::{EVENT_EPS_S, Simulation};
use crate::error::SimError;
use crate::recorder::Recorder;
use plate_model::N_PATCHES;
use plate_model::inputs::to_pwm_counts;

impl Simulation {
    /// Handles every event up to and including `t_end_s`, stepping between them.
    pub fn advance_to(&mut self, t_end_s: f64, rec: &mut dyn Recorder) -> Result<(), SimError> {
        let t_end_s = t_end_s.min(self.scenario.run.duration_s);
        for (t, cmd) in std::mem::take(&mut self.pending_commands) {
            rec.command(t, &cmd).map_err(|source| SimError::Recorder { t_s: t, source })?;
        }
        if !self.started {
            self.started = true;
            self.handle_events(rec)?;
        }
        while self.t_s < t_end_s - EVENT_EPS_S && !self.summary.stopped_early {
            let next = self.next_event_time().min(t_end_s);
            self.integrate_to(next)?;
            self.handle_events(rec)?;
        }
        Ok(())
    }

    fn next_event_time(&self) -> f64 {
        let mut t = self.breakpoints.get(self.next_bp).copied().unwrap_or(f64::INFINITY);
        if let Some(cam) = &self.camera {
            t = t.min(cam.next_frame_time_s());
        } else if self.controller.is_some()
            || self.scenario.inputs.iter().any(|i| i.is_continuous())
            || !self.ambient.is_constant()
        {
            // Without a camera, commands (and a drifting air) are taken
            // anew every solver step: the reduced model's one step per
            // interval is exact only for inputs constant over it.
            t = t.min(self.t_s + self.scenario.solver.dt_s);
        }
        t
    }

    /// Everything due at the current time: field snapshot, frame,
    /// controller, new commands.
    fn handle_events(&mut self, rec: &mut dyn Recorder) -> Result<(), SimError> {
        let t = self.t_s;
        let rec_err = |source| SimError::Recorder { t_s: t, source };
        while self.breakpoints.get(self.next_bp).is_some_and(|&b| b <= t + EVENT_EPS_S) {
            self.next_bp += 1;
        }
        if self.field_times.get(self.next_field).is_some_and(|&f| f <= t + EVENT_EPS_S) {
            while self.field_times.get(self.next_field).is_some_and(|&f| f <= t + EVENT_EPS_S) {
                self.next_field += 1;
            }
            self.refresh_state();
            rec.field(t, &self.state[..self.grid.n_cells()]).map_err(rec_err)?;
        }
        if let Some(dt) = self.ambient.record_interval_s()
            && t + EVENT_EPS_S >= self.next_ambient_record_s
        {
            rec.ambient(t, self.ambient.temperature_c(t)).map_err(rec_err)?;
            self.next_ambient_record_s = ((t + EVENT_EPS_S) / dt).floor() * dt + dt;
        }
        let frame_due = self.camera.as_ref().is_some_and(|c| c.next_frame_time_s() <= t + EVENT_EPS_S);
        if frame_due && self.lazy.is_some() {
            if let Some(cam) = self.camera.as_mut().filter(|_| !self.ambient.is_constant()) {
                cam.set_ambient_c(self.ambient.temperature_c(t));
            }
            match self.capture_lazy() {
                Some(frame) => {
                    let pts = self.last_frame_points_c();
                    self.measured = std::array::from_fn(|p| pts.map(|v| v[p]));
                    self.measured_flags = frame.flags;
                    self.summary.frames += 1;
                    rec.frame(&frame).map_err(rec_err)?;
                }
                None => {
                    self.measured = [None; N_PATCHES];
                    self.measured_flags = 0;
                }
            }
        } else if frame_due {
            self.refresh_state();
            let cam = self.camera.as_mut().expect("frame_due implies a camera");
            if !self.ambient.is_constant() {
                cam.set_ambient_c(self.ambient.temperature_c(t));
            }
            if let Some(frame) = cam.capture(&self.grid, &self.state[..self.grid.n_cells()]) {
                let width = cam.size().0;
                let pts = self.point_pixels.expect("a camera has its measurement pixels");
                self.measured = std::array::from_fn(|p| Some(frame.pixel_c(width, pts[p].0, pts[p].1)));
                self.measured_flags = frame.flags;
                self.measured_image.clear();
                if self.controller.as_ref().is_some_and(|c| c.reads_image()) {
                    self.measured_image.extend_from_slice(&frame.pixels);
                }
                self.summary.frames += 1;
                if rec.wants_truth() {
                    let bg = cam.background_c();
                    let n = self.grid.n_cells();
                    self.truth_image_c.resize(frame.pixels.len(), 0.0);
                    cam.footprints().render(&self.grid, &self.state[..n], bg, &mut self.truth_image_c);
                    let img = &self.truth_image_c;
                    let points = std::array::from_fn(|p| img[pts[p].1 * width + pts[p].0]);
                    rec.truth(t, &points, img).map_err(rec_err)?;
                }
                rec.frame(&frame).map_err(rec_err)?;
            } else {
                self.measured = [None; N_PATCHES];
                self.measured_flags = 0;
                self.measured_image.clear();
            }
        }
        let points = if self.lazy.is_some() { self.points_fast_c() } else { self.points_c() };
        for p in 0..N_PATCHES {
            self.summary.peak_points_c[p] = self.summary.peak_points_c[p].max(points[p]);
        }
        if self.camera.is_none() {
            self.measured = points.map(Some);
        }
        let cmd = match self.external {
            Some(c) => c,
            None => {
                let ambient = self.rig.losses.ambient_c;
                if let Some(ctl) = &mut self.controller {
                    if frame_due || self.camera.is_none() {
                        let image = (!self.measured_image.is_empty()).then_some(&self.measured_image[..]);
                        let u = ctl.update_with_image(t, &self.measured, image, self.measured_flags, ambient);
                        self.last_controller = u;
                    }
                    for (c, sp) in ctl.setpoints_c(t, ambient).iter().enumerate() {
                        if let Some(sp) = sp {
                            self.tracking_sum += (sp - points[c]).powi(2);
                            self.tracking_n += 1;
                        }
                    }
                }
                self.scenario_commands(t)
            }
        };
        if cmd != self.commands || t == 0.0 {
            self.commands = cmd;
            rec.command(t, &cmd).map_err(rec_err)?;
        }
        if rec.progress(t).is_break() {
            self.summary.stopped_early = true;
        }
        Ok(())
    }

    /// The scenario's commands at `t_s`: its inputs plus the controller's
    /// latest output.
    pub(super) fn scenario_commands(&self, t_s: f64) -> [i16; N_PATCHES] {
        let mut counts = [0.0; N_PATCHES];
        for inp in &self.scenario.inputs {
            inp.add_counts(t_s, &mut counts);
        }
        if self.controller.is_some() {
            counts.iter_mut().zip(self.last_controller).for_each(|(c, u)| *c += u);
        }
        to_pwm_counts(&counts)
    }
}
