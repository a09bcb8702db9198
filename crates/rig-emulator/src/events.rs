//! What an emulator tells its caller: events worth telling the operator
//! while it runs, and the summary of a run.

use crate::options::Link;
use plate_model::Fault;
use std::fmt;
use std::net::SocketAddr;

/// Something worth telling the operator; [`Emulator::run`](crate::Emulator::run) hands each to its callback.
#[derive(Debug, Clone, PartialEq)]
pub enum EmulatorEvent {
    /// A client opened the actuator link.
    ActuatorConnected {
        /// Connection number.
        conn: u64,
        /// Its address.
        peer: SocketAddr,
    },
    /// A client of the actuator link went away.
    ActuatorDisconnected {
        /// Connection number.
        conn: u64,
        /// Why, in words.
        reason: String,
    },
    /// The number of camera or tap clients changed.
    Clients {
        /// Which server.
        link: Link,
        /// Clients connected now.
        n: usize,
    },
    /// The host was silent for the watchdog period: every command went to 0.
    Watchdog {
        /// Simulated time, s.
        t_s: f64,
        /// The board's clock.
        rig_ms: u32,
    },
    /// A `FAULT` line was injected into the twin.
    FaultInjected {
        /// The fault, on the simulated clock.
        fault: Fault,
    },
    /// A `FAULT` line was refused.
    FaultRefused {
        /// Simulated time, s.
        t_s: f64,
        /// Why.
        reason: String,
    },
    /// The simulation could not keep up: the simulated clock slipped.
    FellBehind {
        /// Simulated time of the late frame, s.
        t_s: f64,
        /// How late it was, wall seconds.
        late_s: f64,
    },
}

impl fmt::Display for EmulatorEvent {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EmulatorEvent::ActuatorConnected { conn, peer } => {
                write!(f, "actuator: client {peer} connected (connection {conn})")
            }
            EmulatorEvent::ActuatorDisconnected { conn, reason } => {
                write!(f, "actuator: connection {conn} closed: {reason}")
            }
            EmulatorEvent::Clients { link, n } => write!(f, "{link}: {n} client(s) connected"),
            EmulatorEvent::Watchdog { t_s, rig_ms } => {
                write!(f, "t = {t_s:.3} s: watchdog fired (rig_ms {rig_ms}): every command set to 0")
            }
            EmulatorEvent::FaultInjected { fault } => write!(
                f,
                "t = {:.3} s: fault injected: {} channel {} magnitude {} until {} s",
                fault.t_start_s, fault.kind, fault.channel, fault.magnitude, fault.t_end_s
            ),
            EmulatorEvent::FaultRefused { t_s, reason } => {
                write!(f, "t = {t_s:.3} s: fault refused: {reason}")
            }
            EmulatorEvent::FellBehind { t_s, late_s } => write!(
                f,
                "t = {t_s:.3} s: the twin cannot keep up at this speed ({late_s:.3} s behind wall time); \
                 the simulated clock slipped"
            ),
        }
    }
}

/// What a finished (or stopped) emulation reports.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorSummary {
    /// Simulated time reached, s.
    pub simulated_s: f64,
    /// Whether it stopped before the scenario's end (stop flag or recorder).
    pub stopped_early: bool,
    /// Frames published on the camera stream.
    pub frames: u64,
    /// Frames not published because they were ready too late (a `frame_id` gap for clients).
    pub frames_late: u64,
    /// Times the watchdog fired.
    pub watchdogs: u64,
    /// Faults injected from `FAULT` lines.
    pub faults_injected: u64,
    /// Times the simulated clock slipped behind wall time x speed.
    pub slips: u64,
}
