//! Fault and event kinds: the label vocabulary of spec/recording.md.

use crate::{N_PATCHES, Rect, RigParams};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// One kind of event on the rig, spelled as in the `/labels/kind` dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// The module pumps only a fraction (`magnitude`) of its nominal heat.
    PeltierDegraded,
    /// Open circuit: the module pumps nothing.
    PeltierOpen,
    /// The module keeps applying one command (`magnitude`, counts).
    PeltierStuck,
    /// Polarity swapped: heats when told to cool.
    PeltierReversed,
    /// Power lost to all modules (channel -1).
    SupplyInterruption,
    /// Flat-field correction: frames freeze, then the offset shifts by `magnitude` K.
    CameraFfc,
    /// No frames arrive.
    CameraDropout,
    /// The whole image reads off by `magnitude` K.
    CameraBias,
    /// An external thermal load, `magnitude` W/(m^2 K) of extra loss where it acts.
    Disturbance,
}

impl FaultKind {
    /// Every kind, in the order of the spec's table.
    pub const ALL: [FaultKind; 9] = [
        FaultKind::PeltierDegraded,
        FaultKind::PeltierOpen,
        FaultKind::PeltierStuck,
        FaultKind::PeltierReversed,
        FaultKind::SupplyInterruption,
        FaultKind::CameraFfc,
        FaultKind::CameraDropout,
        FaultKind::CameraBias,
        FaultKind::Disturbance,
    ];

    /// The label string of this kind (`peltier_degraded`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            FaultKind::PeltierDegraded => "peltier_degraded",
            FaultKind::PeltierOpen => "peltier_open",
            FaultKind::PeltierStuck => "peltier_stuck",
            FaultKind::PeltierReversed => "peltier_reversed",
            FaultKind::SupplyInterruption => "supply_interruption",
            FaultKind::CameraFfc => "camera_ffc",
            FaultKind::CameraDropout => "camera_dropout",
            FaultKind::CameraBias => "camera_bias",
            FaultKind::Disturbance => "disturbance",
        }
    }

    /// True for the kinds that act on one Peltier module and need a channel 0..15.
    pub fn needs_channel(self) -> bool {
        matches!(
            self,
            FaultKind::PeltierDegraded
                | FaultKind::PeltierOpen
                | FaultKind::PeltierStuck
                | FaultKind::PeltierReversed
        )
    }

    /// True for the kinds whose `magnitude` must be a finite number.
    pub fn needs_magnitude(self) -> bool {
        matches!(
            self,
            FaultKind::PeltierDegraded
                | FaultKind::PeltierStuck
                | FaultKind::CameraBias
                | FaultKind::Disturbance
        )
    }
}

impl fmt::Display for FaultKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A label string that names no known kind.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown event kind `{found}`; allowed: {}", FaultKind::ALL.map(|k| k.as_str()).join(", "))]
pub struct UnknownFaultKind {
    /// The string that was found.
    pub found: String,
}

impl FromStr for FaultKind {
    type Err = UnknownFaultKind;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        FaultKind::ALL
            .into_iter()
            .find(|k| k.as_str() == s)
            .ok_or_else(|| UnknownFaultKind { found: s.to_owned() })
    }
}

/// One event of a fault schedule or of a recording's `/labels`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    /// What happens.
    pub kind: FaultKind,
    /// Peltier index 0..15, or -1 for the whole rig / the camera.
    #[serde(default = "minus_one")]
    pub channel: i32,
    /// Start of the interval, s.
    pub t_start_s: f64,
    /// End of the interval, s (may be +inf, the default).
    #[serde(default = "infinity")]
    pub t_end_s: f64,
    /// Kind-specific size (see [`FaultKind`]); NaN if none.
    #[serde(default = "nan")]
    pub magnitude: f64,
}

impl Fault {
    /// True while the event is active at time `t_s` (start inclusive, end exclusive).
    pub fn active_at(&self, t_s: f64) -> bool {
        t_s >= self.t_start_s && t_s < self.t_end_s
    }
}

/// Where a [`FaultKind::Disturbance`] on `channel` acts: a square twice
/// the patch size around patch `channel`'s centre, or the whole plate for
/// channel -1 (or any channel that is no patch).
pub fn disturbance_footprint(rig: &RigParams, channel: i32) -> Rect {
    match usize::try_from(channel) {
        Ok(p) if p < N_PATCHES => {
            let c = rig.patches.centres(&rig.plate)[p];
            Rect::centred(c, [2.0 * rig.patches.size_m[0], 2.0 * rig.patches.size_m[1]])
        }
        _ => {
            Rect { x_min_m: 0.0, x_max_m: rig.plate.length_x_m, y_min_m: 0.0, y_max_m: rig.plate.length_y_m }
        }
    }
}

/// The heat a [`FaultKind::Disturbance`] of `magnitude_w_per_m2_k` (an
/// extra loss coefficient) takes from `area_m2` of plate that is
/// `excess_k` above ambient, W: negative, a loss. The simulator applies it
/// per cell; the shadow model's disturbance signature is its value per unit
/// magnitude and excess over the footprint.
pub fn disturbance_heat_w(magnitude_w_per_m2_k: f64, area_m2: f64, excess_k: f64) -> f64 {
    -magnitude_w_per_m2_k * area_m2 * excess_k
}

fn minus_one() -> i32 {
    -1
}
fn infinity() -> f64 {
    f64::INFINITY
}
fn nan() -> f64 {
    f64::NAN
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_patch_disturbance_covers_twice_the_patch_around_its_centre_and_minus_one_the_plate() {
        let rig = RigParams::default();
        let c = rig.patches.centres(&rig.plate)[5];
        let [sx, sy] = rig.patches.size_m;
        let r = disturbance_footprint(&rig, 5);
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        assert!(close(r.x_max_m - r.x_min_m, 2.0 * sx) && close(r.y_max_m - r.y_min_m, 2.0 * sy), "{r:?}");
        assert!(
            close(0.5 * (r.x_min_m + r.x_max_m), c[0]) && close(0.5 * (r.y_min_m + r.y_max_m), c[1]),
            "{r:?}"
        );
        let whole = disturbance_footprint(&rig, -1);
        assert_eq!((whole.x_min_m, whole.x_max_m), (0.0, rig.plate.length_x_m));
        assert_eq!((whole.y_min_m, whole.y_max_m), (0.0, rig.plate.length_y_m));
        assert_eq!(disturbance_footprint(&rig, 16), whole);
    }
}
