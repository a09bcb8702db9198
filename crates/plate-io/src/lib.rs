//! File formats of the plate twin.
//!
//! - [`recording`]: the HDF5 recording format of `spec/recording.md`
//!   (camera frames, actuator commands, labels, the twin's field), with a
//!   streaming [`RecordingWriter`] and a validating [`RecordingReader`].
//!
//! This crate does I/O only; the model types it stores come from
//! `plate_model`.

pub mod recording;

pub use recording::{
    CameraMeta, CommandSchedule, ParamValue, RecordingError, RecordingMeta, RecordingReader, RecordingWriter,
};
pub mod scenario;
pub use scenario::{Origin, ParamsFile, ScenarioError, load_params, load_scenario, write_params};
