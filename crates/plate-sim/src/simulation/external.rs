//! What comes from outside the scenario during a run: host commands from a
//! live link or an emulated rig, faults injected at run time, and the
//! labels a recording of the run carries.

use super::{EVENT_EPS_S, Integrator, Simulation, disturbance_cells, sort_dedup};
use crate::error::SimError;
use plate_model::{Fault, FaultKind, N_PATCHES};

impl Simulation {
    /// Hands the host commands to an outside source (a live link, an
    /// emulated rig) from the current time on, or back to the scenario.
    ///
    /// `Some(counts)`: these commands replace the scenario's inputs and
    /// controller from now on (zero-order hold until the next call); they
    /// are the recording's `/actuators` rows like any command, and the
    /// faults still act downstream of them. Values outside -4000..=4000 are
    /// clamped, as [`plate_model::inputs::to_pwm_counts`] does.
    ///
    /// `None`: the scenario's inputs and controller take over again from
    /// now; the controller restarts from rest (its integrators were not
    /// running meanwhile, and one update over the whole gap would jump).
    ///
    /// A change made between events reaches the recorder, stamped with the
    /// current time, at the start of the next [`Self::advance_to`] (call
    /// `advance_to(self.time_s(), ..)` to hand it over at once).
    pub fn set_external_commands(&mut self, counts: Option<[i16; N_PATCHES]>) {
        let limit = plate_model::PWM_FULL_COUNTS as i16;
        let was_external = self.external.is_some();
        self.external = counts.map(|c| c.map(|v| v.clamp(-limit, limit)));
        let cmd = match self.external {
            Some(c) => c,
            None if was_external => {
                if let Some(c) = &mut self.controller {
                    c.restart();
                }
                self.last_controller = [0.0; N_PATCHES];
                self.scenario_commands(self.t_s)
            }
            None => return,
        };
        // Before the first event, the t = 0 event records whatever is set.
        if self.started && cmd != self.commands {
            self.commands = cmd;
            match self.pending_commands.last_mut() {
                Some(last) if last.0 == self.t_s => last.1 = cmd,
                _ => self.pending_commands.push((self.t_s, cmd)),
            }
        }
    }

    /// Adds a fault during the run: it acts like one of the scenario's
    /// (its boundaries become events, the camera sees `camera_*` kinds)
    /// and appears in [`Self::labels`].
    ///
    /// A fault cannot start in the past: a start before the current time
    /// (beyond 1 ns of rounding, which is clamped to now) is refused with
    /// [`SimError::FaultInPast`] rather than moved, so that a label never
    /// claims a time the plate did not see it. Invalid values (channel,
    /// magnitude, an end before the start) are refused as in a scenario,
    /// and a `disturbance` needs the full integrator: it is refused under
    /// `solver.method = "reduced"`.
    pub fn inject_fault(&mut self, fault: Fault) -> Result<(), SimError> {
        let mut fault = fault;
        if fault.t_start_s < self.t_s - EVENT_EPS_S {
            return Err(SimError::FaultInPast {
                kind: fault.kind,
                t_start_s: fault.t_start_s,
                now_s: self.t_s,
            });
        }
        fault.t_start_s = fault.t_start_s.max(self.t_s);
        // One fault checked with the scenario's own rules.
        let mut probe = self.scenario.clone();
        probe.faults = vec![fault];
        let errors: Vec<_> = probe
            .validate()
            .into_iter()
            .filter_map(|mut e| {
                e.key = e.key.strip_prefix("faults[0]").map(|k| format!("fault{k}"))?;
                Some(e)
            })
            .collect();
        if !errors.is_empty() {
            return Err(SimError::Invalid(errors));
        }
        if fault.kind == FaultKind::Disturbance {
            if matches!(self.integ, Integrator::Reduced { .. }) {
                return Err(SimError::NotLinear("a disturbance fault changes the operator"));
            }
            self.disturbances.push((fault, disturbance_cells(&self.rig, &self.grid, fault.channel)));
        }
        if let Some(cam) = &mut self.camera {
            cam.add_fault(&fault);
        }
        self.faults.push(fault);
        let now = self.t_s;
        let mut ahead = self.breakpoints.split_off(self.next_bp);
        ahead.extend([fault.t_start_s, fault.t_end_s].into_iter().filter(|&t| t > now + EVENT_EPS_S));
        sort_dedup(&mut ahead, self.scenario.run.duration_s);
        self.breakpoints.extend(ahead);
        Ok(())
    }

    /// The labels a recording of this run carries: the fault schedule
    /// (with the faults injected so far) and every flat-field correction,
    /// those starting before the run's end (a scenario shortened with
    /// `--set run.duration_s` keeps listed FFCs and faults that never come).
    pub fn labels(&self) -> Vec<Fault> {
        let mut labels: Vec<Fault> =
            self.faults.iter().filter(|f| f.kind != FaultKind::CameraFfc).copied().collect();
        if let Some(cam) = &self.camera {
            labels.extend(cam.ffc_events().iter().map(|e| Fault {
                kind: FaultKind::CameraFfc,
                channel: -1,
                t_start_s: e.t_start_s,
                t_end_s: e.t_end_s,
                magnitude: e.offset_step_k,
            }));
        }
        labels.retain(|f| f.t_start_s < self.scenario.run.duration_s);
        labels.sort_by(|a, b| a.t_start_s.total_cmp(&b.t_start_s));
        labels
    }
}
