//! Stepping the plate between two events with the commands in force: the
//! faults act on them (`plate_model::actuators`), disturbances add their
//! losses, the air is taken at each sub-step's middle.

use super::{EVENT_EPS_S, Integrator, Simulation};
use crate::error::SimError;
use plate_model::{
    ActuatorModel, INPUT_AMBIENT, N_INPUTS, N_PATCHES, Sink, disturbance_heat_w, effective_commands,
    module_heat,
};

impl Simulation {
    /// Steps the plate from the current time to `t_next` with the commands
    /// now in force, in equal sub-steps no longer than `solver.dt_s`.
    pub(super) fn integrate_to(&mut self, t_next: f64) -> Result<(), SimError> {
        let t0 = self.t_s;
        let span = t_next - t0;
        if span <= EVENT_EPS_S {
            self.t_s = t_next.max(t0);
            return Ok(());
        }
        let linear = matches!(self.rig.patches.actuator, ActuatorModel::Linear);
        let n = match self.integ {
            // Exact for piecewise-constant inputs: one step per interval.
            Integrator::Reduced { .. } => 1,
            Integrator::Full { .. } => ((span / self.scenario.solver.dt_s) - 1e-9).ceil().max(1.0) as usize,
        };
        let h = span / n as f64;
        let mut w = [0.0; N_INPUTS];
        for k in 0..n {
            let t_mid = t0 + (k as f64 + 0.5) * h;
            let ambient = self.ambient.temperature_c(t_mid);
            if k == 0 || !linear {
                let (u, factor) = effective_commands(&self.commands, &self.faults, t_mid);
                let patch_c: [f64; N_PATCHES] = if linear {
                    [0.0; N_PATCHES]
                } else {
                    std::array::from_fn(|p| self.op.patch_mean(&self.state, p))
                };
                let sink_c = match self.rig.sink {
                    Sink::Constant { temperature_c } => temperature_c,
                    Sink::Lumped { .. } => self.state[self.state.len() - 1],
                };
                w = module_heat(&self.rig, &u, &factor, &patch_c, sink_c).inputs(&self.rig);
            }
            w[INPUT_AMBIENT] = ambient;
            self.summary.pumped_heat_j += w[..N_PATCHES].iter().map(|q| q.abs()).sum::<f64>() * h;
            match &mut self.integ {
                Integrator::Full { stepper, source } => {
                    self.op.source_into(&w, source)?;
                    for (f, cells) in &self.disturbances {
                        if f.active_at(t_mid) {
                            for &(i, area) in cells {
                                source[i] += disturbance_heat_w(f.magnitude, area, self.state[i] - ambient);
                            }
                        }
                    }
                    stepper.step(&mut self.state, h, source)?;
                }
                Integrator::Reduced { model, z } => {
                    model.step(z, h, &w)?;
                    self.state_fresh = false;
                }
            }
            self.summary.steps += 1;
        }
        self.t_s = t_next;
        Ok(())
    }
}
