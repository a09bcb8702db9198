//! The reconnecting link thread one client owns: it opens the transport,
//! reads and parses every line into [`RigEvent`]s, watches the writer and
//! the silence, and on failure backs off and reopens it; what it reports,
//! why a line was not sent, and its pacing ([`LinkOptions`]).

use super::transport::{Opened, Transport, open};
use super::writer::{WRITE_QUEUE, Writer, WriterState, lock, spawn_writer};
use crate::actuator_wire::{LineError, LineReadError, LineReader, RigLine, parse_rig_line};
use crate::backoff::{Backoff, StopSignal};
use crate::tap_probe::TapLiveness;
use std::io;
use std::net::{Shutdown, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, Sender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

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

/// A client's end of its link: the reader thread, its events, and the
/// writer behind it. Dropping it closes the link and joins the thread.
pub(super) struct LinkHandle {
    link: Arc<Link>,
    events: Receiver<RigEvent>,
    thread: Option<JoinHandle<()>>,
}

impl LinkHandle {
    /// Starts the reader thread of `transport` (`writable`: the actuator
    /// link, else the read-only tap).
    pub(super) fn spawn(transport: Transport, opts: LinkOptions, writable: bool) -> Self {
        let (link, events, thread) = Link::spawn(transport, opts, writable);
        Self { link, events, thread }
    }

    /// The next event, waiting at most `timeout`; `None` on timeout.
    pub(super) fn recv_timeout(&self, timeout: Duration) -> Option<RigEvent> {
        self.events.recv_timeout(timeout).ok()
    }

    /// Whether the link is open now.
    pub(super) fn is_connected(&self) -> bool {
        self.link.connected.load(Ordering::SeqCst)
    }

    /// Queues one line (without its newline) for the writer thread.
    pub(super) fn write(&self, text: &str) -> Result<(), LinkError> {
        self.link.write(text)
    }
}

impl Drop for LinkHandle {
    fn drop(&mut self) {
        self.link.shutdown();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// One client's link: its transport, options, thread state and writer.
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
            let reason = match open(&self.transport, self.opts.connect_timeout) {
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
