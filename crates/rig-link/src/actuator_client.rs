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

use crate::actuator_wire::{
    COMMAND_LIMIT, HostLine, LineError, LineReadError, LineReader, MAX_LINE, N_CHANNELS, RigLine,
    parse_host_line, parse_rig_line,
};
use crate::backoff::{Backoff, StopSignal};
use crate::tap_probe::{TAP_PROBE_AFTER, TapLiveness};
use crate::tcp::connect;
use std::io::{self, Read, Write};
use std::net::{Shutdown, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::mpsc::{self, Receiver, Sender, SyncSender, TrySendError};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Serial speed of the rig's actuator board (8N1).
pub const SERIAL_BAUD: u32 = 115_200;

/// How to reach the actuator board.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Transport {
    /// TCP, `host:port` (the emulator, or a serial-to-TCP bridge).
    Tcp(String),
    /// A serial device, 8N1 without flow control.
    Serial {
        /// Device path, e.g. `/dev/ttyACM0`.
        path: String,
        /// Baud rate; the rig uses [`SERIAL_BAUD`].
        baud: u32,
    },
}

/// Reads a transport from a command-line string: `serial:<path>` or a path starting
/// with `/dev/` is a serial device at 115200 baud; `tcp:<host:port>` or anything else is TCP.
pub fn parse_transport(s: &str) -> Transport {
    let s = s.trim();
    if let Some(path) = s.strip_prefix("serial:") {
        Transport::Serial { path: path.to_string(), baud: SERIAL_BAUD }
    } else if s.starts_with("/dev/") {
        Transport::Serial { path: s.to_string(), baud: SERIAL_BAUD }
    } else {
        Transport::Tcp(s.strip_prefix("tcp:").unwrap_or(s).to_string())
    }
}

impl std::fmt::Display for Transport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Transport::Tcp(a) => write!(f, "tcp:{a}"),
            Transport::Serial { path, baud } => write!(f, "serial:{path}@{baud}"),
        }
    }
}

/// What the clients report.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RigEvent {
    /// The link opened (expect `HELLO` next from a rig that just booted).
    Connected,
    /// A well-formed line from the rig, with the client's monotonic receive time.
    Line {
        /// The parsed line.
        line: RigLine,
        /// When it was read.
        received: Instant,
    },
    /// A line that did not parse (or broke the framing); the link stays open.
    Malformed {
        /// The line as received (empty when the framing dropped it: too long, not UTF-8).
        text: String,
        /// What was wrong.
        reason: String,
    },
    /// The link failed or closed; the client is backing off and will reopen it.
    Lost {
        /// What happened.
        reason: String,
    },
}

/// Why a line was not sent.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The link is not open right now (the client is reconnecting).
    #[error("actuator link not connected")]
    NotConnected,
    /// A command outside -4000..=4000; nothing was sent.
    #[error("command {value} on channel {channel} is outside -4000..=4000; not sent")]
    OutOfRange {
        /// Channel index 0..=15.
        channel: usize,
        /// The refused value.
        value: i16,
    },
    /// The line would not be accepted by the rig's parser (e.g. a FAULT kind that is not
    /// one word, or a line over 256 bytes); nothing was sent.
    #[error("line not sent: {0}")]
    Invalid(LineError),
    /// Writing failed; the link is closed and will be reopened.
    #[error("write failed: {0}")]
    Io(#[from] io::Error),
}

/// Pacing of the reconnecting clients.
#[derive(Debug, Clone)]
pub struct LinkOptions {
    /// Limit on one TCP connect attempt.
    pub connect_timeout: Duration,
    /// First delay before reopening; doubles after each failed attempt.
    pub backoff_min: Duration,
    /// Largest delay before reopening.
    pub backoff_max: Duration,
    /// No line for this long declares the link lost and reopens it (None: never,
    /// for a link that may stay quiet, as the tap).
    pub silence_timeout: Option<Duration>,
    /// Tap only: after this long without a line, a probe connection checks
    /// that the tap still greets, with the `APPLIED` this one last got
    /// ([`crate::tap_probe`]); None: never.
    pub probe_after: Option<Duration>,
}

impl Default for LinkOptions {
    /// 1 s connect timeout, backoff from 100 ms doubling up to 5 s (as the camera client).
    fn default() -> Self {
        LinkOptions {
            connect_timeout: Duration::from_secs(1),
            backoff_min: Duration::from_millis(100),
            backoff_max: Duration::from_secs(5),
            silence_timeout: None,
            probe_after: None,
        }
    }
}

