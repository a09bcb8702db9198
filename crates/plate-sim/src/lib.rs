//! Runs a scenario: the plate solver stepped from event to event, the
//! actuators with their faults (`plate_model::actuators`), the camera, the
//! controller, and a [`Recorder`] that receives frames, commands and field
//! snapshots.
//!
//! The simulator knows nothing of files or terminals: the recorder decides
//! what to do with the data (write HDF5, draw a progress bar, check a
//! residual) and may ask the run to stop.
//!
//! ```no_run
//! # use plate_sim::{Simulation, NullRecorder};
//! let scenario = plate_model::Scenario::default();
//! let mut sim = Simulation::new(&scenario, None).expect("valid scenario");
//! let summary = sim.run(&mut NullRecorder).expect("runs");
//! println!("{:?}", summary.final_points_c);
//! ```
//!
//! Modules depend one way: `ambient`, `camera`; `recorder` (on camera's
//! frames); `error`; `summary`; `simulation` (the struct in its mod.rs, one
//! file per concern of its methods); `file_recorder`.

pub mod ambient;
pub mod camera;
mod error;
pub mod file_recorder;
mod recorder;
mod simulation;
mod summary;

pub use error::SimError;
pub use recorder::{NullRecorder, Recorder, RecorderError};
pub use simulation::Simulation;
pub use summary::RunSummary;
