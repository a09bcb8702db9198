//! The twin's live page in the browser, served by the twin's own process.
//!
//! [`Dashboard::start`] binds the address, starts a hub thread and a server
//! thread (its own single-threaded tokio runtime with axum) and returns a
//! [`DashboardSink`], the [`plate_live::Observer`] the pipeline is given.
//! The sink only `try_send`s into a bounded channel: when the hub falls
//! behind, events are dropped and counted, and the detector never waits.
//! It takes one frame whole per update period and the others in brief
//! (rows: points, prediction, image), so that the detector's thread writes
//! little for the page ([`DashboardSink`]'s `wants_snapshot`).
//! Each viewer has its own bounded queue that drops the oldest frame
//! ([`viewer`]); a viewer joining late gets the session facts, every alarm,
//! the last 30 min of point history and the latest images ([`hub`]).
//!
//! Routes (all GET; anything else is an HTTP error): `/` the page, `/app.js`,
//! `/style.css`, `/api/status`, `/api/alarms` (the alarm objects of the
//! JSON lines), `/ws` (the live stream: JSON text messages and binary
//! images, see [`hub::image_message`]). The page is read-only: nothing a
//! client sends changes the session.
//!
//! `twin emulate --dashboard` feeds the same page with the emulated rig's
//! own view (mode `emulate`): frames whose "prediction" is the noise-free
//! truth, the truth's image ([`DashboardSink::truth_image`]) in place of
//! the twin's, and the rig's faults as alarm entries when they start and end.

pub mod hub;
mod server;
pub mod viewer;

use hub::Feed;
use plate_fdi::FramePredictor;
use plate_live::{FrameSnapshot, Observed, Observer};
use serde::Serialize;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};

/// Events the sink's channel holds before it drops.
pub const SINK_CAPACITY: usize = 4096;

/// Why the dashboard could not start.
#[derive(Debug, thiserror::Error)]
pub enum DashboardError {
    /// The address could not be bound.
    #[error("dashboard: cannot listen on {addr}: {source}")]
    Bind {
        /// The address asked for.
        addr: String,
        /// Why.
        source: std::io::Error,
    },
    /// A thread or the runtime could not be started.
    #[error("dashboard: cannot start: {0}")]
    Start(std::io::Error),
}

/// Where the plate is in the image, for the page's drawing.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Geometry {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Pixel coordinates of plate corners (0, 0) and (Lx, Ly).
    pub plate_corners_px: [[f64; 2]; 2],
    /// The 16 measurement points (col, row), continuous pixel coordinates; index = patch number.
    pub points_px: Vec<[f64; 2]>,
}

/// What the page's "session" panel shows.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SessionFacts {
    /// `replay`, `passive`, `active` or `emulate`.
    pub mode: String,
    /// The recording replayed, or the camera's address.
    pub source: String,
    /// The parameter file, if one was given.
    pub params: Option<String>,
    /// Replay speed (`max` or a factor), if a replay.
    pub speed: Option<String>,
    /// The shadow model's grid, `NXxNY`.
    pub grid: String,
    /// The image and the plate in it.
    pub geometry: Geometry,
    /// Setpoints per patch, deg C, when a controller is known (active mode, emulate).
    pub setpoints_c: Option<Vec<(f64, [f64; 16])>>,
}

/// A running dashboard.
pub struct Dashboard {
    addr: SocketAddr,
    shared: Arc<Mutex<hub::Shared>>,
}

/// Snapshots the hub hands back to the sink for reuse (a few: the hub
/// sends at most one per frame, and the runner takes one per frame).
const SPARE_SNAPSHOTS: usize = 4;

/// Images the hub hands back to be freed on the runner's thread: more than
/// the frames of one of the hub's polls at the fastest replay (10 ms at
/// 100x is ~9 frames); the sink frees them at every frame.
const SPARE_IMAGES: usize = 64;

/// The runner's side: an [`Observer`] that never blocks.
pub struct DashboardSink {
    tx: SyncSender<Feed>,
    dropped: Arc<AtomicU64>,
    /// Snapshots the hub is done with (their buffers reused).
    spares: Receiver<Box<FrameSnapshot>>,
    /// Images the hub is done with, freed here ([`hub::Spares`]).
    spare_images: Receiver<Vec<u16>>,
    /// When the last frame went whole (the others go as rows).
    last_whole: Option<std::time::Instant>,
}

impl DashboardSink {
    /// Events dropped because the hub's channel was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    fn send(&mut self, feed: Feed) {
        match self.tx.try_send(feed) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// The noise-free image (deg C per pixel, row-major) of the frame at
    /// `t_s` that follows: shown in the twin's place when the session has
    /// no twin of its own (`twin emulate`). Never blocks.
    pub fn truth_image(&mut self, t_s: f64, image_c: &[f64]) {
        let image_ck = image_c.iter().map(|&c| hub::centikelvin(c)).collect();
        self.send(Feed::Truth { t_s, image_ck });
    }
}

