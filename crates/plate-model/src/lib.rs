//! The plate twin's model: geometry, grid, patch layout and overlap,
//! material and loss parameters, the actuator model (faults included) and
//! the solver's input vector, the air's drift, the camera model and frame flags, input
//! schedules, the PI controller and scenarios. No I/O and no solver here: plain data,
//! pure functions, validation.

pub mod actuators;
pub mod ambient;
pub mod camera;
pub mod control;
pub mod fault;
pub mod geometry;
pub mod inputs;
pub mod rig;
pub mod scenario;

pub use actuators::{
    INPUT_AMBIENT, INPUT_SINK, ModuleOutput, N_INPUTS, effective_commands, input_vector, module_heat,
};
pub use ambient::AmbientDrift;
pub use camera::{CameraMapping, CameraParams, PixelFootprints, frame_flags};
pub use control::{Controller, ControllerKind, PiController, PiParams, Setpoint, setpoints_at};
pub use fault::{Fault, FaultKind, UnknownFaultKind, disturbance_footprint, disturbance_heat_w};
pub use geometry::{Grid, PlateGeometry, Rect};
pub use inputs::{InputSpec, TableRow};
pub use rig::{
    ActuatorModel, ConductivityRegion, Losses, Material, Patches, PeltierParams, PerPatch, RigParams, Sink,
};
pub use scenario::{Method, Scenario, ValidationError};

/// Number of Peltier modules (4 x 4).
pub const N_PATCHES: usize = 16;
/// Full-duty PWM command, counts.
pub const PWM_FULL_COUNTS: i32 = 4000;
/// Offset between degrees Celsius and kelvin.
pub const KELVIN_OFFSET: f64 = 273.15;
