//! A reconnecting client of the camera stream with newest-frame semantics.
//!
//! [`CameraClient::spawn`] starts one background thread that connects, reads
//! messages, and on any failure logs one `warn` line (naming the address, what
//! was wrong and the delay before the next attempt), closes the socket, backs
//! off exponentially and reconnects. The consumer sees [`CameraEvent`]s; of the
//! frames only the newest unread one is kept, so a slow consumer never works
//! through a backlog.

use crate::backoff::{Backoff, StopSignal};
use crate::camera_wire::{FrameError, WireFrame, read_frame};
use crate::tcp::connect;
use std::collections::VecDeque;
use std::io::{self, BufReader};
use std::net::{Shutdown, TcpStream};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Connection and pacing settings of a [`CameraClient`].
#[derive(Debug, Clone)]
pub struct CameraClientOptions {
    /// Limit on one TCP connect attempt.
    pub connect_timeout: Duration,
    /// A server silent for this long counts as lost (the camera sends at ~9 Hz).
    pub read_timeout: Duration,
    /// First delay before reconnecting; doubles after each failed attempt.
    pub backoff_min: Duration,
    /// Largest delay before reconnecting.
    pub backoff_max: Duration,
}

impl Default for CameraClientOptions {
    /// 1 s connect timeout, 3 s read timeout, backoff from 100 ms doubling up to 5 s.
    fn default() -> Self {
        CameraClientOptions {
            connect_timeout: Duration::from_secs(1),
            read_timeout: Duration::from_secs(3),
            backoff_min: Duration::from_millis(100),
            backoff_max: Duration::from_secs(5),
        }
    }
}

/// A frame as the client received it.
#[derive(Debug, Clone, PartialEq)]
pub struct ReceivedFrame {
    /// The decoded message.
    pub frame: WireFrame,
    /// When the client finished reading it (its own monotonic clock).
    pub received: Instant,
    /// Frame ids missing between the previous frame received and this one, across a
    /// reconnect too (the frames an outage cost, when the camera host's ids continue),
    /// wrap-aware; 0 if consecutive, for the first frame ever, and for an id that is not
    /// ahead of the previous one (a restarted host; counted in [`CameraStats::ids_backwards`]).
    /// A frame replaced unread passes its own count on to the next (see `superseded`).
    pub ids_skipped: u32,
    /// Number of the connection it came on (1 for the first; +1 per reconnect).
    pub connection: u64,
}

/// Counters of a [`CameraClient`] since it was spawned.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CameraStats {
    /// Valid frames received.
    pub frames: u64,
    /// Sum of [`ReceivedFrame::ids_skipped`]: frames the camera host dropped.
    pub ids_skipped: u64,
    /// Frames whose id was equal to or behind the previous one (a restarted camera host).
    pub ids_backwards: u64,
    /// Successful connections.
    pub connects: u64,
    /// Messages rejected as protocol violations (wrong magic, bad size); each closes the connection.
    pub rejected: u64,
    /// Connections lost (closed, truncated, rejected, silent or failed).
    pub lost: u64,
    /// Frames replaced by a newer one before the consumer read them.
    pub superseded: u64,
    /// Whether a connection is open now.
    pub connected: bool,
}

/// What [`CameraClient::recv_timeout`] returns.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraEvent {
    /// The newest frame not yet read.
    Frame(ReceivedFrame),
    /// A connection opened; frames that follow carry this `connection` number.
    Connected {
        /// Number of this connection (1 for the first).
        connection: u64,
    },
    /// An open connection was lost; the client is backing off and will reconnect.
    Lost {
        /// What happened, in words (the same text as the log line).
        reason: String,
    },
}

/// Status events kept at most (oldest dropped first) if the consumer never reads.
const MAX_STATUS_EVENTS: usize = 256;

#[derive(Default)]
struct State {
    queue: VecDeque<CameraEvent>,
    stats: CameraStats,
}

