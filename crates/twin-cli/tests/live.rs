//! `twin live --replay` through the binary: alarms on a short faulty run made
//! with `twin run`, the session recording with its `/twin` datasets, what a
//! `kill -9` leaves of a recorded session, and the option errors a user meets.

#![allow(clippy::unwrap_used)]

use assert_cmd::Command;
use plate_io::RecordingReader;
use predicates::prelude::*;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

mod common;
use common::root;

fn twin() -> Command {
    let mut c = Command::cargo_bin("twin").expect("binary");
    c.current_dir(root());
    c
}

fn make_recording(dir: &Path) -> PathBuf {
    let sc = dir.join("s.toml");
    std::fs::write(&sc, common::faulty_pi_scenario("live-replay-test")).unwrap();
    let rec = dir.join("s.h5");
    twin().args(["run", "-q"]).arg(&sc).arg("-o").arg(&rec).assert().success();
    rec
}

#[test]
fn replay_raises_the_faults_and_records_the_session_with_twin_datasets() {
    let dir = tempfile::tempdir().unwrap();
    let rec = make_recording(dir.path());
    let session = dir.path().join("session.h5");
    let out = twin()
        .args(["live", "--grid", "16x16", "--replay"])
        .arg(&rec)
        .arg("--record")
        .arg(&session)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let alarms = plate_fdi::parse_alarm_lines(&String::from_utf8_lossy(&out.stdout)).unwrap();
    let raised = |kind: &str, ch: i32, t0: f64, t1: f64| {
        alarms.iter().any(|a| {
            a.event == plate_fdi::AlarmEvent::Raise
                && a.kind.as_str() == kind
                && a.channel == ch
                && (t0..t1).contains(&a.t)
        })
    };
    assert!(raised("peltier_open", 10, 120.0, 150.0), "{alarms:?}");
    // The dropout: frames stop after 210 s; due 2 s after the last one.
    assert!(raised("camera_dropout", -1, 211.0, 213.0), "{alarms:?}");
    assert!(!alarms.iter().any(|a| a.t < 120.0), "false alarm before the fault: {alarms:?}");

    let input = RecordingReader::open(&rec).unwrap();
    let r = RecordingReader::open(&session).unwrap();
    assert_eq!(r.n_frames(), input.n_frames());
    assert_eq!(r.frame_times(), input.frame_times());
    assert_eq!(r.commands().1, input.commands().1);
    assert_eq!(r.read_frames(100..101).unwrap(), input.read_frames(100..101).unwrap());
    let n = r.n_frames();
    let (pred, pred_shape) = r.read_extra_f64("/twin", "predicted_c").unwrap().expect("/twin/predicted_c");
    let (resid, resid_shape) = r.read_extra_f64("/twin", "residual_k").unwrap().expect("/twin/residual_k");
    let (time, _) = r.read_extra_f64("/twin", "time").unwrap().expect("/twin/time");
    assert_eq!(pred_shape, vec![n, 16]);
    assert_eq!(resid_shape, vec![n, 16]);
    assert_eq!(time, r.frame_times());
    // Prediction + residual is the measurement at every usable frame.
    let points = r.read_pixel_series(&r.meta().camera.point_pixels()).unwrap();
    for k in [10, n / 2, n - 1] {
        for j in 0..16 {
            let (p, e) = (pred[k * 16 + j], resid[k * 16 + j]);
            assert!(
                (p + e - points[[k, j]]).abs() < 1e-9,
                "frame {k} point {j}: {p} + {e} vs {}",
                points[[k, j]]
            );
        }
    }
}

#[test]
fn paced_replay_follows_the_wall_clock() {
    let dir = tempfile::tempdir().unwrap();
    let rec = make_recording(dir.path());
    // 40 s of camera time at 40x: about 1 s of wall time.
    let t0 = Instant::now();
    twin()
        .args(["live", "--grid", "8x8", "--speed", "40", "--duration-s", "40", "--alarms"])
        .arg(dir.path().join("a.jsonl"))
        .arg("--replay")
        .arg(&rec)
        .assert()
        .success()
        .stderr(predicate::str::contains("duration reached"));
    let wall = t0.elapsed();
    assert!(wall >= Duration::from_millis(950), "paced replay took only {wall:?}");
}

