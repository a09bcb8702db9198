//! The over-temperature guard end to end with a frozen image: an active
//! session drives the emulator's actuators (its watchdog off, so zeros
//! prove the runner's STOP) while a hand-driven camera first sends live
//! frames, then repeats one image pixel for pixel, then live frames again,
//! then frames flagged "FFC in progress". A frozen image past
//! `camera_timeout` is no image: the rig must be stopped while the frames
//! keep coming, and driven again once the image is live.

#![allow(clippy::unwrap_used)]

mod common;

use common::*;
use plate_live::{Control, Pipeline, StatusLine};
use plate_model::frame_flags::FFC_IN_PROGRESS;
use rig_link::actuator_client::{RigEvent, TapClient, Transport};
use rig_link::actuator_wire::RigLine;
use rig_link::camera_wire::WireFrame;
use rig_link::server::CameraServer;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Frame period of the hand-driven camera, wall and camera time.
const PERIOD: Duration = Duration::from_millis(20);

/// Every APPLIED the tap reports, first value of each, with its arrival.
fn watch(tap: TapClient) -> Arc<Mutex<Vec<(Instant, i16)>>> {
    let seen = Arc::new(Mutex::new(Vec::new()));
    let out = seen.clone();
    std::thread::spawn(move || {
        loop {
            match tap.recv_timeout(Duration::from_millis(20)) {
                Some(RigEvent::Line { line: RigLine::Applied { counts, .. }, received }) => {
                    out.lock().unwrap().push((received, counts[0]));
                }
                Some(_) | None if Arc::strong_count(&out) == 1 => return,
                _ => {}
            }
        }
    });
    seen
}

/// Publishes frames for `d`: live ones (pixels change) unless `frozen`, with `flags`.
fn publish(cam: &CameraServer, size: (u32, u32), id: &mut u32, d: Duration, frozen: bool, flags: u16) {
    let end = Instant::now() + d;
    while Instant::now() < end {
        *id += 1;
        let level = if frozen { 0 } else { *id % 7 };
        let pixels = (0..size.0 * size.1).map(|i| 30_315 + ((i + level) % 7) as u16).collect();
        let f = WireFrame {
            width: size.0 as u16,
            height: size.1 as u16,
            frame_id: *id,
            t_capture_us: 1_000_000 + u64::from(*id) * PERIOD.as_micros() as u64,
            flags,
            fpa_temp_ck: 0,
            pixels,
        };
        cam.publish(&f);
        std::thread::sleep(PERIOD);
    }
}

/// The last value the tap reported by `at`.
fn held_at(seen: &[(Instant, i16)], at: Instant) -> Option<i16> {
    seen.iter().rev().find(|(t, _)| *t <= at).map(|(_, v)| *v)
}

#[test]
fn a_frozen_image_stops_the_rig_and_a_live_one_resumes_it() {
    let dir = tempfile::tempdir().unwrap();
    let (s, _) = scenario(dir.path(), 1e6, "[[inputs]]\nkind = \"constant\"\ncounts = 1500.0\n");
    let emu = Emu::start(&s, false, 0, None);
    let seen = watch(TapClient::spawn(emu.tap.to_string()));
    let cam = CameraServer::bind("127.0.0.1:0").unwrap();
    let (rig, mapping) = (s.rig(), s.camera.mapping());
    let size = (mapping.width, mapping.height);
    let det = plate_live::build_detector(&rig, &mapping, 16, 16).unwrap();
    let timeout = Duration::from_millis(800);
    let opts = camera_options(&cam, size, &det, timeout);
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let actuator = emu.actuator.to_string();
    let runner = std::thread::spawn(move || {
        let mut pipe = Pipeline::new(det, Box::new(std::io::sink()), None);
        let mut quiet = |_: &StatusLine| {};
        let mut ctl = Control { stop: &flag, duration_s: None, status_every: None, on_status: &mut quiet };
        plate_live::run_active(&opts, Transport::Tcp(actuator), &s, &mut pipe, &mut ctl).unwrap()
    });
    let deadline = Instant::now() + Duration::from_secs(20);
    while cam.n_clients() == 0 {
        assert!(Instant::now() < deadline, "the runner never connected to the camera");
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut id = 0;
    let mut marks = Vec::new();
    for (frozen, flags) in [(false, 0), (true, 0), (false, 0), (false, FFC_IN_PROGRESS), (false, 0)] {
        publish(&cam, size, &mut id, Duration::from_millis(2500), frozen, flags);
        marks.push(Instant::now());
    }
    stop.store(true, Ordering::SeqCst);
    runner.join().unwrap();
    std::thread::sleep(Duration::from_millis(200));
    let seen = seen.lock().unwrap().clone();
    emu.kill();
    // At the end of each 2.5 s stretch (well past the 0.8 s bound): driven,
    // stopped (repeated image), driven, stopped (shutter closed), driven.
    let held: Vec<Option<i16>> = marks.iter().map(|&m| held_at(&seen, m)).collect();
    assert_eq!(held, vec![Some(1500), Some(0), Some(1500), Some(0), Some(1500)], "{seen:?}");
    // The stop came near the bound after the image froze, not at once.
    let frozen_from = marks[0];
    let zero_at = seen.iter().find(|(t, v)| *t > frozen_from && *v == 0).unwrap().0;
    let after = zero_at - frozen_from;
    assert!(after >= timeout - Duration::from_millis(100), "stopped {after:?} after the freeze");
    assert!(after < timeout + Duration::from_millis(1500), "stopped {after:?} after the freeze");
}
