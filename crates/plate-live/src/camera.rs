//! The camera side of a live session: the camera client on a thread of its
//! own behind a bounded queue, and the placing of its frames on the session
//! clock (re-basing a clock that does not continue the session's, telling a
//! frozen image from a live one).

use crate::ClockSync;
use crate::pipeline::FrameInput;
use plate_io::recording::counts_to_celsius;
use plate_model::N_PATCHES;
use rig_link::camera_client::{CameraClient, CameraClientOptions, CameraEvent, ReceivedFrame};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// A reconnected camera whose clock is ahead of the session by more than
/// the outage (at the estimated rate) plus this much is re-based, camera s.
pub const CLOCK_JUMP_S: f64 = 10.0;
/// Frames kept between the camera client and the pipeline.
pub const FRAME_BACKLOG: usize = 256;

/// The camera client on a thread of its own, feeding a bounded queue: the
/// client keeps only the newest frame, so without the queue a pipeline
/// busy for a moment (an isolation takes up to tens of milliseconds, two
/// seconds of camera time at 20x) would lose the frames meanwhile and see
/// a camera gap. When the queue is full the forwarder waits and the client
/// drops the oldest frames again.
struct CameraFeed {
    rx: Receiver<CameraEvent>,
    stop: Arc<AtomicBool>,
    /// Frames the client replaced in its one-frame slot before the forwarder took them.
    superseded: Arc<AtomicU64>,
    thread: Option<JoinHandle<()>>,
}

impl CameraFeed {
    fn spawn(addr: &str) -> Self {
        let client = CameraClient::spawn(addr.to_string(), CameraClientOptions::default());
        let (tx, rx) = mpsc::sync_channel(FRAME_BACKLOG);
        let stop = Arc::new(AtomicBool::new(false));
        let superseded = Arc::new(AtomicU64::new(0));
        let (s, lost) = (Arc::clone(&stop), Arc::clone(&superseded));
        let thread = std::thread::Builder::new()
            .name("plate-live-camera".into())
            .spawn(move || {
                while !s.load(Ordering::Relaxed) {
                    let ev = client.recv_timeout(Duration::from_millis(50));
                    lost.store(client.stats().superseded, Ordering::Relaxed);
                    if let Some(ev) = ev
                        && tx.send(ev).is_err()
                    {
                        break;
                    }
                }
            })
            .map_err(|e| log::error!("camera: cannot start the feed thread: {e}"))
            .ok();
        Self { rx, stop, superseded, thread }
    }

    fn recv_timeout(&self, timeout: Duration) -> Option<CameraEvent> {
        self.rx.recv_timeout(timeout).ok()
    }

    /// Frames lost in the client's slot so far (the queue was full).
    fn superseded(&self) -> u64 {
        self.superseded.load(Ordering::Relaxed)
    }
}

impl Drop for CameraFeed {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        // Unblock a forwarder waiting on a full queue.
        while self.rx.try_recv().is_ok() {}
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The camera stream on the session clock.
pub struct CameraSide {
    client: CameraFeed,
    epoch: Instant,
    clock: ClockSync,
    image_size: (u32, u32),
    pixels: [(usize, usize); N_PATCHES],
    /// Session time = (`t_capture_us` - .0) us + .1 s: the base is subtracted
    /// in integers, so the time keeps 1 us resolution at any clock value.
    base: Option<(u64, f64)>,
    connection: u64,
    last: Option<(f64, f64)>,
    last_frame_at: Option<Instant>,
    /// When the last frame that was not frozen (FFC in progress, or the
    /// same 16 points as the frame before) arrived.
    last_live_at: Option<Instant>,
    last_pixels: Vec<u16>,
    refused_size_on: u64,
}

impl CameraSide {
    /// Starts the camera client; `epoch` is the runner's receive-time origin.
    pub fn spawn(
        addr: &str,
        image_size: (u32, u32),
        pixels: [(usize, usize); N_PATCHES],
        epoch: Instant,
    ) -> Self {
        Self {
            client: CameraFeed::spawn(addr),
            epoch,
            clock: ClockSync::default(),
            image_size,
            pixels,
            base: None,
            connection: 0,
            last: None,
            last_frame_at: None,
            last_live_at: None,
            last_pixels: Vec::new(),
            refused_size_on: 0,
        }
    }

    /// The next camera event, waiting at most `timeout`.
    pub(crate) fn recv_timeout(&self, timeout: Duration) -> Option<CameraEvent> {
        self.client.recv_timeout(timeout)
    }

    /// Frames the camera client replaced in its one-frame slot so far.
    pub(crate) fn superseded(&self) -> u64 {
        self.client.superseded()
    }

    /// The receive-to-camera clock map (session time).
    pub fn clock(&self) -> &ClockSync {
        &self.clock
    }

    /// Runner receive time of an instant, s.
    pub fn receive_s(&self, at: Instant) -> f64 {
        at.saturating_duration_since(self.epoch).as_secs_f64()
    }

    /// Session camera time of an instant (None before the first frame).
    pub fn camera_s(&self, at: Instant) -> Option<f64> {
        self.clock.to_camera(self.receive_s(at))
    }

    /// When the last accepted frame arrived.
    pub fn last_frame_at(&self) -> Option<Instant> {
        self.last_frame_at
    }

    /// When the last accepted frame that shows a live image arrived: a frame
    /// taken with the shutter closed (FFC in progress) or repeating the one
    /// before it pixel for pixel (a real sensor's noise never does; a sensor that repeats
    /// frames, a host re-sending its last one) does not count. The
    /// over-temperature guard treats a frozen image as no image.
    pub fn last_live_at(&self) -> Option<Instant> {
        self.last_live_at
    }