/// A write that makes no progress for this long declares the link lost.
pub const WRITE_DEADLINE: Duration = Duration::from_secs(1);
/// Lines waiting for the writer thread; a full queue means the link is not draining.
pub const WRITE_QUEUE: usize = 16;
/// Reads wake this often to look at the stop flag, the writer and the silence.
const READ_POLL: Duration = Duration::from_millis(100);
/// Serial writes give up after this long (the writer then reports the link lost).
#[cfg(feature = "serial")]
const SERIAL_WRITE_POLL: Duration = Duration::from_millis(100);

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

struct Opened {
    reader: Box<dyn Read + Send>,
    writer: Box<dyn Write + Send>,
    /// TCP only: a handle to shut the socket down and unblock the reader.
    socket: Option<TcpStream>,
}

fn open(t: &Transport, opts: &LinkOptions) -> io::Result<Opened> {
    match t {
        Transport::Tcp(addr) => {
            let s = connect(addr, opts.connect_timeout)?;
            s.set_write_timeout(Some(WRITE_DEADLINE))?;
            s.set_read_timeout(Some(READ_POLL))?;
            let _ = s.set_nodelay(true);
            let writer = Box::new(s.try_clone()?);
            let socket = Some(s.try_clone()?);
            Ok(Opened { reader: Box::new(s), writer, socket })
        }
        #[cfg(feature = "serial")]
        Transport::Serial { path, baud } => {
            let port = serialport::new(path, *baud)
                .data_bits(serialport::DataBits::Eight)
                .parity(serialport::Parity::None)
                .stop_bits(serialport::StopBits::One)
                .flow_control(serialport::FlowControl::None)
                .timeout(SERIAL_WRITE_POLL.min(READ_POLL))
                .open()
                .map_err(io::Error::from)?;
            let writer = port.try_clone().map_err(io::Error::from)?;
            Ok(Opened { reader: Box::new(port), writer: Box::new(writer), socket: None })
        }
        #[cfg(not(feature = "serial"))]
        Transport::Serial { .. } => {
            Err(io::Error::new(io::ErrorKind::Unsupported, "rig-link was built without the `serial` feature"))
        }
    }
}

/// What the writer thread of one connection reports to its reader.
#[derive(Default)]
struct WriterState {
    /// When the write under way began (None: idle).
    busy_since: Mutex<Option<Instant>>,
    /// Why writing failed, once it did.
    failed: Mutex<Option<String>>,
}

/// The caller's end of one connection's writer thread.
struct Writer {
    tx: SyncSender<Vec<u8>>,
    state: Arc<WriterState>,
}

/// Starts the writer thread of a connection: it writes each queued line in
/// full (no flush: see the module docs) and stops at the first error.
fn spawn_writer(mut w: Box<dyn Write + Send>, state: Arc<WriterState>) -> io::Result<SyncSender<Vec<u8>>> {
    let (tx, rx) = mpsc::sync_channel::<Vec<u8>>(WRITE_QUEUE);
    std::thread::Builder::new().name("rig-link-writer".into()).spawn(move || {
        while let Ok(bytes) = rx.recv() {
            *lock(&state.busy_since) = Some(Instant::now());
            let r = w.write_all(&bytes);
            *lock(&state.busy_since) = None;
            if let Err(e) = r {
                *lock(&state.failed) = Some(format!("write failed: {e}"));
                break;
            }
        }
    })?;
    Ok(tx)
}

impl WriterState {
    /// Why the connection must be given up, from the writer's side.
    fn trouble(&self) -> Option<String> {
        if let Some(why) = lock(&self.failed).clone() {
            return Some(why);
        }
        match *lock(&self.busy_since) {
            Some(t) if t.elapsed() >= WRITE_DEADLINE => Some(format!(
                "a write made no progress for {} s (the link is not draining)",
                WRITE_DEADLINE.as_secs_f64()
            )),
            _ => None,
        }
    }
}

struct Link {
    transport: Transport,
    opts: LinkOptions,
    writable: bool,
    stop: StopSignal,
    connected: AtomicBool,
    writer: Mutex<Option<Writer>>,
    socket: Mutex<Option<TcpStream>>,
}

