//! The plate twin's model: geometry, grid, patch layout and overlap,
//! material and loss parameters, the camera model and input schedules.
//! No I/O and no solver here: every type is plain data with validation.

pub mod fault;
pub mod geometry;
pub mod rig;

pub use fault::{Fault, FaultKind, UnknownFaultKind};
pub use geometry::{Grid, PlateGeometry, Rect};
pub use rig::{
    ActuatorModel, ConductivityRegion, Losses, Material, Patches, PeltierParams, PerPatch, RigParams, Sink,
};

/// Number of Peltier modules (4 x 4).
pub const N_PATCHES: usize = 16;
/// Full-duty PWM command, counts.
pub const PWM_FULL_COUNTS: i32 = 4000;
/// Offset between degrees Celsius and kelvin.
pub const KELVIN_OFFSET: f64 = 273.15;
