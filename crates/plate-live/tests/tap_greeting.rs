//! The tap's greeting racing the rig's broadcasts and the camera's frames,
//! end to end: a passive session joins a rig whose commands change every
//! millisecond and whose camera is already streaming. Frames that come
//! before the greeting's `APPLIED` must not be used (the commands are not
//! known yet), the session must start with the first frame after it, and
//! no broadcast may be lost between the greeting and the stream: the
//! recording's `/actuators` ends with the rig's last broadcast, in order.

#![allow(clippy::unwrap_used)]

mod common;

use common::passive_runner;
use plate_io::recording::RecordingReader;
use plate_live::SessionRecorder;
use rig_link::actuator_wire::RigLine;
use rig_link::camera_wire::WireFrame;
use rig_link::server::{CameraServer, TapServer};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::time::{Duration, Instant};

const PERIOD_US: u64 = 20_000;

fn frame(id: u32, (w, h): (u32, u32)) -> WireFrame {
    let pixels = (0..w * h).map(|i| 30_315 + ((i + id) % 7) as u16).collect();
    WireFrame {
        width: w as u16,
        height: h as u16,
        frame_id: id,
        t_capture_us: 1_000_000 + u64::from(id) * PERIOD_US,
        flags: 0,
        fpa_temp_ck: 0,
        pixels,
    }
}

fn applied(v: i16) -> RigLine {
    RigLine::Applied { rig_ms: v as u32, counts: [v; 16] }
}

#[test]
fn frames_before_the_greeting_are_not_used_and_no_broadcast_is_lost() {
    let dir = tempfile::tempdir().unwrap();
    let rig = plate_model::RigParams::default();
    let mapping = plate_model::CameraMapping::default();
    let size = (mapping.width, mapping.height);
    let det = plate_live::build_detector(&rig, &mapping, 8, 8).unwrap();
    let cam = Arc::new(CameraServer::bind("127.0.0.1:0").unwrap());
    let tap = Arc::new(
        TapServer::bind("127.0.0.1:0", RigLine::Hello { firmware: "t".into(), n_channels: 16 }).unwrap(),
    );
    let done = Arc::new(AtomicBool::new(false));
    // The rig: a broadcast every millisecond (1, 2, 3, ...), frames every 20 ms,
    // both already going before the runner starts.
    let last_sent = Arc::new(AtomicU32::new(0));
    let (t, d, l) = (tap.clone(), done.clone(), last_sent.clone());
    let broadcaster = std::thread::spawn(move || {
        let mut v = 0i16;
        let stop_at = Instant::now() + Duration::from_secs(3);
        while Instant::now() < stop_at && !d.load(Ordering::SeqCst) {
            v += 1;
            t.broadcast(&applied(v));
            l.store(v as u32, Ordering::SeqCst);
            std::thread::sleep(Duration::from_millis(1));
        }
    });
    let (c, d) = (cam.clone(), done.clone());
    let camera = std::thread::spawn(move || {
        let mut id = 0;
        while !d.load(Ordering::SeqCst) {
            id += 1;
            c.publish(&frame(id, size));
            std::thread::sleep(Duration::from_micros(PERIOD_US));
        }
    });
    std::thread::sleep(Duration::from_millis(300));
    let session = dir.path().join("greeting.h5");
    let meta = plate_live::session_meta(&rig, &mapping, "rig", "2026-12-17T00:00:00Z", "passive", (8, 8));
    let recorder = SessionRecorder::create(&session, &meta, true).unwrap();
    let (stop, runner) = passive_runner(&cam, &tap, size, det, Some(recorder));
    broadcaster.join().unwrap();
    // Frames after the last change, so that it is handed over.
    std::thread::sleep(Duration::from_millis(500));
    stop.store(true, Ordering::SeqCst);
    let counters = runner.join().unwrap();
    done.store(true, Ordering::SeqCst);
    camera.join().unwrap();

    let r = RecordingReader::open(&session).unwrap();
    let (times, rows) = r.commands();
    let values: Vec<i16> = rows.iter().map(|row| row[0]).collect();
    assert!(values.len() > 100, "few commands recorded: {}", values.len());
    assert!(values.windows(2).all(|w| w[1] == w[0] + 1), "a broadcast was lost or reordered: {values:?}");
    assert_eq!(
        values.last().copied(),
        Some(last_sent.load(Ordering::SeqCst) as i16),
        "the last broadcast is not the last command recorded"
    );
    // The session starts with the first frame after the greeting: the
    // commands known then hold from its first frame on.
    assert_eq!(r.frame_times()[0], 0.0);
    assert_eq!(times[0], 0.0, "the first command is not in force at the first frame");
    assert_eq!(counters.frames as usize, r.n_frames(), "{counters:?}");
}