impl Link {
    fn spawn(
        transport: Transport,
        opts: LinkOptions,
        writable: bool,
    ) -> (Arc<Link>, Receiver<RigEvent>, Option<JoinHandle<()>>) {
        let link = Arc::new(Link {
            transport,
            opts,
            writable,
            stop: StopSignal::default(),
            connected: AtomicBool::new(false),
            writer: Mutex::new(None),
            socket: Mutex::new(None),
        });
        let (tx, rx) = mpsc::channel();
        let l = Arc::clone(&link);
        let thread = std::thread::Builder::new()
            .name(if writable { "rig-link-actuator" } else { "rig-link-tap" }.into())
            .spawn(move || l.run(&tx))
            .map_err(|e| log::error!("actuator link: cannot start thread: {e}"))
            .ok();
        (link, rx, thread)
    }

    fn name(&self) -> &'static str {
        if self.writable { "actuator link" } else { "tap" }
    }

    fn run(&self, tx: &Sender<RigEvent>) {
        let mut backoff = Backoff::new(self.opts.backoff_min, self.opts.backoff_max);
        let mut failed_opens = 0u32;
        while !self.stop.is_stopped() {
            let reason = match open(&self.transport, &self.opts) {
                Err(e) => {
                    failed_opens += 1;
                    format!("cannot open: {e}")
                }
                Ok(o) => {
                    failed_opens = 0;
                    let Some((reason, got_lines)) = self.serve(o, tx) else {
                        return;
                    };
                    if got_lines {
                        backoff.reset();
                    }
                    let _ = tx.send(RigEvent::Lost { reason: reason.clone() });
                    reason
                }
            };
            let delay = backoff.next_delay();
            let (name, t) = (self.name(), &self.transport);
            if failed_opens <= 1 {
                log::warn!("{name} {t}: {reason}; reopening in {} ms", delay.as_millis());
            } else {
                log::debug!(
                    "{name} {t}: {reason} (attempt {failed_opens}); retrying in {} ms",
                    delay.as_millis()
                );
            }
            if self.stop.sleep(delay) {
                return;
            }
        }
    }

    /// Reads one open link until it fails: `None` when stopped, else why and whether
    /// any line arrived.
    fn serve(&self, o: Opened, tx: &Sender<RigEvent>) -> Option<(String, bool)> {
        {
            let mut socket = lock(&self.socket);
            if self.stop.is_stopped() {
                return None;
            }
            *socket = o.socket;
        }
        let state = Arc::new(WriterState::default());
        if self.writable {
            match spawn_writer(o.writer, Arc::clone(&state)) {
                Ok(tx) => *lock(&self.writer) = Some(Writer { tx, state: Arc::clone(&state) }),
                Err(e) => *lock(&state.failed) = Some(format!("cannot start the writer thread: {e}")),
            }
        }
        self.connected.store(true, Ordering::SeqCst);
        log::info!("{} {}: open", self.name(), self.transport);
        let _ = tx.send(RigEvent::Connected);

        let mut reader = LineReader::new(o.reader);
        let mut got_lines = false;
        let mut last_line = Instant::now();
        let mut liveness = TapLiveness::new(self.opts.probe_after.filter(|_| !self.writable));
        let reason = loop {
            if let Some(why) = state.trouble() {
                break why;
            }
            if let Err(why) = liveness.check(&self.transport, &self.opts, last_line) {
                break why;
            }
            if let Some(limit) = self.opts.silence_timeout
                && last_line.elapsed() >= limit
            {
                break format!("no line for {} s (the rig stopped answering)", limit.as_secs_f64());
            }
            match reader.next_line() {
                Ok(None) => break "closed by the rig".to_string(),
                Ok(Some(text)) => {
                    got_lines = true;
                    last_line = Instant::now();
                    let ev = match parse_rig_line(&text) {
                        Ok(line) => {
                            liveness.heard(&line);
                            RigEvent::Line { line, received: Instant::now() }
                        }
                        Err(e) => {
                            log::debug!("{} {}: malformed line {text:?}: {e}", self.name(), self.transport);
                            RigEvent::Malformed { text, reason: e.to_string() }
                        }
                    };
                    let _ = tx.send(ev);
                }
                // On Unix a TCP read timeout is EAGAIN (WouldBlock); ETIMEDOUT is the
                // kernel giving up on the peer (keepalive, user timeout: src/tcp.rs).
                Err(LineReadError::Io(e))
                    if cfg!(unix)
                        && e.kind() == io::ErrorKind::TimedOut
                        && matches!(self.transport, Transport::Tcp(_)) =>
                {
                    break format!("the peer stopped answering TCP probes (gone without closing): {e}");
                }
                // Reads time out on purpose, to look at the stop flag, the writer and the silence.
                Err(LineReadError::Io(e))
                    if matches!(e.kind(), io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock) =>
                {
                    if self.stop.is_stopped() {
                        break String::new();
                    }
                }
                Err(LineReadError::Io(e)) => break format!("read failed: {e}"),
                Err(e) => {
                    got_lines = true;
                    let _ = tx.send(RigEvent::Malformed { text: String::new(), reason: e.to_string() });
                }
            }
        };
        self.close();
        if self.stop.is_stopped() { None } else { Some((reason, got_lines)) }
    }

    fn close(&self) {
        self.connected.store(false, Ordering::SeqCst);
        *lock(&self.writer) = None;
        if let Some(s) = lock(&self.socket).take() {
            let _ = s.shutdown(Shutdown::Both);
        }
    }

    /// Queues `text` for the writer thread; never blocks. A full queue marks the
    /// connection failed: the reader closes and reopens it.
    fn write(&self, text: &str) -> Result<(), LinkError> {
        let guard = lock(&self.writer);
        let w = guard.as_ref().ok_or(LinkError::NotConnected)?;
        let mut bytes = Vec::with_capacity(text.len() + 1);
        bytes.extend_from_slice(text.as_bytes());
        bytes.push(b'\n');
        match w.tx.try_send(bytes) {
            Ok(()) => Ok(()),
            Err(TrySendError::Full(_)) => {
                let why = format!("{WRITE_QUEUE} lines queued and none written (the link is not draining)");
                *lock(&w.state.failed) = Some(why.clone());
                Err(LinkError::Io(io::Error::new(io::ErrorKind::WouldBlock, why)))
            }
            Err(TrySendError::Disconnected(_)) => Err(LinkError::NotConnected),
        }
    }

    fn shutdown(&self) {
        self.stop.stop();
        if let Some(s) = lock(&self.socket).as_ref() {
            let _ = s.shutdown(Shutdown::Both);
        }
    }
}

