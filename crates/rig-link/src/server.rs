//! Servers for the rig side of both links (used by the emulator and by tests).
//!
//! All of them accept any number of clients on a background thread, give every
//! client threads of their own (so a slow or dead client delays no one), survive
//! clients that vanish at any byte, bind `127.0.0.1:0` for tests, and stop their
//! threads on drop.

use crate::actuator_wire::{LineReadError, LineReader, RigLine};
use crate::backoff::StopSignal;
use crate::camera_wire::{WireFrame, encode};
use std::collections::BTreeMap;
use std::io::{self, Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

/// A client that accepts no bytes for this long is dropped (a write cannot be abandoned
/// halfway without breaking the framing, so the connection goes).
const WRITE_TIMEOUT: Duration = Duration::from_secs(5);
/// How often the accept loop checks for shutdown.
const ACCEPT_POLL: Duration = Duration::from_millis(10);
/// Lines queued for one client before it counts as not reading and is dropped.
const LINE_QUEUE: usize = 1024;
/// Lines (of all connections) waiting for the line server's owner; a full
/// queue stops the readers, and TCP slows the senders.
pub const LINE_EVENTS: usize = 1024;

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

fn spawn_named(name: &str, f: impl FnOnce() + Send + 'static) -> io::Result<JoinHandle<()>> {
    std::thread::Builder::new().name(name.into()).spawn(f)
}

/// Binds `addr` and runs `on_conn` for every accepted connection until `stop`.
fn start_acceptor(
    addr: &str,
    name: &str,
    stop: Arc<StopSignal>,
    mut on_conn: impl FnMut(TcpStream, SocketAddr) + Send + 'static,
) -> io::Result<(SocketAddr, JoinHandle<()>)> {
    let listener = TcpListener::bind(addr)?;
    // Non-blocking accept polled against the stop flag: no self-connect trick needed to stop.
    listener.set_nonblocking(true)?;
    let local = listener.local_addr()?;
    let thread = spawn_named(name, move || {
        while !stop.is_stopped() {
            match listener.accept() {
                Ok((s, peer)) => {
                    let setup =
                        s.set_nonblocking(false).and_then(|_| s.set_write_timeout(Some(WRITE_TIMEOUT)));
                    if let Err(e) = setup {
                        log::warn!("server {local}: cannot set up connection from {peer}: {e}");
                        continue;
                    }
                    let _ = s.set_nodelay(true);
                    on_conn(s, peer);
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                    stop.sleep(ACCEPT_POLL);
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => {
                    // E.g. out of file descriptors: wait rather than spin.
                    log::warn!("server {local}: accept failed: {e}");
                    stop.sleep(Duration::from_millis(100));
                }
            }
        }
    })?;
    Ok((local, thread))
}

// ---------------------------------------------------------------- camera

struct SlotState {
    frame: Option<Arc<Vec<u8>>>,
    closed: bool,
}

/// One camera client's one-frame mailbox.
struct Slot {
    state: Mutex<SlotState>,
    cv: Condvar,
}

impl Slot {
    fn close(&self) {
        lock(&self.state).closed = true;
        self.cv.notify_all();
    }

    fn is_closed(&self) -> bool {
        lock(&self.state).closed
    }
}

struct CamClient {
    slot: Arc<Slot>,
    stream: TcpStream,
    threads: Vec<JoinHandle<()>>,
}

struct CamShared {
    clients: Mutex<Vec<CamClient>>,
    skipped: AtomicU64,
}

/// Camera stream server; see [`crate::camera_wire`] for the messages.
///
/// [`CameraServer::publish`] hands the frame to every client's one-frame slot; each
/// client's writer thread sends whatever is in its slot when it is ready, so a slow
/// client skips frames (counted by [`CameraServer::frames_skipped`]) and never queues.
/// A new client receives the frames published after it connected. Anything a client
/// sends is read and ignored (that is also how a departed client is noticed).
pub struct CameraServer {
    local: SocketAddr,
    stop: Arc<StopSignal>,
    shared: Arc<CamShared>,
    acceptor: Option<JoinHandle<()>>,
}

impl CameraServer {
    /// Listens on `addr` (e.g. `0.0.0.0:5995`, or `127.0.0.1:0` for an ephemeral port).
    pub fn bind(addr: &str) -> io::Result<CameraServer> {
        let stop = Arc::new(StopSignal::default());
        let shared = Arc::new(CamShared { clients: Mutex::new(Vec::new()), skipped: AtomicU64::new(0) });
        let sh = Arc::clone(&shared);
        let (local, acceptor) =
            start_acceptor(addr, "rig-link-camera-accept", Arc::clone(&stop), move |s, peer| {
                match start_camera_client(s, peer) {
                    Ok(c) => lock(&sh.clients).push(c),
                    Err(e) => log::warn!("camera server: cannot serve {peer}: {e}"),
                }
            })?;
        Ok(CameraServer { local, stop, shared, acceptor: Some(acceptor) })
    }

    /// The address actually bound.
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// Hands `f` to every connected client (replacing a frame a client has not taken yet).
    pub fn publish(&self, f: &WireFrame) {
        let mut bytes = Vec::new();
        encode(f, &mut bytes);
        let bytes = Arc::new(bytes);
        let mut clients = lock(&self.shared.clients);
        reap(&mut clients);
        for c in clients.iter() {
            let mut st = lock(&c.slot.state);
            if st.frame.replace(Arc::clone(&bytes)).is_some() {
                self.shared.skipped.fetch_add(1, Ordering::Relaxed);
            }
            drop(st);
            c.slot.cv.notify_all();
        }
    }

    /// Clients connected now.
    pub fn n_clients(&self) -> usize {
        let mut clients = lock(&self.shared.clients);
        reap(&mut clients);
        clients.len()
    }

    /// Frames replaced in some client's slot before its writer took them (summed over clients).
    pub fn frames_skipped(&self) -> u64 {
        self.shared.skipped.load(Ordering::Relaxed)
    }
}

/// Drops clients whose threads have ended (their threads finish on their own).
fn reap(clients: &mut Vec<CamClient>) {
    clients.retain(|c| !c.slot.is_closed());
}

fn start_camera_client(stream: TcpStream, peer: SocketAddr) -> io::Result<CamClient> {
    let slot =
        Arc::new(Slot { state: Mutex::new(SlotState { frame: None, closed: false }), cv: Condvar::new() });
    let mut w = stream.try_clone()?;
    let mut r = stream.try_clone()?;
    let ws = Arc::clone(&slot);
    let writer = spawn_named("rig-link-camera-write", move || {
        loop {
            let frame = {
                let mut st = lock(&ws.state);
                loop {
                    if st.closed {
                        return;
                    }
                    if let Some(f) = st.frame.take() {
                        break f;
                    }
                    st = ws.cv.wait(st).unwrap_or_else(|e| e.into_inner());
                }
            };
            if let Err(e) = w.write_all(&frame) {
                log::info!("camera server: client {peer} dropped: {e}");
                break;
            }
        }
        ws.close();
        let _ = w.shutdown(Shutdown::Both);
    })?;
    let rs = Arc::clone(&slot);
    let reader = spawn_named("rig-link-camera-drain", move || {
        drain(&mut r);
        log::debug!("camera server: client {peer} closed");
        rs.close();
        let _ = r.shutdown(Shutdown::Both);
    })
    .inspect_err(|_| slot.close())?; // lets the writer thread end
    log::info!("camera server: client {peer} connected");
    Ok(CamClient { slot, stream, threads: vec![writer, reader] })
}

/// Reads and discards until the peer closes or the socket fails.
fn drain(r: &mut TcpStream) {
    let mut buf = [0u8; 512];
    loop {
        match r.read(&mut buf) {
            Ok(0) => return,
            Ok(_) => {}
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(_) => return,
        }
    }
}

impl Drop for CameraServer {
    fn drop(&mut self) {
        self.stop.stop();
        if let Some(t) = self.acceptor.take() {
            let _ = t.join();
        }
        let clients = std::mem::take(&mut *lock(&self.shared.clients));
        for c in clients {
            c.slot.close();
            let _ = c.stream.shutdown(Shutdown::Both);
            for t in c.threads {
                let _ = t.join();
            }
        }
    }
}

// ---------------------------------------------------------------- lines

/// A line that arrived on a [`LineServer`] connection (or the framing's complaint about it).
#[derive(Debug)]
pub struct LineEvent {
    /// The connection it came on.
    pub conn: u64,
    /// The line without `'\n'` (and `'\r'`), or why it was rejected
    /// ([`LineReadError::TooLong`] or [`LineReadError::NotUtf8`]; I/O errors end the
    /// connection and come as [`ServerEvent::Disconnected`]).
    pub line: Result<String, LineReadError>,
}

/// What a [`LineServer`] reports, in the order it happened per connection.
#[derive(Debug)]
pub enum ServerEvent {
    /// A client connected; its lines carry this `conn` number (1, 2, ...).
    Connected {
        /// Connection number.
        conn: u64,
        /// The client's address.
        peer: SocketAddr,
    },
    /// A line (or a rejected line) from a client.
    Line(LineEvent),
    /// A client went away (closed, failed, or stopped reading its replies).
    Disconnected {
        /// Connection number.
        conn: u64,
        /// Why, in words.
        reason: String,
    },
}

struct LineConn {
    tx: SyncSender<Arc<[u8]>>,
    stream: TcpStream,
    threads: Vec<JoinHandle<()>>,
}

/// Connections of a line server, keyed by number; each has a writer thread fed by a
/// bounded queue, so sending never blocks the caller.
#[derive(Default)]
struct Pool {
    conns: Mutex<BTreeMap<u64, LineConn>>,
    next: AtomicU64,
}

impl Pool {
    fn encode(l: &RigLine) -> Arc<[u8]> {
        let mut s = l.to_string();
        s.push('\n');
        Arc::from(s.into_bytes())
    }

    fn queue(conns: &mut BTreeMap<u64, LineConn>, conn: u64, bytes: &Arc<[u8]>) -> bool {
        let Some(c) = conns.get(&conn) else {
            return false;
        };
        match c.tx.try_send(Arc::clone(bytes)) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) => {
                log::warn!("line server: connection {conn} is not reading its replies; dropping it");
                let _ = c.stream.shutdown(Shutdown::Both);
                // Its reader sees the shutdown and removes it; forget it now so no more is queued.
                conns.remove(&conn);
                false
            }
            Err(TrySendError::Disconnected(_)) => {
                conns.remove(&conn);
                false
            }
        }
    }

    fn send(&self, conn: u64, l: &RigLine) -> bool {
        Self::queue(&mut lock(&self.conns), conn, &Self::encode(l))
    }

    fn broadcast(&self, l: &RigLine) {
        let bytes = Self::encode(l);
        let mut conns = lock(&self.conns);
        let ids: Vec<u64> = conns.keys().copied().collect();
        for id in ids {
            Self::queue(&mut conns, id, &bytes);
        }
    }

    fn len(&self) -> usize {
        lock(&self.conns).len()
    }

    /// Registers `stream` and starts its writer (sending `hello` first, if any) and a
    /// reader running `read` with the connection number.
    fn add(
        self: &Arc<Self>,
        stream: TcpStream,
        greeting: &[RigLine],
        read: impl FnOnce(u64, TcpStream) -> String + Send + 'static,
    ) -> io::Result<u64> {
        let conn = self.next.fetch_add(1, Ordering::Relaxed) + 1;
        let (tx, rx) = mpsc::sync_channel::<Arc<[u8]>>(LINE_QUEUE);
        for h in greeting {
            let _ = tx.try_send(Self::encode(h));
        }
        let mut w = stream.try_clone()?;
        let r = stream.try_clone()?;
        // Register before the threads run, so that a reply to the first line finds the connection.
        let mut conns = lock(&self.conns);
        let writer = spawn_named("rig-link-line-write", move || {
            while let Ok(bytes) = rx.recv() {
                if let Err(e) = w.write_all(&bytes) {
                    log::info!("line server: connection {conn}: write failed: {e}");
                    break;
                }
            }
            let _ = w.shutdown(Shutdown::Both);
        })?;
        let pool = Arc::clone(self);
        let reader = spawn_named("rig-link-line-read", move || {
            let reason = read(conn, r);
            if let Some(c) = lock(&pool.conns).remove(&conn) {
                let _ = c.stream.shutdown(Shutdown::Both);
            }
            log::debug!("line server: connection {conn} closed: {reason}");
        })?;
        conns.insert(conn, LineConn { tx, stream, threads: vec![writer, reader] });
        Ok(conn)
    }

    fn close_all(&self) {
        let conns = std::mem::take(&mut *lock(&self.conns));
        for (_, c) in conns {
            let _ = c.stream.shutdown(Shutdown::Both);
            drop(c.tx);
            for t in c.threads {
                let _ = t.join();
            }
        }
    }
}