impl Observer for DashboardSink {
    fn wants_pixels(&self) -> bool {
        true
    }

    fn observe(&mut self, ev: Observed) {
        // Freed on the thread that allocated them (see hub::Spares).
        while let Ok(px) = self.spare_images.try_recv() {
            drop(px);
        }
        self.send(Feed::Observed(ev));
    }

    fn spare_snapshot(&mut self) -> Option<Box<FrameSnapshot>> {
        self.spares.try_recv().ok()
    }

    /// A frame whole when the page's next update may show it (one every
    /// [`hub::UPDATE_EVERY`] at most); the frames between go as rows, for
    /// the history: at the camera's 8.7 Hz every frame goes whole, in a
    /// 40x replay (350 frames a second) one in 35.
    fn wants_snapshot(&mut self) -> bool {
        let now = std::time::Instant::now();
        let due = self.last_whole.is_none_or(|t| now.duration_since(t) >= hub::UPDATE_EVERY);
        if due {
            self.last_whole = Some(now);
        }
        due
    }
}

impl Dashboard {
    /// Binds `addr` and starts serving `facts`; `predictor` (the twin's
    /// whole frame) may be None (the twin canvas then stays empty).
    pub fn start(
        addr: &str,
        facts: SessionFacts,
        predictor: Option<FramePredictor>,
    ) -> Result<(Dashboard, DashboardSink), DashboardError> {
        let bind_err = |source| DashboardError::Bind { addr: addr.to_string(), source };
        let listener = std::net::TcpListener::bind(addr).map_err(bind_err)?;
        listener.set_nonblocking(true).map_err(bind_err)?;
        let local = listener.local_addr().map_err(bind_err)?;
        let shared = Arc::new(Mutex::new(hub::Shared::default()));
        let facts = Arc::new(facts);
        let dropped = Arc::new(AtomicU64::new(0));
        let (tx, rx) = std::sync::mpsc::sync_channel(SINK_CAPACITY);
        let (spare_tx, spares) = std::sync::mpsc::sync_channel(SPARE_SNAPSHOTS);
        let (image_tx, spare_images) = std::sync::mpsc::sync_channel(SPARE_IMAGES);
        let to_runner = hub::Spares { snapshots: spare_tx, pixels: image_tx };
        let hub = hub::Hub::new(
            Arc::clone(&shared),
            Arc::clone(&facts),
            Arc::clone(&dropped),
            predictor,
            to_runner,
        );
        std::thread::Builder::new()
            .name("twin-dashboard-hub".into())
            .spawn(move || {
                yield_to_the_detector();
                hub.run(rx)
            })
            .map_err(DashboardError::Start)?;
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(DashboardError::Start)?;
        let state = server::AppState { shared: Arc::clone(&shared), facts };
        std::thread::Builder::new()
            .name("twin-dashboard-http".into())
            .spawn(move || {
                yield_to_the_detector();
                runtime.block_on(server::serve(listener, state))
            })
            .map_err(DashboardError::Start)?;
        Ok((
            Dashboard { addr: local, shared },
            DashboardSink { tx, dropped, spares, spare_images, last_whole: None },
        ))
    }

    /// The address it listens on (the port the system chose for `:0`).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Viewers connected now.
    pub fn viewers(&self) -> usize {
        let mut s = self.shared.lock().unwrap_or_else(|e| e.into_inner());
        s.viewers.retain(|v| !v.is_closed());
        s.viewers.len()
    }

    /// Waits (at most `timeout`) until the hub has taken in everything the
    /// dropped sink sent and marked the session ended, so that the page and
    /// `/api/status` show the final state; false if it had not by then.
    pub fn wait_ended(&self, timeout: std::time::Duration) -> bool {
        let t0 = std::time::Instant::now();
        loop {
            if self.shared.lock().unwrap_or_else(|e| e.into_inner()).ended {
                return true;
            }
            if t0.elapsed() >= timeout {
                return false;
            }
            std::thread::sleep(hub::POLL);
        }
    }

    /// Frames the hub has taken in.
    pub fn frames(&self) -> u64 {
        self.shared.lock().unwrap_or_else(|e| e.into_inner()).frames
    }
}

/// Lowers the calling thread's priority to nice 9, so that on a busy
/// machine the scheduler runs the detector's thread before the page's (the
/// hub and the HTTP server): the page then gets fewer frames, the detector
/// is not delayed. thread-priority maps its 0..99 scale onto nice 19..-20
/// (23 is nice 9). Best effort: raising nice needs no privilege, and a
/// failure leaves the thread at the default priority.
fn yield_to_the_detector() {
    use thread_priority::{ThreadPriority, ThreadPriorityValue, set_current_thread_priority};
    let result = ThreadPriorityValue::try_from(23u8).map_err(|e| e.to_string()).and_then(|v| {
        set_current_thread_priority(ThreadPriority::Crossplatform(v)).map_err(|e| format!("{e:?}"))
    });
    if let Err(e) = result {
        log::debug!("dashboard thread left at the default priority: {e}");
    }
}
