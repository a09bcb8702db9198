//! Why an emulator could not start or go on.

use crate::options::Link;
use plate_sim::SimError;
use rig_link::camera_wire::MAX_DIM;

/// Why an emulator could not start or go on.
#[derive(Debug, thiserror::Error)]
pub enum EmulatorError {
    /// A server could not listen.
    #[error("cannot listen for the {link} link on {addr}: {source}")]
    Bind {
        /// Which server.
        link: Link,
        /// The address asked for.
        addr: String,
        /// Why.
        source: std::io::Error,
    },
    /// The scenario has no camera: there is nothing to stream or pace by.
    #[error("the emulator needs the scenario's camera (camera.enabled = true)")]
    NoCamera,
    /// The camera image does not fit the wire format.
    #[error("camera image {width} x {height} does not fit the wire format (1..={MAX_DIM} per side)")]
    ImageSize {
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
    },
    /// The speed is not a finite positive number.
    #[error("speed {0} must be a finite number > 0")]
    Speed(f64),
    /// The simulation failed (a recorder error included).
    #[error(transparent)]
    Sim(#[from] SimError),
}