/// Reconnecting client of the actuator link; see the module docs. Dropping it closes the
/// link and joins the reader thread.
pub struct ActuatorClient {
    link: Arc<Link>,
    events: Receiver<RigEvent>,
    thread: Option<JoinHandle<()>>,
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
        let (link, events, thread) = Link::spawn(t, opts, true);
        ActuatorClient { link, events, thread, next_seq: AtomicU32::new(1) }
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
        self.events.recv_timeout(timeout).ok()
    }

    /// Whether the link is open now.
    pub fn is_connected(&self) -> bool {
        self.link.connected.load(Ordering::SeqCst)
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

impl Drop for ActuatorClient {
    fn drop(&mut self) {
        self.link.shutdown();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Passive, reconnecting client of the tap (TCP). It never writes a byte.
pub struct TapClient {
    link: Arc<Link>,
    events: Receiver<RigEvent>,
    thread: Option<JoinHandle<()>>,
}

impl TapClient {
    /// Starts the client for `addr` (`host:port`) with the default [`LinkOptions`]
    /// and the probe of a quiet tap after [`TAP_PROBE_AFTER`].
    pub fn spawn(addr: String) -> TapClient {
        Self::spawn_with(addr, LinkOptions { probe_after: Some(TAP_PROBE_AFTER), ..LinkOptions::default() })
    }

    /// Starts the client with explicit pacing.
    pub fn spawn_with(addr: String, opts: LinkOptions) -> TapClient {
        let (link, events, thread) = Link::spawn(Transport::Tcp(addr), opts, false);
        TapClient { link, events, thread }
    }

    /// The next event, waiting at most `timeout`; `None` on timeout.
    pub fn recv_timeout(&self, timeout: Duration) -> Option<RigEvent> {
        self.events.recv_timeout(timeout).ok()
    }

    /// Whether the tap connection is open now.
    pub fn is_connected(&self) -> bool {
        self.link.connected.load(Ordering::SeqCst)
    }

    /// Closes the connection and joins the thread.
    pub fn shutdown(self) {
        drop(self);
    }
}

impl Drop for TapClient {
    fn drop(&mut self) {
        self.link.shutdown();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
