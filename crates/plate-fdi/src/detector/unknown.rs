//! Commands the detector is told it does not know.
//!
//! The live runner in active mode loses the actuator link now and then;
//! the rig's watchdog zeroes every module 2 s after the last line it heard,
//! and the lines it sends meanwhile (its `WATCHDOG`, the `APPLIED` zeros)
//! reach nobody. Until the rig reports what it applies again, the twin does
//! not know its own inputs: a prediction run on the last commands would see
//! the plate cool or warm for no reason, and raise a supply interruption or
//! a module fault that never happened.
//!
//! So from [`Detector::commands_unknown`] on, frames are not tested (no
//! residual, no CUSUM, no offset learnt), and a change being confirmed is
//! dropped. The next command ends it; the first frame after that re-joins
//! the plate as a new session joins a running rig: the twin's state restarts
//! from the steady plate that reads the frame's 16 values, the offsets from
//! what then remains, and the warm-up runs again before any test. Faults
//! already raised stay adopted (nothing said they ended), as does the
//! camera's FFC offset.

use super::{Detector, Phase};
use plate_model::N_PATCHES;

/// Whether the detector knows the commands in force.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Inputs {
    /// Every command is known.
    Known,
    /// Since `since_s` (the detector's clock) they are not: frames are not tested.
    Unknown {
        /// When the stretch began, s.
        since_s: f64,
    },
    /// A command came after an unknown stretch: the next frame re-joins.
    Rejoin,
}

impl Detector {
    /// The applied commands are unknown from `t_s` on (an outage of the
    /// actuator link, during which the rig's watchdog may have zeroed them),
    /// until the next [`Detector::command`]. See the module docs. Called
    /// again within the same stretch, the stretch keeps its first start
    /// ([`Detector::commands_unknown_since_s`]).
    pub fn commands_unknown(&mut self, t_s: f64) {
        if !self.commands_are_unknown() {
            self.inputs = Inputs::Unknown { since_s: t_s };
        }
        if matches!(self.phase, Phase::Confirm { .. }) {
            // The change may be the outage's own: not explained, not raised.
            self.phase = Phase::Monitor;
            self.cusums.reset();
        }
    }

    /// Whether the detector is waiting for a command after [`Detector::commands_unknown`].
    pub fn commands_are_unknown(&self) -> bool {
        self.commands_unknown_since_s().is_some()
    }

    /// While the commands are unknown: since when (the `t_s` the stretch
    /// began with, on the detector's clock), s; None otherwise.
    pub fn commands_unknown_since_s(&self) -> Option<f64> {
        match self.inputs {
            Inputs::Unknown { since_s } => Some(since_s),
            Inputs::Known | Inputs::Rejoin => None,
        }
    }

    /// A command came: an unknown stretch ends at the next frame.
    pub(super) fn commands_known_again(&mut self) {
        if self.commands_are_unknown() {
            self.inputs = Inputs::Rejoin;
        }
    }

    /// The first frame after an unknown stretch: the twin restarts from the
    /// plate as it reads now, and warms up again (see the module docs).
    pub(super) fn rejoin(&mut self, t_s: f64, points_c: &[f64; N_PATCHES]) {
        self.inputs = Inputs::Known;
        if self.z.is_none() {
            return; // never joined: the ordinary join does it
        }
        let z = self.shadow.steady_state_for(points_c).0;
        self.z = Some(z);
        self.t_model_s = t_s;
        self.segments.clear();
        let y = self.model_outputs();
        let camera = self.ffc.camera_offset_k;
        self.bias_k = std::array::from_fn(|i| points_c[i] - y[i] - camera);
        self.phase = Phase::Warmup;
        self.t_first_s = Some(t_s);
        self.cusums.reset();
        self.history.clear();
        self.whitener.break_differences();
        self.whitener.running_mean = [0.0; N_PATCHES];
    }
}

#[cfg(test)]
mod tests {
    use super::super::DetectorConfig;
    use super::*;
    use crate::shadow::ShadowModel;
    use plate_model::{CameraMapping, RigParams};

    fn detector() -> Detector {
        let shadow =
            ShadowModel::new(&RigParams::default(), &CameraMapping::default(), 12, 12).expect("shadow model");
        Detector::new(shadow, DetectorConfig::default())
    }

    #[test]
    fn a_stretch_keeps_its_first_start_and_ends_with_the_next_command() {
        let mut det = detector();
        assert_eq!(det.commands_unknown_since_s(), None);
        det.commands_unknown(5.0);
        // Reopened and lost again before the rig spoke: the same stretch.
        det.commands_unknown(7.5);
        assert_eq!(det.commands_unknown_since_s(), Some(5.0));
        assert!(det.commands_are_unknown());
        det.command(9.0, &[100; N_PATCHES]);
        assert_eq!(det.commands_unknown_since_s(), None);
        assert!(!det.commands_are_unknown());
        // A new outage starts a new stretch.
        det.commands_unknown(12.0);
        assert_eq!(det.commands_unknown_since_s(), Some(12.0));
    }
}
