//! Host-side clients of the actuator link and of the tap.
//!
//! [`ActuatorClient`] talks to the rig over TCP or a serial line: a background
//! thread opens the link, reads and parses every line into [`RigEvent`]s, and on
//! failure logs a `warn` line, backs off exponentially and reopens it. [`TapClient`]
//! is the passive version: it reads the tap and never writes a byte.
//!
//! # Writes, deadlines, liveness
//!
//! - Sending never blocks the caller: a line goes into a short queue served by a
//!   writer thread of the open connection. A write that makes no progress for
//!   [`WRITE_DEADLINE`] (a serial device that stopped draining, a TCP peer that
//!   stopped reading), a failed write or a full queue declare the link lost; the
//!   reader closes it and reopens it, on TCP and serial alike. There is no
//!   `flush`: on a serial port it is `tcdrain`, which has no timeout.
//! - Reads wake every 100 ms (TCP and serial) to look at the stop flag, the writer
//!   and the silence: with [`LinkOptions::silence_timeout`], a link on which no line
//!   arrived for that long is declared lost (a half-open TCP link, a rig that hung).
//!   The host must make the rig talk meanwhile (`PING` gets `PONG`).
//! - Only the reader thread closes its connection, so a failure seen by the caller
//!   can never close a connection that was just reopened.
//!
//! # Its parts
//!
//! Modules depend one way: `writer` (one connection's writer thread),
//! `transport` (TCP or serial, and opening it), `link` (the reconnecting
//! reader thread, its events and options), then the two clients here.

mod link;
mod transport;
mod writer;

pub use link::{LinkError, LinkOptions, RigEvent};
pub use transport::{SERIAL_BAUD, Transport, parse_transport};
pub use writer::{WRITE_DEADLINE, WRITE_QUEUE};

use crate::actuator_wire::{COMMAND_LIMIT, HostLine, LineError, MAX_LINE, N_CHANNELS, parse_host_line};
use crate::tap_probe::TAP_PROBE_AFTER;
use link::LinkHandle;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

/// Reconnecting client of the actuator link; see the module docs. Dropping it closes the
/// link and joins the reader thread.
pub struct ActuatorClient {
    link: LinkHandle,
    next_seq: AtomicU32,
}

impl ActuatorClient {
    /// Starts the client with the default [`LinkOptions`]. Never fails: a link that cannot
    /// be opened is retried with backoff.
    pub fn spawn(t: Transport) -> ActuatorClient {
        Self::spawn_with(t, LinkOptions::default())
    }

    /// Starts the client with explicit pacing.
    pub fn spawn_with(t: Transport, opts: LinkOptions) -> ActuatorClient {
        ActuatorClient { link: LinkHandle::spawn(t, opts, true), next_seq: AtomicU32::new(1) }
    }

    /// The next seq: 1, 2, ..., u32::MAX, then 1 again (0 is never used, because the rig
    /// answers malformed lines with seq 0).
    fn seq(&self) -> u32 {
        loop {
            let s = self.next_seq.fetch_add(1, Ordering::Relaxed);
            if s != 0 {
                return s;
            }
        }
    }

    /// Sends `PWM <seq> <counts>`; values outside -4000..=4000 are an error and nothing is
    /// sent (no clamping). Returns the seq used.
    pub fn send_pwm(&self, counts: &[i16; N_CHANNELS]) -> Result<u32, LinkError> {
        check_counts(counts)?;
        let seq = self.seq();
        self.send_line(&HostLine::Pwm { seq, counts: *counts })?;
        Ok(seq)
    }

    /// Sends `STOP <seq>`; returns the seq used.
    pub fn send_stop(&self) -> Result<u32, LinkError> {
        let seq = self.seq();
        self.send_line(&HostLine::Stop { seq })?;
        Ok(seq)
    }

    /// Sends `PING <seq>`; returns the seq used.
    pub fn send_ping(&self) -> Result<u32, LinkError> {
        let seq = self.seq();
        self.send_line(&HostLine::Ping { seq })?;
        Ok(seq)
    }

    /// Sends `line` with its own seq, after checking that the rig's parser would accept it.
    pub fn send_line(&self, line: &HostLine) -> Result<(), LinkError> {
        if let HostLine::Pwm { counts, .. } = line {
            check_counts(counts)?;
        }
        let text = line.to_string();
        if text.len() + 1 > MAX_LINE {
            return Err(LinkError::Invalid(LineError {
                seq: line.seq(),
                reason: "too_long",
                detail: format!("{} bytes with the newline, limit {MAX_LINE}", text.len() + 1),
            }));
        }
        parse_host_line(&text).map_err(LinkError::Invalid)?;
        self.link.write(&text)
    }

    /// The next event, waiting at most `timeout`; `None` on timeout.
    pub fn recv_timeout(&self, timeout: Duration) -> Option<RigEvent> {
        self.link.recv_timeout(timeout)
    }

    /// Whether the link is open now.
    pub fn is_connected(&self) -> bool {
        self.link.is_connected()
    }

    /// Closes the link and joins the thread.
    pub fn shutdown(self) {
        drop(self);
    }
}

fn check_counts(counts: &[i16; N_CHANNELS]) -> Result<(), LinkError> {
    let limit = COMMAND_LIMIT as i16;
    match counts.iter().position(|c| !(-limit..=limit).contains(c)) {
        Some(channel) => Err(LinkError::OutOfRange { channel, value: counts[channel] }),
        None => Ok(()),
    }
}

/// Passive, reconnecting client of the tap (TCP). It never writes a byte.
pub struct TapClient {
    link: LinkHandle,
}

impl TapClient {
    /// Starts the client for `addr` (`host:port`) with the default [`LinkOptions`]
    /// and the probe of a quiet tap after [`TAP_PROBE_AFTER`].
    pub fn spawn(addr: String) -> TapClient {
        Self::spawn_with(addr, LinkOptions { probe_after: Some(TAP_PROBE_AFTER), ..LinkOptions::default() })
    }

    /// Starts the client with explicit pacing.
    pub fn spawn_with(addr: String, opts: LinkOptions) -> TapClient {
        TapClient { link: LinkHandle::spawn(Transport::Tcp(addr), opts, false) }
    }

    /// The next event, waiting at most `timeout`; `None` on timeout.
    pub fn recv_timeout(&self, timeout: Duration) -> Option<RigEvent> {
        self.link.recv_timeout(timeout)
    }

    /// Whether the tap connection is open now.
    pub fn is_connected(&self) -> bool {
        self.link.is_connected()
    }

    /// Closes the connection and joins the thread.
    pub fn shutdown(self) {
        drop(self);
    }
}