/// Line server for the actuator link: lines from every connection arrive, in order per
/// connection, as [`ServerEvent`]s on one channel; replies go out with
/// [`LineServer::send`], unsolicited lines with [`LineServer::broadcast`]. It does not
/// interpret the lines (the emulator runs a [`crate::firmware::Firmware`] on them).
pub struct LineServer {
    local: SocketAddr,
    stop: Arc<StopSignal>,
    pool: Arc<Pool>,
    events: Receiver<ServerEvent>,
    acceptor: Option<JoinHandle<()>>,
}

impl LineServer {
    /// Listens on `addr`; sends nothing on connect.
    pub fn bind(addr: &str) -> io::Result<LineServer> {
        Self::bind_inner(addr, None)
    }

    /// Listens on `addr` and sends `hello` first on every new connection (before any reply).
    pub fn bind_with_hello(addr: &str, hello: RigLine) -> io::Result<LineServer> {
        Self::bind_inner(addr, Some(hello))
    }

    fn bind_inner(addr: &str, hello: Option<RigLine>) -> io::Result<LineServer> {
        let stop = Arc::new(StopSignal::default());
        let pool = Arc::new(Pool::default());
        // Bounded: a client flooding lines is slowed by TCP back-pressure
        // instead of growing the queue without limit.
        let (tx, events) = mpsc::sync_channel(LINE_EVENTS);
        let p = Arc::clone(&pool);
        let (local, acceptor) =
            start_acceptor(addr, "rig-link-line-accept", Arc::clone(&stop), move |s, peer| {
                let ev_tx: SyncSender<ServerEvent> = tx.clone();
                // Connected must precede the connection's lines: send it from inside `read`,
                // which runs on the reader thread before it reads anything.
                let read = move |conn: u64, r: TcpStream| -> String {
                    let _ = ev_tx.send(ServerEvent::Connected { conn, peer });
                    let reason = read_lines(conn, r, &ev_tx);
                    let _ = ev_tx.send(ServerEvent::Disconnected { conn, reason: reason.clone() });
                    reason
                };
                if let Err(e) = p.add(s, hello.as_slice(), read) {
                    log::warn!("line server: cannot serve {peer}: {e}");
                }
            })?;
        Ok(LineServer { local, stop, pool, events, acceptor: Some(acceptor) })
    }

