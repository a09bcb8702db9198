//! The hub: one thread that takes the runner's events off the sink's
//! channel, keeps what the page and the JSON API need (status, alarms, the
//! recent history for late joiners, the latest images), computes the twin's
//! whole frame when someone watches, and fans messages out to the viewers'
//! bounded queues, at most [`UPDATE_EVERY`]: every frame's row, the latest
//! frame's figures and its images go out together.

use crate::SessionFacts;
use crate::viewer::{Out, ViewerQueue};
use axum::body::Bytes;
use plate_fdi::{Alarm, AlarmEvent, FramePredictor};
use plate_live::{FrameSnapshot, Observed};
use plate_model::N_PATCHES;
use serde::Serialize;
use serde_json::{Value, json};
use std::collections::VecDeque;
use std::ops::Range;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Camera time the history keeps, s (the page's longest window).
pub const HISTORY_S: f64 = 1800.0;
/// Rows the greeting sends at most (the history is thinned evenly to fit).
pub const GREETING_ROWS: usize = 3000;
/// Shortest wall time between two updates sent to viewers (10 per second):
/// one `frames` message with the rows of every frame since the last update
/// and the latest frame's figures, then that frame's image pair. At the
/// camera's 8.7 Hz every frame still gets its own update; a replay at 40x
/// brings ~350 frames a second, and one message each kept the hub, the
/// server and every viewer busy beside the detector (its p99 rose 17 % with
/// one viewer), for updates no screen shows. 25 a second still left the
/// page's own work measurable in the detector's p99 (benches/results.md).
pub const UPDATE_EVERY: Duration = Duration::from_millis(100);

/// How often the images are made while no viewer is connected: a viewer
/// who joins gets images at most this old until the next update.
pub const UNWATCHED_IMAGES_EVERY: Duration = Duration::from_secs(1);

/// How often the hub looks at the sink's channel when it found it empty.
/// Waiting in `recv` instead has every `try_send` of the runner wake the
/// hub, and the scheduler then often runs the woken hub in the runner's
/// place (wake-up preemption): on the loaded 2-core machine the detector's
/// per-frame p99 went from 40 us to 1.9 ms with the page on. Costs the page
/// up to this much latency.
pub const POLL: Duration = Duration::from_millis(10);

/// Image kinds in a binary message's first byte.
pub const IMAGE_CAMERA: u8 = 1;
/// The twin's predicted frame.
pub const IMAGE_TWIN: u8 = 2;

/// What the sink's channel carries.
#[derive(Debug)]
pub enum Feed {
    /// An event of the live runner.
    Observed(Observed),
    /// The noise-free image of the frame at `t_s` (emulate), centikelvin.
    Truth {
        /// Camera time, s.
        t_s: f64,
        /// Row-major pixels, centikelvin.
        image_ck: Vec<u16>,
    },
}

/// deg C to the frames' u16 centikelvin (clamped).
pub fn centikelvin(c: f64) -> u16 {
    ((c + plate_model::KELVIN_OFFSET) * 100.0).round().clamp(0.0, 65535.0) as u16
}

/// One frame's row of the history.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Camera time, s.
    pub t: f64,
    /// Measured points, deg C.
    pub m: [f32; N_PATCHES],
    /// Predicted points, deg C.
    pub p: [f32; N_PATCHES],
    /// Spatial standard deviation over the plate's pixels, K (NaN without pixels).
    pub sd: f32,
    /// Max - min over the plate's pixels, K.
    pub rg: f32,
}

/// What the HTTP side reads; the hub writes it.
#[derive(Default)]
pub struct Shared {
    /// Every alarm so far.
    pub alarms: Vec<Alarm>,
    /// Active alarms as (kind, channel, raised at).
    pub active: Vec<(String, i32, f64)>,
    /// The last frame's figures (JSON object), for `/api/status` and the page.
    pub last: Option<Value>,
    /// Frames seen.
    pub frames: u64,
    /// Recent rows.
    pub history: VecDeque<Row>,
    /// Commands within the history (and the one in force at its start).
    pub commands: VecDeque<(f64, [i16; N_PATCHES])>,
    /// The latest image pair (camera, twin), binary messages.
    pub images: Option<(Bytes, Option<Bytes>)>,
    /// Viewers connected.
    pub viewers: Vec<Arc<ViewerQueue>>,
    /// Whether the session has ended (the runner dropped the sink).
    pub ended: bool,
}

