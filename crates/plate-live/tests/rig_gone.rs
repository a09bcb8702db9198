//! The end of a session when the rig goes away: `rig_gone_after` ends it
//! by itself (no camera clock assumed), and the exit STOP that finds the rig
//! gone is recorded as what is known — unconfirmed, and when the rig's
//! watchdog has zeroed the modules — while `/actuators` keeps only what the
//! rig reported applied.

#![allow(clippy::unwrap_used)]

mod common;

use common::*;
use plate_io::recording::RecordingReader;
use plate_live::Outcome;
use plate_live::session::{EXIT_STOP_TABLE, WATCHDOG_PERIOD_S};
use std::time::{Duration, Instant};

/// One value of a `[1, 1]` column of `/twin/exit_stop`.
fn exit_stop(r: &RecordingReader, column: &str) -> f64 {
    let (v, shape) = r.read_extra_f64(EXIT_STOP_TABLE, column).unwrap().expect(column);
    assert_eq!(shape, vec![1, 1], "{column}");
    v[0]
}

#[test]
fn a_session_ends_by_itself_when_the_rig_is_gone_and_records_the_unconfirmed_stop() {
    let dir = tempfile::tempdir().unwrap();
    let (s, _) = scenario(dir.path(), 2000.0, "[[inputs]]\nkind = \"constant\"\ncounts = 1500.0\n");
    let emu = Emu::start(&s, false, 2000, None);
    let session = dir.path().join("gone.h5");
    let runner = run(
        &s,
        emu.camera,
        Mode::Active(Box::new(s.clone()), emu.actuator),
        Some(session.clone()),
        1e6,
        |o| o.rig_gone_after = Some(Duration::from_millis(1500)),
    );
    // The rig talks all along: the session must not end meanwhile.
    std::thread::sleep(Duration::from_secs(4));
    assert!(!runner.thread.is_finished(), "the session ended while the rig was there");
    let killed_at = Instant::now();
    let held = emu.kill().simulation().commands();
    assert!(held.iter().any(|&c| c != 0), "the rig was never driven: {held:?}");
    // 1.5 s of silence, then at most 3 s of STOP attempts: well within 20 s.
    let (outcome, _, _) = join(runner, Duration::from_secs(20));
    let took = killed_at.elapsed();
    match outcome {
        Outcome::RigGone { silent_s } => assert!(silent_s >= 1.5, "{silent_s}"),
        o => panic!("expected the rig-gone end, got {o:?}"),
    }
    assert!(took < Duration::from_secs(15), "the session took {took:?} to end after the rig went");

    let r = RecordingReader::open(&session).unwrap();
    // `/actuators` is what the rig reported applied: its last row is what the
    // killed rig held, not zeros the runner never saw confirmed.
    let (_, rows) = r.commands();
    assert_eq!(rows.last(), Some(&held), "the last /actuators row is not what the rig held");
    assert_eq!(exit_stop(&r, "confirmed"), 0.0);
    let last_line = exit_stop(&r, "last_line_s");
    let zeroed_by = exit_stop(&r, "watchdog_zeroed_by_s");
    assert!(last_line.is_finite(), "no last line time");
    assert!((zeroed_by - last_line - WATCHDOG_PERIOD_S).abs() < 1e-9, "{zeroed_by} vs {last_line}");
    // The last line was sent while frames still came: near the last frame.
    let t_last_frame = *r.frame_times().last().unwrap();
    assert!((last_line - t_last_frame).abs() < 5.0, "last line at {last_line}, last frame at {t_last_frame}");
    let (t_stop, _) = r.read_extra_f64(EXIT_STOP_TABLE, "time").unwrap().unwrap();
    assert!(t_stop[0] >= t_last_frame, "the STOP at {} before the last frame {t_last_frame}", t_stop[0]);
}