    /// The address actually bound.
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// The next event if one is waiting.
    pub fn try_recv(&self) -> Option<ServerEvent> {
        self.events.try_recv().ok()
    }

    /// The next event, waiting at most `d`.
    pub fn recv_timeout(&self, d: Duration) -> Option<ServerEvent> {
        self.events.recv_timeout(d).ok()
    }

    /// Queues `l` for connection `conn`; false if it is gone (or was dropped for not reading).
    pub fn send(&self, conn: u64, l: &RigLine) -> bool {
        self.pool.send(conn, l)
    }

    /// Queues `l` for every connection.
    pub fn broadcast(&self, l: &RigLine) {
        self.pool.broadcast(l)
    }

    /// Connections open now.
    pub fn n_clients(&self) -> usize {
        self.pool.len()
    }
}

fn read_lines(conn: u64, r: TcpStream, events: &SyncSender<ServerEvent>) -> String {
    let mut reader = LineReader::new(r);
    loop {
        match reader.next_line() {
            Ok(None) => return "closed by the client".into(),
            Ok(Some(line)) => {
                if events.send(ServerEvent::Line(LineEvent { conn, line: Ok(line) })).is_err() {
                    return "server dropped".into();
                }
            }
            Err(LineReadError::Io(e)) => return format!("read failed: {e}"),
            Err(e) => {
                if events.send(ServerEvent::Line(LineEvent { conn, line: Err(e) })).is_err() {
                    return "server dropped".into();
                }
            }
        }
    }
}