    /// Places a received frame on the session clock (see the crate docs:
    /// a reconnected camera whose clock does not continue the session's is
    /// re-based). `floor_s` is the pipeline's last time: a re-based frame
    /// lands after it. Returns None for a frame of the wrong size; the
    /// second value is the number of frames it counts as dropped.
    pub fn place(&mut self, rf: ReceivedFrame, with_pixels: bool, floor_s: f64) -> (Option<FrameInput>, u64) {
        let f = &rf.frame;
        if (u32::from(f.width), u32::from(f.height)) != self.image_size {
            if self.refused_size_on != rf.connection {
                self.refused_size_on = rf.connection;
                log::warn!(
                    "camera frames are {} x {}, the camera mapping expects {} x {}: refused",
                    f.width,
                    f.height,
                    self.image_size.0,
                    self.image_size.1
                );
            }
            return (None, 1);
        }
        let r = self.receive_s(rf.received);
        let c_us = f.t_capture_us;
        let at = |base: (u64, f64)| (i128::from(c_us) - i128::from(base.0)) as f64 * 1e-6 + base.1;
        let new_connection = rf.connection != self.connection;
        self.connection = rf.connection;
        if let (Some(base), Some((last_r, last_t))) = (self.base, self.last) {
            // A clock that does not continue the session's, on a reconnect or
            // within one connection (a camera host whose clock stepped, a
            // restarted forwarder): re-based after the wall-time gap.
            let expected = last_t + (r - last_r).max(0.0) * self.clock.rate();
            let t = at(base);
            if t < last_t || t > expected + CLOCK_JUMP_S {
                let t_new = expected.max(floor_s + 1e-3).max(last_t + 1e-3);
                let how = if new_connection { "after reconnecting" } else { "within the connection" };
                log::warn!(
                    "camera clock does not continue the session's {how} (t_capture {:.6} s would be \
                     t = {t:.3} s, last frame t = {last_t:.3} s): re-based so that this frame is at t = {t_new:.3} s",
                    c_us as f64 * 1e-6
                );
                self.base = Some((c_us, t_new));
                self.clock.reset();
            }
        }
        let t = at(*self.base.get_or_insert((c_us, 0.0)));
        self.clock.add(r, t);
        self.last = Some((r, t));
        self.last_frame_at = Some(rf.received);
        let w = usize::from(f.width);
        let shutter = f.flags & plate_model::frame_flags::FFC_IN_PROGRESS != 0;
        if !shutter && self.last_pixels != f.pixels {
            self.last_live_at = Some(rf.received);
        }
        self.last_pixels.clone_from(&f.pixels);
        let points_c = self.pixels.map(|(col, row)| counts_to_celsius(f64::from(f.pixels[row * w + col])));
        let dropped = u64::from(rf.ids_skipped);
        let ReceivedFrame { frame, .. } = rf;
        let input = FrameInput {
            t_s: t,
            frame_id: frame.frame_id,
            flags: frame.flags,
            points_c,
            pixels: with_pixels.then_some(frame.pixels),
            receive_s: Some(r),
        };
        (Some(input), dropped)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use plate_model::frame_flags as flags;
    use rig_link::camera_wire::WireFrame;

    fn received(id: u32, t_us: u64, flags: u16, level: u16) -> ReceivedFrame {
        let frame = WireFrame {
            width: 4,
            height: 2,
            frame_id: id,
            t_capture_us: t_us,
            flags,
            fpa_temp_ck: 0,
            pixels: vec![30_000 + level; 8],
        };
        ReceivedFrame { frame, received: Instant::now(), ids_skipped: 0, connection: 1 }
    }

    fn side() -> CameraSide {
        // Nothing listens there: the client only retries in the background.
        CameraSide::spawn("127.0.0.1:1", (4, 2), [(0, 0); N_PATCHES], Instant::now())
    }

    #[test]
    fn a_shutter_closed_or_repeated_image_is_not_a_live_one() {
        let mut cam = side();
        cam.place(received(1, 1_000_000, 0, 1), false, 0.0);
        let live = cam.last_live_at().unwrap();
        std::thread::sleep(Duration::from_millis(2));
        // FFC in progress: a frame, not a live image.
        cam.place(received(2, 1_115_000, flags::FFC_IN_PROGRESS, 2), false, 0.0);
        // The same image again (a repeated sensor frame).
        cam.place(received(3, 1_230_000, 0, 2), false, 0.0);
        assert_eq!(cam.last_live_at(), Some(live), "a frozen image counted as live");
        assert!(cam.last_frame_at().unwrap() > live, "frames still count as frames");
        cam.place(received(4, 1_345_000, 0, 3), false, 0.0);
        assert!(cam.last_live_at().unwrap() > live, "a changed image is live again");
    }

    #[test]
    fn capture_times_near_the_top_of_the_u64_range_keep_microseconds() {
        let mut cam = side();
        let t0 = u64::MAX - 10_000_000;
        let (a, _) = cam.place(received(1, t0, 0, 1), false, 0.0);
        let (b, _) = cam.place(received(2, t0 + 1, 0, 2), false, 0.0);
        assert_eq!(a.unwrap().t_s, 0.0);
        // In f64 before the subtraction, 1 us would read as 0 or 4096 us.
        assert!((b.unwrap().t_s - 1e-6).abs() < 1e-12);
    }
}