/// What the hub hands back to the runner's thread when done with: the
/// snapshots to fill again, and the images to be freed there. Why the
/// images: they are allocated on the runner's thread, and glibc's malloc
/// frees a block on the arena it came from, under that arena's lock, so
/// a free on the hub's thread could make the detector's next allocation
/// wait (a lock shared between the two threads, taken a few hundred times a
/// second in a fast replay).
#[derive(Debug)]
pub struct Spares {
    /// Snapshots for the runner to fill again (their images taken out).
    pub snapshots: SyncSender<Box<FrameSnapshot>>,
    /// Images (rows' and snapshots') for the runner's thread to free.
    pub pixels: SyncSender<Vec<u16>>,
}

/// Everything the hub thread owns.
pub struct Hub {
    /// Shared with the server.
    pub shared: Arc<Mutex<Shared>>,
    /// The session facts and geometry (for the greeting).
    pub facts: Arc<SessionFacts>,
    /// Events the sink could not queue (the hub fell behind).
    pub sink_dropped: Arc<AtomicU64>,
    predictor: Option<FramePredictor>,
    /// The plate's pixels, as runs ([`plate_runs`]).
    plate: Vec<Range<usize>>,
    /// When the last update went out.
    last_update: Option<Instant>,
    /// When the images were last made.
    last_images: Option<Instant>,
    /// Rows of the frames since the last update.
    pending_rows: Vec<Row>,
    /// The latest frame that came whole and is not yet sent, with its uniformity (sd, range).
    pending: Option<(Box<FrameSnapshot>, f64, f64)>,
    /// The runner's frame count at the latest frame (whole or a row): the
    /// figures' `frames` is kept to it (and `t` to the latest row's).
    latest_frames: u64,
    /// Where snapshots and images go when done with, back to the runner.
    spares: Spares,
    /// (wall, camera time) of recent frames, for the frame rates.
    recent: VecDeque<(Instant, f64)>,
    twin_buf: Vec<f64>,
    /// The latest noise-free image (emulate), shown as the twin's.
    truth: Option<(f64, Vec<u16>)>,
}

impl Hub {
    /// A hub for `facts`; `predictor` maps the twin's state to a frame.
    pub fn new(
        shared: Arc<Mutex<Shared>>,
        facts: Arc<SessionFacts>,
        sink_dropped: Arc<AtomicU64>,
        predictor: Option<FramePredictor>,
        spares: Spares,
    ) -> Self {
        let plate_mask: Vec<bool> = match &predictor {
            Some(p) => p.background().iter().map(|b| *b < 1e-9).collect(),
            None => inside_plate(&facts.geometry),
        };
        let plate = plate_runs(&plate_mask);
        Self {
            shared,
            facts,
            sink_dropped,
            predictor,
            plate,
            last_update: None,
            last_images: None,
            pending_rows: Vec::new(),
            pending: None,
            latest_frames: 0,
            spares,
            recent: VecDeque::new(),
            twin_buf: Vec::new(),
            truth: None,
        }
    }