struct Shared {
    addr: String,
    opts: CameraClientOptions,
    state: Mutex<State>,
    ready: Condvar,
    stop: StopSignal,
    /// The open socket, so that shutdown can unblock a pending read.
    stream: Mutex<Option<TcpStream>>,
}

impl Shared {
    fn state(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn push(&self, mut ev: CameraEvent) {
        let mut st = self.state();
        if let CameraEvent::Frame(newer) = &mut ev {
            if let Some(pos) = st.queue.iter().position(|e| matches!(e, CameraEvent::Frame(_))) {
                // The replaced frame is counted as superseded; the ids the camera
                // host skipped before it pass to the newer frame, so that every
                // gap reaches the consumer.
                if let Some(CameraEvent::Frame(older)) = st.queue.remove(pos) {
                    newer.ids_skipped = newer.ids_skipped.saturating_add(older.ids_skipped);
                }
                st.stats.superseded += 1;
            }
        } else if st.queue.len() >= MAX_STATUS_EVENTS
            && let Some(pos) = st.queue.iter().position(|e| !matches!(e, CameraEvent::Frame(_)))
        {
            st.queue.remove(pos);
        }
        st.queue.push_back(ev);
        drop(st);
        self.ready.notify_all();
    }
}

/// Background client of the camera stream; see the module docs. Dropping it stops
/// and joins the thread.
pub struct CameraClient {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl CameraClient {
    /// Starts the client thread for `addr` (`host:port`). Never fails: an unreachable
    /// or unresolvable address is retried with backoff like any other failure.
    pub fn spawn(addr: String, opts: CameraClientOptions) -> CameraClient {
        let shared = Arc::new(Shared {
            addr,
            opts,
            state: Mutex::new(State::default()),
            ready: Condvar::new(),
            stop: StopSignal::default(),
            stream: Mutex::new(None),
        });
        let s = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name("rig-link-camera".into())
            .spawn(move || run(&s))
            .map_err(|e| log::error!("camera client: cannot start thread: {e}"))
            .ok();
        CameraClient { shared, thread }
    }

    /// The next event, waiting at most `timeout`; `None` on timeout.
    pub fn recv_timeout(&self, timeout: Duration) -> Option<CameraEvent> {
        let deadline = Instant::now() + timeout;
        let mut st = self.shared.state();
        loop {
            if let Some(ev) = st.queue.pop_front() {
                return Some(ev);
            }
            let now = Instant::now();
            if now >= deadline {
                return None;
            }
            st = match self.shared.ready.wait_timeout(st, deadline - now) {
                Ok((g, _)) => g,
                Err(e) => e.into_inner().0,
            };
        }
    }

    /// A snapshot of the counters.
    pub fn stats(&self) -> CameraStats {
        self.shared.state().stats.clone()
    }

