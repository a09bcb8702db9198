//! How an emulator serves its scenario: addresses, speed, control, the
//! firmware's watchdog and name, the clocks; and the names of its links.

use crate::pacing::RigClocks;
use std::fmt;
use std::time::Duration;

/// How an [`Emulator`] serves its scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorOptions {
    /// Camera stream address (`host:port`; port 0 picks a free one).
    pub camera_listen: String,
    /// Actuator link address.
    pub actuator_listen: String,
    /// Tap address.
    pub tap_listen: String,
    /// Simulated seconds per wall second (finite, > 0).
    pub speed: f64,
    /// The scenario's own inputs and controller drive the rig; host commands are refused.
    pub internal_control: bool,
    /// Host silence after which the firmware zeroes the commands, simulated ms (0: never).
    pub watchdog_ms: u32,
    /// Name in the `HELLO` lines.
    pub firmware_name: String,
    /// Start values of the camera's and the board's clocks.
    pub clocks: RigClocks,
    /// Longest wall time between two looks at the watchdog and the client counts.
    pub poll: Duration,
}

impl Default for EmulatorOptions {
    /// The protocol's default ports on loopback, real time, host control, 2 s watchdog.
    fn default() -> Self {
        Self {
            camera_listen: "127.0.0.1:5995".into(),
            actuator_listen: "127.0.0.1:5996".into(),
            tap_listen: "127.0.0.1:5997".into(),
            speed: 1.0,
            internal_control: false,
            watchdog_ms: 2000,
            firmware_name: format!("twin-emulator-{}", env!("CARGO_PKG_VERSION")),
            clocks: RigClocks::default(),
            poll: Duration::from_millis(5),
        }
    }
}

/// Which of the three servers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Link {
    /// The camera stream.
    Camera,
    /// The actuator link.
    Actuator,
    /// The tap.
    Tap,
}

impl fmt::Display for Link {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Link::Camera => "camera",
            Link::Actuator => "actuator",
            Link::Tap => "tap",
        })
    }
}
