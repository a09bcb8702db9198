//! `twin live --until-rig-gone S` through the binary: an active session on a
//! `twin emulate` whose own run is shorter than the runner's scenario ends
//! by itself S wall seconds after the emulator is gone, exit 0, and the
//! session recording says what is known of the exit STOP that could not
//! reach the rig (`/twin/exit_stop`: unconfirmed, the watchdog's zeros).

#![allow(clippy::unwrap_used)]

mod common;

use common::{emulate, root};
use plate_io::RecordingReader;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn scenario(duration_s: f64) -> String {
    let inputs = "[[inputs]]\nkind = \"constant\"\ncounts = 1500.0\n";
    plate_test_kit::small_plate_toml("rig-gone", 12, duration_s, inputs)
}

#[test]
fn the_session_ends_when_the_rig_is_gone_and_records_the_unconfirmed_stop() {
    let dir = tempfile::tempdir().unwrap();
    // The rig's session: 60 s at 20x (3 s of wall time); the runner's
    // scenario would go on for 100000 s.
    let (emu_sc, live_sc) = (dir.path().join("emu.toml"), dir.path().join("live.toml"));
    std::fs::write(&emu_sc, scenario(60.0)).unwrap();
    std::fs::write(&live_sc, scenario(100000.0)).unwrap();
    let mut emu = emulate(&emu_sc, &["--speed", "20"]);
    let session = dir.path().join("session.h5");
    let started = Instant::now();
    let live = Command::new(env!("CARGO_BIN_EXE_twin"))
        .current_dir(root())
        .args(["live", "--grid", "8x8", "--alarms", "/dev/null", "--camera", &emu.camera])
        .args(["--actuators", &emu.actuator, "--until-rig-gone", "1", "--scenario"])
        .arg(&live_sc)
        .arg("--record")
        .arg(&session)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out = live.wait_with_output().unwrap();
    let took = started.elapsed();
    let _ = emu.child.kill();
    let _ = emu.child.wait();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{}\n{log}", out.status);
    assert!(log.contains("the rig is gone"), "not ended by the rig's silence:\n{log}");
    // 3 s of emulation, 1 s of silence, at most 3 s of STOP attempts.
    assert!(took < Duration::from_secs(30), "took {took:?}:\n{log}");
    let r = RecordingReader::open(&session).unwrap_or_else(|e| panic!("{e}\n{log}"));
    assert!(r.n_frames() > 100, "{} frames:\n{log}", r.n_frames());
    let column = |c: &str| r.read_extra_f64("/twin/exit_stop", c).unwrap().unwrap_or_else(|| panic!("{c}")).0;
    assert_eq!(column("confirmed"), vec![0.0], "{log}");
    let (last, zeroed) = (column("last_line_s")[0], column("watchdog_zeroed_by_s")[0]);
    assert!((zeroed - last - 2.0).abs() < 1e-9, "last line {last}, zeroed by {zeroed}");
    // /actuators keeps what the rig reported: the 1500s it held, no invented zeros.
    let (_, rows) = r.commands();
    assert_eq!(rows.last(), Some(&[1500; 16]), "{log}");
}
