//! The PHELP paper's decentralized PI controller: one PI per channel, on
//! the camera point over its patch, output in duty percent (counts / 40),
//! clamped to +/-100 % with conditional-integration anti-windup; and the
//! [`Controller`] trait every closed-loop controller (this PI, the
//! model-based ones of plate-control) runs behind in the simulator, the
//! emulator and the live runner.

use crate::rig::PerPatch;
use crate::{N_PATCHES, PWM_FULL_COUNTS};
use serde::{Deserialize, Serialize};

/// The paper's proportional gains, % duty per K (design.md).
pub const PAPER_KP: [f64; N_PATCHES] = [
    65.73, 83.33, 83.33, 83.33, 83.33, 83.33, 83.33, 83.33, 83.33, 68.57, 83.33, 83.33, 83.33, 83.33, 83.33,
    83.33,
];
/// The paper's integral gains, % duty per (K s) (design.md).
pub const PAPER_KI: [f64; N_PATCHES] =
    [1.17, 2.01, 2.44, 2.83, 1.5, 1.5, 1.5, 1.5, 1.5, 1.23, 3.34, 2.35, 1.5, 1.5, 1.5, 4.45];

/// A setpoint change: from `t_s` on, every point's target is `value_c`, or
/// ambient + `offset_k`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Setpoint {
    /// When it takes effect, s.
    pub t_s: f64,
    /// Absolute target, deg C.
    #[serde(default)]
    pub value_c: Option<f64>,
    /// Target above ambient, K.
    #[serde(default)]
    pub offset_k: Option<f64>,
    /// Channels it applies to (default all).
    #[serde(default)]
    pub channels: Option<Vec<usize>>,
}

/// Which controller a scenario runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ControllerKind {
    /// The decentralized PI of this module (gains in the section).
    #[default]
    Pi,
    /// LQR with integral action and a Kalman filter (plate-control; gains in `file`).
    Lqi,
    /// Model predictive control (plate-control; design in `file`).
    Mpc,
}

impl ControllerKind {
    fn is_pi(&self) -> bool {
        *self == Self::Pi
    }
}

impl std::fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Pi => "pi",
            Self::Lqi => "lqi",
            Self::Mpc => "mpc",
        })
    }
}

/// The controller section of a scenario (`[controller]`): the kind, the
/// setpoints (every kind), and the PI's gains or the designed controller's file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PiParams {
    /// Which controller runs (default the PI).
    #[serde(default, skip_serializing_if = "ControllerKind::is_pi")]
    pub kind: ControllerKind,
    /// The controller file of `twin control design` (kinds lqi, mpc),
    /// relative to the scenario file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
    /// The text of `file`, read by the scenario loader (not a key).
    #[serde(skip)]
    pub file_text: Option<String>,
    /// Accept a controller file designed for other rig parameters or
    /// another grid (a robustness study, a finer truth); the camera period,
    /// and for a filter on pixel blocks the camera's size, must still match.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub allow_other_params: bool,
    /// Proportional gain, % duty per K (default: the paper's).
    #[serde(default = "paper_kp")]
    pub kp_percent_per_k: PerPatch,
    /// Integral gain, % duty per (K s) (default: the paper's).
    #[serde(default = "paper_ki")]
    pub ki_percent_per_k_s: PerPatch,
    /// Output limit, % duty.
    #[serde(default = "hundred")]
    pub limit_percent: f64,
    /// Setpoint schedule; a channel is left uncontrolled (0) before its first setpoint.
    pub setpoints: Vec<Setpoint>,
}

/// A closed-loop controller run at every camera frame (or solver step
/// without a camera) by the simulator, the emulator and the live runner.
pub trait Controller: Send + std::fmt::Debug {
    /// One update at `t_s` with the measured point temperatures (None: no
    /// frame, a dropout), the frame's whole image (row-major TLinear
    /// centikelvin, the camera's width x height; None: no image with this
    /// frame; only a controller that [`Self::reads_image`] is sure to get
    /// one) and its flags ([`crate::frame_flags`]); returns the commands in
    /// counts (not yet rounded).
    fn update_with_image(
        &mut self,
        t_s: f64,
        measured_c: &[Option<f64>; N_PATCHES],
        image: Option<&[u16]>,
        flags: u16,
        ambient_c: f64,
    ) -> [f64; N_PATCHES];
    /// [`Self::update_with_image`] without an image.
    fn update(
        &mut self,
        t_s: f64,
        measured_c: &[Option<f64>; N_PATCHES],
        flags: u16,
        ambient_c: f64,
    ) -> [f64; N_PATCHES] {
        self.update_with_image(t_s, measured_c, None, flags, ambient_c)
    }
    /// Whether it needs every frame's whole image (a filter fed by pixel
    /// blocks): the runner then hands it over.
    fn reads_image(&self) -> bool {
        false
    }
    /// The targets at `t_s` (None: not controlled yet).
    fn setpoints_c(&self, t_s: f64, ambient_c: f64) -> [Option<f64>; N_PATCHES];
    /// Back to rest (after the runner held the rig or handed it elsewhere).
    fn restart(&mut self);
}

