//! The crate's error type.

use std::path::PathBuf;

use plate_io::RecordingError;
use thiserror::Error;

/// Everything that can go wrong in identification and tuning.
///
/// Every variant names what was found and what is allowed, so that a caller
/// can turn it into one clear sentence for the user.
#[derive(Debug, Error)]
pub enum CalibError {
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
    /// The recording has too few usable frames (FFC frames excluded).
    #[error("{path}: {found} usable camera frames, at least {needed} are needed")]
    TooFewFrames {
        /// The recording.
        path: PathBuf,
        /// Frames found (not flagged FFC in progress).
        found: usize,
        /// Frames needed.
        needed: usize,
    },
}
