//! The live runner against the rig emulator over loopback at 20x real time
//! (16 x 16 plate, ephemeral ports): passive shadow mode with a fault
//! injected through a `FAULT` line, active mode across an emulator killed
//! and restarted, and the over-temperature stop. Every wait has a deadline
//! and bounds are loose, so that a loaded machine slows the tests without
//! failing them.

#![allow(clippy::unwrap_used)]

mod common;

use common::*;
use plate_fdi::AlarmEvent;
use plate_io::recording::RecordingReader;
use plate_live::{Control, LiveOptions, Outcome, Pipeline, StatusLine};
use plate_model::N_PATCHES;
use rig_link::actuator_client::{ActuatorClient, RigEvent, Transport};
use rig_link::actuator_wire::{HostLine, RigLine};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

#[test]
fn passive_mode_follows_an_internally_controlled_rig_and_isolates_an_injected_fault() {
    let dir = tempfile::tempdir().unwrap();
    let (s, _) = scenario(dir.path(), 2000.0, PI);
    let emu = Emu::start(&s, true, 2000, None);
    let session = dir.path().join("passive.h5");
    let runner = run(&s, emu.camera, Mode::Passive(emu.tap), Some(session.clone()), 240.0, |_| {});
    // After the detector's 60 s warm-up (about 5 s of wall time at 20x),
    // module 10 goes open for good, through the emulator's FAULT line.
    std::thread::sleep(Duration::from_secs(6));
    let host = ActuatorClient::spawn(Transport::Tcp(emu.actuator.to_string()));
    let deadline = Instant::now() + Duration::from_secs(10);
    while !host.is_connected() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
    }
    let fault = HostLine::Fault {
        seq: 77,
        kind: "peltier_open".into(),
        channel: 10,
        magnitude: f64::NAN,
        duration_s: f64::INFINITY,
    };
    host.send_line(&fault).unwrap();
    let mut acked = false;
    while !acked && Instant::now() < deadline {
        acked = matches!(
            host.recv_timeout(Duration::from_millis(50)),
            Some(RigEvent::Line { line: RigLine::Ok { seq: 77 }, .. })
        );
    }
    assert!(acked, "the emulator did not acknowledge the FAULT line");
    let (outcome, counters, alarms) = join(runner, Duration::from_secs(60));
    drop(host);
    emu.kill();
    assert_eq!(outcome, Outcome::DurationReached);
    // 240 s at 8.7 Hz is about 2090 frames; commands change at every frame.
    assert!(counters.frames > 1200, "{counters:?}");
    assert!(counters.commands > 500, "APPLIED lines do not flow: {counters:?}");
    let open = raised(&alarms, "peltier_open");
    assert!(open.iter().any(|a| a.channel == 10 && a.t > 60.0), "no peltier_open on 10: {alarms:?}");

    let r = RecordingReader::open(&session).unwrap();
    assert_eq!(r.frame_times()[0], 0.0);
    assert!(r.frame_times().windows(2).all(|w| w[1] > w[0]));
    assert!(*r.frame_times().last().unwrap() >= 239.0);
    assert!(r.commands().0.len() > 500);
    let (recv, shape) = r.read_extra_f64("/twin", "receive_time_s").unwrap().expect("/twin/receive_time_s");
    assert_eq!(shape, vec![r.n_frames(), 1]);
    // Camera time over receive time is the emulator's speed-up.
    let n = recv.len();
    let rate = (r.frame_times()[n - 1] - r.frame_times()[0]) / (recv[n - 1] - recv[0]);
    assert!((rate - SPEED).abs() < 0.2 * SPEED, "camera s per wall s: {rate}");
}

#[test]
fn active_mode_drives_the_rig_survives_an_emulator_restart_and_stops_it_on_exit() {
    let dir = tempfile::tempdir().unwrap();
    let (s, _) = scenario(dir.path(), 2000.0, PI);
    let emu = Emu::start(&s, false, 2000, None);
    let addrs = emu.addrs();
    let session = dir.path().join("active.h5");
    let runner = run(
        &s,
        emu.camera,
        Mode::Active(Box::new(s.clone()), emu.actuator),
        Some(session.clone()),
        300.0,
        |o| {
            o.camera_timeout = Duration::from_secs(1);
        },
    );
    std::thread::sleep(Duration::from_secs(4));
    // Dropping the emulator closes its sockets, as a killed process would.
    let driven = emu.kill().simulation().commands();
    assert!(driven.iter().any(|&c| c != 0), "the runner never drove the rig: {driven:?}");
    std::thread::sleep(Duration::from_millis(1500));
    // The new rig has no watchdog: commands at 0 at the end prove the STOP.
    let emu = Emu::start(&s, false, 0, Some(addrs));
    let (outcome, counters, alarms) = join(runner, Duration::from_secs(60));
    std::thread::sleep(Duration::from_millis(300));
    let second = emu.kill();
    assert_eq!(outcome, Outcome::DurationReached);
    assert!(counters.reconnects >= 1, "{counters:?}");
    let drop_raise = raised(&alarms, "camera_dropout");
    assert!(!drop_raise.is_empty(), "no camera_dropout: {alarms:?}");
    let t_drop = drop_raise[0].t;
    assert!(
        alarms
            .iter()
            .any(|a| a.event == AlarmEvent::Clear && a.kind.as_str() == "camera_dropout" && a.t > t_drop),
        "the dropout was never cleared: {alarms:?}"
    );
    assert_eq!(second.simulation().commands(), [0; N_PATCHES], "no STOP on exit");

    let r = RecordingReader::open(&session).unwrap();
    let t = r.frame_times();
    assert_eq!(t[0], 0.0);
    assert!(t.windows(2).all(|w| w[1] > w[0]), "session times not monotonic");
    assert!(*t.last().unwrap() >= 299.0);
    // Frames and applied commands after the restart.
    assert!(t.iter().filter(|&&x| x > t_drop + 30.0).count() > 100);
    let (ct, rows) = r.commands();
    assert!(
        ct.iter().zip(rows).any(|(&tc, row)| tc > t_drop + 10.0 && row.iter().any(|&c| c != 0)),
        "no command applied after the restart"
    );
    assert!(r.read_extra_f64("/twin", "predicted_c").unwrap().is_some());
    // The rig answered the exit STOP: confirmed, its zeros the last row.
    assert_eq!(rows.last(), Some(&[0; N_PATCHES]), "the exit STOP's zeros are not the last row");
    let (confirmed, _) =
        r.read_extra_f64(plate_live::session::EXIT_STOP_TABLE, "confirmed").unwrap().unwrap();
    assert_eq!(confirmed, vec![1.0], "the exit STOP not recorded as confirmed");
    let (zeroed, _) =
        r.read_extra_f64(plate_live::session::EXIT_STOP_TABLE, "watchdog_zeroed_by_s").unwrap().unwrap();
    assert!(zeroed[0].is_nan(), "a confirmed STOP needs no watchdog: {zeroed:?}");
}