/// The targets of a setpoint schedule at `t_s` (None: not controlled yet).
pub fn setpoints_at(setpoints: &[Setpoint], t_s: f64, ambient_c: f64) -> [Option<f64>; N_PATCHES] {
    let mut sp = [None; N_PATCHES];
    for s in setpoints.iter().filter(|s| s.t_s <= t_s) {
        let v = s.value_c.unwrap_or(ambient_c + s.offset_k.unwrap_or(0.0));
        match &s.channels {
            Some(chs) => chs.iter().filter(|&&c| c < N_PATCHES).for_each(|&c| sp[c] = Some(v)),
            None => sp = [Some(v); N_PATCHES],
        }
    }
    sp
}

fn paper_kp() -> PerPatch {
    PerPatch::Each(PAPER_KP.to_vec())
}
fn paper_ki() -> PerPatch {
    PerPatch::Each(PAPER_KI.to_vec())
}
fn hundred() -> f64 {
    100.0
}

/// The running controller: its integrators and the time of its last update.
#[derive(Debug, Clone)]
pub struct PiController {
    params: PiParams,
    kp: [f64; N_PATCHES],
    ki: [f64; N_PATCHES],
    integral_percent: [f64; N_PATCHES],
    last_t_s: Option<f64>,
}

impl PiController {
    /// A controller at rest.
    pub fn new(params: PiParams) -> Self {
        let kp = params.kp_percent_per_k.values();
        let ki = params.ki_percent_per_k_s.values();
        Self { params, kp, ki, integral_percent: [0.0; N_PATCHES], last_t_s: None }
    }

    /// The targets at `t_s` (None: not controlled yet).
    pub fn setpoints_c(&self, t_s: f64, ambient_c: f64) -> [Option<f64>; N_PATCHES] {
        setpoints_at(&self.params.setpoints, t_s, ambient_c)
    }

    /// One controller update at time `t_s` with the measured point
    /// temperatures; returns the commands in counts (not yet rounded).
    /// Measurements that are None (a frozen or missing frame) hold the
    /// integrator and the previous error.
    pub fn update(
        &mut self,
        t_s: f64,
        measured_c: &[Option<f64>; N_PATCHES],
        ambient_c: f64,
    ) -> [f64; N_PATCHES] {
        let dt = self.last_t_s.map_or(0.0, |t0| (t_s - t0).max(0.0));
        self.last_t_s = Some(t_s);
        let sp = self.setpoints_c(t_s, ambient_c);
        let lim = self.params.limit_percent;
        let mut out = [0.0; N_PATCHES];
        for p in 0..N_PATCHES {
            let (Some(target), Some(y)) = (sp[p], measured_c[p]) else {
                out[p] = self.integral_percent[p].clamp(-lim, lim) * (PWM_FULL_COUNTS as f64 / 100.0);
                continue;
            };
            let e = target - y;
            let trial = self.integral_percent[p] + self.ki[p] * e * dt;
            let unsat = self.kp[p] * e + trial;
            // Conditional integration: stop integrating when the output is
            // saturated and the error would drive it further into saturation.
            let winding = (unsat > lim && e > 0.0) || (unsat < -lim && e < 0.0);
            if !winding {
                self.integral_percent[p] = trial;
            }
            let u = (self.kp[p] * e + self.integral_percent[p]).clamp(-lim, lim);
            out[p] = u * (PWM_FULL_COUNTS as f64 / 100.0);
        }
        out
    }
}

impl Controller for PiController {
    fn update_with_image(
        &mut self,
        t_s: f64,
        measured_c: &[Option<f64>; N_PATCHES],
        _image: Option<&[u16]>,
        _flags: u16,
        ambient_c: f64,
    ) -> [f64; N_PATCHES] {
        PiController::update(self, t_s, measured_c, ambient_c)
    }
    fn setpoints_c(&self, t_s: f64, ambient_c: f64) -> [Option<f64>; N_PATCHES] {
        PiController::setpoints_c(self, t_s, ambient_c)
    }
    fn restart(&mut self) {
        *self = PiController::new(self.params.clone());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> PiParams {
        PiParams {
            kind: ControllerKind::Pi,
            file: None,
            file_text: None,
            allow_other_params: false,
            kp_percent_per_k: PerPatch::All(10.0),
            ki_percent_per_k_s: PerPatch::All(1.0),
            limit_percent: 100.0,
            setpoints: vec![Setpoint { t_s: 0.0, value_c: None, offset_k: Some(5.0), channels: None }],
        }
    }

    #[test]
    fn pi_is_proportional_plus_integral_in_percent_of_4000_counts() {
        let mut c = PiController::new(params());
        let y = [Some(24.0); N_PATCHES];
        let u0 = c.update(0.0, &y, 25.0);
        assert!((u0[0] - 10.0 * 6.0 * 40.0).abs() < 1e-9);
        let u1 = c.update(2.0, &y, 25.0);
        assert!((u1[0] - (60.0 + 12.0) * 40.0).abs() < 1e-9);
    }

    #[test]
    fn anti_windup_stops_integrating_in_saturation() {
        let mut c = PiController::new(params());
        let far = [Some(0.0); N_PATCHES];
        for k in 0..100 {
            let u = c.update(k as f64, &far, 25.0);
            assert_eq!(u[3], 4000.0);
        }
        // Once the error reverses, the output leaves saturation at once.
        let u = c.update(100.0, &[Some(31.0); N_PATCHES], 25.0);
        assert!(u[3] < 0.0, "{}", u[3]);
    }
}
