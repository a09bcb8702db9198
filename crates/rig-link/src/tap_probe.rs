//! Liveness of a quiet tap: a second connection, to see the greeting.
//!
//! The tap speaks only when the commands change and ignores what it is
//! sent, so neither its silence nor a PING can tell a quiet tap from a hung
//! one (a server process stopped or wedged whose kernel still accepts and
//! ACKs: keepalive probes are answered). What a live tap always does is
//! greet a new client at once: `HELLO`, then the last `APPLIED` if there
//! was one (spec/rig-protocol.md). So after [`TAP_PROBE_AFTER`] without a
//! line the tap client opens a probe connection: no `HELLO` within
//! [`TAP_PROBE_TIMEOUT`] declares the tap lost; a greeting whose `APPLIED`
//! differs from the last one the main connection received (and stays
//! different for [`STALE_GRACE`], the time a broadcast under way needs to
//! arrive) declares the main connection stale. Either way the client
//! reopens it, and the caller treats the commands as unknown until the
//! next `APPLIED`, as after any outage.

use crate::actuator_client::{LinkOptions, Transport};
use crate::actuator_wire::{LineReadError, LineReader, N_CHANNELS, RigLine, parse_rig_line};
use crate::tcp::connect;
use std::io::ErrorKind;
use std::time::{Duration, Instant};

/// Tap silence after which a probe connection checks the tap is alive:
/// four of the actuator runner's 0.5 s ping periods, the bound the actuator
/// link's silence uses.
pub const TAP_PROBE_AFTER: Duration = Duration::from_secs(2);
/// The greeting's `HELLO` must come within this.
pub const TAP_PROBE_TIMEOUT: Duration = Duration::from_secs(1);
/// After the `HELLO`, how long the probe waits for the greeting's `APPLIED`.
const APPLIED_WAIT: Duration = Duration::from_millis(200);
/// A probe's `APPLIED` newer than the main connection's must reach the main
/// connection within this, or the main connection is stale.
pub const STALE_GRACE: Duration = Duration::from_millis(500);

/// What a probe connection saw.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Probe {
    /// The tap greeted; with the last `APPLIED` if it sent one.
    Alive(Option<[i16; N_CHANNELS]>),
    /// Why the tap is taken as lost.
    Lost(String),
}

/// Opens a probe connection to the tap at `addr` and reads its greeting.
pub(crate) fn probe(addr: &str, connect_timeout: Duration) -> Probe {
    let s = match connect(addr, connect_timeout) {
        Ok(s) => s,
        Err(e) => return Probe::Lost(format!("a probe connection could not be opened: {e}")),
    };
    if let Err(e) = s.set_read_timeout(Some(Duration::from_millis(50))) {
        return Probe::Lost(format!("probe connection: {e}"));
    }
    let started = Instant::now();
    let mut reader = LineReader::new(&s);
    let mut hello_at: Option<Instant> = None;
    let mut applied = None;
    loop {
        let waited = match hello_at {
            None if started.elapsed() >= TAP_PROBE_TIMEOUT => {
                return Probe::Lost(format!(
                    "a probe connection got no HELLO within {} s (the tap accepts but does not speak)",
                    TAP_PROBE_TIMEOUT.as_secs_f64()
                ));
            }
            None => false,
            Some(t) => t.elapsed() >= APPLIED_WAIT,
        };
        if waited {
            break;
        }
        match reader.next_line() {
            Ok(Some(text)) => match parse_rig_line(&text) {
                Ok(RigLine::Hello { .. }) => hello_at = hello_at.or(Some(Instant::now())),
                Ok(RigLine::Applied { counts, .. }) if hello_at.is_some() => applied = Some(counts),
                _ => {}
            },
            Ok(None) => {
                if hello_at.is_some() {
                    break;
                }
                return Probe::Lost("a probe connection was closed before the tap's HELLO".into());
            }
            // Read timeouts: look at the clock again.
            Err(LineReadError::Io(e)) if matches!(e.kind(), ErrorKind::TimedOut | ErrorKind::WouldBlock) => {}
            Err(LineReadError::Io(e)) => return Probe::Lost(format!("probe connection: read failed: {e}")),
            Err(_) => {} // an over-long line: skipped
        }
    }
    let _ = s.shutdown(std::net::Shutdown::Both);
    Probe::Alive(applied)
}

/// The tap's liveness on one connection ([`crate::tap_probe`]).
pub(crate) struct TapLiveness {
    probe_after: Option<Duration>,
    last_probe: Option<Instant>,
    last_applied: Option<[i16; N_CHANNELS]>,
    /// A probe's greeting this connection has not caught up with, and until when it may.
    newer: Option<([i16; N_CHANNELS], Instant)>,
}

impl TapLiveness {
    pub(crate) fn new(probe_after: Option<Duration>) -> Self {
        Self { probe_after, last_probe: None, last_applied: None, newer: None }
    }

    pub(crate) fn heard(&mut self, line: &RigLine) {
        if let RigLine::Applied { counts, .. } = line {
            self.last_applied = Some(*counts);
        }
    }

    /// Probes a quiet tap when due; Err(why) when the connection must be given up.
    pub(crate) fn check(
        &mut self,
        t: &Transport,
        opts: &LinkOptions,
        last_line: Instant,
    ) -> Result<(), String> {
        let (Some(after), Transport::Tcp(addr)) = (self.probe_after, t) else { return Ok(()) };
        if let Some((counts, until)) = self.newer {
            if self.last_applied == Some(counts) {
                self.newer = None;
            } else if Instant::now() >= until {
                return Err(format!(
                    "stale: the tap greets a new client with APPLIED {counts:?}, this connection last got {:?}",
                    self.last_applied
                ));
            }
        }
        let quiet_since = self.last_probe.map_or(last_line, |p| p.max(last_line));
        if quiet_since.elapsed() < after {
            return Ok(());
        }
        self.last_probe = Some(Instant::now());
        match probe(addr, opts.connect_timeout) {
            Probe::Lost(why) => Err(why),
            Probe::Alive(Some(counts)) if self.last_applied != Some(counts) && self.newer.is_none() => {
                self.newer = Some((counts, Instant::now() + STALE_GRACE));
                Ok(())
            }
            Probe::Alive(_) => Ok(()),
        }
    }
}
