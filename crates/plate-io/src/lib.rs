//! File formats of the plate twin.
//!
//! - [`recording`]: the HDF5 recording format of `spec/recording.md`
//!   (camera frames, actuator commands, labels, the twin's field), with a
//!   streaming [`RecordingWriter`] and a validating [`RecordingReader`].
//! - [`scenario`]: scenario files (TOML, with an optional parameter file
//!   merged under them and `key.path=value` overrides on top, every value
//!   checked, errors naming file, line and key: [`load_scenario`]),
//!   parameter files ([`load_params`], [`write_params`]) and the CSV
//!   tables they refer to.
//!
//! This crate does I/O only; the model types it stores come from
//! `plate_model`.

pub mod recording;

pub use recording::{
    CameraMeta, CommandSchedule, ParamValue, RecordingError, RecordingMeta, RecordingReader, RecordingWriter,
};
pub mod scenario;
pub use scenario::{
    Origin, ParamsFile, ScenarioError, load_params, load_scenario, load_scenario_text, write_params,
};