#[test]
fn active_mode_stops_the_rig_above_the_temperature_limit() {
    let dir = tempfile::tempdir().unwrap();
    let (s, _) = scenario(dir.path(), 2000.0, "[[inputs]]\nkind = \"constant\"\ncounts = 4000.0\n");
    let emu = Emu::start(&s, false, 0, None);
    let runner = run(&s, emu.camera, Mode::Active(Box::new(s.clone()), emu.actuator), None, 1000.0, |o| {
        o.max_temp_c = 27.0
    });
    let (outcome, _, _) = join(runner, Duration::from_secs(60));
    std::thread::sleep(Duration::from_millis(300));
    let emu = emu.kill();
    match outcome {
        Outcome::OverTemperature { temp_c, t_s, .. } => {
            assert!(temp_c > 27.0 && t_s < 1000.0, "{temp_c} at {t_s}");
        }
        o => panic!("expected an over-temperature stop, got {o:?}"),
    }
    assert_eq!(emu.simulation().commands(), [0; N_PATCHES], "the rig was not stopped");
}

/// A panic inside the run loop (here: the status callback, which runs on
/// the loop's thread) unwinds past the normal exit; the driver's guard must
/// still stop the rig. The emulator has no watchdog: zeros prove the STOP.
#[test]
fn a_panic_in_the_run_loop_still_stops_the_rig() {
    let dir = tempfile::tempdir().unwrap();
    let (s, _) = scenario(dir.path(), 2000.0, "[[inputs]]\nkind = \"constant\"\ncounts = 1500.0\n");
    let emu = Emu::start(&s, false, 0, None);
    let rig = s.rig();
    let mapping = s.camera.mapping();
    let det = plate_live::build_detector(&rig, &mapping, 16, 16).unwrap();
    let opts = LiveOptions {
        camera_addr: emu.camera.to_string(),
        image_size: (mapping.width, mapping.height),
        point_pixels: det.shadow().point_pixels(),
        camera_timeout: Duration::from_secs(3),
        max_temp_c: 80.0,
        rig_gone_after: None,
    };
    // The tap reports every change the rig makes (connected before the runner).
    let tap = rig_link::actuator_client::TapClient::spawn(emu.tap.to_string());
    let deadline = Instant::now() + Duration::from_secs(10);
    while !tap.is_connected() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
    }
    let actuator = emu.actuator.to_string();
    let sc = s.clone();
    let runner = std::thread::spawn(move || {
        let mut pipe = Pipeline::new(det, Box::new(std::io::sink()), None);
        let flag = AtomicBool::new(false);
        let started = Instant::now();
        // Panics once the rig has been driven for a while (2 s of wall time).
        let mut on_status = |_: &StatusLine| {
            if started.elapsed() > Duration::from_secs(2) {
                panic!("injected panic in the run loop");
            }
        };
        let mut ctl = Control {
            stop: &flag,
            duration_s: None,
            status_every: Some(Duration::from_millis(100)),
            on_status: &mut on_status,
        };
        let _ = plate_live::run_active(&opts, Transport::Tcp(actuator), &sc, &mut pipe, &mut ctl);
    });
    let mut applied: Vec<[i16; N_PATCHES]> = Vec::new();
    let watch = |applied: &mut Vec<[i16; N_PATCHES]>| {
        while let Some(ev) = tap.recv_timeout(Duration::from_millis(20)) {
            if let RigEvent::Line { line: RigLine::Applied { counts, .. }, .. } = ev {
                applied.push(counts);
            }
        }
    };
    while !runner.is_finished() {
        watch(&mut applied);
    }
    assert!(runner.join().is_err(), "the injected panic did not happen");
    std::thread::sleep(Duration::from_millis(200));
    watch(&mut applied);
    let emu = emu.kill();
    assert!(applied.iter().any(|c| c.iter().any(|&v| v != 0)), "the rig was never driven: {applied:?}");
    assert_eq!(emu.simulation().commands(), [0; N_PATCHES], "no STOP after the panic");
    assert_eq!(applied.last(), Some(&[0; N_PATCHES]), "the tap never saw the zeros");
}