#[test]
fn a_killed_session_keeps_all_but_the_last_second() {
    let dir = tempfile::tempdir().unwrap();
    let rec = make_recording(dir.path());
    let session = dir.path().join("killed.h5");
    let bin = assert_cmd::cargo::cargo_bin("twin");
    // 240 s at 40x: 6 s of wall time; killed after 3 s.
    let mut child = std::process::Command::new(bin)
        .args(["live", "--grid", "8x8", "--speed", "40", "--alarms", "/dev/null", "--replay"])
        .arg(&rec)
        .arg("--record")
        .arg(&session)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Wait until the runner is past its start-up (the file exists), then 3 s more.
    let deadline = Instant::now() + Duration::from_secs(20);
    while !session.exists() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    let started = Instant::now();
    std::thread::sleep(Duration::from_secs(3));
    child.kill().unwrap(); // SIGKILL
    let wall_s = started.elapsed().as_secs_f64();
    child.wait().unwrap();
    let r = RecordingReader::open(&session).expect("a killed session's recording opens");
    let last_t = r.frame_times().last().copied().unwrap_or(0.0);
    // Camera time reached before the kill is about 40 x wall; the flush is
    // once a second, so at least (wall - 1 s) x 40 minus slack for start-up.
    assert!(
        last_t >= (wall_s - 1.0 - 0.5) * 40.0,
        "only {last_t} s of frames kept after {wall_s} s of wall time"
    );
    assert!(last_t < 240.0, "the run finished before the kill; the test proves nothing");
    let (ct, _) = r.commands();
    assert!(ct.last().is_some_and(|&t| t > last_t - 5.0), "commands lag the frames");
    let (twin_t, _) = r.read_extra_f64("/twin", "time").unwrap().expect("/twin/time survives the kill");
    assert!(twin_t.last().is_some_and(|&t| t > last_t - 2.0), "/twin lags the frames");
}

#[test]
fn option_errors_name_the_problem() {
    twin()
        .args(["live", "--tap", "127.0.0.1:1"])
        .assert()
        .failure()
        .stderr(predicate::str::contains("--camera"));
    twin()
        .args(["live", "--replay", "x.h5", "--speed", "fast"])
        .assert()
        .failure()
        .stderr(predicate::str::contains("speed `fast`"));
    twin()
        .args(["live", "--camera", "127.0.0.1:1", "--actuators", "127.0.0.1:2"])
        .assert()
        .failure()
        .stderr(predicate::str::contains("--scenario"));
    // Too large for a Duration: an error naming the option, not a panic.
    twin()
        .args(["live", "--grid", "8x8", "--camera", "127.0.0.1:1", "--actuators", "127.0.0.1:2"])
        .args(["--scenario", "none.toml", "--camera-timeout-s", "1e30"])
        .assert()
        .failure()
        .stderr(
            predicate::str::contains("--camera-timeout-s 1e30: too large")
                .and(predicate::str::contains("panicked").not()),
        );
}

/// 180 s fault-free under the PI at ambient + 8 K (the test kit's small
/// plate on a 12 x 12 grid) with the three FFCs of [`FFC_SET`], whose
/// offset steps are drawn with a 0.5 K standard deviation (seed 3: steps
/// of 0.57, -0.64 and 0.41 K, as the recording's camera_ffc labels say).
fn ffc_scenario() -> String {
    plate_test_kit::small_plate_toml("ffc-bound-test", 12, 180.0, plate_test_kit::PI_AT_8K)
}

/// `twin run --set` overrides of [`ffc_scenario`]: three FFCs and their step spread.
const FFC_SET: [&str; 3] =
    ["camera.ffc_times_s=[80.0, 115.0, 150.0]", "camera.ffc_offset_step_std_k=0.5", "run.seed=3"];

/// The FFC bound is the user's setting: the same fault-free replay raises
/// no alarm with the default 1 K bound, and camera_bias alarms at the FFC
/// steps with `--max-ffc-step-k 0.2`; a bound that is not a number of
/// kelvin is refused by name.
#[test]
fn the_ffc_step_bound_is_a_setting() {
    let dir = tempfile::tempdir().unwrap();
    let sc = dir.path().join("ffc.toml");
    std::fs::write(&sc, ffc_scenario()).unwrap();
    let rec = dir.path().join("ffc.h5");
    let sets = FFC_SET.iter().flat_map(|s| ["--set", s]);
    twin().args(["run", "-q"]).arg(&sc).args(sets).arg("-o").arg(&rec).assert().success();
    let alarms = |bound: &str| {
        let out = dir.path().join(format!("alarms-{bound}.jsonl"));
        twin()
            .args(["live", "--grid", "12x12", "--max-ffc-step-k", bound, "--alarms"])
            .arg(&out)
            .arg("--replay")
            .arg(&rec)
            .assert()
            .success();
        let text = std::fs::read_to_string(&out).unwrap();
        text.lines().map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()).collect::<Vec<_>>()
    };
    let default = alarms("1.0");
    assert!(default.is_empty(), "no alarm for FFC steps under 1 K: {default:?}");
    let tight = alarms("0.2");
    let raised: Vec<_> =
        tight.iter().filter(|a| a["event"] == "raise" && a["kind"] == "camera_bias").collect();
    assert!(!raised.is_empty(), "FFC steps above a 0.2 K bound read as a camera bias: {tight:?}");
    twin()
        .args(["live", "--max-ffc-step-k", "NaN", "--alarms", "/dev/null", "--replay"])
        .arg(&rec)
        .assert()
        .failure()
        .stderr(predicate::str::contains("max_ffc_step_k` is NaN; allowed: a finite number >= 0"));
}
