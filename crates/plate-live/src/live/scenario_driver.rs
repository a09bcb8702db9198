//! The scenario's commands in active mode, as the simulator computes them.

use crate::LiveError;
use plate_model::inputs::to_pwm_counts;
use plate_model::{Controller, InputSpec, N_PATCHES, Scenario};

/// The scenario's commands as the simulator computes them: its inputs at
/// time `t_s` plus the controller's output on the measured points
/// (`plate_model`'s [`InputSpec::add_counts`], the scenario's
/// [`Controller`] built by [`plate_control::build_controller`],
/// [`to_pwm_counts`]).
#[derive(Debug)]
pub struct ScenarioDriver {
    inputs: Vec<InputSpec>,
    controller: Option<Box<dyn Controller>>,
    ambient_c: f64,
    duration_s: f64,
}

impl ScenarioDriver {
    /// The driver of `scenario`'s inputs and controller.
    pub fn new(scenario: &Scenario) -> Result<Self, LiveError> {
        Ok(Self {
            inputs: scenario.inputs.clone(),
            controller: plate_control::build_controller(scenario)?,
            ambient_c: scenario.losses.ambient_c,
            duration_s: scenario.run.duration_s,
        })
    }

    /// The scenario's duration, s.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// Restarts the controller from rest (after the runner held the rig at 0).
    pub fn restart(&mut self) {
        if let Some(c) = &mut self.controller {
            c.restart();
        }
    }

    /// Whether the controller reads the frames' whole images.
    pub fn reads_image(&self) -> bool {
        self.controller.as_ref().is_some_and(|c| c.reads_image())
    }

    /// The commands at session time `t_s` given the frame's points, image
    /// (when [`Self::reads_image`]) and flags.
    pub fn commands(
        &mut self,
        t_s: f64,
        points_c: &[f64; N_PATCHES],
        image: Option<&[u16]>,
        flags: u16,
    ) -> [i16; N_PATCHES] {
        let mut counts = [0.0; N_PATCHES];
        for inp in &self.inputs {
            inp.add_counts(t_s, &mut counts);
        }
        if let Some(ctl) = &mut self.controller {
            let u = ctl.update_with_image(t_s, &points_c.map(Some), image, flags, self.ambient_c);
            counts.iter_mut().zip(u).for_each(|(c, u)| *c += u);
        }
        to_pwm_counts(&counts)
    }
}
