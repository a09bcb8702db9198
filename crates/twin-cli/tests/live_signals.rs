//! STOP on every exit, for real: `twin live` in active mode drives a
//! `twin emulate` whose watchdog is disabled (so zeros prove the runner's
//! STOP), and is ended by SIGINT, two SIGINTs, SIGTERM and SIGHUP. Each way
//! out must leave every module at 0 on the emulator (seen on its tap) and
//! the session recording's `/actuators` ending at 0.

#![allow(clippy::unwrap_used)]

mod common;

use common::{emulate, root};
use plate_io::RecordingReader;
use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Constant 1500 counts on every module (the plate warms by a few K, far
/// from the over-temperature limit), long enough never to end by itself.
fn scenario() -> String {
    let inputs = "[[inputs]]\nkind = \"constant\"\ncounts = 1500.0\n";
    plate_test_kit::small_plate_toml("signals", 12, 100000.0, inputs)
}

/// Every `APPLIED` the tap reports, as the 16 values, collected on a thread.
fn watch_tap(addr: &str) -> Arc<Mutex<Vec<Vec<i32>>>> {
    let applied = Arc::new(Mutex::new(Vec::new()));
    let out = applied.clone();
    let stream = TcpStream::connect(addr).unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stream).lines() {
            let Ok(line) = line else { break };
            let mut words = line.split_whitespace();
            if words.next() == Some("APPLIED") {
                let v: Vec<i32> = words.skip(1).map(|w| w.parse().unwrap()).collect();
                out.lock().unwrap().push(v);
            }
        }
    });
    applied
}

fn signal(pid: u32, sig: &str) {
    let ok = Command::new("kill").args(["-s", sig, &pid.to_string()]).status().unwrap().success();
    assert!(ok, "kill -s {sig} {pid}");
}

/// Drives the emulator until the rig holds non-zero commands, sends
/// `signals` (with 50 ms between them), and checks the way out.
fn ends_with_stop(signals: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let sc = dir.path().join("s.toml");
    std::fs::write(&sc, scenario()).unwrap();
    let mut emu = emulate(&sc, &["--speed", "10", "--watchdog-ms", "0"]);
    let applied = watch_tap(&emu.tap);
    let session = dir.path().join("session.h5");
    let mut live = Command::new(env!("CARGO_BIN_EXE_twin"))
        .current_dir(root())
        .args(["live", "--grid", "8x8", "--alarms", "/dev/null", "--camera", &emu.camera])
        .args(["--actuators", &emu.actuator, "--scenario"])
        .arg(&sc)
        .arg("--record")
        .arg(&session)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let driven = |a: &Vec<Vec<i32>>| a.last().is_some_and(|c| c.iter().any(|&v| v != 0));
    let deadline = Instant::now() + Duration::from_secs(30);
    while !driven(&applied.lock().unwrap()) {
        assert!(Instant::now() < deadline, "the runner never drove the rig");
        assert!(live.try_wait().unwrap().is_none(), "twin live ended before the signal");
        std::thread::sleep(Duration::from_millis(20));
    }
    // A little more driving, so that frames and commands are recorded.
    std::thread::sleep(Duration::from_millis(500));
    for (i, sig) in signals.iter().enumerate() {
        if i > 0 {
            std::thread::sleep(Duration::from_millis(50));
        }
        signal(live.id(), sig);
    }
    let deadline = Instant::now() + Duration::from_secs(20);
    let status = loop {
        if let Some(st) = live.try_wait().unwrap() {
            break st;
        }
        assert!(Instant::now() < deadline, "twin live did not exit after {signals:?}");
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut log = String::new();
    std::io::Read::read_to_string(&mut live.stderr.take().unwrap(), &mut log).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let last = applied.lock().unwrap().last().cloned();
    let _ = emu.child.kill();
    let _ = emu.child.wait();
    assert_eq!(last, Some(vec![0; 16]), "after {signals:?} the rig holds {last:?} ({status}):\n{log}");
    let r = RecordingReader::open(&session).unwrap_or_else(|e| panic!("{e}\n{log}"));
    let (_, rows) = r.commands();
    assert!(rows.iter().any(|row| row.iter().any(|&c| c != 0)), "no driving recorded:\n{log}");
    assert!(
        rows.last().is_some_and(|row| row.iter().all(|&c| c == 0)),
        "/actuators does not end at 0 after {signals:?}: {:?}\n{log}",
        rows.last()
    );
}

#[test]
fn sigint_stops_the_rig_and_records_it() {
    ends_with_stop(&["INT"]);
}

#[test]
fn a_second_sigint_does_not_skip_the_stop() {
    ends_with_stop(&["INT", "INT"]);
}

#[test]
fn sigterm_stops_the_rig_and_records_it() {
    ends_with_stop(&["TERM"]);
}

#[test]
fn sighup_stops_the_rig_and_records_it() {
    ends_with_stop(&["HUP"]);
}
