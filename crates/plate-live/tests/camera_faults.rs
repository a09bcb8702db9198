//! Camera streams that misbehave the way a real camera host does, served by
//! a hand-driven camera server and tap: a stall followed by a burst of the
//! frames captured meanwhile, a clock stepped back with frame_id reset
//! within one connection. No frame may be lost without being counted.

#![allow(clippy::unwrap_used)]

mod common;

use common::passive_runner;
use plate_live::Counters;
use rig_link::actuator_wire::RigLine;
use rig_link::camera_wire::WireFrame;
use rig_link::server::{CameraServer, TapServer};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// The Lepton's frame period, us.
const PERIOD_US: u64 = 115_000;

fn frame(id: u32, t_us: u64, (w, h): (u32, u32)) -> WireFrame {
    // 30 deg C with a pattern that changes per frame (a live sensor's noise).
    let pixels = (0..w * h).map(|i| 30_315 + ((i + id) % 7) as u16).collect();
    WireFrame {
        width: w as u16,
        height: h as u16,
        frame_id: id,
        t_capture_us: t_us,
        flags: 0,
        fpa_temp_ck: 0,
        pixels,
    }
}

fn wait(what: &str, mut ok: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(20);
    while !ok() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Starts a passive session on a camera server and a tap of our own, runs
/// `script` (which publishes frames and returns how many), stops, and
/// returns the counters with that number.
fn session(script: impl FnOnce(&CameraServer, (u32, u32)) -> u64) -> (Counters, u64) {
    let rig = plate_model::RigParams::default();
    let mapping = plate_model::CameraMapping::default();
    let size = (mapping.width, mapping.height);
    let det = plate_live::build_detector(&rig, &mapping, 8, 8).unwrap();
    let cam = CameraServer::bind("127.0.0.1:0").unwrap();
    let tap =
        TapServer::bind("127.0.0.1:0", RigLine::Hello { firmware: "test".into(), n_channels: 16 }).unwrap();
    tap.broadcast(&RigLine::Applied { rig_ms: 1, counts: [0; 16] });
    let (stop, runner) = passive_runner(&cam, &tap, size, det, None);
    wait("the runner's connections", || cam.n_clients() == 1 && tap.n_clients() == 1);
    // The tap's greeting (HELLO, last APPLIED) needs a moment to be read.
    std::thread::sleep(Duration::from_millis(200));
    let sent = script(&cam, size);
    std::thread::sleep(Duration::from_millis(300));
    stop.store(true, Ordering::Relaxed);
    (runner.join().unwrap(), sent)
}

/// Publishes frames `ids` at their capture times, `gap` of wall time apart.
fn stream(cam: &CameraServer, size: (u32, u32), ids: std::ops::Range<u32>, t0_us: u64, gap: Duration) -> u64 {
    let n = ids.len() as u64;
    for (k, id) in ids.enumerate() {
        cam.publish(&frame(id, t0_us + k as u64 * PERIOD_US, size));
        std::thread::sleep(gap);
    }
    n
}

#[test]
fn frames_late_after_a_stall_are_all_kept() {
    let (c, sent) = session(|cam, size| {
        let t0 = 5_000_000_000;
        let mut n = stream(cam, size, 0..10, t0, Duration::from_millis(115));
        // A 0.58 s stall of the camera host, then the 5 frames captured
        // meanwhile in a burst (10 ms apart, so that the client takes each).
        std::thread::sleep(Duration::from_millis(580));
        n += stream(cam, size, 10..15, t0 + 10 * PERIOD_US, Duration::from_millis(10));
        n += stream(cam, size, 15..20, t0 + 15 * PERIOD_US, Duration::from_millis(115));
        n
    });
    assert_eq!(c.frames_dropped, 0, "{c:?}");
    assert_eq!(c.frames + c.frames_superseded, sent, "frames lost without being counted: {c:?}");
    assert_eq!(c.frames, sent, "{c:?}");
}

#[test]
fn a_clock_stepped_back_with_frame_id_reset_within_one_connection_is_rebased() {
    let (c, sent) = session(|cam, size| {
        let mut n = stream(cam, size, 100..110, 200_000_000, Duration::from_millis(30));
        // The host's clock steps back 100 s and its frame counter restarts,
        // on the same connection.
        n += stream(cam, size, 0..20, 100_000_000, Duration::from_millis(30));
        n
    });
    assert_eq!(c.frames_dropped, 0, "frames after the step were dropped: {c:?}");
    assert_eq!(c.frames, sent, "{c:?}");
}
