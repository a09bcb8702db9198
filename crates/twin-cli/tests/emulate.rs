//! `twin emulate` as a user runs it: addresses on stderr, a fault injected
//! over the actuator link, and the recording's `/labels` holding it next to
//! the scenario's own faults.

use plate_io::recording::RecordingReader;
use plate_model::FaultKind;
use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn a_fault_sent_over_the_link_lands_in_the_recordings_labels() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("emu.h5");
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    // 40 s simulated at 20x: about 2 s of wall time to connect and inject.
    let mut child = Command::new(env!("CARGO_BIN_EXE_twin"))
        .current_dir(&root)
        .args(["emulate", "scenarios/plate16.toml", "--speed", "20", "--record"])
        .arg(&out)
        .args([
            "--camera-listen",
            "127.0.0.1:0",
            "--actuator-listen",
            "127.0.0.1:0",
            "--tap-listen",
            "127.0.0.1:0",
        ])
        .args(["--set", "grid.nx=16", "--set", "grid.ny=16", "--set", "run.duration_s=40"])
        .args(["--set", "run.field_times_s=[10.0]", "--set"])
        .arg("faults=[{kind = \"camera_bias\", t_start_s = 1.0, t_end_s = 2.0, magnitude = 0.3}]")
        .stderr(Stdio::piped())
        .spawn()
        .expect("twin runs");
    let mut stderr = BufReader::new(child.stderr.take().expect("piped"));
    let mut actuator = None;
    let mut seen = String::new();
    while actuator.is_none() {
        let mut line = String::new();
        if stderr.read_line(&mut line).expect("reads stderr") == 0 {
            panic!("twin emulate ended before printing its addresses:\n{seen}");
        }
        seen.push_str(&line);
        actuator = line.strip_prefix("  actuator link").map(|a| a.trim().to_string());
    }
    let actuator = actuator.expect("found");
    let mut link = TcpStream::connect(&actuator).expect("connects to the actuator link");
    link.set_read_timeout(Some(Duration::from_secs(10))).expect("timeout");
    link.write_all(b"FAULT 3 peltier_degraded 7 0.4 5\n").expect("writes");
    let mut replies = BufReader::new(link.try_clone().expect("clone"));
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut reply = String::new();
    while !reply.starts_with("OK") && !reply.starts_with("ERR") {
        assert!(Instant::now() < deadline, "no answer to FAULT");
        reply.clear();
        replies.read_line(&mut reply).expect("a reply");
    }
    assert_eq!(reply.trim(), "OK 3");
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut stderr, &mut rest).expect("stderr to the end");
    assert!(child.wait().expect("exits").success(), "{seen}{rest}");
    assert!(rest.contains("fault injected: peltier_degraded channel 7"), "{rest}");
    let rec = RecordingReader::open(&out).expect("a valid recording");
    // Labels are in time order; the injection may come before or after 1 s.
    let mut labels: Vec<(FaultKind, i32)> =
        rec.labels().unwrap_or(&[]).iter().map(|f| (f.kind, f.channel)).collect();
    labels.sort_by_key(|l| l.0.as_str());
    assert_eq!(labels, vec![(FaultKind::CameraBias, -1), (FaultKind::PeltierDegraded, 7)]);
    let degraded = *rec.labels().unwrap_or(&[]).iter().find(|f| f.channel == 7).expect("injected");
    assert!((degraded.t_end_s - degraded.t_start_s - 5.0).abs() < 1e-9 && degraded.magnitude == 0.4);
}