impl Drop for LineServer {
    fn drop(&mut self) {
        self.stop.stop();
        if let Some(t) = self.acceptor.take() {
            let _ = t.join();
        }
        self.pool.close_all();
    }
}

// ---------------------------------------------------------------- tap

/// The tap (passive shadow mode): sends `hello` to every client on connect, then every
/// [`TapServer::broadcast`] line; reads and ignores whatever clients send.
pub struct TapServer {
    local: SocketAddr,
    /// The last `APPLIED` broadcast, sent to each new client after `HELLO`
    /// (the tap reports changes only: a client joining a rig whose commands
    /// hold still would otherwise never learn them).
    applied: Arc<Mutex<Option<RigLine>>>,
    stop: Arc<StopSignal>,
    pool: Arc<Pool>,
    acceptor: Option<JoinHandle<()>>,
}

impl TapServer {
    /// Listens on `addr`; `hello` is the `HELLO` line sent on connect.
    pub fn bind(addr: &str, hello: RigLine) -> io::Result<TapServer> {
        let stop = Arc::new(StopSignal::default());
        let pool = Arc::new(Pool::default());
        let applied: Arc<Mutex<Option<RigLine>>> = Arc::default();
        let p = Arc::clone(&pool);
        let a = Arc::clone(&applied);
        let (local, acceptor) =
            start_acceptor(addr, "rig-link-tap-accept", Arc::clone(&stop), move |s, peer| {
                let read = |_conn: u64, mut r: TcpStream| -> String {
                    drain(&mut r);
                    "closed".into()
                };
                // The last APPLIED stays locked until the client is registered:
                // a broadcast either lands in the greeting or reaches the client.
                let last = lock(&a);
                let mut greeting = vec![hello.clone()];
                greeting.extend(last.clone());
                let added = p.add(s, &greeting, read);
                drop(last);
                match added {
                    Ok(conn) => log::info!("tap: client {peer} connected (connection {conn})"),
                    Err(e) => log::warn!("tap: cannot serve {peer}: {e}"),
                }
            })?;
        Ok(TapServer { local, applied, stop, pool, acceptor: Some(acceptor) })
    }

    /// The address actually bound.
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// Queues `l` for every client; an `APPLIED` line is also kept for
    /// clients that connect later.
    pub fn broadcast(&self, l: &RigLine) {
        // Under the same lock as a new client's greeting (see `bind`).
        let mut last = lock(&self.applied);
        if matches!(l, RigLine::Applied { .. }) {
            *last = Some(l.clone());
        }
        self.pool.broadcast(l);
        drop(last);
    }

    /// Clients connected now.
    pub fn n_clients(&self) -> usize {
        self.pool.len()
    }
}

impl Drop for TapServer {
    fn drop(&mut self) {
        self.stop.stop();
        if let Some(t) = self.acceptor.take() {
            let _ = t.join();
        }
        self.pool.close_all();
    }
}
