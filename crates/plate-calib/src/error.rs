//! The crate's error type.

use std::path::PathBuf;

use plate_io::RecordingError;
use plate_solver::SolverError;
use thiserror::Error;

/// Everything that can go wrong in calibration, identification and tuning.
///
/// Every variant names what was found and what is allowed, so that a caller
/// can turn it into one clear sentence for the user.
#[derive(Debug, Error)]
pub enum CalibError {
    /// The caller raised [`crate::calibrate::CalibrateOptions::cancel`].
    #[error("calibration cancelled")]
    Cancelled,
    /// The recording could not be read.
    #[error(transparent)]
    Recording(#[from] RecordingError),
    /// A model, simulation or tuning parameter is out of its allowed range.
    #[error("invalid parameter `{name}`: found {value}, allowed: {allowed}")]
    InvalidParameter {
        /// Name of the parameter.
        name: &'static str,
        /// The value found.
        value: f64,
        /// What is allowed, in words.
        allowed: &'static str,
    },
    /// Input arrays that must agree in length do not.
    #[error("`{what}` has {found} values, expected {expected}")]
    LengthMismatch {
        /// Which array.
        what: &'static str,
        /// Its length.
        found: usize,
        /// The length required.
        expected: usize,
    },
    /// The recording holds no step of any channel applied alone, so there is
    /// nothing to identify.
    #[error(
        "{path}: no input channel is ever stepped alone (with all other commands 0); \
         identification needs the one-channel-at-a-time protocol"
    )]
    NoExcitation {
        /// The recording.
        path: PathBuf,
    },
    /// The recording holds no actuator command (no `/actuators` rows, or
    /// every command 0 up to the end of the windows): nothing excites the
    /// plate, so nothing can be calibrated.
    #[error("{}: {what}; calibration needs commands that drive the Peltiers", path.display())]
    NoCommands {
        /// The recording.
        path: PathBuf,
        /// What was found.
        what: String,
    },
    /// Too few frames remain once FFC frames (flag bit 1) are left out.
    #[error("{}: {found} usable camera frames in {what}, at least {needed} are needed", path.display())]
    TooFewFrames {
        /// The recording.
        path: PathBuf,
        /// Which frames (the whole file, or an option's window).
        what: String,
        /// Frames found.
        found: usize,
        /// Frames needed.
        needed: usize,
    },
    /// A time window (option `window` or `validate`) that is empty or lies
    /// outside the recording's frames.
    #[error(
        "{}: option `{option}` = [{start_s}, {end_s}] s is outside the data: frames span [{data_start_s}, {data_end_s}] s; \
         allowed: start < end, overlapping the frames",
        path.display()
    )]
    WindowOutsideData {
        /// The recording.
        path: PathBuf,
        /// `window` or `validate`.
        option: &'static str,
        /// Window start, s.
        start_s: f64,
        /// Window end, s.
        end_s: f64,
        /// First frame time, s.
        data_start_s: f64,
        /// Last frame time, s.
        data_end_s: f64,
    },
    /// A name in option `fit` that is not a parameter calibration knows.
    #[error("option `fit`: unknown parameter `{name}`; allowed: {allowed}")]
    UnknownParameter {
        /// The name found.
        name: String,
        /// The names allowed.
        allowed: &'static str,
    },
    /// An option outside its allowed range.
    #[error("option `{option}`: found {found}; allowed: {allowed}")]
    InvalidOption {
        /// The option.
        option: &'static str,
        /// The value found.
        found: String,
        /// What is allowed.
        allowed: String,
    },
    /// The plate model could not be built or run for some parameters (a
    /// base parameter out of range, a grid that does not fit the plate).
    #[error("model for {what}: {source}")]
    Model {
        /// Which model (parameters, grid).
        what: String,
        /// The solver's error.
        source: SolverError,
    },
}