    /// Stops the thread (closing any connection) and waits for it.
    pub fn shutdown(self) {
        drop(self);
    }
}

impl Drop for CameraClient {
    fn drop(&mut self) {
        self.shared.stop.stop();
        if let Some(s) = self.shared.stream.lock().unwrap_or_else(|e| e.into_inner()).as_ref() {
            let _ = s.shutdown(Shutdown::Both);
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Connects to the first address `addr` resolves to that answers.
fn run(sh: &Shared) {
    let addr = sh.addr.as_str();
    let mut backoff = Backoff::new(sh.opts.backoff_min, sh.opts.backoff_max);
    let mut connection = 0u64;
    let mut failed_connects = 0u32;
    // Kept across reconnects: a camera host whose ids continue says how many
    // frames the outage cost (one that restarted goes back, and counts none).
    let mut last_id: Option<u32> = None;
    while !sh.stop.is_stopped() {
        let opened = connect(addr, sh.opts.connect_timeout).and_then(|s| {
            s.set_read_timeout(Some(sh.opts.read_timeout))?;
            let clone = s.try_clone()?;
            Ok((s, clone))
        });
        let reason = match opened {
            Err(e) => {
                failed_connects += 1;
                format!("cannot connect: {e}")
            }
            Ok((stream, clone)) => {
                failed_connects = 0;
                connection += 1;
                match serve(sh, stream, clone, connection, &mut last_id) {
                    None => return, // stopped
                    Some((reason, got_frames)) => {
                        if got_frames {
                            backoff.reset();
                        }
                        sh.push(CameraEvent::Lost { reason: reason.clone() });
                        reason
                    }
                }
            }
        };
        let delay = backoff.next_delay();
        // A camera host that is down would otherwise log a warning every few seconds forever.
        if failed_connects <= 1 {
            log::warn!("camera {addr}: {reason}; reconnecting in {} ms", delay.as_millis());
        } else {
            log::debug!(
                "camera {addr}: {reason} (attempt {failed_connects}); retrying in {} ms",
                delay.as_millis()
            );
        }
        if sh.stop.sleep(delay) {
            return;
        }
    }
}

/// Reads one connection until it fails. Returns `None` when stopped, otherwise what
/// went wrong and whether any valid frame arrived.
/// `clone` is a second handle to the socket, kept so that shutdown can unblock the read.
fn serve(
    sh: &Shared,
    stream: TcpStream,
    clone: TcpStream,
    connection: u64,
    last_id: &mut Option<u32>,
) -> Option<(String, bool)> {
    let addr = sh.addr.as_str();
    {
        let mut slot = sh.stream.lock().unwrap_or_else(|e| e.into_inner());
        if sh.stop.is_stopped() {
            return None;
        }
        *slot = Some(clone);
    }
    {
        let mut st = sh.state();
        st.stats.connects += 1;
        st.stats.connected = true;
    }
    log::info!("camera {addr}: connected (connection {connection})");
    sh.push(CameraEvent::Connected { connection });

    let mut reader = BufReader::with_capacity(1 << 16, stream);
    let mut got_frames = false;
    let outcome = loop {
        match read_frame(&mut reader) {
            Ok(frame) => {
                got_frames = true;
                let received = Instant::now();
                let mut backwards = false;
                let ids_skipped = match *last_id {
                    None => 0,
                    Some(prev) => {
                        let d = frame.frame_id.wrapping_sub(prev);
                        // More than half the id space ahead means "behind" (ids wrap).
                        if d == 0 || d > u32::MAX / 2 {
                            backwards = true;
                            0
                        } else {
                            d - 1
                        }
                    }
                };
                if backwards {
                    log::debug!(
                        "camera {addr}: frame_id {} after {:?} (not ahead; camera host restarted?)",
                        frame.frame_id,
                        last_id
                    );
                }
                *last_id = Some(frame.frame_id);
                {
                    let mut st = sh.state();
                    st.stats.frames += 1;
                    st.stats.ids_skipped += u64::from(ids_skipped);
                    st.stats.ids_backwards += u64::from(backwards);
                }
                sh.push(CameraEvent::Frame(ReceivedFrame { frame, received, ids_skipped, connection }));
            }
            Err(e) => {
                if sh.stop.is_stopped() {
                    break None;
                }
                let reason = match &e {
                    FrameError::Io(io)
                        if matches!(io.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) =>
                    {
                        format!("no data for {} ms", sh.opts.read_timeout.as_millis())
                    }
                    e if e.is_rejection() => format!("rejected message: {e}"),
                    e => e.to_string(),
                };
                break Some((format!("{reason} (connection {connection})"), e.is_rejection()));
            }
        }
    };
    let _ = reader.get_ref().shutdown(Shutdown::Both);
    *sh.stream.lock().unwrap_or_else(|e| e.into_inner()) = None;
    let mut st = sh.state();
    st.stats.connected = false;
    let (reason, rejected) = outcome?;
    st.stats.lost += 1;
    st.stats.rejected += u64::from(rejected);
    Some((reason, got_frames))
}