    /// Runs until the sink is dropped.
    pub fn run(mut self, rx: Receiver<Feed>) {
        loop {
            match rx.try_recv() {
                Ok(Feed::Observed(ev)) => self.handle(ev),
                Ok(Feed::Truth { t_s, image_ck }) => self.truth = Some((t_s, image_ck)),
                Err(TryRecvError::Empty) => {
                    self.update_if_due();
                    std::thread::sleep(POLL);
                }
                Err(TryRecvError::Disconnected) => break,
            }
        }
        // The last update makes its images, watched or not: the ended
        // page shows the last frame to whoever opens it.
        self.last_images = None;
        self.update();
        self.lock().ended = true;
        self.broadcast(&Out::Text { json: json!({"type": "end"}).to_string(), droppable: false });
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Shared> {
        self.shared.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn broadcast(&self, m: &Out) {
        let mut s = self.lock();
        s.viewers.retain(|v| !v.is_closed());
        for v in &s.viewers {
            v.push(m.clone());
        }
    }

    /// One event from the runner.
    pub fn handle(&mut self, ev: Observed) {
        match ev {
            Observed::Alarm(a) => {
                {
                    let mut s = self.lock();
                    let key = (a.kind.as_str().to_string(), a.channel);
                    match a.event {
                        AlarmEvent::Raise => s.active.push((key.0, key.1, a.t)),
                        AlarmEvent::Clear => s.active.retain(|(k, c, _)| (k, *c) != (&key.0, key.1)),
                    }
                    s.alarms.push(a.clone());
                }
                let json = json!({"type": "alarm", "alarm": a}).to_string();
                self.broadcast(&Out::Text { json, droppable: false });
            }
            Observed::Command { t_s, counts } => {
                {
                    let mut s = self.lock();
                    s.commands.push_back((t_s, counts));
                    trim_commands(&mut s.commands, t_s - HISTORY_S);
                }
                let json = json!({"type": "command", "t": t_s, "counts": counts}).to_string();
                self.broadcast(&Out::Text { json, droppable: false });
            }
            Observed::Frame(f) => {
                self.frame(f);
                self.update_if_due();
            }
            Observed::Row(r) => {
                self.latest_frames = r.frames;
                self.row(r.t_s, r.points_c, r.predicted_c, r.pixels.as_deref());
                if let Some(px) = r.pixels {
                    self.give_back_pixels(px);
                }
                self.update_if_due();
            }
        }
    }

    /// Takes in one frame whole: its row of the history, and it becomes the latest.
    fn frame(&mut self, f: Box<FrameSnapshot>) {
        self.latest_frames = f.counters.frames;
        let (m, p) = (f.points_c.map(|v| v as f32), f.predicted_c.map(|v| v as f32));
        let (sd, rg) = self.row(f.t_s, m, p, f.pixels.as_deref());
        if let Some((old, ..)) = self.pending.replace((f, sd, rg)) {
            self.give_back(old);
        }
    }

    /// One frame's row of the history (every frame, whole or in brief);
    /// returns the plate's uniformity (sd, max - min), K.
    fn row(
        &mut self,
        t: f64,
        m: [f32; N_PATCHES],
        p: [f32; N_PATCHES],
        pixels: Option<&[u16]>,
    ) -> (f64, f64) {
        let now = Instant::now();
        self.recent.push_back((now, t));
        while self.recent.front().is_some_and(|(w, _)| now.duration_since(*w) > Duration::from_secs(3)) {
            self.recent.pop_front();
        }
        let (sd, rg) = pixels.map_or((f64::NAN, f64::NAN), |px| uniformity(px, &self.plate));
        let row = Row { t, m, p, sd: sd as f32, rg: rg as f32 };
        {
            let mut s = self.lock();
            s.frames += 1;
            s.history.push_back(row.clone());
            while s.history.front().is_some_and(|r| r.t < t - HISTORY_S) {
                s.history.pop_front();
            }
        }
        self.pending_rows.push(row);
        (sd, rg)
    }

    /// Hands a snapshot back to the runner, its image apart; when the
    /// runner has enough spares it is simply dropped.
    fn give_back(&self, mut f: Box<FrameSnapshot>) {
        if let Some(px) = f.pixels.take() {
            self.give_back_pixels(px);
        }
        let _ = self.spares.snapshots.try_send(f);
    }

    /// An image back to the runner's thread, to be freed there (here only
    /// when its channel is full).
    fn give_back_pixels(&self, px: Vec<u16>) {
        let _ = self.spares.pixels.try_send(px);
    }

    fn update_if_due(&mut self) {
        if self.last_update.is_none_or(|t| t.elapsed() >= UPDATE_EVERY) {
            self.update();
        }
    }

    /// Sends what came since the last update: the rows, the latest frame's
    /// figures (also kept for `/api/status` and late joiners) and images.
    /// The hub's thread calls it every [`UPDATE_EVERY`] at most, and once at the end.
    pub fn update(&mut self) {
        let whole = self.pending.take();
        if whole.is_none() && self.pending_rows.is_empty() {
            return;
        }
        let watched = {
            let mut s = self.lock();
            s.viewers.retain(|v| !v.is_closed());
            !s.viewers.is_empty()
        };
        // The images are the update's dearest part (the twin's frame
        // predicted, the residual, three messages encoded): with no viewer
        // they are only kept fresh enough for one who joins
        // (UNWATCHED_IMAGES_EVERY).
        let images_due = watched || self.last_images.is_none_or(|t| t.elapsed() >= UNWATCHED_IMAGES_EVERY);
        let (mut figures, images) = match &whole {
            Some((f, sd, rg)) => (self.figures(f, *sd, *rg), if images_due { self.images(f) } else { None }),
            // Only rows since the last update (the runner sends a frame
            // whole at most every UPDATE_EVERY): the last figures again.
            None => match self.lock().last.clone() {
                Some(last) => (last, None),
                None => return,
            },
        };
        // The status's time and frame count are the latest frame's, whole
        // or not (the rest is the last whole frame's, at most an update old).
        if let Some(r) = self.pending_rows.last() {
            figures["t"] = json!(r.t);
        }
        figures["frames"] = json!(self.latest_frames);
        self.last_update = Some(Instant::now());
        if images.is_some() {
            self.last_images = self.last_update;
        }
        {
            let mut s = self.lock();
            s.last = Some(figures.clone());
            if images.is_some() {
                s.images.clone_from(&images);
            }
        }
        if watched {
            self.broadcast(&Out::Text {
                json: json!({"type": "frames", "rows": self.pending_rows, "f": figures}).to_string(),
                droppable: true,
            });
            if let Some((cam, twin)) = images {
                self.broadcast(&Out::Image(cam));
                if let Some(t) = twin {
                    self.broadcast(&Out::Image(t));
                }
            }
        }
        self.pending_rows.clear();
        if let Some((f, ..)) = whole {
            self.give_back(f);
        }
    }

    /// The frame's figures: what the page's status, strip charts and CUSUM bars show.
    fn figures(&self, f: &FrameSnapshot, sd: f64, rg: f64) -> Value {
        let (fps_cam, fps_wall) = match (self.recent.front(), self.recent.back()) {
            (Some(a), Some(b)) if self.recent.len() > 1 && b.1 > a.1 => {
                let n = (self.recent.len() - 1) as f64;
                (n / (b.1 - a.1), n / b.0.duration_since(a.0).as_secs_f64().max(1e-9))
            }
            _ => (f64::NAN, f64::NAN),
        };
        let c = &f.counters;
        json!({
            "t": f.t_s,
            "id": f.frame_id,
            "flags": f.flags,
            "ffc": f.flags & plate_model::frame_flags::FFC_IN_PROGRESS != 0,
            "m": f.points_c,
            "p": f.predicted_c,
            "r": f.residual_k,
            "cusum": f.cusum,
            "h": f.cusum_threshold,
            "sd": sd,
            "rg": rg,
            // The emulated rig has no detector: its page says what it is.
            "phase": if self.facts.mode == "emulate" { "emulating" } else { f.phase.as_str() },
            "noise_k": f.noise_k,
            "frames": c.frames,
            "dropped": c.frames_dropped,
            "superseded": c.frames_superseded,
            "unused": c.frames_unused,
            "reconnects": c.reconnects,
            "commands": c.commands,
            "alarm_lines": c.alarms,
            "fps_camera": fps_cam,
            "fps_wall": fps_wall,
            "clock_rate": f.link.map(|l| l.clock_rate),
            "clock_ready": f.link.map(|l| l.clock_ready),
            "lag_ms": f.link.map(|l| l.lag_s * 1e3),
            "events_dropped": self.sink_dropped.load(Ordering::Relaxed),
        })
    }

    /// The camera image and, with a predictor and the twin's state, the twin's.
    fn images(&mut self, f: &FrameSnapshot) -> Option<(Bytes, Option<Bytes>)> {
        let px = f.pixels.as_deref()?;
        let (w, h) = (self.facts.geometry.width as u16, self.facts.geometry.height as u16);
        if px.len() != usize::from(w) * usize::from(h) {
            return None;
        }
        let cam = image_message(IMAGE_CAMERA, w, h, f.t_s, px.iter().copied());
        let twin = match (&self.predictor, &f.twin_coords) {
            (Some(p), Some(z)) if p.size() == (usize::from(w), usize::from(h)) => {
                self.twin_buf.resize(px.len(), 0.0);
                p.predict(z, &f.predicted_c, &mut self.twin_buf).then(|| {
                    let ck = self.twin_buf.iter().map(|&c| centikelvin(c));
                    image_message(IMAGE_TWIN, w, h, f.t_s, ck)
                })
            }
            // No twin of its own (emulate): the truth of this frame, or the
            // latest one before it when this frame's was dropped (the sink
            // drops what a full channel cannot take, and the truth comes as
            // its own event: an ended page would otherwise keep an empty
            // canvas for want of the last frame's truth).
            _ => match &self.truth {
                Some((t, ck)) if *t <= f.t_s && ck.len() == px.len() => {
                    Some(image_message(IMAGE_TWIN, w, h, f.t_s, ck.iter().copied()))
                }
                _ => None,
            },
        };
        Some((cam, twin))
    }
}

/// A binary image message: kind u8, 0 u8, width u16, height u16, 0 u16,
/// camera time f64 (all little-endian), then width*height u16 centikelvin.
pub fn image_message(kind: u8, w: u16, h: u16, t_s: f64, px: impl Iterator<Item = u16>) -> Bytes {
    let mut b = Vec::with_capacity(16 + 2 * usize::from(w) * usize::from(h));
    b.extend_from_slice(&[kind, 0]);
    b.extend_from_slice(&w.to_le_bytes());
    b.extend_from_slice(&h.to_le_bytes());
    b.extend_from_slice(&[0, 0]);
    b.extend_from_slice(&t_s.to_le_bytes());
    for v in px {
        b.extend_from_slice(&v.to_le_bytes());
    }
    Bytes::from(b)
}

/// The plate's pixels as runs of consecutive indices (row-major), so that
/// [`uniformity`] walks slices, not a mask.
pub fn plate_runs(plate: &[bool]) -> Vec<Range<usize>> {
    let mut runs: Vec<Range<usize>> = Vec::new();
    for (i, _) in plate.iter().enumerate().filter(|(_, on)| **on) {
        match runs.last_mut() {
            Some(r) if r.end == i => r.end = i + 1,
            _ => runs.push(i..i + 1),
        }
    }
    runs
}

/// Spatial standard deviation and max - min of the plate's pixels
/// (`runs` of [`plate_runs`]), K (NaN, NaN when no pixel is on the plate).
/// Sums in integers: exact, and a loop the compiler vectorizes (the hub
/// does this for every frame: 350 a second in a 40x replay).
pub fn uniformity(px: &[u16], runs: &[Range<usize>]) -> (f64, f64) {
    let (mut n, mut sum, mut sum2) = (0u64, 0u64, 0u64);
    let (mut lo, mut hi) = (u16::MAX, 0u16);
    for r in runs {
        let Some(run) = px.get(r.clone()) else { continue };
        n += run.len() as u64;
        sum += run.iter().map(|&v| u64::from(v)).sum::<u64>();
        sum2 += run.iter().map(|&v| u64::from(v) * u64::from(v)).sum::<u64>();
        lo = run.iter().copied().fold(lo, u16::min);
        hi = run.iter().copied().fold(hi, u16::max);
    }
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    // Variance in counts^2 from exact integer sums: n sum2 - sum^2 >= 0.
    let nf = n as f64;
    let var = (n as u128 * u128::from(sum2) - u128::from(sum) * u128::from(sum)) as f64 / (nf * nf);
    (var.sqrt() * 0.01, f64::from(hi - lo) * 0.01)
}

/// The pixels wholly inside the plate's outline (as the page draws it),
/// for the uniformity when no predictor knows the pixels' footprints.
fn inside_plate(g: &crate::Geometry) -> Vec<bool> {
    let [[c0, r0], [c1, r1]] = g.plate_corners_px;
    let (cl, ch, rl, rh) = (c0.min(c1), c0.max(c1), r0.min(r1), r0.max(r1));
    let (w, h) = (g.width as usize, g.height as usize);
    (0..w * h)
        .map(|p| {
            let (c, r) = ((p % w) as f64, (p / w) as f64);
            c >= cl && c + 1.0 <= ch && r >= rl && r + 1.0 <= rh
        })
        .collect()
}

/// Keeps the commands after `t0_s` and the one in force at `t0_s`.
fn trim_commands(q: &mut VecDeque<(f64, [i16; N_PATCHES])>, t0_s: f64) {
    while q.len() > 1 && q[1].0 <= t0_s {
        q.pop_front();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniformity_is_over_the_plate_pixels_only() {
        // Plate pixels 30.00, 30.10, 30.20 deg-ish (counts), one off-plate pixel far away.
        let px = [30_000, 30_010, 30_020, 10_000];
        let plate = [true, true, true, false];
        let (sd, rg) = uniformity(&px, &plate_runs(&plate));
        assert!((rg - 0.2).abs() < 1e-9, "{rg}");
        assert!((sd - (0.02f64 / 3.0).sqrt() * 1.0).abs() < 1e-9, "{sd}");
        assert!(uniformity(&px, &plate_runs(&[false; 4])).0.is_nan());
        // Runs split where the mask does; the sums are the mask's.
        let mask = [true, true, false, true, false, true];
        assert_eq!(plate_runs(&mask), vec![0..2, 3..4, 5..6]);
        let px = [30_000, 30_300, 0, 30_100, 0, 30_200];
        let (sd, rg) = uniformity(&px, &plate_runs(&mask));
        assert!((rg - 3.0).abs() < 1e-9 && (sd - 1.25f64.sqrt()).abs() < 1e-9, "{sd} {rg}");
    }

    #[test]
    fn image_messages_have_the_stated_layout() {
        let b = image_message(IMAGE_TWIN, 2, 1, 1.5, [7u16, 65535].into_iter());
        assert_eq!(b.len(), 16 + 4);
        assert_eq!(&b[..6], &[2, 0, 2, 0, 1, 0]);
        assert_eq!(f64::from_le_bytes(b[8..16].try_into().unwrap_or_default()), 1.5);
        assert_eq!(&b[16..], &[7, 0, 255, 255]);
    }
}
